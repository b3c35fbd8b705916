//! Wall time of the benchmark grid: 4 policies (passive, skyhook, lqr, clipped-lqr) ×
//! 4 road classes (A–D) × 3 speeds (10, 20, 30 m/s) × 64 seeds × 10 s episodes, in-process,
//! and the car-steps/s achieved (a plain bench binary: one grid is ~2 M car-steps × 15 … 30,
//! too long for criterion's sampling).
//!
//! Then the scenario grid of `benchmark --scenarios all`: 7 policies (passive, skyhook,
//! groundhook, hybrid, lqr, clipped-lqr and `GRID_POLICY`, a trained policy file, or
//! skyhook@semi_active without one; a relative path is from the workspace root) × the 10
//! built-in scenarios × 64 seeds.
//!
//! `cargo bench -p halfcar-trainer --bench grid` (set `GRID_REPS` for more repetitions; the
//! median is reported). Also `GRID_OUT=DIR` writes the grid's results files there.

use halfcar_env::params::RoadClass;
use halfcar_env::Config;
use halfcar_trainer::bench::{run_grid, write_outputs, Grid};

fn main() {
    // `cargo bench` passes `--bench`; nothing to parse.
    let reps: usize = std::env::var("GRID_REPS").ok().and_then(|s| s.parse().ok()).unwrap_or(3);
    let grid = Grid {
        policies: ["passive", "skyhook", "lqr", "clipped-lqr"].iter().map(|s| s.to_string()).collect(),
        roads: vec![RoadClass::A, RoadClass::B, RoadClass::C, RoadClass::D],
        speeds: vec![10.0, 20.0, 30.0],
        seeds: 64,
        seed: 0,
        env: "local".into(),
        config: Config::default(),
    };
    let (r, med, reps_run) = repeat("grid", reps, || {
        let r = run_grid(&grid, None).expect("grid runs");
        let stats = (r.wall_seconds, r.car_steps, r.threads);
        (r, stats)
    });
    println!(
        "grid 4 policies x 4 roads x 3 speeds x 64 seeds x 10 s: median {:.3} s wall over {} reps, {:.1} M car-steps/s",
        med,
        reps_run,
        r.car_steps as f64 / med / 1e6
    );
    if let Ok(dir) = std::env::var("GRID_OUT") {
        write_outputs(&r, std::path::Path::new(&dir)).expect("outputs written");
        println!("wrote {dir}/results.csv, results.md, j_vs_speed.png, j_vs_speed.svg");
    }
    scenarios(reps);
}

fn scenarios(reps: usize) {
    use halfcar_trainer::scenario::grid::{run_grid, ScenarioGrid};
    use halfcar_trainer::scenario::Library;
    let mut trained = std::env::var("GRID_POLICY").unwrap_or_else(|_| "skyhook@semi_active".into());
    // cargo runs a bench in its crate's folder: a relative file path is taken from the workspace
    // root, where the command was typed (an absolute path, or a policy name, as given)
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    if std::path::Path::new(&trained).is_relative() && root.join(&trained).is_file() {
        trained = root.join(&trained).display().to_string();
    }
    let grid = ScenarioGrid {
        policies: ["passive", "skyhook", "groundhook", "hybrid", "lqr", "clipped-lqr", trained.as_str()]
            .iter()
            .map(|s| s.to_string())
            .collect(),
        scenarios: Library::builtin().scenarios,
        seeds: 64,
        seed: 0,
        config: Config::default(),
    };
    let (r, med, reps_run) = repeat("scenario grid", reps, || {
        let r = run_grid(&grid, None).expect("scenario grid runs");
        let stats = (r.wall_seconds, r.car_steps, r.threads);
        (r, stats)
    });
    println!(
        "scenario grid 7 policies ({trained} the 7th) x {} scenarios x 64 seeds: median {:.3} s wall over {} reps, {:.1} M car-steps/s",
        grid.scenarios.len(),
        med,
        reps_run,
        r.car_steps as f64 / med / 1e6
    );
}

/// Runs `run` `reps` times (at least once), printing each repetition's wall time, car-steps and
/// threads; returns the last result, the median wall time and the repetitions run.
fn repeat<R>(what: &str, reps: usize, mut run: impl FnMut() -> (R, (f64, u64, usize))) -> (R, f64, usize) {
    let mut times = Vec::new();
    let mut last = None;
    for i in 0..reps.max(1) {
        let (r, (wall, steps, threads)) = run();
        println!(
            "{what} rep {i}: {wall:.3} s wall, {steps} car-steps, {:.1} M car-steps/s ({threads} threads)",
            steps as f64 / wall / 1e6
        );
        times.push(wall);
        last = Some(r);
    }
    times.sort_by(|a, b| a.partial_cmp(b).unwrap());
    (last.expect("at least one rep"), times[times.len() / 2], times.len())
}
