//! Evaluation: rolling a [`Policy`] out on any [`VecEnv`] ([`rollout`], [`episode`]), scoring a
//! generation of individuals on common roads ([`Evaluator`], [`LocalEvaluator`],
//! [`evaluate_with_fitness`]), the run's road seeds ([`train_seed`], [`validation_seed`],
//! [`heldout_seed`]), held-out scores ([`heldout`]) and a policy against the passive car on the
//! same roads ([`evaluate`]).
//!
//! `halfcar-train train`, `benchmark` and `evaluate` all evaluate through this module, so that a
//! number means the same thing wherever it is computed.
//!
//! ## Fitness on common random roads
//! Every individual of generation `g` drives the same `K` roads (streams `s_g .. s_g + K`, where
//! `s_g` is [`train_seed`]`(seed, g)`). A car's trajectory depends only on its stream and its
//! actions, so an individual's `J̄` is the same bit for bit in a `K`-car env of its own, in a
//! lane of a big batch ([`LocalEvaluator`]) or over any other [`VecEnv`] ([`SerialEvaluator`]).
//! A car that diverges scores `J =` [`DIVERGED_J`].
//!
//! ## Seeds
//! Training roads use streams below 2⁶¹, the finalists' validation roads `[2⁶¹, 2⁶²)`, the
//! held-out roads `[2⁶³, 2⁶³ + 2⁶⁰)`: held-out roads are never seen in training.

use crate::arch::Arch;
use crate::envs::{make_env, EnvChoice};
use crate::mlp::{NetPolicy, Population, TILE};
use crate::policy::{Passive, Policy, Requirements};
use crate::run::spec::{Fitness, Preset};
use anyhow::{Context, Result};
use halfcar_env::batch::observation_channels;
use halfcar_env::batch::{obs_len, ObsLayout};
use halfcar_env::params::{Config, ControlMode, ObservationPreset};
use halfcar_env::rng::mix64;
use halfcar_env::summary::{Summary, HEADLINE};
use halfcar_env::BatchEnv;
use halfcar_protocol::{EnvError, EnvSpec, Metrics, StepBuffers, VecEnv};
use rayon::prelude::*;
use std::collections::BTreeMap;

/// Resets `env` with `seed`, runs one episode (`max_episode_steps` steps) under `policy` and
/// returns the per-car metrics and the mean reward per car and step.
pub fn rollout(env: &mut dyn VecEnv, policy: &mut dyn Policy, seed: u64) -> Result<(Metrics, f64), EnvError> {
    rollout_with_progress(env, policy, seed, u64::MAX, &mut |_| {})
}

/// [`rollout`] with a progress callback: `on_steps(k)` is called with the number of control
/// steps done since the last call (every `every` steps and at the end).
pub fn rollout_with_progress(
    env: &mut dyn VecEnv,
    policy: &mut dyn Policy,
    seed: u64,
    every: u64,
    on_steps: &mut dyn FnMut(u64),
) -> Result<(Metrics, f64), EnvError> {
    let spec = env.spec().clone();
    let n = spec.num_envs;
    let mut obs = vec![0.0f32; n * spec.obs_dim];
    let mut actions = vec![0.0f32; n * spec.act_dim];
    let mut rew = vec![0.0f32; n];
    let mut term = vec![0u8; n];
    let mut trunc = vec![0u8; n];
    env.reset(seed, &mut obs)?;
    policy.reset(&spec);
    let mut total = 0.0f64;
    let every = every.max(1);
    let mut pending = 0;
    for _ in 0..spec.max_episode_steps {
        policy.act(&spec, &obs, &mut actions);
        env.step(
            &actions,
            StepBuffers { obs: &mut obs, rewards: &mut rew, terminated: &mut term, truncated: &mut trunc },
        )?;
        total += rew.iter().map(|&r| r as f64).sum::<f64>();
        pending += 1;
        if pending == every {
            on_steps(pending);
            pending = 0;
        }
    }
    if pending > 0 {
        on_steps(pending);
    }
    let mean = total / (n as f64 * spec.max_episode_steps as f64);
    Ok((env.metrics()?, mean))
}

