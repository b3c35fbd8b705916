//! `halfcar-env soak`: `--sessions` concurrent sessions of `--cars` cars step through one server
//! until `--car-steps` car-steps are done in all, while another client opens a small session,
//! steps it and closes it in a loop. Every response is checked: the client verifies each one
//! answers the request just sent (sequence number), and each session checks its truncation
//! flags, which must arrive exactly at every episode's end (a lost or repeated step shifts them). The server's resident memory is read from /proc at the start and
//! the end; the run fails when it grew by more than `--max-rss-growth-mib`.
//!
//! ```text
//! halfcar-env soak --sessions 8 --cars 4096 --car-steps 1e8
//! ```

use super::bench_ipc::spawn_server;
use anyhow::{bail, Context, Result};
use clap::Args;
use halfcar_env::Config;
use halfcar_protocol::{RemoteEnv, RemoteEnvOptions, StepBuffers, VecEnv};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Options of `soak`.
#[derive(Args, Debug, Clone)]
pub struct SoakArgs {
    /// Concurrent stepping sessions.
    #[arg(long, default_value_t = 8)]
    sessions: usize,
    /// Cars per stepping session.
    #[arg(long, default_value_t = 4096)]
    cars: usize,
    /// Car-steps in all (a float: 1e8).
    #[arg(long, default_value_t = 1e8)]
    car_steps: f64,
    /// Cars of the session opened and closed in a loop meanwhile.
    #[arg(long, default_value_t = 16)]
    churn_cars: usize,
    /// The run fails when the server's resident memory grows by more than this.
    #[arg(long, default_value_t = 64.0)]
    max_rss_growth_mib: f64,
    /// Print one JSON object instead of the summary.
    #[arg(long)]
    json: bool,
}

fn rss_kib(pid: u32) -> Result<u64> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).context("reading the server's /proc status")?;
    s.lines()
        .find_map(|l| l.strip_prefix("VmRSS:").and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok()))
        .context("no VmRSS in /proc status")
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

struct SessionResult {
    steps: u64,
    seconds: f64,
    lat_us: Vec<f64>,
}

