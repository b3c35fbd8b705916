//! Atomic file writes: a killed process leaves the previous file or the new one, never half.

use anyhow::{bail, Result};
use std::io::Write;
use std::path::Path;

/// Writes `bytes` to `path` atomically: temporary file, fsync, rename, fsync of the directory.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    write_atomic_sync(path, bytes, true)
}

/// [`write_atomic`], with the fsyncs optional: the rename alone is atomic against a killed
/// process (the page cache survives it); the fsyncs make the file survive a power loss.
pub fn write_atomic_sync(path: &Path, bytes: &[u8], sync: bool) -> Result<()> {
    let dir = path.parent().unwrap_or(Path::new("."));
    let tmp = dir.join(format!(".{}.tmp", path.file_name().unwrap().to_string_lossy()));
    let written = (|| -> std::io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        if sync {
            f.sync_all()?;
        }
        Ok(())
    })();
    if let Err(e) = written {
        // a full disk or a read-only folder: the previous file stays as it was
        let _ = std::fs::remove_file(&tmp);
        bail!(
            "cannot write {} ({e}); the previous {} is unchanged",
            path.display(),
            path.file_name().unwrap().to_string_lossy()
        );
    }
    if let Err(e) = std::fs::rename(&tmp, path) {
        let _ = std::fs::remove_file(&tmp);
        bail!("cannot replace {} ({e}); the previous file is unchanged", path.display());
    }
    if sync {
        if let Ok(d) = std::fs::File::open(dir) {
            let _ = d.sync_all();
        }
    }
    Ok(())
}
