//! The [`VecEnv`] trait: a batch of independent environments stepped in lockstep.
//!
//! Buffers are owned by the caller and laid out row-major, car by car:
//! `obs[car * obs_dim + channel]`, `actions[car * act_dim + axle]`, one reward and one
//! terminated/truncated flag (0 or 1) per car.
//!
//! Autoreset follows gymnasium's `NEXT_STEP` mode: the step that ends an episode returns the
//! final observation with its flag set; the following `step` ignores that car's action, resets the
//! car (continuing its own random stream) and returns the first observation of the new episode with
//! reward 0 and both flags clear.

use serde::{Deserialize, Serialize};

/// Static description of a vectorised environment, fixed between resets.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EnvSpec {
    /// Number of cars stepped together.
    pub num_envs: usize,
    /// Observation channels per car.
    pub obs_dim: usize,
    /// Action channels per car (2: front, rear), each in `[-1, 1]`.
    pub act_dim: usize,
    /// Name of each observation channel, `obs_dim` entries.
    pub obs_names: Vec<String>,
    /// Physical value of a channel = observation × scale (the channel's passive RMS, SI units).
    pub obs_scales: Vec<f64>,
    /// Control steps per episode before truncation.
    pub max_episode_steps: u64,
    /// Control period in seconds (physics step × substeps).
    pub control_dt: f64,
    /// Names of the per-car metrics returned by [`VecEnv::metrics`].
    pub metric_names: Vec<String>,
}

/// The caller-owned output buffers of one [`VecEnv::step`].
#[derive(Debug)]
pub struct StepBuffers<'a> {
    /// `num_envs × obs_dim` observations after the step.
    pub obs: &'a mut [f32],
    /// `num_envs` rewards of the step.
    pub rewards: &'a mut [f32],
    /// `num_envs` flags: 1 when the episode ended in a terminal state (divergence).
    pub terminated: &'a mut [u8],
    /// `num_envs` flags: 1 when the episode reached its time limit.
    pub truncated: &'a mut [u8],
}

/// Per-car metrics accumulated since the last [`VecEnv::reset`] (warm-up excluded).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// Metric names, one per column.
    pub names: Vec<String>,
    /// Number of cars (rows).
    pub num_envs: usize,
    /// Row-major values, `num_envs × names.len()`.
    pub values: Vec<f64>,
}

impl Metrics {
    /// Column index of a metric by name.
    pub fn column(&self, name: &str) -> Option<usize> {
        self.names.iter().position(|n| n == name)
    }

    /// One car's value of the metric `name`.
    pub fn get(&self, car: usize, name: &str) -> Option<f64> {
        let c = self.column(name)?;
        self.values.get(car * self.names.len() + c).copied()
    }

    /// Mean of a metric over the cars `cars` (all cars if `None`), summed in car order.
    pub fn mean(&self, name: &str, cars: Option<std::ops::Range<usize>>) -> Option<f64> {
        let c = self.column(name)?;
        let r = cars.unwrap_or(0..self.num_envs);
        if r.is_empty() {
            return None;
        }
        let k = self.names.len();
        let s: f64 = r.clone().map(|i| self.values[i * k + c]).sum();
        Some(s / r.len() as f64)
    }
}

/// Everything that can go wrong when driving a [`VecEnv`].
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum EnvError {
    /// A buffer had the wrong number of elements.
    #[error("{what}: expected {expected} elements, got {got}")]
    WrongLength {
        /// Which buffer.
        what: &'static str,
        /// Required length.
        expected: usize,
        /// Length given.
        got: usize,
    },
    /// An action was NaN or infinite.
    #[error("actions[{index}] (car {car}, channel {channel}) is {value}: actions must be finite numbers in [-1, 1] (larger magnitudes are clipped)")]
    NonFiniteAction {
        /// Flat index into the action buffer.
        index: usize,
        /// Car of the offending action.
        car: usize,
        /// Channel (0 = front, 1 = rear).
        channel: usize,
        /// The value, printed.
        value: f32,
    },
    /// `step` was called before the first `reset`.
    #[error("step called before reset: call reset(seed) first")]
    NotReset,
    /// The configuration was rejected; the message names the key, value and allowed range.
    #[error("config rejected: {0}")]
    Config(String),
    /// A transport-level failure (shared memory, service creation, decoding).
    #[error("transport: {0}")]
    Transport(String),
    /// The remote peer is gone (dead process or closed service).
    #[error("{0}")]
    PeerGone(String),
    /// A wait ran out of time.
    #[error("timed out after {after_ms} ms waiting for {what}")]
    Timeout {
        /// What was waited for.
        what: String,
        /// The deadline that expired.
        after_ms: u64,
    },
    /// The two sides speak different protocol versions.
    #[error("protocol version mismatch: this side speaks {ours}, the peer speaks {theirs}")]
    VersionMismatch {
        /// Our version.
        ours: u32,
        /// The peer's version.
        theirs: u32,
    },
    /// The server does not know the session.
    #[error("unknown session {0}")]
    UnknownSession(u64),
    /// No server of that name runs (its control service does not exist or has no live server).
    #[error("server `{name}` not found: no live server offers the service `{service}` (start it with `halfcar-env serve --name {name}`)")]
    ServerNotFound {
        /// The server name looked for.
        name: String,
        /// The control service looked for.
        service: String,
    },
    /// The server refused a new session (it hosts its maximum number of sessions).
    #[error("{0}")]
    ServerBusy(String),
    /// `metrics` on an env built with `sim.metrics = false`, which keeps none.
    #[error("sim.metrics = false: this env keeps no metrics (build it with sim.metrics = true to read them)")]
    MetricsOff,
    /// Anything else the implementation reports.
    #[error("{0}")]
    Other(String),
}

