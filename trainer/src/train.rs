//! The training pipelines behind `halfcar-train train`: GA neuroevolution (`neuro`) and the
//! paper's GA + backprop (`ga-bp`), with checkpoints, logs and the final comparison.
//!
//! ## Fitness on common random roads
//! Every individual of generation `g` drives the same `K` roads (streams `s_g .. s_g + K`, where
//! `s_g` is a hash of the run seed and `g`): in-process, each individual gets its own `K`-car
//! [`BatchEnv`] reset with `s_g`, and the individuals are stepped in parallel on rayon; over any
//! other [`VecEnv`] one `K`-car env runs the individuals one after the other. Both give the same
//! numbers, since a car's trajectory depends only on its stream and its actions. Fresh roads each
//! generation; elites are evaluated again on them. `J̄` of an individual is the mean over its `K`
//! cars of the per-car metric `J` (time-mean cost after warm-up, MODEL.md §6); fitness is `1/J̄`.
//! A car that diverges scores `J = 100`.
//!
//! With `fitness = margin` ([`Fitness::Margin`], `train --fitness margin`) the fitness is instead
//! the margin over the paper's Table 1 ([`crate::table1::margin`]): the worst of the six
//! improvements over the passive car minus the paper's, the passive car driving the same K roads
//! in the same batch (a zero network is exactly passive), each RMS pooled over the K cars. The
//! finalists are then ranked by their margin on the validation roads, and the held-out margin
//! is reported beside J̄. A car that diverges makes its individual's margin −∞.
//!
//! ## Seeds
//! Training roads use streams below 2⁶¹, the finalists' validation roads `[2⁶¹, 2⁶²)`, the
//! held-out roads (final champion, passive and LQR) `[2⁶³, 2⁶³ + 2⁶⁰)`: held-out roads are never
//! seen in training.
//!
//! ## Champion
//! After the last generation the best `finalists` individuals (by last-generation fitness) are
//! evaluated on `validation_roads` further roads and the best there becomes the champion; it is
//! then evaluated on `heldout_cars` held-out roads with the config's own episode length.
//!
//! ## Checkpoints
//! `checkpoint.bin` (bincode) holds the run's definition, the GA (population, generation, RNG
//! state) and the log; it is written to a temporary file and renamed over the old one after every
//! generation, so a killed process (even `kill -9`) loses at most one generation, and `--resume`
//! continues bit for bit. The file is also fsynced (against power loss) at most once per
//! [`FSYNC_INTERVAL_S`] and at the end: an fsync costs ≈ 20 ms here, a third of the paper
//! preset's whole run if done every generation.

use crate::ga::{argmax, ranking, Encoding, Ga, GaConfig, Selection};
use crate::gdx::{self, Data, Gdx, GdxConfig};
use crate::mlp::{Activation, Mlp, MlpShape, Net, NetPolicy};
use crate::policy::{Passive, Policy, Requirements};
use crate::policy_file::PolicyFile;
use anyhow::{bail, Context, Result};
use halfcar_env::batch::observation_channels;
use halfcar_env::params::{ControlMode, ObservationPreset};
use halfcar_env::rng::mix64;
use halfcar_env::{BatchEnv, Config};
use halfcar_protocol::{EnvSpec, StepBuffers, VecEnv};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// J of a car that diverged (terminated) during a fitness episode.
pub const DIVERGED_J: f64 = halfcar_env::batch::DIVERGED_COST;

/// What the GA maximises.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Fitness {
    /// `1/J̄` (the paper).
    #[default]
    InverseJ,
    /// The worst Table 1 improvement over passive minus the paper's (percentage points).
    Margin,
}

/// Which pipeline.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Pipeline {
    /// GA neuroevolution of the policy network.
    Neuro,
    /// The paper's two stages: GA-tuned linear gain, then a 1-10-3-1 network fitted by traingdx.
    GaBp,
}

/// Network architecture of an individual.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Arch {
    /// One network per axle, each `obs → hidden… → 1`, bipolar output (the paper: 1-10-3-1 each).
    PerAxle {
        /// Hidden layer sizes.
        hidden: Vec<usize>,
    },
    /// One network for both axles, `obs → hidden… → 2`, bipolar output.
    Joint {
        /// Hidden layer sizes.
        hidden: Vec<usize>,
    },
    /// Linear feedback `action = clip(G · obs)`: `2 × obs_dim` genes, no bias. On the `full`
    /// observation this is `u = −K x` with `K_ji = −G_ji · F_max / scale_i`: searching `G`
    /// searches the gains in units of "full force per passive RMS of the state", which puts all 24
    /// gains on the same O(1) scale.
    LinearGain,
}

impl Arch {
    /// The networks (shape, action channels) for `obs_dim` observations.
    pub fn nets(&self, obs_dim: usize) -> Vec<(MlpShape, Vec<usize>)> {
        let with = |hidden: &[usize], out: usize| {
            let mut l = vec![obs_dim];
            l.extend_from_slice(hidden);
            l.push(out);
            l
        };
        match self {
            Arch::PerAxle { hidden } => {
                (0..2).map(|ax| (MlpShape::new(&with(hidden, 1), Activation::Bipolar), vec![ax])).collect()
            }
            Arch::Joint { hidden } => vec![(MlpShape::new(&with(hidden, 2), Activation::Bipolar), vec![0, 1])],
            Arch::LinearGain => vec![(MlpShape::new(&[obs_dim, 2], Activation::Linear), vec![0, 1])],
        }
    }

    /// Genes per individual.
    pub fn genes(&self, obs_dim: usize) -> usize {
        match self {
            Arch::LinearGain => 2 * obs_dim,
            _ => self.nets(obs_dim).iter().map(|(s, _)| s.num_params()).sum(),
        }
    }

    /// Parses `joint:16`, `joint:32,8`, `per_axle:10,3` (or `per-axle:…`) or `linear` (the CLI's
    /// `--arch`); the error names the accepted forms.
    pub fn parse(spec: &str) -> Result<Self> {
        let forms = "expected joint:H[,H…], per_axle:H[,H…] or linear (H: hidden layer sizes ≥ 1)";
        let (kind, sizes) = spec.trim().split_once(':').unwrap_or((spec.trim(), ""));
        let hidden = || -> Result<Vec<usize>> {
            let h: Vec<usize> = sizes
                .split(',')
                .map(|x| x.trim().parse::<usize>().ok().filter(|&n| n >= 1))
                .collect::<Option<_>>()
                .with_context(|| format!("--arch {spec:?}: {forms}"))?;
            Ok(h)
        };
        match kind {
            "joint" => Ok(Arch::Joint { hidden: hidden()? }),
            "per_axle" | "per-axle" => Ok(Arch::PerAxle { hidden: hidden()? }),
            "linear" if sizes.is_empty() => Ok(Arch::LinearGain),
            _ => anyhow::bail!("--arch {spec:?}: {forms}"),
        }
    }

