//! MLP forward pass next to the env step, N = 4096 cars (seeded inputs), of one car, and of
//! a generation's population (one network per individual on its own K roads: the GA's K = 8 and
//! the strategies' K = 2, as `train` runs them on one thread).
//!
//! `cargo bench -p halfcar-trainer --bench mlp`

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use halfcar_env::params::ObservationPreset;
use halfcar_env::{BatchEnv, Config};
use halfcar_protocol::{StepBuffers, VecEnv};
use halfcar_trainer::mlp::Population;
use halfcar_trainer::policy::{Policy, Requirements};
use halfcar_trainer::train::Preset;
use std::hint::black_box;

const N: usize = 4096;

fn genes(n: usize) -> Vec<f64> {
    let mut r = halfcar_trainer::ga::Rng::new(1);
    (0..n).map(|_| (r.uniform() * 2.0 - 1.0) * 0.5).collect()
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("N=4096");
    g.throughput(Throughput::Elements(N as u64));
    for (label, obs) in [("sensors", ObservationPreset::Sensors), ("paper", ObservationPreset::Paper)] {
        let cfg = Config { observation: obs, ..Default::default() };
        let mut env = BatchEnv::new(cfg, N).unwrap();
        let spec = env.spec().clone();
        let mut o = vec![0.0f32; N * spec.obs_dim];
        env.reset(3, &mut o).unwrap();
        let (mut r, mut t, mut u) = (vec![0.0f32; N], vec![0u8; N], vec![0u8; N]);
        let a = vec![0.1f32; N * 2];
        g.bench_function(format!("env step ({label} obs)"), |b| {
            b.iter(|| {
                env.step(&a, StepBuffers { obs: &mut o, rewards: &mut r, terminated: &mut t, truncated: &mut u })
                    .unwrap();
            })
        });
        let arch = match obs {
            ObservationPreset::Paper => Preset::paper().arch,
            _ => Preset::neuro_ga().arch,
        };
        let od = spec.obs_dim;
        let mut pol = arch.policy(od, &genes(arch.genes(od)), Requirements::default(), "bench");
        let mut act = vec![0.0f32; N * 2];
        g.bench_function(format!("MLP forward {} ({label} obs)", arch.describe(od)), |b| {
            b.iter(|| {
                pol.act(&spec, black_box(&o), &mut act);
                black_box(&act);
            })
        });
    }
    g.finish();

    // one car a call (a Python `RustPolicy`, a scenario's event, the FMU's controller)
    let cfg = Config::default();
    let mut env = BatchEnv::new(cfg.clone(), 1).unwrap();
    let spec = env.spec().clone();
    let mut o = vec![0.0f32; spec.obs_dim];
    env.reset(3, &mut o).unwrap();
    let arch = Preset::neuro_ga().arch;
    let mut pol = arch.policy(spec.obs_dim, &genes(arch.genes(spec.obs_dim)), Requirements::default(), "bench");
    let mut act = vec![0.0f32; 2];
    let mut g = c.benchmark_group("N=1");
    g.throughput(Throughput::Elements(1));
    g.bench_function(format!("MLP forward {}", arch.describe(spec.obs_dim)), |b| {
        b.iter(|| {
            pol.act(&spec, black_box(&o), &mut act);
            black_box(&act);
        })
    });
    g.finish();

    // a thread's half of a generation: 32 individuals × K roads
    let cfg = Config::default();
    let arch = Preset::neuro_ga().arch;
    for k in [8usize, 2] {
        let n = 32 * k;
        let mut env = BatchEnv::new(cfg.clone(), n).unwrap();
        let spec = env.spec().clone();
        let od = spec.obs_dim;
        let mut o = vec![0.0f32; n * od];
        env.reset(3, &mut o).unwrap();
        let mut pols: Vec<_> = (0..32)
            .map(|i| {
                let mut r = halfcar_trainer::ga::Rng::new(i);
                let g: Vec<f64> = (0..arch.genes(od)).map(|_| (r.uniform() * 2.0 - 1.0) * 0.5).collect();
                arch.policy(od, &g, Requirements::default(), "bench")
            })
            .collect();
        for p in &mut pols {
            p.reset(&spec);
        }
        let mut pop = Population::new(&pols, k).unwrap();
        let mut act = vec![0.0f32; n * 2];
        let mut g = c.benchmark_group(format!("population 32 x {k} cars"));
        g.throughput(Throughput::Elements(n as u64));
        g.bench_function(format!("MLP forward {}", arch.describe(od)), |b| {
            b.iter(|| {
                pop.forward(black_box(&o), od, &mut act, 2);
                black_box(&act);
            })
        });
        g.finish();
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
