//! Files in and out: images, Middlebury .flo, trajectories, calibration, dataset layouts, and
//! atomic writes.

pub mod calib;
pub mod dataset;
pub mod flo;
pub mod image;
pub mod trajectory;

use std::io::Write;
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};

use crate::error::{Error, Result};

/// Writes `bytes` to `path` through a temporary file in the same folder, flushed to disk, and a
/// rename, so a reader never sees a half-written file (not after a crash or power loss either)
/// and an existing file survives a failed write. Safe to call from several threads.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    static SERIAL: AtomicU64 = AtomicU64::new(0);
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let name = path.file_name().ok_or_else(|| Error::Invalid(format!("{}: not a file path", path.display())))?;
    let tmp = dir.join(format!(".{}.{}-{}.tmp", name.to_string_lossy(), std::process::id(), SERIAL.fetch_add(1, Ordering::Relaxed)));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        drop(f);
        std::fs::rename(&tmp, path)?;
        // The rename itself reaches the disk with the folder (best effort: not on every OS).
        if let Ok(d) = std::fs::File::open(dir) {
            let _ = d.sync_all();
        }
        Ok(())
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(Error::io(path, e));
    }
    Ok(())
}

/// Checks that files can be created in `dir` (creating it when missing), before any long work
/// whose results would go there.
pub fn check_writable_dir(dir: &Path, what: &str) -> Result<()> {
    if dir.exists() && !dir.is_dir() {
        return Err(Error::Invalid(format!("{}: cannot be the {what}: it exists and is not a folder", dir.display())));
    }
    std::fs::create_dir_all(dir).map_err(|e| Error::Invalid(format!("{}: cannot create the {what}: {e}", dir.display())))?;
    let probe = dir.join(format!(".posefm-write-test-{}", std::process::id()));
    std::fs::write(&probe, b"").and_then(|_| std::fs::remove_file(&probe)).map_err(|e| Error::Invalid(format!("{}: cannot write into the {what}: {e}", dir.display())))
}