/// One policy's evaluation against the passive car on the same roads (paired: same seed, same
/// number of cars, so car `i` meets the same road in both runs).
#[derive(Clone, Debug, PartialEq)]
pub struct Evaluation {
    /// The policy's name ([`Policy::name`]).
    pub policy: String,
    /// The policy's metrics.
    pub summary: Summary,
    /// The passive car's metrics (`control.mode = passive`) on the same roads.
    pub passive: Summary,
    /// Improvement over passive per [`HEADLINE`] metric, % (positive = better, i.e. smaller).
    pub improvement_pct: BTreeMap<String, f64>,
    /// The policy's per-car metrics.
    pub metrics: Metrics,
}

impl Evaluation {
    /// The JSON of `halfcar-train evaluate --json`: the [`Summary`] keys of `halfcar-env simulate
    /// --json`, plus `policy`, `improvement_pct` (per headline metric) and `J_passive`.
    pub fn to_json(&self) -> serde_json::Value {
        let mut v = serde_json::to_value(&self.summary).expect("summary serialises");
        let o = v.as_object_mut().expect("summary is an object");
        o.insert("policy".into(), self.policy.clone().into());
        o.insert("improvement_pct".into(), serde_json::to_value(&self.improvement_pct).expect("map serialises"));
        o.insert("J_passive".into(), self.passive.j.into());
        v
    }

    /// A human-readable table: metric, policy, passive, improvement.
    pub fn table(&self) -> String {
        let mut s = format!("policy: {}\n\n{}", self.policy, self.summary.table());
        s.push_str(&format!(
            "\n{:<28} {:>12} {:>12} {:>10}\n",
            "vs passive (same roads)", "policy", "passive", "better"
        ));
        for k in HEADLINE {
            let (a, b) = (self.summary.get(k).unwrap_or(f64::NAN), self.passive.get(k).unwrap_or(f64::NAN));
            let pct = self.improvement_pct.get(k).copied().unwrap_or(f64::NAN);
            s.push_str(&format!("{k:<28} {a:>12.5} {b:>12.5} {pct:>9.1} %\n"));
        }
        s
    }
}

/// `100 (passive − policy) / passive` for every [`HEADLINE`] metric.
pub fn improvement_pct(policy: &Summary, passive: &Summary) -> BTreeMap<String, f64> {
    HEADLINE
        .iter()
        .map(|k| {
            let (a, b) = (policy.get(k).unwrap_or(f64::NAN), passive.get(k).unwrap_or(f64::NAN));
            (k.to_string(), 100.0 * (b - a) / b)
        })
        .collect()
}

/// Evaluates the policy `spec` ([`crate::baselines::by_name`]: a baseline name or a policy file)
/// on `cars` cars of the env `env_spec` ([`crate::envs::make_env`]) for one episode from `seed`,
/// and the passive car on the same roads. `config.observation` and `control.mode` are set from
/// the policy's [`crate::policy::Requirements`].
pub fn evaluate(env_spec: &str, config: &Config, spec: &str, cars: usize, seed: u64) -> anyhow::Result<Evaluation> {
    let (mut policy, cfg) = crate::baselines::by_name(spec, config)?;
    evaluate_policy(env_spec, &cfg, policy.as_mut(), cars, seed)
}

/// [`evaluate`] for a policy object; `config` must already suit it (observation, mode).
pub fn evaluate_policy(
    env_spec: &str,
    config: &Config,
    policy: &mut dyn Policy,
    cars: usize,
    seed: u64,
) -> anyhow::Result<Evaluation> {
    let mut env = make_env(env_spec, config, cars)?;
    let (metrics, _) = rollout(env.as_mut(), policy, seed)?;
    env.close()?;
    let summary = Summary::from_metrics(&metrics, None);
    let passive = passive_summary(env_spec, config, cars, seed)?;
    Ok(Evaluation {
        policy: policy.name(),
        improvement_pct: improvement_pct(&summary, &passive),
        summary,
        passive,
        metrics,
    })
}

/// The passive car (`control.mode = passive`) on `config`'s roads: the reference of every
/// improvement.
pub fn passive_summary(env_spec: &str, config: &Config, cars: usize, seed: u64) -> anyhow::Result<Summary> {
    let mut pc = config.clone();
    pc.control.mode = ControlMode::Passive;
    let mut env = make_env(env_spec, &pc, cars)?;
    let (m, _) = rollout(env.as_mut(), &mut Passive, seed)?;
    env.close()?;
    Ok(Summary::from_metrics(&m, None))
}

