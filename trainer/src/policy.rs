//! The [`Policy`] trait: a map from an observation batch to an action batch.
//!
//! MLPs, LQR, skyhook, groundhook and the passive car are all policies, so evaluation, the GA,
//! the benchmarks and the reports are written once.

use halfcar_env::params::{ControlMode, ObservationPreset};
use halfcar_protocol::EnvSpec;

/// What a policy needs from the environment it drives.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Requirements {
    /// The observation preset the policy reads (`None`: any).
    pub observation: Option<ObservationPreset>,
    /// The control mode its actions mean (`None`: any).
    pub mode: Option<ControlMode>,
}

/// A controller for a batch of cars.
pub trait Policy: Send {
    /// A short name for tables and plots.
    fn name(&self) -> String;

    /// The observation preset and control mode the policy was designed for.
    fn requirements(&self) -> Requirements {
        Requirements::default()
    }

    /// Called after every env reset (stateful policies clear their state here).
    fn reset(&mut self, _spec: &EnvSpec) {}

    /// Writes `num_envs × act_dim` actions in [-1, 1] for `num_envs × obs_dim` observations.
    fn act(&mut self, spec: &EnvSpec, obs: &[f32], actions: &mut [f32]);
}

/// The passive car: zero action (in `active` mode, no control force).
#[derive(Clone, Copy, Debug, Default)]
pub struct Passive;

impl Policy for Passive {
    fn name(&self) -> String {
        "passive".into()
    }
    fn act(&mut self, _spec: &EnvSpec, _obs: &[f32], actions: &mut [f32]) {
        actions.fill(0.0);
    }
}

/// `paper`, `sensors`, `full`.
pub fn obs_name(o: ObservationPreset) -> String {
    serde_json::to_value(o).ok().and_then(|v| v.as_str().map(String::from)).unwrap_or_default()
}