/// A batch of environments stepped in lockstep over caller-owned buffers.
///
/// Implementations must be deterministic: the same seed and the same actions give bit-identical
/// observations, rewards and flags.
pub trait VecEnv {
    /// Dimensions, channel names and scales.
    fn spec(&self) -> &EnvSpec;

    /// Starts a new episode in every car from `seed` (car `i` uses the stream `seed + i`) and
    /// writes the first observations into `obs` (`num_envs × obs_dim`). Clears the metrics.
    fn reset(&mut self, seed: u64, obs: &mut [f32]) -> Result<(), EnvError>;

    /// Applies `actions` (`num_envs × act_dim`, each clipped to `[-1, 1]`; NaN/inf rejected) for
    /// one control period and writes the results into `out`.
    fn step(&mut self, actions: &[f32], out: StepBuffers<'_>) -> Result<(), EnvError>;

    /// Per-car metrics accumulated since the last reset.
    fn metrics(&mut self) -> Result<Metrics, EnvError>;

    /// Releases resources (a remote session, say). Further calls may fail.
    fn close(&mut self) -> Result<(), EnvError> {
        Ok(())
    }

    /// The state of car `car` after the last step (what a renderer draws). Envs that keep no
    /// car state report [`EnvError::Other`].
    fn car_state(&mut self, car: usize) -> Result<CarState, EnvError> {
        let _ = car;
        Err(EnvError::Other("this env reports no car state".into()))
    }

    /// The effective config as a serde JSON value, where the env has one.
    fn config_json(&self) -> Option<serde_json::Value> {
        None
    }
}

/// One car's state after a step ([`VecEnv::car_state`]; on the wire the STATE op).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CarState {
    /// Physics steps since the car's episode started (its time is `steps · sim.dt`).
    pub steps: u64,
    /// `[mechanical 10, q_f, q_r]` (docs/src/model.md's state order).
    pub state: [f64; 12],
    /// Body, pitch and passenger accelerations at the end of the step (m/s², rad/s², m/s²).
    pub accelerations: [f64; 3],
}

impl CarState {
    /// The wire form: [`crate::wire::CAR_STATE_LEN`] f64.
    pub fn to_values(&self) -> [f64; crate::wire::CAR_STATE_LEN] {
        let mut v = [0.0; crate::wire::CAR_STATE_LEN];
        v[0] = self.steps as f64;
        v[1..13].copy_from_slice(&self.state);
        v[13..16].copy_from_slice(&self.accelerations);
        v
    }
    /// From the wire form.
    pub fn from_values(v: &[f64; crate::wire::CAR_STATE_LEN]) -> Self {
        Self {
            steps: v[0] as u64,
            state: v[1..13].try_into().expect("12 values"),
            accelerations: v[13..16].try_into().expect("3 values"),
        }
    }
}

/// Checks the lengths of a step's buffers against `spec`; implementations call it first.
pub fn check_step_buffers(spec: &EnvSpec, actions: &[f32], out: &StepBuffers<'_>) -> Result<(), EnvError> {
    check_step_buffers_with(spec, spec.num_envs * spec.obs_dim, actions, out)
}

/// [`check_step_buffers`] for observations of `obs_len` values (an env's own layout of them).
pub fn check_step_buffers_with(
    spec: &EnvSpec,
    obs_len: usize,
    actions: &[f32],
    out: &StepBuffers<'_>,
) -> Result<(), EnvError> {
    let n = spec.num_envs;
    let want = [
        ("actions", n * spec.act_dim, actions.len()),
        ("obs", obs_len, out.obs.len()),
        ("rewards", n, out.rewards.len()),
        ("terminated", n, out.terminated.len()),
        ("truncated", n, out.truncated.len()),
    ];
    for (what, expected, got) in want {
        if expected != got {
            return Err(EnvError::WrongLength { what, expected, got });
        }
    }
    Ok(())
}

/// Returns the first non-finite action as an error.
pub fn check_actions_finite(actions: &[f32], act_dim: usize) -> Result<(), EnvError> {
    // a branch-free scan first (it vectorises; `position` alone stops to test every element and
    // cost 12 instructions per car), then the index only when there is a bad value
    let all_finite = actions.chunks(64).all(|c| c.iter().fold(true, |ok, a| ok & a.is_finite()));
    if all_finite {
        return Ok(());
    }
    match actions.iter().position(|a| !a.is_finite()) {
        None => Ok(()),
        Some(index) => Err(EnvError::NonFiniteAction {
            index,
            car: index / act_dim.max(1),
            channel: index % act_dim.max(1),
            value: actions[index],
        }),
    }
}
