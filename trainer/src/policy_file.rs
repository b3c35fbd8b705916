//! Trained policy files: `policy.bin` (bincode) with its `policy.json` sidecar.
//! (Placeholder until the trainer lands: loading always fails with a clear message.)

use crate::policy::Policy;
use std::path::Path;

/// Loads a trained policy file.
pub fn load(path: &Path) -> anyhow::Result<Box<dyn Policy>> {
    anyhow::bail!("cannot load {}: trained policy files are not supported yet", path.display())
}