    /// `"2 × 1-10-3-1"`.
    pub fn describe(&self, obs_dim: usize) -> String {
        let nets = self.nets(obs_dim);
        match self {
            Arch::LinearGain => format!("linear gain {obs_dim}→2"),
            _ if nets.len() == 1 => nets[0].0.describe(),
            _ => format!("{} × {}", nets.len(), nets[0].0.describe()),
        }
    }

    /// The policy coded by `genes`.
    pub fn policy(&self, obs_dim: usize, genes: &[f64], req: Requirements, name: &str) -> NetPolicy {
        let mut nets = Vec::new();
        let mut off = 0;
        for (shape, outs) in self.nets(obs_dim) {
            let params: Vec<f32> = match self {
                Arch::LinearGain => {
                    let mut p = vec![0.0f32; shape.num_params()];
                    for (d, s) in p[..2 * obs_dim].iter_mut().zip(genes) {
                        *d = *s as f32;
                    }
                    off += 2 * obs_dim;
                    p
                }
                _ => {
                    let n = shape.num_params();
                    let p = genes[off..off + n].iter().map(|&g| g as f32).collect();
                    off += n;
                    p
                }
            };
            nets.push(Net::plain(Mlp::new(shape, params), (0..obs_dim).collect(), outs));
        }
        NetPolicy::new(nets, req, name)
    }
}

/// A named set of training settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Preset {
    /// `paper`, `neuro` or `gain`.
    pub name: String,
    /// GA settings.
    pub ga: GaConfig,
    /// Network of an individual.
    pub arch: Arch,
    /// Observation preset the networks read.
    pub observation: ObservationPreset,
    /// Roads (cars) per individual and generation, K.
    pub roads: usize,
    /// Training episode length, s (held-out evaluation uses the config's `sim.duration`).
    pub train_duration: f64,
    /// Warm-up excluded from the training metrics, s.
    pub train_warmup: f64,
    /// Physics step of the training episodes, s (0: the config's `sim.dt`). RK4 at 2 ms is
    /// still accurate for this car (fastest mode, wheel hop ≈ 11 Hz: ω·Δt ≈ 0.14) and halves
    /// the cost; held-out evaluation always uses the config's step.
    pub train_dt: f64,
    /// Best individuals of the last generation re-evaluated on validation roads.
    pub finalists: usize,
    /// Validation roads per finalist (a multiple of `roads`).
    pub validation_roads: usize,
    /// Held-out roads for the champion and the baselines.
    pub heldout_cars: usize,
    /// What the GA maximises.
    #[serde(default)]
    pub fitness: Fitness,
}

impl Preset {
    /// The paper's GA: binary coding (12 bits per weight on [−4, 4]), population 45, 100
    /// generations, crossover 0.5, bit-flip mutation 0.01, roulette selection on 1/J̄, one elite;
    /// one 1-10-3-1 network per axle reading the scaled body acceleration (observation `paper`).
    /// The paper gives neither the episode nor the number of roads: 8 roads of 1.5 s (0.3 s
    /// warm-up) per individual, integrated at 4 ms (RK4 at ω·Δt ≈ 0.28 on the wheel hop), keep
    /// the whole run near 2 s on 2 cores; one individual of the first generation is the all-zero
    /// (passive) network.
    pub fn paper() -> Self {
        Self {
            name: "paper".into(),
            ga: GaConfig {
                population: 45,
                generations: 100,
                encoding: Encoding::Binary { bits: 12, lo: -4.0, hi: 4.0 },
                selection: Selection::Roulette,
                crossover_prob: 0.5,
                mutation_prob: 0.01,
                sigma_start: 0.0,
                sigma_end: 0.0,
                elites: 1,
            },
            arch: Arch::PerAxle { hidden: vec![10, 3] },
            observation: ObservationPreset::Paper,
            roads: 8,
            train_duration: 1.5,
            train_warmup: 0.3,
            train_dt: 0.004,
            finalists: 5,
            validation_roads: 32,
            heldout_cars: 64,
            fitness: Fitness::InverseJ,
        }
    }

    /// The paper's GA settings on a linear full-state gain (stage 1 of `ga-bp`): 24 genes, 12 bits
    /// each on [−0.3, 0.3] in the normalised units of [`Arch::LinearGain`]. Range experiment
    /// (seed 0, held-out J̄ of the gain; passive 1.127): [−3, 3] → 1.125 (random gains saturate
    /// and the GA never leaves passive), [−1, 1] → 0.962, [−0.3, 0.3] → 0.876.
    pub fn gain() -> Self {
        let mut p = Self::paper();
        p.name = "gain".into();
        p.ga.encoding = Encoding::Binary { bits: 12, lo: -0.3, hi: 0.3 };
        p.arch = Arch::LinearGain;
        p.observation = ObservationPreset::Full;
        p
    }

    /// The modern default: real-coded GA, tournament selection (3), 2 elites, uniform crossover
    /// 0.5, Gaussian mutation of 10 % of the genes with σ falling geometrically from 0.2 to 0.01;
    /// a 9-16-2 network on the `sensors` observation.
    ///
    /// Population and generations come from an experiment on the development VM (2 vCPU shared
    /// with other builds, release build, seed 0, held-out J̄ on 64 roads × 10 s, passive 1.127,
    /// LQR of the linear model 0.795 on this nonlinear car). Population 64, 8 roads of 3 s at 2 ms:
    ///
    /// | generations | held-out J̄ | CPU s (user) |
    /// |---|---|---|
    /// | 30  | 0.771 | 5.3  |
    /// | 60  | 0.754 | 10.4 |
    /// | 150 | 0.737 | 22.5 |
    /// | 400 | 0.729 | 66.7 |
    ///
    /// 400 generations is the first setting of the sweep that reaches J̄ ≤ 0.73. After the
    /// population-batched evaluator and the faster sigmoid (same quiet VM, no other jobs):
    /// 50 generations reach 0.755 in 3.5 s wall, 60 reach 0.754 in 4.3 s, 400 reach 0.729 in 49 s.
    pub fn neuro() -> Self {
        Self {
            name: "neuro".into(),
            ga: GaConfig {
                population: 64,
                generations: 400,
                encoding: Encoding::Real { init: 0.3 },
                selection: Selection::Tournament { size: 3 },
                crossover_prob: 0.5,
                mutation_prob: 0.1,
                sigma_start: 0.2,
                sigma_end: 0.01,
                elites: 2,
            },
            arch: Arch::Joint { hidden: vec![16] },
            observation: ObservationPreset::Sensors,
            roads: 8,
            train_duration: 3.0,
            train_warmup: 0.5,
            train_dt: 0.002,
            finalists: 5,
            validation_roads: 32,
            heldout_cars: 64,
            fitness: Fitness::InverseJ,
        }
    }