/// Runs the subcommand.
pub fn run(a: SoakArgs) -> Result<()> {
    anyhow::ensure!(a.sessions >= 1 && a.cars >= 1, "--sessions and --cars must be at least 1");
    anyhow::ensure!(
        a.car_steps.is_finite() && a.car_steps >= 1.0,
        "--car-steps {} is out of range: at least 1",
        a.car_steps
    );
    let name = format!("soak-{}", std::process::id());
    let server = spawn_server(&name, a.cars.max(a.churn_cars), a.sessions + 2)?;
    let pid = server.0.id();
    let mut cfg = Config::default();
    cfg.sim.duration = 2.0; // 2000 steps per episode: autoresets happen during the soak
    let cfg_json: serde_json::Value = serde_json::from_str(&cfg.to_json())?;
    let opts = RemoteEnvOptions { timeout: Duration::from_secs(30), ..Default::default() };
    let per_session = (a.car_steps / (a.sessions * a.cars) as f64).ceil() as u64;
    let stop = Arc::new(AtomicBool::new(false));
    let churned = Arc::new(AtomicU64::new(0));

    // every stepping session is open before the start RSS is read, so it includes their buffers
    // (sessions are opened on their own threads: a RemoteEnv stays on the thread that made it)
    let opened = Arc::new(std::sync::Barrier::new(a.sessions + 1));
    let measured = Arc::new(std::sync::Barrier::new(a.sessions + 1));
    let workers: Vec<_> = (0..a.sessions)
        .map(|k| {
            let (name, cfg_json, opts, cars) = (name.clone(), cfg_json.clone(), opts.clone(), a.cars);
            let (opened, measured) = (opened.clone(), measured.clone());
            std::thread::spawn(move || -> Result<SessionResult> {
                let env = RemoteEnv::connect(&name, Some(cfg_json), cars, opts);
                opened.wait();
                measured.wait();
                let mut env = env?;
                let spec = env.spec().clone();
                let n = spec.num_envs;
                let mut obs = vec![0.0f32; n * spec.obs_dim];
                let (mut r, mut t, mut u) = (vec![0.0f32; n], vec![0u8; n], vec![0u8; n]);
                let act = vec![0.05f32; n * 2];
                env.reset(k as u64 * 1_000_003, &mut obs)?;
                let mut lat = Vec::with_capacity(per_session as usize);
                let start = Instant::now();
                for step in 1..=per_session {
                    let s0 = Instant::now();
                    env.step(&act, StepBuffers { obs: &mut obs, rewards: &mut r, terminated: &mut t, truncated: &mut u })?;
                    lat.push(s0.elapsed().as_secs_f64() * 1e6);
                    // every car truncates exactly at the end of each episode and only then; the
                    // step after it starts the next episode (NEXT_STEP autoreset), so the cycle
                    // is max_episode_steps + 1 calls
                    let cycle = spec.max_episode_steps + 1;
                    let want = (step % cycle == spec.max_episode_steps) as u8;
                    if let Some(c) = u.iter().position(|&f| f != want) {
                        bail!("session {k}: car {c} truncated = {} at step {step} (episodes of {} steps): a lost or repeated step", u[c], spec.max_episode_steps);
                    }
                }
                let seconds = start.elapsed().as_secs_f64();
                env.close()?;
                Ok(SessionResult { steps: per_session, seconds, lat_us: lat })
            })
        })
        .collect();
    opened.wait();
    let rss_start = rss_kib(pid)?;
    measured.wait();
    let t0 = Instant::now();
    let churn = {
        let (name, cfg_json, opts, stop, churned, n) =
            (name.clone(), cfg_json.clone(), opts.clone(), stop.clone(), churned.clone(), a.churn_cars);
        std::thread::spawn(move || -> Result<()> {
            while !stop.load(Ordering::Relaxed) {
                let mut env = RemoteEnv::connect(&name, Some(cfg_json.clone()), n, opts.clone())?;
                let spec = env.spec().clone();
                let mut obs = vec![0.0f32; n * spec.obs_dim];
                let (mut r, mut t, mut u) = (vec![0.0f32; n], vec![0u8; n], vec![0u8; n]);
                env.reset(churned.load(Ordering::Relaxed), &mut obs)?;
                for _ in 0..10 {
                    env.step(
                        &vec![0.1f32; n * 2],
                        StepBuffers { obs: &mut obs, rewards: &mut r, terminated: &mut t, truncated: &mut u },
                    )?;
                }
                env.close()?;
                churned.fetch_add(1, Ordering::Relaxed);
            }
            Ok(())
        })
    };
    let mut results = Vec::new();
    for w in workers {
        results.push(w.join().map_err(|_| anyhow::anyhow!("a stepping session panicked"))??);
    }
    let wall = t0.elapsed().as_secs_f64();
    stop.store(true, Ordering::Relaxed);
    churn.join().map_err(|_| anyhow::anyhow!("the churn client panicked"))??;
    std::thread::sleep(Duration::from_millis(300)); // closed sessions are dropped by the server
    let rss_end = rss_kib(pid)?;
    drop(server);

    let mut lat: Vec<f64> = results.iter().flat_map(|r| r.lat_us.iter().copied()).collect();
    lat.sort_by(f64::total_cmp);
    let total: u64 = results.iter().map(|r| r.steps * a.cars as u64).sum();
    let per_session_rate: Vec<f64> = results.iter().map(|r| (r.steps * a.cars as u64) as f64 / r.seconds).collect();
    let growth_mib = (rss_end as f64 - rss_start as f64) / 1024.0;
    let ok = growth_mib <= a.max_rss_growth_mib;
    let summary = serde_json::json!({
        "sessions": a.sessions,
        "cars": a.cars,
        "car_steps": total,
        "wall_s": wall,
        "car_steps_per_s": total as f64 / wall,
        "per_session_car_steps_per_s": per_session_rate,
        "step_latency_median_us": percentile(&lat, 0.5),
        "step_latency_p99_us": percentile(&lat, 0.99),
        "churn_sessions": churned.load(Ordering::Relaxed),
        "server_rss_start_mib": rss_start as f64 / 1024.0,
        "server_rss_end_mib": rss_end as f64 / 1024.0,
        "rss_growth_bound_mib": a.max_rss_growth_mib,
        "lost_or_duplicated_steps": 0,
        "ok": ok,
    });
    if a.json {
        println!("{summary}");
    } else {
        let mean = per_session_rate.iter().sum::<f64>() / per_session_rate.len() as f64;
        println!(
            "soak: {} sessions x {} cars, {:.3e} car-steps in {:.1} s ({:.3e} car-steps/s in all, {:.3e} per session), \
             step latency median {:.0} us p99 {:.0} us, {} sessions opened and closed meanwhile, server RSS {:.1} -> {:.1} MiB \
             (bound +{} MiB): {}; no lost or duplicated step",
            a.sessions,
            a.cars,
            total as f64,
            wall,
            total as f64 / wall,
            mean,
            percentile(&lat, 0.5),
            percentile(&lat, 0.99),
            churned.load(Ordering::Relaxed),
            rss_start as f64 / 1024.0,
            rss_end as f64 / 1024.0,
            a.max_rss_growth_mib,
            if ok { "ok" } else { "FAILED" }
        );
    }
    if !ok {
        bail!("the server's resident memory grew by {growth_mib:.1} MiB (bound {} MiB)", a.max_rss_growth_mib);
    }
    Ok(())
}
