//! Rolling a [`Policy`] out on any [`VecEnv`].

use crate::policy::Policy;
use halfcar_protocol::{EnvError, Metrics, StepBuffers, VecEnv};

/// Resets `env` with `seed`, runs one episode (`max_episode_steps` steps) under `policy` and
/// returns the per-car metrics and the mean reward per car and step.
pub fn rollout(env: &mut dyn VecEnv, policy: &mut dyn Policy, seed: u64) -> Result<(Metrics, f64), EnvError> {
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
    for _ in 0..spec.max_episode_steps {
        policy.act(&spec, &obs, &mut actions);
        env.step(
            &actions,
            StepBuffers { obs: &mut obs, rewards: &mut rew, terminated: &mut term, truncated: &mut trunc },
        )?;
        total += rew.iter().map(|&r| r as f64).sum::<f64>();
    }
    let mean = total / (n as f64 * spec.max_episode_steps as f64);
    Ok((env.metrics()?, mean))
}