    /// Looks a preset up by name.
    pub fn by_name(name: &str) -> Option<Self> {
        match name {
            "paper" => Some(Self::paper()),
            "neuro" => Some(Self::neuro()),
            "gain" => Some(Self::gain()),
            _ => None,
        }
    }

    /// Checks the ranges; the message names the field.
    pub fn validate(&self) -> Result<()> {
        self.ga.validate().map_err(anyhow::Error::msg)?;
        anyhow::ensure!(self.roads >= 1, "roads = 0 is out of range: at least 1");
        anyhow::ensure!(self.heldout_cars >= 1, "heldout_cars = 0 is out of range: at least 1");
        anyhow::ensure!(
            self.train_duration > self.train_warmup && self.train_warmup >= 0.0,
            "train_duration = {} is out of range: longer than train_warmup = {}",
            self.train_duration,
            self.train_warmup
        );
        Ok(())
    }

    /// The config of the training episodes.
    pub fn train_config(&self, base: &Config) -> Config {
        let mut c = base.clone();
        c.observation = self.observation;
        c.sim.duration = self.train_duration;
        c.sim.warmup = self.train_warmup;
        if self.train_dt > 0.0 {
            // the control period stays the config's, or one training step if that is longer
            let period = c.sim.control_dt();
            c.sim.dt = self.train_dt;
            c.sim.substeps = ((period / self.train_dt).round() as u32).max(1);
        }
        c
    }

    /// The config of held-out evaluation: the base config with this preset's observation.
    pub fn eval_config(&self, base: &Config) -> Config {
        let mut c = base.clone();
        c.observation = self.observation;
        c
    }
}

/// Training roads of generation `g`.
pub fn train_seed(seed: u64, g: usize) -> u64 {
    mix64(seed ^ mix64(g as u64 + 1)) >> 3
}

/// First validation road of the run (`[2⁶¹, 2⁶²)`).
pub fn validation_seed(seed: u64) -> u64 {
    (1 << 61) + (mix64(seed ^ 0x0076_616c_6964) >> 4)
}

/// First held-out road of the run (`[2⁶³, 2⁶³ + 2⁶⁰)`).
pub fn heldout_seed(seed: u64) -> u64 {
    (1 << 63) + (mix64(seed ^ 0x0068_656c_646f) >> 4)
}

/// Where environments come from.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum EnvChoice {
    /// The in-process [`BatchEnv`].
    Local,
    /// Any env made by a spec string (`ipc:NAME`) through the trainer's env factory.
    Spec(String),
}

impl EnvChoice {
    /// Parses `local` or another spec.
    pub fn parse(s: &str) -> Self {
        if s == "local" {
            EnvChoice::Local
        } else {
            EnvChoice::Spec(s.to_string())
        }
    }

    /// An env of `n` cars ([`crate::envs::make_env`]).
    pub fn make(&self, config: &Config, n: usize) -> Result<Box<dyn VecEnv>> {
        match self {
            EnvChoice::Local => Ok(Box::new(BatchEnv::new(config.clone(), n)?)),
            EnvChoice::Spec(s) => crate::envs::make_env(s, config, n),
        }
    }
}

/// One individual's result on its K roads: J̄ and the mean squares of the six Table 1 metrics
/// pooled over the cars (∞ when a car diverged).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Episode {
    /// Mean over the cars of the metric `J`.
    pub j: f64,
    /// Mean over the cars of the squared Table 1 RMS values ([`crate::table1::PAPER_TABLE1`]).
    pub ms: [f64; 6],
}

impl Episode {
    /// The pooled RMS values.
    pub fn rms(&self) -> [f64; 6] {
        self.ms.map(f64::sqrt)
    }
    /// The margin over the paper's Table 1 against `passive` on the same roads.
    pub fn margin(&self, passive: &Episode) -> f64 {
        let imp = crate::table1::improvements(&self.rms(), &passive.rms());
        let m = crate::table1::margin(&imp, &crate::table1::paper_targets());
        if m.is_nan() {
            f64::NEG_INFINITY
        } else {
            m
        }
    }
    /// The mean of per-car results, summed in car order (so `j` is what `episode_j` gives).
    fn mean(cars: &[Episode]) -> Episode {
        let n = cars.len() as f64;
        Episode {
            j: cars.iter().map(|c| c.j).sum::<f64>() / n,
            ms: std::array::from_fn(|i| cars.iter().map(|c| c.ms[i]).sum::<f64>() / n),
        }
    }
}

/// Runs one episode and returns the mean over the cars of the metric `J`.
pub fn episode_j(env: &mut dyn VecEnv, policy: &mut dyn Policy, seed: u64) -> Result<f64> {
    Ok(episode(env, policy, seed)?.j)
}

/// Runs one episode and returns its [`Episode`] over all the env's cars.
pub fn episode(env: &mut dyn VecEnv, policy: &mut dyn Policy, seed: u64) -> Result<Episode> {
    let spec = env.spec().clone();
    let n = spec.num_envs;
    let mut obs = vec![0.0f32; n * spec.obs_dim];
    let mut act = vec![0.0f32; n * spec.act_dim];
    let mut rew = vec![0.0f32; n];
    let mut term = vec![0u8; n];
    let mut trunc = vec![0u8; n];
    let mut dead = vec![false; n];
    env.reset(seed, &mut obs)?;
    policy.reset(&spec);
    for _ in 0..spec.max_episode_steps {
        policy.act(&spec, &obs, &mut act);
        env.step(&act, StepBuffers { obs: &mut obs, rewards: &mut rew, terminated: &mut term, truncated: &mut trunc })?;
        for (d, &t) in dead.iter_mut().zip(&term) {
            *d |= t != 0;
        }
    }
    Ok(Episode::mean(&car_episodes(&env.metrics()?, &dead)?))
}

/// Evaluates a generation on common roads.
pub trait Evaluator {
    /// Observation spec of the training env.
    fn spec(&self) -> &EnvSpec;
    /// Each policy's [`Episode`] over the K roads starting at `seed`.
    fn evaluate(&mut self, policies: &mut [NetPolicy], seed: u64) -> Result<Vec<Episode>>;
}

