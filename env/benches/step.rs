//! Throughput of `BatchEnv::step` (car-steps/s) at N = 1, 64, 4096 and 65 536 with the default
//! config (MODEL.md defaults: asymmetric damper, class C, 20 m/s, independent roads, active mode,
//! `sensors` observations, metrics on), plus the delayed-road and `full`-observation variants at
//! 4096, and road preview at 4096 (issue 9): the delayed road with `sensors` observations (the
//! baseline of the comparison), the same road generated 0.1 s / 0.5 s ahead, and the `preview`
//! observation (sensors + 2 × 8 road samples) on it. Run: `cargo bench -p halfcar-env --bench step`
//! (`-- preview` for the preview rows alone).

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use halfcar_env::{BatchEnv, Config};
use halfcar_protocol::{StepBuffers, VecEnv};
use std::time::Duration;

struct Bufs {
    obs: Vec<f32>,
    rew: Vec<f32>,
    term: Vec<u8>,
    trunc: Vec<u8>,
    act: Vec<f32>,
}

fn setup(config: Config, n: usize) -> (BatchEnv, Bufs) {
    let mut env = BatchEnv::new(config, n).unwrap();
    let od = env.spec().obs_dim;
    let mut b = Bufs {
        obs: vec![0.0; n * od],
        rew: vec![0.0; n],
        term: vec![0; n],
        trunc: vec![0; n],
        // a fixed, varied action pattern so both damper branches and the clip are exercised
        act: (0..2 * n).map(|k| ((k % 7) as f32 - 3.0) / 3.0).collect(),
    };
    env.reset(1, &mut b.obs).unwrap();
    (env, b)
}

fn step(env: &mut BatchEnv, b: &mut Bufs) {
    env.step(
        &b.act,
        StepBuffers { obs: &mut b.obs, rewards: &mut b.rew, terminated: &mut b.term, truncated: &mut b.trunc },
    )
    .unwrap();
}

fn bench_step(c: &mut Criterion) {
    let mut g = c.benchmark_group("step");
    g.warm_up_time(Duration::from_secs(1)).measurement_time(Duration::from_secs(3));
    for n in [1usize, 64, 4096, 65_536] {
        let (mut env, mut b) = setup(Config::default(), n);
        g.throughput(Throughput::Elements(n as u64));
        g.bench_with_input(BenchmarkId::new("default", n), &n, |bench, _| bench.iter(|| step(&mut env, &mut b)));
    }
    let n = 4096;
    g.throughput(Throughput::Elements(n as u64));
    let (mut env, mut b) = setup(Config::delayed_road(), n);
    g.bench_with_input(BenchmarkId::new("delayed_road", n), &n, |bench, _| bench.iter(|| step(&mut env, &mut b)));
    let full = Config { observation: halfcar_env::params::ObservationPreset::Full, ..Default::default() };
    let (mut env, mut b) = setup(full, n);
    g.bench_with_input(BenchmarkId::new("full_obs", n), &n, |bench, _| bench.iter(|| step(&mut env, &mut b)));
    g.finish();
}

fn bench_preview(c: &mut Criterion) {
    use halfcar_env::params::ObservationPreset;
    let mut g = c.benchmark_group("preview");
    g.warm_up_time(Duration::from_secs(1)).measurement_time(Duration::from_secs(3));
    let n = 4096;
    g.throughput(Throughput::Elements(n as u64));
    for (label, preview, obs) in [
        ("delayed_sensors", 0.0, ObservationPreset::Sensors),
        ("ahead_0.1s_sensors", 0.1, ObservationPreset::Sensors),
        ("ahead_0.1s_preview_obs", 0.1, ObservationPreset::Preview),
        ("ahead_0.5s_preview_obs", 0.5, ObservationPreset::Preview),
    ] {
        let mut c = Config::delayed_road();
        c.road.preview = preview;
        c.observation = obs;
        let (mut env, mut b) = setup(c, n);
        g.bench_with_input(BenchmarkId::new(label, n), &n, |bench, _| bench.iter(|| step(&mut env, &mut b)));
    }
    g.finish();
}

criterion_group!(benches, bench_step, bench_preview);
criterion_main!(benches);
