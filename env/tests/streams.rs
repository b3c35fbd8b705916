//! `road.streams`: a batch of P·K cars holding P controllers on the same K roads (what the GA
//! and the Ray evaluator of the Python client need over the protocol).

use halfcar_env::{BatchEnv, Config};
use halfcar_protocol::{StepBuffers, VecEnv};

/// Observations of every step of `cars` cars with per-car actions `act(car, step)`.
fn trace(c: &Config, cars: usize, steps: usize, act: &dyn Fn(usize, usize) -> f32) -> Vec<Vec<f32>> {
    let mut env = BatchEnv::new(c.clone(), cars).unwrap();
    let od = env.spec().obs_dim;
    let mut obs = vec![0f32; cars * od];
    env.reset(1234, &mut obs).unwrap();
    let (mut r, mut te, mut tr) = (vec![0f32; cars], vec![0u8; cars], vec![0u8; cars]);
    let mut out = vec![obs.clone()];
    for k in 0..steps {
        let a: Vec<f32> = (0..cars * 2).map(|i| act(i / 2, k)).collect();
        env.step(&a, StepBuffers { obs: &mut obs, rewards: &mut r, terminated: &mut te, truncated: &mut tr }).unwrap();
        out.push(obs.clone());
    }
    out
}

#[test]
fn cars_share_k_roads_and_match_a_k_car_env() {
    let mut c = Config::default();
    // short episodes: the autoreset continues each car's own stream, which must stay shared
    c.sim.duration = 0.4;
    c.sim.warmup = 0.0;
    let (k, p, steps) = (3usize, 4usize, 500usize);
    let own = trace(&c, k, steps, &|_, _| 0.0);
    c.road.streams = k as u64;
    let shared = trace(&c, p * k, steps, &|_, _| 0.0);
    let od = own[0].len() / k;
    for (s, (a, b)) in own.iter().zip(&shared).enumerate() {
        for car in 0..p * k {
            let r = car % k;
            assert_eq!(&b[car * od..(car + 1) * od], &a[r * od..(r + 1) * od], "step {s}, car {car} (road {r})");
        }
    }
    // with different actions per controller, the roads are still the K roads: controller j's
    // cars equal a K-car env driven by controller j alone
    let act = |car: usize, step: usize| (((car / k) as f32 + 1.0) * 0.3 * (step as f32 * 0.05).sin()).clamp(-1.0, 1.0);
    let shared = trace(&c, p * k, steps, &act);
    c.road.streams = 0;
    for j in 0..p {
        let alone = trace(&c, k, steps, &|car, step| act(j * k + car, step));
        for (a, b) in alone.iter().zip(&shared) {
            assert_eq!(&b[j * k * od..(j + 1) * k * od], &a[..], "controller {j}");
        }
    }
}

#[test]
fn streams_zero_is_not_written_and_parses_from_toml() {
    let c = Config::default();
    assert!(!c.to_json().contains("streams"), "{}", c.to_json());
    let c = Config::load(None, &["road.streams=8".to_string()]).unwrap();
    assert_eq!(c.road.streams, 8);
    assert!(c.to_json().contains("\"streams\":8"), "{}", c.to_json());
}