/// Per-car results of an episode's metrics, a car that terminated (diverged) or exceeded it
/// scoring [`DIVERGED_J`] (and infinite mean squares).
fn car_episodes(m: &halfcar_protocol::Metrics, dead: &[bool]) -> Result<Vec<Episode>> {
    let c = m.column("J").context("the env reports no metric J")?;
    let cols: Vec<usize> = crate::table1::PAPER_TABLE1
        .iter()
        .map(|(key, _)| m.column(key).with_context(|| format!("the env reports no metric {key}")))
        .collect::<Result<_>>()?;
    let k = m.names.len();
    Ok(dead
        .iter()
        .enumerate()
        .map(|(i, &d)| {
            let j = m.values[i * k + c];
            if d || j.is_nan() || j > DIVERGED_J {
                Episode { j: DIVERGED_J, ms: [f64::INFINITY; 6] }
            } else {
                Episode { j, ms: std::array::from_fn(|q| m.values[i * k + cols[q]].powi(2)) }
            }
        })
        .collect())
}

/// In-process: a generation in a few big [`BatchEnv`]s, one per worker thread, each holding
/// its share of the individuals × K cars, with car `j·K + r` of a batch on road `r` (every
/// individual on the same K roads). Each batch steps all its cars at once (64-car tiles instead
/// of one 8-car env per individual) while each individual's network drives its K rows.
///
/// A car's trajectory does not depend on its batch or lane, so the J̄ of every individual equals
/// what a K-car env of its own gives, bit for bit, on any number of threads.
pub struct LocalEvaluator {
    config: Config,
    roads: usize,
    groups: Vec<BatchEnv>,
    spec: EnvSpec,
}

impl LocalEvaluator {
    /// Evaluates on `roads` cars per individual with `config`.
    pub fn new(config: &Config, roads: usize) -> Result<Self> {
        let spec = BatchEnv::new(config.clone(), roads)?.spec().clone();
        Ok(Self { config: config.clone(), roads, groups: Vec::new(), spec })
    }
}

impl Evaluator for LocalEvaluator {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }
    fn evaluate(&mut self, policies: &mut [NetPolicy], seed: u64) -> Result<Vec<Episode>> {
        let k = self.roads;
        let n = policies.len();
        let groups = rayon::current_num_threads().clamp(1, n.max(1));
        let per = n.div_ceil(groups);
        let sizes: Vec<usize> = policies.chunks(per).map(|c| c.len()).collect();
        self.groups.truncate(sizes.len());
        for (g, &m) in sizes.iter().enumerate() {
            if self.groups.get(g).is_none_or(|e| e.spec().num_envs != m * k) {
                let env = BatchEnv::new(self.config.clone(), m * k)?;
                if g < self.groups.len() {
                    self.groups[g] = env;
                } else {
                    self.groups.push(env);
                }
            }
        }
        let spec = &self.spec;
        let js: Vec<Result<Vec<Episode>>> = self
            .groups
            .par_iter_mut()
            .zip(policies.par_chunks_mut(per))
            .with_max_len(1)
            .map(|(env, pols)| {
                let cars = pols.len() * k;
                let (od, ad) = (spec.obs_dim, spec.act_dim);
                let mut obs = vec![0.0f32; cars * od];
                let mut act = vec![0.0f32; cars * ad];
                let (mut rew, mut term, mut trunc) = (vec![0.0f32; cars], vec![0u8; cars], vec![0u8; cars]);
                let mut dead = vec![false; cars];
                env.reset_streams(seed, &|car| (car % k) as u64, &mut obs)?;
                for p in pols.iter_mut() {
                    p.reset(spec);
                }
                for _ in 0..spec.max_episode_steps {
                    for (j, p) in pols.iter_mut().enumerate() {
                        p.act(spec, &obs[j * k * od..(j + 1) * k * od], &mut act[j * k * ad..(j + 1) * k * ad]);
                    }
                    env.step(
                        &act,
                        StepBuffers { obs: &mut obs, rewards: &mut rew, terminated: &mut term, truncated: &mut trunc },
                    )?;
                    for (d, &t) in dead.iter_mut().zip(&term) {
                        *d |= t != 0;
                    }
                }
                let per_car = car_episodes(&env.metrics()?, &dead)?;
                // the mean of each individual's K cars, summed in car order as `episode_j` does
                Ok(per_car.chunks(k).map(Episode::mean).collect())
            })
            .collect();
        let mut out = Vec::with_capacity(n);
        for j in js {
            out.extend(j?);
        }
        Ok(out)
    }
}

/// Any [`VecEnv`] of K cars: individuals one after the other.
pub struct SerialEvaluator {
    env: Box<dyn VecEnv>,
    spec: EnvSpec,
}

impl SerialEvaluator {
    /// Wraps an env of K cars.
    pub fn new(env: Box<dyn VecEnv>) -> Self {
        let spec = env.spec().clone();
        Self { env, spec }
    }
}

impl Evaluator for SerialEvaluator {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }
    fn evaluate(&mut self, policies: &mut [NetPolicy], seed: u64) -> Result<Vec<Episode>> {
        policies.iter_mut().map(|p| episode(self.env.as_mut(), p, seed)).collect()
    }
}

/// One row of `log.csv`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LogRow {
    /// Generation (0-based).
    pub generation: usize,
    /// Best fitness 1/J̄.
    pub best_fitness: f64,
    /// Mean fitness.
    pub mean_fitness: f64,
    /// Standard deviation of the fitness.
    pub std_fitness: f64,
    /// Best J̄ of the generation (on its training roads).
    pub best_j: f64,
    /// Mean J̄ of the population (on the same roads).
    pub mean_j: f64,
    /// Individual evaluations so far.
    pub evaluations: u64,
    /// Wall seconds since the start of the run (across resumes).
    pub wall_s: f64,
}

/// Everything that defines a run; a resumed run must match it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunSpec {
    /// Pipeline.
    pub pipeline: Pipeline,
    /// GA preset (for `ga-bp`, the stage-1 gain preset).
    pub preset: Preset,
    /// The base config as JSON.
    pub config_json: String,
    /// Run seed.
    pub seed: u64,
    /// Env choice.
    pub env: EnvChoice,
}

/// `checkpoint.bin`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Checkpoint {
    /// File format version.
    pub format: u32,
    /// The run.
    pub spec: RunSpec,
    /// GA state after the last completed generation.
    pub ga: Ga,
    /// Log so far.
    pub log: Vec<LogRow>,
    /// Evaluations so far.
    pub evaluations: u64,
    /// Wall seconds spent before this session.
    pub wall_s: f64,
    /// The champion's genes once the GA has finished.
    pub champion: Option<Vec<f64>>,
}

// 2: `LogRow::mean_j`.
const CHECKPOINT_FORMAT: u32 = 3;

/// Writes `bytes` to `path` atomically: temporary file, fsync, rename, fsync of the directory.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    write_atomic_sync(path, bytes, true)
}