/// J of a car that diverged (terminated) during a fitness episode.
pub const DIVERGED_J: f64 = halfcar_env::batch::DIVERGED_COST;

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

/// Runs one episode and returns its [`Episode`] over all the env's cars (the mean of
/// [`episode_cars`], summed in car order).
pub fn episode(env: &mut dyn VecEnv, policy: &mut dyn Policy, seed: u64) -> Result<Episode> {
    Ok(Episode::mean(&episode_cars(env, policy, seed)?))
}

/// Runs one episode (car `i` on stream `seed + i`) and returns each car's [`Episode`].
pub fn episode_cars(env: &mut dyn VecEnv, policy: &mut dyn Policy, seed: u64) -> Result<Vec<Episode>> {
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
    car_episodes(&env.metrics()?, &dead)
}

/// Evaluates a generation on common roads.
pub trait Evaluator {
    /// Observation spec of the training env.
    fn spec(&self) -> &EnvSpec;
    /// Each policy's [`Episode`] over the K roads starting at `seed`.
    fn evaluate(&mut self, policies: &mut [NetPolicy], seed: u64) -> Result<Vec<Episode>>;
    /// Each individual's [`Episode`] over the K roads starting at `seed`: the networks `arch`
    /// codes from `genes` (one row per individual). By default the networks are built here and
    /// driven by [`Evaluator::evaluate`]; an evaluator that hands genes to another process (the
    /// Python package's Ray driver, whose actors run `halfcar-train worker`) overrides it.
    fn evaluate_genes(
        &mut self,
        arch: &Arch,
        genes: &[Vec<f64>],
        req: Requirements,
        name: &str,
        seed: u64,
    ) -> Result<Vec<Episode>> {
        let od = self.spec().obs_dim;
        let mut pols: Vec<NetPolicy> = genes.iter().map(|x| arch.policy(od, x, req, name)).collect();
        self.evaluate(&mut pols, seed)
    }
}

