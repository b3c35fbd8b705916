//! `halfcar-train benchmark`: a policy × road × speed × seed grid, written as CSV, Markdown and
//! plots (see [`crate::bench`] for the batching, the paired comparison and the statistics).
//!
//! ```text
//! halfcar-train benchmark --policies passive,skyhook,lqr,clipped-lqr --roads A,B,C,D \
//!     --speeds 10,20,30 --seeds 64 --out bench-out
//! ```

use crate::bench::{run_grid, write_outputs, Grid};
use halfcar_env::params::RoadClass;
use halfcar_env::Config;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;

/// Arguments of `halfcar-train benchmark`.
#[derive(clap::Args, Debug)]
pub struct BenchmarkArgs {
    /// Comma-separated policies (baseline names, NAME@MODE:c=GAIN:alpha=A, or policy files);
    /// `passive` is always run as the reference.
    #[arg(long, value_delimiter = ',', default_value = "passive,skyhook,lqr,clipped-lqr")]
    pub policies: Vec<String>,
    /// Comma-separated ISO 8608 road classes (A..H).
    #[arg(long, value_delimiter = ',', default_value = "A,B,C,D")]
    pub roads: Vec<String>,
    /// Comma-separated speeds, m/s.
    #[arg(long, value_delimiter = ',', default_value = "10,20,30")]
    pub speeds: Vec<f64>,
    /// Cars (independent roads, common to every policy) per cell.
    #[arg(long, default_value_t = 64)]
    pub seeds: usize,
    /// Reset seed (car s of every cell uses road stream seed + s).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output directory.
    #[arg(long, default_value = "benchmark")]
    pub out: PathBuf,
    /// TOML config file (MODEL.md defaults when absent); each cell sets road.class and road.speed.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Config overrides `section.key=value` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// `local` (in-process, cells in parallel) or `ipc:NAME` (a `halfcar-env serve --name NAME`).
    #[arg(long, default_value = "local")]
    pub env: String,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// Runs the subcommand.
pub fn run(args: BenchmarkArgs) -> anyhow::Result<()> {
    let config = Config::load(args.config.as_deref(), &args.set)?;
    let roads = args
        .roads
        .iter()
        .map(|r| RoadClass::parse(r).ok_or_else(|| anyhow::anyhow!("--roads: {r:?} is not an ISO 8608 class A..H")))
        .collect::<anyhow::Result<Vec<_>>>()?;
    for &v in &args.speeds {
        if !(v > 0.0 && v <= 100.0) {
            anyhow::bail!("--speeds: {v} is out of range: a speed > 0 and <= 100 m/s");
        }
    }
    let grid = Grid {
        policies: args.policies.iter().map(|s| s.trim().to_string()).filter(|s| !s.is_empty()).collect(),
        roads,
        speeds: args.speeds.clone(),
        seeds: args.seeds,
        seed: args.seed,
        env: args.env.clone(),
        config,
    };
    let pb = if args.quiet { ProgressBar::hidden() } else { ProgressBar::new(grid.car_steps()) };
    pb.set_style(
        ProgressStyle::with_template(
            "{elapsed_precise} [{bar:40}] {percent:>3}% {human_pos}/{human_len} car-steps, eta {eta}",
        )
        .expect("valid template")
        .progress_chars("=> "),
    );
    let results = run_grid(&grid, Some(&pb))?;
    pb.finish_and_clear();
    let rows = write_outputs(&results, &args.out)?;
    eprintln!(
        "{} runs ({} policies x {} roads x {} speeds, {} seeds): {:.2} s wall, {} car-steps, {:.1} M car-steps/s",
        rows.len(),
        grid.policies_run().len(),
        grid.roads.len(),
        grid.speeds.len(),
        grid.seeds,
        results.wall_seconds,
        results.car_steps,
        results.car_steps_per_second() / 1e6
    );
    for f in ["results.csv", "results.md", "j_vs_speed.png", "j_vs_speed.svg"] {
        eprintln!("wrote {}", args.out.join(f).display());
    }
    Ok(())
}