/// [`write_atomic`], with the fsyncs optional: the rename alone is atomic against a killed
/// process (the page cache survives it); the fsyncs make the file survive a power loss.
pub fn write_atomic_sync(path: &Path, bytes: &[u8], sync: bool) -> Result<()> {
    let dir = path.parent().unwrap_or(Path::new("."));
    let tmp = dir.join(format!(".{}.tmp", path.file_name().unwrap().to_string_lossy()));
    let written = (|| -> std::io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        if sync {
            f.sync_all()?;
        }
        Ok(())
    })();
    if let Err(e) = written {
        // a full disk or a read-only folder: the previous file stays as it was
        let _ = std::fs::remove_file(&tmp);
        bail!(
            "cannot write {} ({e}); the previous {} is unchanged",
            path.display(),
            path.file_name().unwrap().to_string_lossy()
        );
    }
    if let Err(e) = std::fs::rename(&tmp, path) {
        let _ = std::fs::remove_file(&tmp);
        bail!("cannot replace {} ({e}); the previous file is unchanged", path.display());
    }
    if sync {
        if let Ok(d) = std::fs::File::open(dir) {
            let _ = d.sync_all();
        }
    }
    Ok(())
}

fn bincode_cfg() -> bincode::config::Configuration {
    bincode::config::standard()
}

impl Checkpoint {
    /// Saves to `dir/checkpoint.bin` atomically (temporary file + rename; fsynced when `sync`).
    pub fn save(&self, dir: &Path, sync: bool) -> Result<()> {
        let bytes = bincode::serde::encode_to_vec(self, bincode_cfg())?;
        write_atomic_sync(&dir.join("checkpoint.bin"), &bytes, sync)
    }

    /// Loads `dir/checkpoint.bin`.
    pub fn load(dir: &Path) -> Result<Self> {
        let p = dir.join("checkpoint.bin");
        let bytes = std::fs::read(&p).with_context(|| format!("cannot resume: no checkpoint at {}", p.display()))?;
        let (ck, _): (Checkpoint, _) = bincode::serde::decode_from_slice(&bytes, bincode_cfg())
            .with_context(|| format!("{} is not a halfcar checkpoint", p.display()))?;
        anyhow::ensure!(
            ck.format == CHECKPOINT_FORMAT,
            "checkpoint format {} (expected {CHECKPOINT_FORMAT})",
            ck.format
        );
        Ok(ck)
    }
}

/// Writes the log as CSV (atomically; fsynced when `sync`).
pub fn write_log(dir: &Path, log: &[LogRow], sync: bool) -> Result<()> {
    let mut s = String::from("generation,best_fitness,mean_fitness,std_fitness,best_J,mean_J,evaluations,wall_s\n");
    for r in log {
        s += &format!(
            "{},{:.6},{:.6},{:.6},{:.6},{:.6},{},{:.3}\n",
            r.generation, r.best_fitness, r.mean_fitness, r.std_fitness, r.best_j, r.mean_j, r.evaluations, r.wall_s
        );
    }
    write_atomic_sync(&dir.join("log.csv"), s.as_bytes(), sync)
}

/// Minimum seconds between fsyncs of the per-generation checkpoint (each fsync costs ≈ 20 ms on
/// the development VM, which would be a third of the paper preset's run).
pub const FSYNC_INTERVAL_S: f64 = 1.0;

/// Receives progress.
pub trait Observer {
    /// The run starts (or resumes) at generation `start` of `total`; `stage` names the GA.
    fn start(&mut self, _stage: &str, _start: usize, _total: usize) {}
    /// A generation finished.
    fn generation(&mut self, _row: &LogRow, _total: usize) {}
    /// A free-text note (stage changes).
    fn note(&mut self, _msg: &str) {}
    /// The GA finished.
    fn finish(&mut self) {}
}

/// An observer that ignores everything.
pub struct Silent;
impl Observer for Silent {}

/// Options of one training run.
#[derive(Clone, Debug)]
pub struct TrainOptions {
    /// Run definition.
    pub spec: RunSpec,
    /// Output directory.
    pub out: PathBuf,
    /// Continue from `out/checkpoint.bin`.
    pub resume: bool,
    /// Stop (as if killed) after this many generations of this session; for tests.
    pub stop_after: Option<usize>,
    /// traingdx settings of the `ga-bp` pipeline.
    pub gdx: GdxConfig,
}

/// One controller's held-out score.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Score {
    /// Controller name.
    pub name: String,
    /// Observation preset it reads.
    pub observation: String,
    /// Held-out J̄ (None: not available).
    pub j: Option<f64>,
}

/// The `ga-bp` fit report.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FitReport {
    /// Samples recorded.
    pub samples: usize,
    /// Per axle: (train MSE, test MSE, test R²), normalised units.
    pub axes: Vec<(f64, f64, f64)>,
    /// Epochs run per axle.
    pub epochs: Vec<usize>,
    /// True when the test error exceeded 1.25 × the training error on an axle.
    pub overfit: bool,
    /// Per axle, per epoch from 0 (the initial network): (train MSE, test MSE).
    pub history: Vec<Vec<(f64, f64)>>,
}

/// Writes `bp_log.csv`: `epoch,train_mse_front,test_mse_front,train_mse_rear,test_mse_rear`
/// (an axle that stopped early repeats its last values).
pub fn write_bp_log(dir: &Path, fit: &FitReport) -> Result<()> {
    let mut s = String::from("epoch,train_mse_front,test_mse_front,train_mse_rear,test_mse_rear\n");
    let n = fit.history.iter().map(Vec::len).max().unwrap_or(0);
    for e in 0..n {
        s += &e.to_string();
        for h in &fit.history {
            let (tr, te) = h.get(e).or(h.last()).copied().unwrap_or((f64::NAN, f64::NAN));
            s += &format!(",{tr:e},{te:e}");
        }
        s.push('\n');
    }
    write_atomic_sync(&dir.join("bp_log.csv"), s.as_bytes(), false)
}

/// Result of a run.
#[derive(Clone, Debug)]
pub struct TrainResult {
    /// True when the run stopped early (`stop_after`).
    pub interrupted: bool,
    /// Champion genes (of the GA stage).
    pub champion: Vec<f64>,
    /// The log.
    pub log: Vec<LogRow>,
    /// Held-out scores: passive, LQR, the GA champion, and for ga-bp the network.
    pub scores: Vec<Score>,
    /// Held-out J̄ of the saved policy.
    pub heldout_j: f64,
    /// The GA champion's margin over the paper's Table 1 on the held-out roads (pp).
    pub heldout_margin: f64,
    /// The ga-bp fit.
    pub fit: Option<FitReport>,
    /// Wall seconds of the whole run (across resumes).
    pub wall_s: f64,
    /// Evaluations of individuals (episodes of K cars).
    pub evaluations: u64,
}

fn stats(f: &[f64]) -> (f64, f64) {
    let n = f.len() as f64;
    let m = f.iter().sum::<f64>() / n;
    let v = f.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n;
    (m, v.sqrt())
}

