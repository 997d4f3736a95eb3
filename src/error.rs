//! One error type for the whole crate. Every message names the file, tensor or frame at fault.

use std::path::{Path, PathBuf};

/// Everything that can go wrong, from loading weights to running on the GPU.
#[derive(thiserror::Error)]
pub enum Error {
    /// No GPU adapter is visible to wgpu at all.
    #[error("no GPU adapter found (Vulkan, Metal or DX12); on Linux without a GPU install Mesa lavapipe: apt-get install mesa-vulkan-drivers")]
    NoAdapter,
    /// `--adapter NAME` (or `POSEFM_ADAPTER`) matched none of the adapters.
    #[error("no GPU adapter matches '{wanted}'; available: {available}")]
    AdapterNotFound { wanted: String, available: String },
    /// The adapter refused to open a device.
    #[error("could not open a device on adapter '{adapter}': {reason}")]
    Device { adapter: String, reason: String },
    /// The device's `limit` (wgpu's name for it) is below what `what` needs.
    #[error("{what} needs {limit} of at least {needed}; the device on '{adapter}' has {value}")]
    Limit {
        what: String,
        limit: &'static str,
        needed: u64,
        value: u64,
        adapter: String,
    },
    /// A validation or out-of-memory error reported by wgpu.
    #[error("GPU error: {0}")]
    Gpu(String),
    /// A buffer could not be allocated: which, its bytes, what was allocated before it.
    #[error("out of GPU memory: {0}")]
    OutOfMemory(String),
    /// The GPU device is gone (a driver reset, an unplugged GPU, `Device::destroy`), as wgpu's
    /// device-lost callback told it: the reason and what to do.
    #[error("GPU device lost: {0}")]
    DeviceLost(String),
    /// A weights file that is unreadable, corrupt, or not the layout we expect.
    #[error("{}: {msg}", path.display())]
    Weights { path: PathBuf, msg: String },
    /// An image that cannot be read or decoded.
    #[error("{}: {msg}", path.display())]
    Image { path: PathBuf, msg: String },
    /// Reading or writing a file failed.
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    /// A caller-supplied value is out of range (sizes, intrinsics, sample counts).
    #[error("{0}")]
    Invalid(String),
    /// A run stopped early on `cause` (a bad frame, a GPU error); `outputs` says what was
    /// written for the frames finished before it.
    #[error("{cause}; {outputs}")]
    Stopped { cause: Box<Error>, outputs: String },
    /// A run was interrupted (SIGINT or SIGTERM); the message says what was written.
    #[error("interrupted: {0}")]
    Interrupted(String),
}

impl Error {
    pub fn weights(path: &Path, msg: impl Into<String>) -> Self {
        Error::Weights {
            path: path.to_path_buf(),
            msg: msg.into(),
        }
    }
    pub fn io(path: &Path, source: std::io::Error) -> Self {
        Error::Io {
            path: path.to_path_buf(),
            source,
        }
    }

    /// The process exit code for this error: 130 for an interrupt (as shells report SIGINT),
    /// 1 for everything else.
    pub fn exit_code(&self) -> u8 {
        match self {
            Error::Interrupted(_) => 130,
            _ => 1,
        }
    }
}

/// The message, as Display gives it: a `main` that returns [`Result`] then prints `Error:
/// MESSAGE` (the file, tensor or frame named), not the variant's fields.
impl std::fmt::Debug for Error {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        std::fmt::Display::fmt(self, f)
    }
}

pub type Result<T> = std::result::Result<T, Error>;

#[cfg(test)]
mod tests {
    use super::*;

    /// `fn main() -> posefm::Result<()>` prints `Error: {e:?}`: the message, naming the file.
    #[test]
    fn debug_is_the_message() {
        let e = Error::io(Path::new("000000.png"), std::io::ErrorKind::NotFound.into());
        assert_eq!(format!("{e:?}"), e.to_string());
        assert!(format!("{e:?}").starts_with("000000.png: "), "{e:?}");
    }
}
