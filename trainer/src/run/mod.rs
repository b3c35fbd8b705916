//! The run directory of `halfcar-train train`: what defines a run ([`spec`]), its checkpoint
//! ([`checkpoint`]), its logs ([`log`]), the trained policy file ([`policy_file`]) and the atomic
//! writes they all go through ([`atomic`]).
//!
//! Nothing here evaluates or trains: [`crate::eval`] and [`crate::train`] sit above this module,
//! [`crate::baselines`] loads policy files from it.

pub mod atomic;
pub mod checkpoint;
pub mod log;
pub mod policy_file;
pub mod spec;

pub use atomic::{write_atomic, write_atomic_sync};
pub use checkpoint::{Checkpoint, CHECKPOINT_FORMAT, CHECKPOINT_INTERVAL_S, FSYNC_INTERVAL_S};
pub use log::{write_bp_log, write_log, FitReport, LogCsv, LogRow};
pub use policy_file::{PolicyFile, Score};
pub use spec::{Fitness, Pipeline, Preset, RunSpec, ES_GENERATIONS, ES_ROADS, NEURO_ALGO, NEURO_SNES_SIGMA0};