fn requirements(p: &Preset, config: &Config) -> Requirements {
    Requirements { observation: Some(p.observation), mode: Some(config.control.mode) }
}

/// Runs the GA stage (from scratch or a checkpoint) and returns the checkpoint at its end.
fn run_ga(
    opts: &TrainOptions,
    config: &Config,
    mut ck: Checkpoint,
    obs: &mut dyn Observer,
    t0: Instant,
) -> Result<(Checkpoint, bool)> {
    let spec = &opts.spec;
    let p = &spec.preset;
    let tcfg = p.train_config(config);
    let mut eval: Box<dyn Evaluator> = match &spec.env {
        EnvChoice::Local => Box::new(LocalEvaluator::new(&tcfg, p.roads)?),
        e => Box::new(SerialEvaluator::new(e.make(&tcfg, p.roads)?)),
    };
    let od = eval.spec().obs_dim;
    let req = requirements(p, config);
    let total = p.ga.generations;
    // log.csv is derived from the checkpoint: a kill between the checkpoint's rename and the
    // log's left the log one generation short (found by the kill/resume test)
    if !ck.log.is_empty() {
        write_log(&opts.out, &ck.log, true)?;
    }
    obs.start(&p.name, ck.ga.generation, total);
    let mut done = 0;
    let mut last_sync = Instant::now();
    while ck.champion.is_none() {
        if opts.stop_after == Some(done) {
            return Ok((ck, true));
        }
        let g = ck.ga.generation;
        let genes = ck.ga.decoded();
        let mut pols: Vec<NetPolicy> = genes.iter().map(|x| p.arch.policy(od, x, req, &p.name)).collect();
        let eps = evaluate_with_fitness(eval.as_mut(), &mut pols, p, od, req, train_seed(spec.seed, g))?;
        let (js, fit): (Vec<f64>, Vec<f64>) = eps.into_iter().unzip();
        let (mean, std) = stats(&fit);
        let best = argmax(&fit);
        ck.evaluations += pols.len() as u64;
        let row = LogRow {
            generation: g,
            best_fitness: fit[best],
            mean_fitness: mean,
            std_fitness: std,
            best_j: js[best],
            mean_j: js.iter().sum::<f64>() / js.len() as f64,
            evaluations: ck.evaluations,
            wall_s: ck.wall_s + t0.elapsed().as_secs_f64(),
        };
        if g + 1 >= total {
            // finalists on validation roads
            let order = ranking(&fit);
            let fin: Vec<usize> = order.into_iter().take(p.finalists.max(1)).collect();
            let mut fp: Vec<NetPolicy> = fin.iter().map(|&i| p.arch.policy(od, &genes[i], req, &p.name)).collect();
            let rounds = (p.validation_roads / p.roads).max(1);
            // mean fitness over the validation rounds (for 1/J̄: ranked by the mean J̄)
            let mut vf = vec![0.0; fin.len()];
            for r in 0..rounds {
                let seed = validation_seed(spec.seed) + (r * p.roads) as u64;
                let eps = evaluate_with_fitness(eval.as_mut(), &mut fp, p, od, req, seed)?;
                for (a, (j, f)) in vf.iter_mut().zip(eps) {
                    *a += (if p.fitness == Fitness::InverseJ { -j } else { f }) / rounds as f64;
                }
                ck.evaluations += fin.len() as u64;
            }
            let w = argmax(&vf);
            ck.champion = Some(genes[fin[w]].clone());
            ck.ga.generation += 1;
        } else {
            ck.ga.evolve(&fit);
        }
        ck.log.push(row.clone());
        let mut saved = ck.clone();
        saved.wall_s = row.wall_s;
        let sync = last_sync.elapsed().as_secs_f64() >= FSYNC_INTERVAL_S || ck.champion.is_some();
        if sync {
            last_sync = Instant::now();
        }
        saved.save(&opts.out, sync)?;
        write_log(&opts.out, &ck.log, sync)?;
        obs.generation(&row, total);
        done += 1;
    }
    obs.finish();
    Ok((ck, false))
}

/// `(J̄, fitness)` of each policy on the K roads from `seed`: fitness `1/J̄`, or for
/// [`Fitness::Margin`] the margin against a zero (passive) network evaluated in the same batch.
fn evaluate_with_fitness(
    eval: &mut dyn Evaluator,
    pols: &mut Vec<NetPolicy>,
    p: &Preset,
    od: usize,
    req: Requirements,
    seed: u64,
) -> Result<Vec<(f64, f64)>> {
    match p.fitness {
        Fitness::InverseJ => Ok(eval.evaluate(pols, seed)?.into_iter().map(|e| (e.j, 1.0 / e.j)).collect()),
        Fitness::Margin => {
            let zeros = vec![0.0; p.arch.genes(od)];
            pols.push(p.arch.policy(od, &zeros, req, "passive"));
            let mut eps = eval.evaluate(pols, seed)?;
            pols.pop();
            let passive = eps.pop().context("the evaluator returned no passive episode")?;
            Ok(eps.into_iter().map(|e| (e.j, e.margin(&passive))).collect())
        }
    }
}

/// Held-out J̄ of a policy on the run's held-out roads (`cars` cars, the config's duration).
pub fn heldout(env: &EnvChoice, config: &Config, policy: &mut dyn Policy, cars: usize, seed: u64) -> Result<f64> {
    Ok(heldout_episode(env, config, policy, cars, seed)?.j)
}

/// [`heldout`]'s whole [`Episode`].
pub fn heldout_episode(
    env: &EnvChoice,
    config: &Config,
    policy: &mut dyn Policy,
    cars: usize,
    seed: u64,
) -> Result<Episode> {
    let mut e = env.make(config, cars)?;
    episode(e.as_mut(), policy, heldout_seed(seed))
}

/// The LQR of the linearised model as a linear-gain policy on the `full` observation
/// (`G_ji = −K_ji · scale_i / F_max`), when the LQR design exists and the mode is `active`.
pub fn lqr_policy(config: &Config) -> Option<NetPolicy> {
    if config.control.mode != ControlMode::Active {
        return None;
    }
    let k = halfcar_env::lqr::LqrDesign::new(config).ok()?.gain_rows();
    let mut fc = config.clone();
    fc.observation = ObservationPreset::Full;
    let scales = observation_channels(&fc).1;
    let fmax = config.control.max_force;
    let genes: Vec<f64> =
        (0..2).flat_map(|j| (0..12).map(move |i| (j, i))).map(|(j, i)| -k[j][i] * scales[i] / fmax).collect();
    let req = Requirements { observation: Some(ObservationPreset::Full), mode: Some(ControlMode::Active) };
    let mut p = Arch::LinearGain.policy(12, &genes, req, "LQR");
    p.trained_scales = Some(scales);
    Some(p)
}

