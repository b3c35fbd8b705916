//! `halfcar-env bench-ipc`: lockstep round trip (median, p99) and car-steps/s over shared memory
//! (a `halfcar-env serve` child process) versus in-process (`BatchEnv`), on the same run: `ipc`
//! steps through `VecEnv::step` (results copied into the caller's buffers), `ipc-view` through
//! `RemoteEnv::step_view` (results read in shared memory). With N = 1 it also measures `raw`: a
//! bare iceoryx2 request-response echo between this process and a child with the same slice
//! sizes (2 floats out, one N = 1 step response back), busy-polling on both sides: the transport's
//! floor on this machine, in the same run.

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
        let labels = ["local", "ipc", "ipc-view"];
        let mut pooled: [(u64, Duration, Vec<f64>); 3] = Default::default();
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
