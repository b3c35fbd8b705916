//! Same seed ⇒ the remote env returns bit-identical observations, rewards, flags and metrics to
//! the local env, over a few thousand steps (three episodes each) with 1 and 4096 cars, in each
//! precision (`sim.precision`).

use halfcar_env::params::Precision;
use halfcar_env::BatchEnv;
use halfcar_protocol::{RemoteEnv, RemoteEnvOptions};
use halfcar_tests::{assert_same_trajectories, config_json, short_config, unique_name, ServerProc};
use std::time::Duration;

fn check(n: usize, steps: u64, seed: u64, precision: Precision) {
    let server = ServerProc::spawn(&unique_name(&format!("determinism{n}{precision:?}")), &[]);
    let mut cfg = short_config();
    cfg.sim.precision = precision;
    let opts = RemoteEnvOptions { timeout: Duration::from_secs(30), ..Default::default() };
    let mut remote = RemoteEnv::connect(&server.name, Some(config_json(&cfg)), n, opts).unwrap();
    let mut local = BatchEnv::new(cfg, n).unwrap();
    let ends = assert_same_trajectories(&mut local, &mut remote, seed, steps);
    assert!(ends >= 2 * n as u64, "episodes ended {ends} times");
}

#[test]
fn one_car_is_bit_identical_over_3000_steps() {
    check(1, 3000, 42, Precision::F64);
}

#[test]
fn one_f32_car_is_bit_identical_over_3000_steps() {
    check(1, 3000, 42, Precision::F32);
}

#[test]
fn batch_of_4096_is_bit_identical_over_2500_steps() {
    check(4096, 2500, 7, Precision::F64);
}

#[test]
fn batch_of_4096_f32_cars_is_bit_identical_over_2500_steps() {
    check(4096, 2500, 7, Precision::F32);
}

#[test]
fn the_server_default_config_is_used_when_none_is_sent() {
    // the server's own --set is its default config; a client sending none gets it
    let server =
        ServerProc::spawn(&unique_name("default-config"), &["--set", "sim.duration=1.0", "--set", "sim.warmup=0.2"]);
    let opts = RemoteEnvOptions { timeout: Duration::from_secs(30), ..Default::default() };
    let mut remote = RemoteEnv::connect(&server.name, None, 3, opts).unwrap();
    let mut local = BatchEnv::new(short_config(), 3).unwrap();
    assert_same_trajectories(&mut local, &mut remote, 1, 1200);
}
