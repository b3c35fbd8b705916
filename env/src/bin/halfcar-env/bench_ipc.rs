//! `halfcar-env bench-ipc`: lockstep round trip (median, p99) and car-steps/s over shared memory
//! (a `halfcar-env serve` child process) versus in-process (`BatchEnv`), on the same run: `ipc`
//! steps through `VecEnv::step` (results copied into the caller's buffers), `ipc-view` through
//! `RemoteEnv::step_view` (results read in shared memory). With N = 1 it also measures `raw`: a
//! bare iceoryx2 request-response echo between this process and a child with the same slice
//! sizes (2 floats out, one N = 1 step response back), busy-polling on both sides: the transport's
//! floor on this machine, in the same run. With N > 1 it also measures `xcore`: the step's bytes
//! (the request's actions, the response's results) handed between two threads pinned to
//! different cores, one side writing the actions and reading the results, the other reading the
//! actions and writing the results, in lockstep with no transport at all; and `1core`, the same
//! on one thread. Their difference is the cost of moving a batch between cores that any
//! two-process env pays on top of the in-process step (whose caller finds its buffers in its own
//! core's cache), and so gives the ceiling of the `ipc` ratio.
//!
//! `--config FILE` and `--set SECTION.KEY=VALUE` configure the env of every row (the local one
//! and the server's session alike), as for `simulate`; without them the defaults.

use anyhow::{Context, Result};
use clap::Args;
use halfcar_env::BatchEnv;
use halfcar_protocol::wire::Layout;
use halfcar_protocol::{RemoteEnv, RemoteEnvOptions, StepBuffers, VecEnv};
use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// Options of `bench-ipc`.
#[derive(Args, Debug, Clone)]
pub struct BenchArgs {
    // the env's config, for the local and the remote envs alike
    #[command(flatten)]
    config: super::ConfigArgs,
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
    /// Measure the in-process env alone (the `local` rows; no server, no remote or floor rows):
    /// what `python-client/benchmarks/bench_peer.py` runs in short rounds between its numpy rows.
    #[arg(long)]
    local_only: bool,
    /// Internal: run the raw echo responder of service NAME (the child of the `raw` row).
    #[arg(long, hide = true, value_name = "NAME")]
    echo_server: Option<String>,
}

/// Floats of an N = 1 step: request (2 actions) and response (9 sensors, reward, 2 flag words).
const RAW_REQUEST: usize = 2;
const RAW_RESPONSE: usize = 9 + 1 + 2;

/// The raw echo service: `[f32]` requests and responses, no user headers.
type EchoService = iceoryx2::service::port_factory::request_response::PortFactory<
    iceoryx2::prelude::ipc::Service,
    [f32],
    (),
    [f32],
    (),
>;

fn echo_service(node: &iceoryx2::prelude::Node<iceoryx2::prelude::ipc::Service>, name: &str) -> Result<EchoService> {
    use iceoryx2::prelude::*;
    let n = ServiceName::new(name).map_err(|e| anyhow::anyhow!("service name {name:?}: {e:?}"))?;
    node.service_builder(&n)
        .request_response::<[f32], [f32]>()
        .max_active_requests_per_client(1)
        .max_response_buffer_size(1)
        .open_or_create()
        .map_err(|e| anyhow::anyhow!("echo service {name}: {e:?}"))
}

/// The child of the `raw` row: answers every request with `RAW_RESPONSE` zeros, busy-polling,
/// until SIGTERM (sent by the benchmark when it ends or dies, see [`die_with_parent`]).
fn echo_server(name: &str) -> Result<()> {
    use iceoryx2::prelude::*;
    halfcar_protocol::wire::quiet_iceoryx2_logs();
    let node = NodeBuilder::new().create::<ipc::Service>().map_err(|e| anyhow::anyhow!("node: {e:?}"))?;
    let svc = echo_service(&node, name)?;
    let server = svc
        .server_builder()
        .initial_max_slice_len(RAW_RESPONSE)
        .create()
        .map_err(|e| anyhow::anyhow!("echo server: {e:?}"))?;
    println!("ready");
    use std::io::Write;
    std::io::stdout().flush()?;
    let zeros = [0f32; RAW_RESPONSE];
    let mut polls = 0u32;
    loop {
        while let Some(req) = server.receive().map_err(|e| anyhow::anyhow!("receive: {e:?}"))? {
            let resp = req.loan_slice_uninit(RAW_RESPONSE).map_err(|e| anyhow::anyhow!("loan: {e:?}"))?;
            resp.write_from_slice(&zeros).send().map_err(|e| anyhow::anyhow!("send: {e:?}"))?;
        }
        polls = polls.wrapping_add(1);
        if polls % 65_536 == 0 && node.wait(Duration::ZERO).is_err() {
            return Ok(()); // SIGTERM
        }
        std::hint::spin_loop();
    }
}

