//! Files in and out: images, Middlebury .flo, trajectories, g2o pose graphs, calibration,
//! dataset layouts, ROS 2 bags (MCAP), scale files, and atomic writes.

pub mod association;
#[cfg(not(target_arch = "wasm32"))]
pub mod bag;
pub mod calib;
pub mod dataset;
pub mod flo;
pub mod g2o;
pub mod image;
pub mod outputs;
pub mod scale;
pub mod sequence;
pub mod trajectory;
pub mod video;

use std::io::{Read, Write};
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};

use crate::error::{Error, Result};

/// The largest weights file read (a PoseFM checkpoint in F32 is about 180 MB).
pub const MAX_WEIGHTS_BYTES: u64 = 2 << 30;
/// The largest image file read.
pub const MAX_IMAGE_BYTES: u64 = 256 << 20;
/// The largest text file read (calibration, trajectories, image lists, x0).
pub const MAX_TEXT_BYTES: u64 = 256 << 20;

/// Reads a whole file of at most `limit` bytes: larger files are refused up front, and pipes or
/// devices (`/dev/zero`, which never ends) are read only up to the limit, so no input can exhaust
/// memory or hang the reader. `what` names the kind of file in the error.
pub fn read_file(path: &Path, limit: u64, what: &str) -> Result<Vec<u8>> {
    let f = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let meta = f.metadata().map_err(|e| Error::io(path, e))?;
    if meta.is_file() && meta.len() > limit {
        return Err(Error::Invalid(format!(
            "{}: {} bytes, more than the {limit} bytes {what} may have",
            path.display(),
            meta.len()
        )));
    }
    let mut bytes = Vec::with_capacity(if meta.is_file() {
        meta.len() as usize
    } else {
        0
    });
    f.take(limit + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| Error::io(path, e))?;
    if bytes.len() as u64 > limit {
        return Err(Error::Invalid(format!("{}: more than the {limit} bytes {what} may have (not a regular file; read up to the limit)", path.display())));
    }
    Ok(bytes)
}

/// [`read_file`] of a UTF-8 text file (at most [`MAX_TEXT_BYTES`]).
pub fn read_text(path: &Path) -> Result<String> {
    let mut text =
        String::from_utf8(read_file(path, MAX_TEXT_BYTES, "a text file")?).map_err(|e| {
            Error::Invalid(format!(
                "{}: not a text file (invalid UTF-8 at byte {})",
                path.display(),
                e.utf8_error().valid_up_to()
            ))
        })?;
    // Windows editors start UTF-8 files with a byte order mark, which no format here has.
    if text.starts_with('\u{feff}') {
        text.drain(..'\u{feff}'.len_utf8());
    }
    Ok(text)
}

/// Writes `bytes` to `path` through a temporary file in the same folder, flushed to disk, and a
/// rename, so a reader never sees a half-written file (not after a crash or power loss either)
/// and an existing file survives a failed write. Safe to call from several threads.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    static SERIAL: AtomicU64 = AtomicU64::new(0);
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .ok_or_else(|| Error::Invalid(format!("{}: not a file path", path.display())))?;
    let tmp = dir.join(format!(
        ".{}.{}-{}.tmp",
        name.to_string_lossy(),
        std::process::id(),
        SERIAL.fetch_add(1, Ordering::Relaxed)
    ));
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
        return Err(Error::Invalid(format!(
            "{}: cannot be the {what}: it exists and is not a folder",
            dir.display()
        )));
    }
    std::fs::create_dir_all(dir)
        .map_err(|e| Error::Invalid(format!("{}: cannot create the {what}: {e}", dir.display())))?;
    let probe = dir.join(format!(".posefm-write-test-{}", std::process::id()));
    std::fs::write(&probe, b"")
        .and_then(|_| std::fs::remove_file(&probe))
        .map_err(|e| {
            Error::Invalid(format!(
                "{}: cannot write into the {what}: {e}",
                dir.display()
            ))
        })
}
