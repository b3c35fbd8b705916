//! `checkpoint.bin`: the run, the search state and the log after the last completed generation.

use crate::run::atomic::write_atomic_sync;
use crate::run::log::LogRow;
use crate::run::spec::RunSpec;
use crate::search::Strategy;
use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// `checkpoint.bin`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Checkpoint {
    /// File format version.
    pub format: u32,
    /// The run.
    pub spec: RunSpec,
    /// The search's state (the GA's population or a strategy's distribution, with the
    /// generator) after the last completed generation.
    pub search: Strategy,
    /// Log so far.
    pub log: Vec<LogRow>,
    /// Evaluations so far.
    pub evaluations: u64,
    /// Wall seconds spent before this session.
    pub wall_s: f64,
    /// The champion's genes once the GA has finished.
    pub champion: Option<Vec<f64>>,
    /// A strategy's centres summed over the last quarter of the generations (empty for the GA
    /// and before that quarter), and how many: their mean is a finalist.
    pub centre_sum: Vec<f64>,
    /// Centres in `centre_sum`.
    pub centre_count: u64,
}

/// Format version of `checkpoint.bin` (2: `LogRow::mean_j`; 3: `Preset::fitness`; 4: the
/// search strategy instead of the GA, `Preset::search`, `LogRow::stats`).
pub const CHECKPOINT_FORMAT: u32 = 4;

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

/// Minimum seconds between fsyncs of the per-generation checkpoint (each fsync costs ≈ 20 ms on
/// the development VM, which would be a third of the paper preset's run).
pub const FSYNC_INTERVAL_S: f64 = 1.0;

/// Minimum seconds between two writes of the checkpoint and `log.csv` during a run (the first
/// generation and the last are always written): what a killed run can lose and `--resume`
/// recomputes.
pub const CHECKPOINT_INTERVAL_S: f64 = 0.25;