/// Round trips of the raw echo for `seconds` (after a 200 ms warm-up), µs each.
fn raw_round_trips(seconds: f64) -> Result<Vec<f64>> {
    use iceoryx2::prelude::*;
    let name = format!("halfcar-bench-raw-{}", std::process::id());
    let exe = std::env::current_exe()?;
    let mut child = die_with_parent(&mut Command::new(exe))
        .args(["bench-ipc", "--echo-server", &name])
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .context("spawning the raw echo responder")?;
    let out = child.stdout.take().expect("piped");
    let child = ServerChild(child);
    let mut line = String::new();
    BufReader::new(out).read_line(&mut line)?;
    anyhow::ensure!(line.starts_with("ready"), "echo responder did not start: {line:?}");
    let node = NodeBuilder::new().create::<ipc::Service>().map_err(|e| anyhow::anyhow!("node: {e:?}"))?;
    let svc = echo_service(&node, &name)?;
    let client = svc
        .client_builder()
        .initial_max_slice_len(RAW_REQUEST)
        .create()
        .map_err(|e| anyhow::anyhow!("echo client: {e:?}"))?;
    let actions = [0f32; RAW_REQUEST];
    let once = || -> Result<f64> {
        let t = Instant::now();
        let req = client.loan_slice_uninit(RAW_REQUEST).map_err(|e| anyhow::anyhow!("loan: {e:?}"))?;
        let pending = req.write_from_slice(&actions).send().map_err(|e| anyhow::anyhow!("send: {e:?}"))?;
        let deadline = t + Duration::from_secs(5);
        loop {
            if let Some(r) = pending.receive().map_err(|e| anyhow::anyhow!("receive: {e:?}"))? {
                std::hint::black_box(r.payload()[0]);
                return Ok(t.elapsed().as_secs_f64() * 1e6);
            }
            anyhow::ensure!(Instant::now() < deadline, "the raw echo responder did not answer within 5 s");
            std::hint::spin_loop();
        }
    };
    let warm = Instant::now();
    while warm.elapsed() < Duration::from_millis(200) {
        once()?;
    }
    let mut lat = Vec::new();
    let start = Instant::now();
    while start.elapsed().as_secs_f64() < seconds {
        lat.push(once()?);
    }
    drop(client);
    drop(child);
    Ok(lat)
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
    #[link_name = "sched_setaffinity"]
    fn libc_sched_setaffinity(pid: i32, size: usize, mask: *const u64) -> i32;
    #[link_name = "sched_getaffinity"]
    fn libc_sched_getaffinity(pid: i32, size: usize, mask: *mut u64) -> i32;
    #[link_name = "kill"]
    fn libc_kill(pid: i32, sig: i32) -> i32;
    #[link_name = "prctl"]
    fn libc_prctl(option: i32, arg2: u64, arg3: u64, arg4: u64, arg5: u64) -> i32;
}

/// Makes the command's child receive SIGTERM when this process dies (also by SIGKILL), so a
/// killed benchmark leaves no server or echo child behind. Linux ties this to the spawning
/// thread: `bench-ipc` and `soak` spawn from their main thread.
fn die_with_parent(cmd: &mut Command) -> &mut Command {
    use std::os::unix::process::CommandExt;
    const PR_SET_PDEATHSIG: i32 = 1;
    // SAFETY: prctl is async-signal-safe; the closure allocates nothing
    unsafe {
        cmd.pre_exec(|| {
            libc_prctl(PR_SET_PDEATHSIG, 15, 0, 0, 0);
            Ok(())
        })
    }
}

