//! `halfcar-env bench-ipc`: lockstep round trip (median, p99) and car-steps/s over shared memory
//! (a `halfcar-env serve` child process) versus in-process (`BatchEnv`), on the same run: `ipc`
//! steps through `VecEnv::step` (results copied into the caller's buffers), `ipc-view` through
//! `RemoteEnv::step_view` (results read in shared memory).

use anyhow::{Context, Result};
use clap::Args;
use halfcar_env::{BatchEnv, Config};
use halfcar_protocol::{RemoteEnv, RemoteEnvOptions, StepBuffers, VecEnv};
use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// Options of `bench-ipc`.
#[derive(Args, Debug, Clone)]
pub struct BenchArgs {
    /// Batch sizes to measure, comma-separated.
    #[arg(long, value_delimiter = ',', default_values_t = vec![1usize, 4096, 65_536])]
    cars: Vec<usize>,
    /// Seconds of stepping per (batch size, env) measurement.
    #[arg(long, default_value_t = 3.0)]
    seconds: f64,
    /// Alternating local/remote rounds per batch size (the figures pool the rounds).
    #[arg(long, default_value_t = 3)]
    rounds: usize,
    /// Print JSON lines instead of a table.
    #[arg(long)]
    json: bool,
}

/// A `serve` child process, stopped with SIGTERM on drop.
pub struct ServerChild(pub Child);

impl Drop for ServerChild {
    fn drop(&mut self) {
        // SIGTERM lets the server remove its shared memory
        unsafe { libc_kill(self.0.id() as i32, 15) };
        let _ = self.0.wait();
    }
}

extern "C" {
    #[link_name = "kill"]
    fn libc_kill(pid: i32, sig: i32) -> i32;
}

/// Spawns `halfcar-env serve --name NAME` (this executable) and waits for its "ready" line.
pub fn spawn_server(name: &str, max_cars: usize, max_sessions: usize) -> Result<ServerChild> {
    let exe = std::env::current_exe()?;
    let mut child = Command::new(exe)
        .args(["serve", "--name", name, "--max-cars", &max_cars.to_string()])
        .args(["--max-sessions", &max_sessions.to_string()])
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .context("spawning `halfcar-env serve`")?;
    let out = child.stdout.take().expect("piped");
    let mut line = String::new();
    BufReader::new(out).read_line(&mut line)?;
    anyhow::ensure!(line.starts_with("ready"), "server did not start: {line:?}");
    Ok(ServerChild(child))
}

struct Sample {
    steps: u64,
    total: Duration,
    lat: Vec<f64>,
}

/// How a measurement steps: through [`VecEnv::step`] into the caller's buffers, or (remote only)
/// through [`RemoteEnv::step_view`] reading the results in place.
enum Stepper<'a> {
    Copy(&'a mut dyn VecEnv),
    View(&'a mut RemoteEnv),
}

fn measure(env: Stepper<'_>, seconds: f64) -> Result<Sample> {
    let spec = match &env {
        Stepper::Copy(e) => e.spec().clone(),
        Stepper::View(e) => e.spec().clone(),
    };
    let n = spec.num_envs;
    let mut obs = vec![0.0f32; n * spec.obs_dim];
    let mut rew = vec![0.0f32; n];
    let mut term = vec![0u8; n];
    let mut trunc = vec![0u8; n];
    let actions = vec![0.0f32; n * spec.act_dim];
    let mut step: Box<dyn FnMut() -> Result<(), halfcar_protocol::EnvError>> = match env {
        Stepper::Copy(env) => {
            env.reset(7, &mut obs)?;
            Box::new(move || {
                env.step(
                    &actions,
                    StepBuffers { obs: &mut obs, rewards: &mut rew, terminated: &mut term, truncated: &mut trunc },
                )
            })
        }
        Stepper::View(env) => {
            env.reset(7, &mut obs)?;
            // the caller reads the results where the server wrote them; like the copying rows,
            // nothing here reads them beyond one value (the view must not be optimised away)
            Box::new(move || env.step_view(&actions, |v| std::hint::black_box(v.rewards[0])).map(|_| ()))
        }
    };
    // warm-up
    let warm = Instant::now();
    while warm.elapsed() < Duration::from_millis(200) {
        step()?;
    }
    let mut lat = Vec::new();
    let start = Instant::now();
    let budget = Duration::from_secs_f64(seconds);
    let mut steps = 0u64;
    while start.elapsed() < budget {
        let t = Instant::now();
        step()?;
        lat.push(t.elapsed().as_secs_f64() * 1e6);
        steps += 1;
    }
    Ok(Sample { steps, total: start.elapsed(), lat })
}

fn quantile(sorted: &[f64], q: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

/// Runs the benchmark.
pub fn run(a: BenchArgs) -> Result<()> {
    let max = a.cars.iter().copied().max().unwrap_or(1);
    let name = format!("bench-ipc-{}", std::process::id());
    let _server = spawn_server(&name, max, 3)?;
    let config = Config::default();
    let json: serde_json::Value = serde_json::from_str(&config.to_json())?;
    if !a.json {
        println!(
            "{:>7} {:>7} {:>12} {:>12} {:>14} {:>8}",
            "cars", "env", "median µs", "p99 µs", "car-steps/s", "steps"
        );
    }
    for &n in &a.cars {
        let mut local = BatchEnv::new(config.clone(), n)?;
        let mut remote = RemoteEnv::connect(&name, Some(json.clone()), n, RemoteEnvOptions::default())?;
        let mut viewed = RemoteEnv::connect(&name, Some(json.clone()), n, RemoteEnvOptions::default())?;
        let labels = ["local", "ipc", "ipc-view"];
        let mut pooled: [(u64, Duration, Vec<f64>); 3] = Default::default();
        for _ in 0..a.rounds.max(1) {
            let envs =
                [Stepper::Copy(&mut local), Stepper::Copy(&mut remote as &mut dyn VecEnv), Stepper::View(&mut viewed)];
            for (i, env) in envs.into_iter().enumerate() {
                let s = measure(env, a.seconds / a.rounds.max(1) as f64)?;
                pooled[i].0 += s.steps;
                pooled[i].1 += s.total;
                pooled[i].2.extend(s.lat);
            }
        }
        remote.close()?;
        viewed.close()?;
        let mut rate = [0.0; 3];
        for (i, label) in labels.iter().enumerate() {
            let (steps, total, lat) = &mut pooled[i];
            lat.sort_by(f64::total_cmp);
            let (med, p99) = (quantile(lat, 0.5), quantile(lat, 0.99));
            rate[i] = *steps as f64 * n as f64 / total.as_secs_f64();
            if a.json {
                println!(
                    "{}",
                    serde_json::json!({"cars": n, "env": label, "median_us": med, "p99_us": p99,
                        "car_steps_per_s": rate[i], "steps": steps})
                );
            } else {
                println!("{n:>7} {label:>7} {med:>12.2} {p99:>12.2} {:>14.4e} {steps:>8}", rate[i]);
            }
        }
        if !a.json {
            for (label, r) in labels.iter().zip(&rate).skip(1) {
                println!("{n:>7} {:>7} {label:>12} {:>12} {:>13.1}%", "ratio", "", 100.0 * r / rate[0]);
            }
        }
    }
    Ok(())
}