/// Per-car results of an episode's metrics, a car that terminated (diverged) or exceeded it
/// scoring [`DIVERGED_J`] (and infinite mean squares).
fn car_episodes(m: &Metrics, dead: &[bool]) -> Result<Vec<Episode>> {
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

impl LocalEvaluator {
    /// Runs one episode of every policy on its K roads from `seed` and returns, per batch (in
    /// policy order), the env's per-car metrics and which cars terminated (diverged).
    fn run_batches(&mut self, policies: &mut [NetPolicy], seed: u64) -> Result<Vec<(Metrics, Vec<bool>)>> {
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
        self.groups
            .par_iter_mut()
            .zip(policies.par_chunks_mut(per))
            .with_max_len(1)
            .map(|(env, pols)| {
                let cars = pols.len() * k;
                let (od, ad) = (spec.obs_dim, spec.act_dim);
                for p in pols.iter_mut() {
                    p.reset(spec);
                }
                // cars per individual not a multiple of a forward tile's lanes (the GA's 8 roads,
                // a strategy's 2, a scenario's one): the individuals share tiles, one network
                // per lane (same bits), which read the env's observations in its own lane blocks
                // where the preset has them (no transposes between the two: the same values)
                let mut pop = if k % TILE != 0 { Population::new(pols, k) } else { None };
                let layout = match &pop {
                    Some(_) if self.config.observation.has_lane_blocks() => ObsLayout::LaneBlocks,
                    _ => ObsLayout::Rows,
                };
                let mut obs = vec![0.0f32; obs_len(layout, cars, od)];
                let mut act = vec![0.0f32; cars * ad];
                let (mut rew, mut term, mut trunc) = (vec![0.0f32; cars], vec![0u8; cars], vec![0u8; cars]);
                let mut dead = vec![false; cars];
                env.reset_streams_in(layout, seed, &|car| (car % k) as u64, &mut obs)?;
                for _ in 0..spec.max_episode_steps {
                    if let Some(pop) = &mut pop {
                        pop.forward_in(layout, &obs, od, &mut act, ad);
                    } else {
                        for (j, p) in pols.iter_mut().enumerate() {
                            p.act(spec, &obs[j * k * od..(j + 1) * k * od], &mut act[j * k * ad..(j + 1) * k * ad]);
                        }
                    }
                    env.step_in(
                        layout,
                        &act,
                        StepBuffers { obs: &mut obs, rewards: &mut rew, terminated: &mut term, truncated: &mut trunc },
                    )?;
                    for (d, &t) in dead.iter_mut().zip(&term) {
                        *d |= t != 0;
                    }
                }
                Ok((env.metrics()?, dead))
            })
            .collect()
    }

    /// Every policy's per-car values of the metrics `names` on its K roads from `seed`:
    /// `out[j][r][m]` for policy `j`, road `r`, metric `names[m]`; `None` for a car that diverged.
    pub fn evaluate_cars(
        &mut self,
        policies: &mut [NetPolicy],
        seed: u64,
        names: &[&str],
    ) -> Result<Vec<Vec<Option<Vec<f64>>>>> {
        let k = self.roads;
        let mut out = Vec::with_capacity(policies.len());
        for (m, dead) in self.run_batches(policies, seed)? {
            let cols: Vec<usize> = names
                .iter()
                .map(|n| m.column(n).with_context(|| format!("the env reports no metric {n}")))
                .collect::<Result<_>>()?;
            let w = m.names.len();
            let rows: Vec<Option<Vec<f64>>> = (0..m.num_envs)
                .map(|i| (!dead[i]).then(|| cols.iter().map(|&c| m.values[i * w + c]).collect()))
                .collect();
            out.extend(rows.chunks(k).map(|c| c.to_vec()));
        }
        Ok(out)
    }
}

impl Evaluator for LocalEvaluator {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }
    fn evaluate(&mut self, policies: &mut [NetPolicy], seed: u64) -> Result<Vec<Episode>> {
        let k = self.roads;
        let mut out = Vec::with_capacity(policies.len());
        for (m, dead) in self.run_batches(policies, seed)? {
            // the mean of each individual's K cars, summed in car order as `episode_j` does
            out.extend(car_episodes(&m, &dead)?.chunks(k).map(Episode::mean));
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

/// Each individual's [`Episode`] on the K roads from `seed`: the networks `arch` codes from
/// `genes` (one row per individual), driven by `eval`.
///
/// The one evaluation of a generation: `halfcar-train train` calls it in-process (through
/// [`evaluate_with_fitness`]) and `halfcar-train worker` calls it for the share of a generation a
/// Ray actor sends ([`crate::worker`]), so both give the same J̄ to the bit.
pub fn evaluate_genes(
    eval: &mut dyn Evaluator,
    arch: &Arch,
    genes: &[Vec<f64>],
    req: Requirements,
    name: &str,
    seed: u64,
) -> Result<Vec<Episode>> {
    eval.evaluate_genes(arch, genes, req, name, seed)
}

/// `(J̄, fitness)` of each individual on the K roads from `seed`: fitness `1/J̄`, or for
/// [`Fitness::Margin`] the margin against a zero (passive) network evaluated in the same batch.
pub fn evaluate_with_fitness(
    eval: &mut dyn Evaluator,
    genes: &[Vec<f64>],
    p: &Preset,
    req: Requirements,
    seed: u64,
) -> Result<Vec<(f64, f64)>> {
    match p.fitness {
        Fitness::InverseJ => Ok(evaluate_genes(eval, &p.arch, genes, req, &p.name, seed)?
            .into_iter()
            .map(|e| (e.j, 1.0 / e.j))
            .collect()),
        Fitness::Margin => {
            let mut all = genes.to_vec();
            all.push(vec![0.0; p.arch.genes(eval.spec().obs_dim)]);
            let mut eps = evaluate_genes(eval, &p.arch, &all, req, &p.name, seed)?;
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
pub fn lqr_score(env: &EnvChoice, config: &Config, cars: usize, seed: u64) -> Option<f64> {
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
pub fn preview_lqr_score(env: &EnvChoice, config: &Config, cars: usize, seed: u64) -> Option<f64> {
    if config.road.rear != halfcar_env::params::RearRoad::Delayed {
        return None;
    }
    let (mut pol, c) = crate::baselines::by_name("preview-lqr", config).ok()?;
    heldout(env, &c, pol.as_mut(), cars, seed).ok()
}
