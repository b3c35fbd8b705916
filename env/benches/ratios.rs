//! Issue 27's kernel ratio, measured so that it holds on a shared VM: the env's full step against
//! the physics-only kernel (and two richer kernels that bound what any step must add to the bare
//! RK4: `common/physics.rs`), in f64 and f32 at N = 4096, in many short rounds that alternate the
//! variants. Each figure is the median over the rounds and each ratio the median of the rounds'
//! ratios, so that a phase of the machine running slow (the 2-vCPU EPYC VMs change speed by up to
//! 2× for seconds to minutes at a time, which criterion's sequential groups put on one side of a
//! ratio) moves both sides of every ratio.
//!
//! The physics kernels run on a rayon pool of as many threads as the env's step team (the env's
//! own scheduler, from a thread outside any pool: the path of a user's loop, the server and
//! `bench-ipc`), 4 tiles per work item like the env. With `RAYON_NUM_THREADS=1` every variant runs
//! on the calling thread alone: the kernels' own ratio, free of the two threads' hand-over per step
//! (on the Zen 5 VM that hand-over took ~0.4 µs per step in one phase and 4–8 µs in the other, for
//! minutes at a time; in the slow phase the physics kernel on rayon's two threads stepped 4096 cars
//! slower than on one).
//!
//! Run: `cargo bench -p halfcar-env --bench ratios [-- --cars 4096 --rounds 60 --steps 200 --json FILE]`.

use halfcar_env::params::Precision;
use halfcar_env::{BatchEnv, Config};
use halfcar_protocol::{StepBuffers, VecEnv};
use std::time::Instant;

#[path = "common/physics.rs"]
mod physics_only;
use physics_only::{Cars, Level};

struct Args {
    cars: usize,
    rounds: usize,
    steps: usize,
    json: Option<String>,
}

fn parse() -> Args {
    let mut a = Args { cars: 4096, rounds: 60, steps: 200, json: None };
    let mut it = std::env::args().skip(1);
    while let Some(k) = it.next() {
        let mut num = |name: &str| -> usize {
            let v = it.next().unwrap_or_else(|| panic!("{name} needs a value"));
            v.parse().unwrap_or_else(|_| panic!("{name} {v}: not a whole number"))
        };
        match k.as_str() {
            "--cars" => a.cars = num("--cars"),
            "--rounds" => a.rounds = num("--rounds"),
            "--steps" => a.steps = num("--steps"),
            "--json" => a.json = Some(it.next().expect("--json needs a file name")),
            // what `cargo bench` passes to every bench binary
            "--bench" => {}
            other => panic!("unknown argument {other}: --cars N, --rounds N, --steps N, --json FILE"),
        }
    }
    assert!(a.cars > 0 && a.rounds > 0 && a.steps > 0, "--cars, --rounds and --steps must be at least 1");
    a
}

const VARIANTS: [&str; 5] =
    ["physics (RK4)", "physics + outputs", "physics + returns", "full step", "full step, no metrics"];

/// Seconds per step of each variant in each round: `[round][variant]`.
fn measure<R: halfcar_env::real::Real>(p: Precision, a: &Args, pool: &rayon::ThreadPool) -> Vec<[f64; 5]> {
    let mut config = Config::default();
    config.sim.precision = p;
    let n = a.cars;
    let mut cars = Cars::<R>::new(&config, n);
    let mut bare = config.clone();
    bare.sim.metrics = false;
    let mut env = BatchEnv::new(config, n).expect("the default config");
    let mut env_bare = BatchEnv::new(bare, n).expect("the default config without metrics");
    let od = env.spec().obs_dim;
    let (mut obs, mut rew, mut term, mut trunc) = (vec![0f32; n * od], vec![0f32; n], vec![0u8; n], vec![0u8; n]);
    // the `step` bench's action pattern: both damper branches and the clip exercised
    let act: Vec<f32> = (0..2 * n).map(|k| ((k % 7) as f32 - 3.0) / 3.0).collect();
    env.reset(1, &mut obs).expect("reset");
    env_bare.reset(1, &mut obs).expect("reset");
    let mut rounds = Vec::with_capacity(a.rounds);
    // one round of warm-up, not kept
    for r in 0..=a.rounds {
        let mut t = [0.0; 5];
        for (v, level) in [Level::Rk4, Level::Outputs, Level::Returns].into_iter().enumerate() {
            t[v] = pool.install(|| {
                let start = Instant::now();
                for _ in 0..a.steps {
                    cars.step(level);
                }
                start.elapsed().as_secs_f64()
            });
        }
        for (v, e) in [(3, &mut env), (4, &mut env_bare)] {
            let start = Instant::now();
            for _ in 0..a.steps {
                let out =
                    StepBuffers { obs: &mut obs, rewards: &mut rew, terminated: &mut term, truncated: &mut trunc };
                e.step(&act, out).expect("step");
            }
            t[v] = start.elapsed().as_secs_f64();
        }
        if r > 0 {
            rounds.push(t.map(|s| s / a.steps as f64));
        }
    }
    rounds
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let m = v.len() / 2;
    if v.len() % 2 == 1 {
        v[m]
    } else {
        0.5 * (v[m - 1] + v[m])
    }
}

