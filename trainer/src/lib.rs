//! # halfcar-trainer
//!
//! Controllers for the half car and the tools to make and judge them: the [`policy::Policy`]
//! trait and its implementations, evaluation over any `VecEnv` ([`eval`]).
#![warn(missing_docs)]

pub mod eval;
pub mod policy;
