//! # halfcar-protocol
//!
//! The contract between halfcar's environment and everything that drives it.
//!
//! * [`VecEnv`]: the vectorised environment interface (reset/step over caller-owned buffers),
//!   implemented in-process by `halfcar_env::BatchEnv` and over shared memory by the iceoryx2
//!   client of this crate, so trainers, benchmarks and tests are written once against the trait.
//!
//! This crate knows nothing of physics: it moves batches of `f32` and small headers.
#![warn(missing_docs)]

pub mod vecenv;

pub use vecenv::{check_actions_finite, check_step_buffers, EnvError, EnvSpec, Metrics, StepBuffers, VecEnv};