fn main() {
    let a = parse();
    let threads = rayon::current_num_threads();
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("a rayon pool");
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    println!(
        "\n{cpu}, {threads} threads; N = {}; {} alternating rounds of {} steps per variant; medians over the rounds\n",
        a.cars, a.rounds, a.steps
    );
    println!(
        "| precision | kernel | median µs/step | lowest µs | M car-steps/s | rate / physics-only rate | \
         full step rate / this rate (rounds' lowest–highest) |"
    );
    println!("|---|---|---:|---:|---:|---:|---:|");
    let mut json = Vec::new();
    for p in [Precision::F64, Precision::F32] {
        let rounds = if p == Precision::F64 { measure::<f64>(p, &a, &pool) } else { measure::<f32>(p, &a, &pool) };
        let name = if p == Precision::F64 { "f64" } else { "f32" };
        for (v, label) in VARIANTS.iter().enumerate() {
            let t: Vec<f64> = rounds.iter().map(|r| r[v]).collect();
            let med = median(t.clone());
            let low = t.iter().copied().fold(f64::INFINITY, f64::min);
            // the full step's throughput over this kernel's, round by round
            let ratios: Vec<f64> = rounds.iter().map(|r| r[v] / r[3]).collect();
            let (rlo, rhi) = ratios.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), &x| (lo.min(x), hi.max(x)));
            let ratio = median(ratios);
            let rate = a.cars as f64 / med / 1e6;
            // this kernel's throughput over the physics-only kernel's, round by round
            let of_rk4 = median(rounds.iter().map(|r| r[0] / r[v]).collect());
            let ratio_cell = if v >= 3 {
                "-".to_string()
            } else {
                format!("{:.1} % ({:.1}–{:.1})", 100.0 * ratio, 100.0 * rlo, 100.0 * rhi)
            };
            println!(
                "| {name} | {label} | {:.2} | {:.2} | {rate:.0} | {:.1} % | {ratio_cell} |",
                med * 1e6,
                low * 1e6,
                100.0 * of_rk4
            );
            json.push(serde_json::json!({
                "precision": name, "kernel": label, "cars": a.cars, "median_us": med * 1e6,
                "lowest_us": low * 1e6, "car_steps_per_s": rate * 1e6, "of_physics_only": of_rk4,
                "full_step_ratio": ratio, "ratio_range": [rlo, rhi],
            }));
        }
    }
    println!("\n- physics (RK4): the issue's physics-only kernel; + outputs: and the fifth derivative evaluation (the accelerations and tyre forces at the new state); + returns: and the cost and the 9 sensor channels an agent receives");
    println!("- full step: `BatchEnv::step` with the default config (sensors observations, metrics, flags, autoreset); no metrics: with `sim.metrics = false`");
    if let Some(path) = &a.json {
        let text = serde_json::to_string_pretty(&json).expect("numbers serialise");
        std::fs::write(path, text + "\n").unwrap_or_else(|e| panic!("{path}: {e}"));
        println!("- written: {path}");
    }
}