/// LQR's held-out J̄ (the project's LQR baseline, `baselines::by_name("lqr")`; the linear-gain
/// form [`lqr_policy`] if that fails), `None` when no LQR is available for the config.
fn lqr_score(env: &EnvChoice, config: &Config, cars: usize, seed: u64) -> Option<f64> {
    if let Ok((mut pol, mut c)) = crate::baselines::by_name("lqr", config) {
        if let Some(o) = pol.requirements().observation {
            c.observation = o;
        }
        if let Ok(j) = heldout(env, &c, pol.as_mut(), cars, seed) {
            return Some(j);
        }
    }
    let mut pol = lqr_policy(config)?;
    let mut c = config.clone();
    c.observation = ObservationPreset::Full;
    heldout(env, &c, &mut pol, cars, seed).ok()
}

/// The preview LQR's held-out J̄ when the config admits one (delayed road, one physics step per
/// action, active mode), `None` otherwise.
fn preview_lqr_score(env: &EnvChoice, config: &Config, cars: usize, seed: u64) -> Option<f64> {
    if config.road.rear != halfcar_env::params::RearRoad::Delayed {
        return None;
    }
    let (mut pol, c) = crate::baselines::by_name("preview-lqr", config).ok()?;
    heldout(env, &c, pol.as_mut(), cars, seed).ok()
}

/// Trains (or resumes) and writes `policy.bin`, `policy.json`, `log.csv` into `opts.out`.
pub fn train(opts: &TrainOptions, obs: &mut dyn Observer) -> Result<TrainResult> {
    let spec = &opts.spec;
    spec.preset.validate()?;
    let config = Config::from_json_str(&spec.config_json)?;
    std::fs::create_dir_all(&opts.out).with_context(|| format!("cannot create {}", opts.out.display()))?;
    let t0 = Instant::now();
    let ck = if opts.resume {
        let ck = Checkpoint::load(&opts.out)?;
        if ck.spec != *spec {
            bail!(
                "cannot resume {}: the checkpoint was made by a different run (preset, config, seed, pipeline or env differ)",
                opts.out.display()
            );
        }
        ck
    } else {
        let p = &spec.preset;
        let od = observation_channels(&p.train_config(&config)).0.len();
        let genes = p.arch.genes(od);
        let ga = Ga::new(p.ga.clone(), genes, spec.seed, &[vec![0.0; genes]]);
        Checkpoint {
            format: CHECKPOINT_FORMAT,
            spec: spec.clone(),
            ga,
            log: Vec::new(),
            evaluations: 0,
            wall_s: 0.0,
            champion: None,
        }
    };
    let (ck, interrupted) = run_ga(opts, &config, ck, obs, t0)?;
    let champion = ck.champion.clone().unwrap_or_default();
    let wall = |ck: &Checkpoint| ck.wall_s + t0.elapsed().as_secs_f64();
    if interrupted {
        return Ok(TrainResult {
            interrupted,
            champion,
            log: ck.log.clone(),
            scores: vec![],
            heldout_j: f64::NAN,
            heldout_margin: f64::NAN,
            fit: None,
            wall_s: wall(&ck),
            evaluations: ck.evaluations,
        });
    }
    let p = &spec.preset;
    let ecfg = p.eval_config(&config);
    let od = observation_channels(&ecfg).0.len();
    let req = requirements(p, &config);
    let mut champ = p.arch.policy(od, &champion, req, &format!("GA {} ({})", p.name, p.arch.describe(od)));
    obs.note("evaluating on held-out roads");
    // the three held-out runs are independent (each a batch of `heldout_cars` cars, one tile
    // wide at the default 64): in-process side by side; remote sessions one after the other
    let run_champ = |c: &mut NetPolicy| heldout_episode(&spec.env, &ecfg, c, p.heldout_cars, spec.seed);
    let run_passive = || heldout_episode(&spec.env, &ecfg, &mut Passive, p.heldout_cars, spec.seed);
    let run_lqr = || lqr_score(&spec.env, &config, p.heldout_cars, spec.seed);
    let run_preview = || preview_lqr_score(&spec.env, &config, p.heldout_cars, spec.seed);
    let ((champ_j, passive_j), (lqr_j, preview_j)) = if spec.env == EnvChoice::Local {
        rayon::join(|| rayon::join(|| run_champ(&mut champ), run_passive), || rayon::join(run_lqr, run_preview))
    } else {
        ((run_champ(&mut champ), run_passive()), (run_lqr(), run_preview()))
    };
    let (champ_ep, passive_ep) = (champ_j?, passive_j?);
    let (champ_j, passive_j) = (champ_ep.j, passive_ep.j);
    let heldout_margin = champ_ep.margin(&passive_ep);
    let mut scores = vec![
        Score { name: "passive".into(), observation: "-".into(), j: Some(passive_j) },
        Score { name: "LQR".into(), observation: "full".into(), j: lqr_j },
    ];
    if config.road.rear == halfcar_env::params::RearRoad::Delayed {
        scores.push(Score { name: "preview-LQR".into(), observation: "preview_state".into(), j: preview_j });
    }
    scores.push(Score { name: champ.name.clone(), observation: obs_name(p.observation), j: Some(champ_j) });
    let scales = observation_channels(&ecfg).1;
    let (saved, saved_j, fit) = match spec.pipeline {
        Pipeline::Neuro => (champ, champ_j, None),
        Pipeline::GaBp => {
            // keep the gain too
            let gain_file = PolicyFile::new(&champ, &ecfg, &scales, spec, champ_j);
            gain_file.save(&opts.out.join("gain.bin"))?;
            obs.note("recording (body acceleration, gain force) samples and fitting 1-10-3-1 networks (traingdx)");
            let (mut nn, fit) = fit_network(&config, &champ, spec.seed, &opts.gdx)?;
            write_bp_log(&opts.out, &fit)?;
            let mut pcfg = config.clone();
            pcfg.observation = ObservationPreset::Paper;
            let nn_j = heldout(&spec.env, &pcfg, &mut nn, p.heldout_cars, spec.seed)?;
            scores.push(Score { name: nn.name.clone(), observation: "paper".into(), j: Some(nn_j) });
            (nn, nn_j, Some(fit))
        }
    };
    let scfg = match spec.pipeline {
        Pipeline::Neuro => ecfg.clone(),
        Pipeline::GaBp => {
            let mut c = config.clone();
            c.observation = ObservationPreset::Paper;
            c
        }
    };
    let sscales = observation_channels(&scfg).1;
    let mut file = PolicyFile::new(&saved, &scfg, &sscales, spec, saved_j);
    file.scores = scores.clone();
    file.save(&opts.out.join("policy.bin"))?;
    let wall_s = wall(&ck);
    let mut fin = ck.clone();
    fin.wall_s = wall_s;
    fin.save(&opts.out, true)?;
    Ok(TrainResult {
        interrupted: false,
        champion,
        log: ck.log.clone(),
        scores,
        heldout_j: saved_j,
        heldout_margin,
        fit,
        wall_s,
        evaluations: ck.evaluations,
    })
}

