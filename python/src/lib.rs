//! posefm for Python: the library's `Engine`, `Odometry`, `Motion` and `eval` behind NumPy
//! arrays. Nothing is computed here: arguments are checked and converted (images to RGBA8,
//! intrinsics, poses), the library runs, and its results are copied into arrays.
//!
//! GPU work runs on a worker thread while the calling thread waits with the GIL released and
//! wakes every 50 ms to run Python's signal handlers, so Ctrl-C raises KeyboardInterrupt at
//! once; the pair in progress finishes in the background (a stream keeps its motion) and the
//! next call on the same engine waits for it.

mod convert;
mod engine;
mod evaluation;
mod video;

use std::panic::AssertUnwindSafe;
use std::sync::mpsc::{self, RecvTimeoutError};
use std::sync::{Mutex, MutexGuard};
use std::time::Duration;

use pyo3::create_exception;
use pyo3::exceptions::{PyException, PyKeyboardInterrupt};
use pyo3::prelude::*;

use posefm::Error;

create_exception!(
    posefm,
    PosefmError,
    PyException,
    "Every error posefm raises; the message is the one the posefm command line prints."
);
create_exception!(
    posefm,
    InputError,
    PosefmError,
    "Bad input: a file that cannot be read, weights, images, intrinsics, arrays of the wrong \
     shape or dtype, out-of-range settings."
);
create_exception!(
    posefm,
    GpuError,
    PosefmError,
    "No adapter, no device, or an error the GPU reported (validation, out of memory, device lost)."
);

fn to_py(e: Error) -> PyErr {
    let msg = e.to_string();
    match e {
        Error::NoAdapter
        | Error::AdapterNotFound { .. }
        | Error::Device { .. }
        | Error::Gpu(_)
        | Error::DeviceLost(_) => GpuError::new_err(msg),
        Error::Interrupted(_) => PyKeyboardInterrupt::new_err(msg),
        _ => InputError::new_err(msg),
    }
}

fn bad(msg: String) -> PyErr {
    InputError::new_err(msg)
}

/// Runs `work` on a worker thread; the caller waits without the GIL and handles signals
/// (a KeyboardInterrupt returns at once, the worker finishes on its own).
fn run_detached<T, F>(py: Python<'_>, work: F) -> PyResult<T>
where
    F: FnOnce() -> posefm::Result<T> + Send + 'static,
    T: Send + 'static,
{
    let (tx, mut rx) = mpsc::channel();
    std::thread::Builder::new()
        .name("posefm-gpu".into())
        .spawn(move || {
            let result = std::panic::catch_unwind(AssertUnwindSafe(work)).unwrap_or_else(|p| {
                let what = p
                    .downcast_ref::<String>()
                    .map(String::as_str)
                    .or_else(|| p.downcast_ref::<&str>().copied())
                    .unwrap_or("unknown");
                Err(Error::Gpu(format!(
                    "internal error in posefm (panic: {what})"
                )))
            });
            let _ = tx.send(result);
        })
        .map_err(|e| GpuError::new_err(format!("cannot start the GPU worker thread: {e}")))?;
    loop {
        // The receiver is not Sync: it moves into the GIL-free closure and back.
        let (received, back) = py.detach(move || (rx.recv_timeout(Duration::from_millis(50)), rx));
        rx = back;
        match received {
            Ok(result) => return result.map_err(to_py),
            Err(RecvTimeoutError::Timeout) => py.check_signals()?,
            Err(RecvTimeoutError::Disconnected) => {
                return Err(GpuError::new_err(
                    "the GPU worker thread ended without a result",
                ))
            }
        }
    }
}

fn lock<T>(m: &Mutex<T>) -> posefm::Result<MutexGuard<'_, T>> {
    m.lock().map_err(|_| {
        Error::Gpu("an earlier call failed inside posefm (panic); build a new Engine".into())
    })
}

#[pymodule]
fn _posefm(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("PosefmError", py.get_type::<PosefmError>())?;
    m.add("InputError", py.get_type::<InputError>())?;
    m.add("GpuError", py.get_type::<GpuError>())?;
    m.add_class::<engine::Engine>()?;
    m.add_class::<engine::Odometry>()?;
    m.add_class::<engine::Motion>()?;
    m.add_class::<evaluation::Stats>()?;
    m.add_class::<evaluation::Metrics>()?;
    m.add_function(wrap_pyfunction!(evaluation::evaluate, m)?)?;
    m.add_function(wrap_pyfunction!(evaluation::ate, m)?)?;
    m.add_function(wrap_pyfunction!(evaluation::rpe, m)?)?;
    m.add_function(wrap_pyfunction!(convert::_frame_rgba, m)?)?;
    m.add_class::<video::VideoFrames>()?;
    m.add_function(wrap_pyfunction!(video::video_frames, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
