//! Rolling a [`Policy`] out on any [`VecEnv`], and evaluating it against the passive car on the
//! same roads ([`evaluate`]).

use crate::envs::make_env;
use crate::policy::{Passive, Policy};
use halfcar_env::params::{Config, ControlMode};
use halfcar_env::summary::{Summary, HEADLINE};
use halfcar_protocol::{EnvError, Metrics, StepBuffers, VecEnv};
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
