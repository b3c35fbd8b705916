//! # halfcar-trainer
//!
//! Controllers for the half car and the tools to make and judge them: the [`policy::Policy`]
//! trait and its implementations, evaluation over any `VecEnv` ([`eval`]), policy files
//! ([`policy_file`]) and the `halfcar-train` subcommands ([`cli`]).
#![warn(missing_docs)]

pub mod baselines;
pub mod bench;
pub mod cli;
pub mod envs;
pub mod eval;
pub mod fmu;
pub mod frf;
pub mod ga;
pub mod gdx;
pub mod mlp;
pub mod plot;
pub mod policy;
pub mod policy_file;
pub mod report;
pub mod scenario;
pub mod table1;
pub mod train;