/// Spawns `halfcar-env serve --name NAME` (this executable) and waits for its "ready" line.
pub fn spawn_server(name: &str, max_cars: usize, max_sessions: usize) -> Result<ServerChild> {
    let exe = std::env::current_exe()?;
    let mut child = die_with_parent(&mut Command::new(exe))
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

/// Pins the calling thread to `cpu` (false if the kernel refused, e.g. the CPU is not ours).
fn pin_to(cpu: usize) -> bool {
    let mut mask = [0u64; 16]; // a 1024-bit cpu_set_t
    if cpu >= 64 * mask.len() {
        return false;
    }
    mask[cpu / 64] |= 1 << (cpu % 64);
    // SAFETY: the mask outlives the call and its size is passed
    unsafe { libc_sched_setaffinity(0, std::mem::size_of_val(&mask), mask.as_ptr()) == 0 }
}

/// A buffer written by one thread and read by another, each in its turn of a lockstep whose
/// Release/Acquire on the turn counter orders the accesses (so there is no data race).
struct Shared(std::cell::UnsafeCell<Vec<f32>>);

// SAFETY: accessed only as `xcore_round_trips` describes: one side at a time, ordered by `turn`.
unsafe impl Sync for Shared {}

impl Shared {
    fn new(n: usize) -> Self {
        Self(std::cell::UnsafeCell::new(vec![0.0; n]))
    }
    /// SAFETY: the caller holds the turn.
    #[allow(clippy::mut_from_ref)]
    unsafe fn get(&self) -> &mut [f32] {
        &mut *self.0.get()
    }
}

/// Reads every element (vectorised; the sum of the bit patterns keeps the loop from being elided).
fn read_all(v: &[f32]) -> u32 {
    v.iter().fold(0u32, |a, x| a.wrapping_add(x.to_bits()))
}

/// The `xcore` row: round trips (µs) of a step's bytes, `request` f32 out and `response` f32 back,
/// as the copying client moves them: this side writes the request and then reads the response;
/// the other reads the request and then writes the response. With `cross`, the other side is a
/// thread pinned to the second CPU of this process's mask and this one to the first for the row
/// (then restored); without it both sides run on this thread (the same bytes through one core's
/// cache, as in-process). `None` where two CPUs or pinning are not available, or the other side
/// stalled past the deadline.
fn xcore_round_trips(request: usize, response: usize, seconds: f64, cross: bool) -> Option<Vec<f64>> {
    use std::sync::atomic::{AtomicBool, AtomicU64, Ordering::*};
    let (req, resp) = (Shared::new(request), Shared::new(response));
    let serve = |t: u64| {
        // SAFETY: this side's turn (odd `t`): the client wrote the request and waits
        let sum = read_all(unsafe { req.get() });
        unsafe { resp.get() }.fill(f32::from_bits(sum ^ t as u32));
    };
    if !cross {
        return Some(timed_rounds(seconds, |t| {
            unsafe { req.get() }.fill(t as f32);
            serve(t + 1);
            std::hint::black_box(read_all(unsafe { resp.get() }));
            true
        }));
    }
    // the first two CPUs this process may run on
    let saved = affinity()?;
    let mut cpus = (0..64 * saved.len()).filter(|&c| saved[c / 64] >> (c % 64) & 1 == 1);
    let (c0, c1) = (cpus.next()?, cpus.next()?);
    let turn = AtomicU64::new(0);
    let stop = AtomicBool::new(false);
    let pinned = AtomicBool::new(true);
    let deadline = Instant::now() + Duration::from_secs_f64(seconds + 5.1);
    let lat = std::thread::scope(|sc| {
        sc.spawn(|| {
            pinned.fetch_and(pin_to(c1), SeqCst);
            let mut seen = 0;
            while !stop.load(Acquire) && Instant::now() < deadline {
                let t = turn.load(Acquire);
                if t == seen || t % 2 == 0 {
                    std::hint::spin_loop();
                    continue;
                }
                seen = t;
                serve(t);
                turn.store(t + 1, Release);
            }
        });
        pinned.fetch_and(pin_to(c0), SeqCst);
        let lat = timed_rounds(seconds, |t| {
            if !pinned.load(SeqCst) {
                return false;
            }
            // SAFETY: this side's turn (even `t`): the other side is done with both buffers
            unsafe { req.get() }.fill(t as f32);
            turn.store(t + 1, Release);
            while turn.load(Acquire) != t + 2 {
                if Instant::now() > deadline {
                    // the other side stalled (or is still writing): no more rounds, no reading
                    pinned.store(false, SeqCst);
                    return false;
                }
                std::hint::spin_loop();
            }
            std::hint::black_box(read_all(unsafe { resp.get() }));
            true
        });
        stop.store(true, Release);
        lat
    });
    // SAFETY: as in `pin_to`
    unsafe { libc_sched_setaffinity(0, std::mem::size_of_val(&saved), saved.as_ptr()) };
    (pinned.load(SeqCst) && !lat.is_empty()).then_some(lat)
}

/// Times `round(t)` for t = 0, 2, 4, ... during `seconds` after 100 ms of warm-up, in µs; stops
/// at the first round that returns false (not counted).
fn timed_rounds(seconds: f64, mut round: impl FnMut(u64) -> bool) -> Vec<f64> {
    let start = Instant::now();
    let measured = start + Duration::from_millis(100);
    let end = measured + Duration::from_secs_f64(seconds);
    let mut lat = Vec::new();
    let mut t = 0u64;
    while Instant::now() < end {
        let t0 = Instant::now();
        if !round(t) {
            break;
        }
        if t0 >= measured {
            lat.push(t0.elapsed().as_secs_f64() * 1e6);
        }
        t += 2;
    }
    lat
}

/// The calling thread's CPU mask (a 1024-bit cpu_set_t), to restore after a pinned row.
fn affinity() -> Option<[u64; 16]> {
    let mut mask = [0u64; 16];
    // SAFETY: the kernel writes at most `size` bytes into the mask
    (unsafe { libc_sched_getaffinity(0, std::mem::size_of_val(&mask), mask.as_mut_ptr()) } >= 0).then_some(mask)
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
    if let Some(name) = &a.echo_server {
        return echo_server(name);
    }
    // before the server starts, so that a config error leaves no child behind
    let config = a.config.load()?;
    let max = a.cars.iter().copied().max().unwrap_or(1);
    let name = format!("bench-ipc-{}", std::process::id());
    let _server = if a.local_only { None } else { Some(spawn_server(&name, max, 3)?) };
    let labels: &[&str] = if a.local_only { &["local"] } else { &["local", "ipc", "ipc-view"] };
    let json: serde_json::Value = serde_json::from_str(&config.to_json())?;
    if !a.json {
        println!(
            "{:>7} {:>7} {:>12} {:>12} {:>14} {:>8}",
            "cars", "env", "median µs", "p99 µs", "car-steps/s", "steps"
        );
    }
    for &n in &a.cars {
        let mut local = BatchEnv::new(config.clone(), n)?;
        let mut pooled: Vec<(u64, Duration, Vec<f64>)> = vec![Default::default(); labels.len()];
        let per_round = a.seconds / a.rounds.max(1) as f64;
        for _ in 0..a.rounds.max(1) {
            // each remote row has the server to itself, as one client would: a second open
            // session costs every request a poll of its port (~0.1-0.2 µs at N = 1)
            for (i, pool) in pooled.iter_mut().enumerate() {
                let s = if i == 0 {
                    measure(Stepper::Copy(&mut local), per_round)?
                } else {
                    let mut remote = RemoteEnv::connect(&name, Some(json.clone()), n, RemoteEnvOptions::default())?;
                    let s = if i == 1 {
                        measure(Stepper::Copy(&mut remote as &mut dyn VecEnv), per_round)?
                    } else {
                        measure(Stepper::View(&mut remote), per_round)?
                    };
                    remote.close()?;
                    s
                };
                pool.0 += s.steps;
                pool.1 += s.total;
                pool.2.extend(s.lat);
            }
        }
        let mut rate = vec![0.0; labels.len()];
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
        if a.local_only {
            continue;
        }
        if n > 1 {
            // the hand-over floor: the step's bytes between two cores, against one core
            let layout = Layout::of(local.spec());
            let (rq, rs) = (layout.request_len(), layout.step_response_len());
            let rows = [("xcore", true), ("1core", false)]
                .map(|(label, cross)| (label, xcore_round_trips(rq, rs, a.seconds / 6.0, cross)));
            let mut medians = [f64::NAN; 2];
            for (k, (label, lat)) in rows.into_iter().enumerate() {
                let Some(mut lat) = lat else { continue };
                lat.sort_by(f64::total_cmp);
                let (med, p99) = (quantile(&lat, 0.5), quantile(&lat, 0.99));
                medians[k] = med;
                if a.json {
                    println!(
                        "{}",
                        serde_json::json!({"cars": n, "env": label, "median_us": med, "p99_us": p99, "steps": lat.len()})
                    );
                } else {
                    println!("{n:>7} {label:>7} {med:>12.2} {p99:>12.2} {:>14} {:>8}", "-", lat.len());
                }
            }
            // the in-process step already moves its bytes through one core; a remote one adds
            // the difference, so the copying row's ratio cannot exceed local / (local + extra)
            let extra = medians[0] - medians[1];
            if !a.json && extra.is_finite() {
                let local_us = n as f64 / rate[0] * 1e6;
                println!(
                    "{n:>7} {:>7} {:>12} {:>12} {:>13.1}%   (hand-over {extra:.1} µs per step)",
                    "ceiling",
                    "ipc",
                    "",
                    100.0 * local_us / (local_us + extra.max(0.0))
                );
            }
        }
        if n == 1 {
            let mut lat = raw_round_trips(a.seconds / 3.0)?;
            lat.sort_by(f64::total_cmp);
            let (med, p99) = (quantile(&lat, 0.5), quantile(&lat, 0.99));
            if a.json {
                println!(
                    "{}",
                    serde_json::json!({"cars": 1, "env": "raw", "median_us": med, "p99_us": p99, "steps": lat.len()})
                );
            } else {
                println!("{n:>7} {:>7} {med:>12.2} {p99:>12.2} {:>14} {:>8}", "raw", "-", lat.len());
            }
        }
    }
    Ok(())
}