/// `paper`, `sensors`, `full`.
pub fn obs_name(o: ObservationPreset) -> String {
    serde_json::to_value(o).ok().and_then(|v| v.as_str().map(String::from)).unwrap_or_default()
}

/// Cars recorded under the gain in `ga-bp` stage 2.
pub const RECORD_CARS: usize = 8;
/// Record one sample every this many control steps.
pub const RECORD_EVERY: usize = 10;
/// Test error above this multiple of the training error counts as over-fitting.
pub const OVERFIT_RATIO: f64 = 1.25;

/// Min–max map of a column onto [−1, 1] (MATLAB `mapminmax`): `(scale, offset)` with
/// `normalised = value · scale + offset`.
fn minmax(v: impl Iterator<Item = f64> + Clone) -> (f64, f64) {
    let lo = v.clone().fold(f64::INFINITY, f64::min);
    let hi = v.fold(f64::NEG_INFINITY, f64::max);
    let s = if hi > lo { 2.0 / (hi - lo) } else { 1.0 };
    (s, -1.0 - lo * s)
}

/// Stages 2–3 of `ga-bp`: records (scaled body acceleration, gain action) pairs under `gain`
/// on in-process roads (the recording reads the body acceleration beside the full state, so it
/// always uses [`BatchEnv`]), normalises them to [−1, 1], fits one 1-10-3-1 network per axle on
/// 70 % of the samples with traingdx and tests it on the other 30 %.
pub fn fit_network(config: &Config, gain: &NetPolicy, seed: u64, gcfg: &GdxConfig) -> Result<(NetPolicy, FitReport)> {
    let mut fcfg = config.clone();
    fcfg.observation = ObservationPreset::Full;
    let mut env = BatchEnv::new(fcfg.clone(), RECORD_CARS)?;
    let mut pcfg = config.clone();
    pcfg.observation = ObservationPreset::Paper;
    let acc_scale = observation_channels(&pcfg).1[0];
    let spec = env.spec().clone();
    let n = RECORD_CARS;
    let mut o = vec![0.0f32; n * spec.obs_dim];
    let mut a = vec![0.0f32; n * 2];
    let (mut r, mut te, mut tr) = (vec![0.0f32; n], vec![0u8; n], vec![0u8; n]);
    // recording roads: the validation range, disjoint from training and held-out roads
    env.reset(validation_seed(seed) + (1 << 40), &mut o)?;
    let mut gain = gain.clone();
    gain.reset(&spec);
    let warm = (config.sim.warmup / spec.control_dt).round() as u64;
    let mut xs = Vec::new();
    let mut ts = Vec::new();
    for step in 0..spec.max_episode_steps {
        gain.act(&spec, &o, &mut a);
        if step >= warm && step % RECORD_EVERY as u64 == 0 {
            for c in 0..n {
                xs.push(env.accelerations(c)[0] / acc_scale);
                ts.push([a[2 * c] as f64, a[2 * c + 1] as f64]);
            }
        }
        env.step(&a, StepBuffers { obs: &mut o, rewards: &mut r, terminated: &mut te, truncated: &mut tr })?;
    }
    let m = xs.len();
    anyhow::ensure!(m >= 10, "too few samples recorded ({m}): lengthen sim.duration");
    let (xs_s, xs_o) = minmax(xs.iter().copied());
    // shuffle and split 70/30
    let mut rng = crate::ga::Rng::new(seed ^ 0x6764_7800);
    let mut idx: Vec<usize> = (0..m).collect();
    for i in (1..m).rev() {
        idx.swap(i, rng.below(i + 1));
    }
    let ntr = (m as f64 * 0.7).round() as usize;
    let shape = MlpShape::new(&[1, 10, 3, 1], Activation::Linear);
    let inits: Vec<Vec<f64>> = (0..2).map(|_| gdx::init_params(&shape, &mut rng)).collect();
    let fits: Vec<_> = (0..2usize)
        .into_par_iter()
        .map(|ax| {
            let (ts_s, ts_o) = minmax(ts.iter().map(|t| t[ax]));
            let mk = |ids: &[usize]| Data {
                x: ids.iter().map(|&i| xs[i] * xs_s + xs_o).collect(),
                t: ids.iter().map(|&i| ts[i][ax] * ts_s + ts_o).collect(),
                inputs: 1,
                outputs: 1,
            };
            let (dtr, dte) = (mk(&idx[..ntr]), mk(&idx[ntr..]));
            let mut g = Gdx::new(gcfg.clone(), &shape, inits[ax].clone(), &dtr);
            // the test error of every epoch, for the report's error curves
            let mut history = vec![(g.perf, gdx::mse(&shape, &g.params, &dte))];
            g.run_observed(&shape, &dtr, |g| history.push((g.perf, gdx::mse(&shape, &g.params, &dte))));
            let test = gdx::mse(&shape, &g.params, &dte);
            let mean = dte.t.iter().sum::<f64>() / dte.t.len() as f64;
            let var = dte.t.iter().map(|t| (t - mean).powi(2)).sum::<f64>() / dte.t.len() as f64;
            let r2 = if var > 0.0 { 1.0 - test / var } else { 0.0 };
            let params: Vec<f32> = g.params.iter().map(|&v| v as f32).collect();
            let net = Net {
                mlp: Mlp::new(shape.clone(), params),
                inputs: vec![0],
                outputs: vec![ax],
                in_scale: vec![xs_s as f32],
                in_offset: vec![xs_o as f32],
                out_scale: vec![(1.0 / ts_s) as f32],
                out_offset: vec![(-ts_o / ts_s) as f32],
            };
            (net, (g.perf, test, r2), g.epochs, history)
        })
        .collect();
    let overfit = fits.iter().any(|f| f.1 .1 > OVERFIT_RATIO * f.1 .0);
    let report = FitReport {
        samples: m,
        axes: fits.iter().map(|f| f.1).collect(),
        epochs: fits.iter().map(|f| f.2).collect(),
        overfit,
        history: fits.iter().map(|f| f.3.clone()).collect(),
    };
    let nets = fits.into_iter().map(|f| f.0).collect();
    let req = Requirements { observation: Some(ObservationPreset::Paper), mode: Some(ControlMode::Active) };
    let mut pol = NetPolicy::new(nets, req, "GA+BP network (2 × 1-10-3-1)");
    pol.requirements.mode = Some(config.control.mode);
    pol.trained_scales = Some(vec![acc_scale]);
    Ok((pol, report))
}
