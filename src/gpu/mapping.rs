//! Waiting for a buffer's mapping without blocking the web: there the browser maps it and the
//! await yields to its event loop (the web has no `poll(Wait)`); natively the device is polled
//! until the work before it is done. Every readback of samples and tensors goes through here,
//! so the blocking API is a wrapper over the async one.

use std::future::Future;
use std::pin::Pin;
use std::sync::{Arc, Mutex};
use std::task::{Context, Poll, Waker};

use super::Gpu;
use crate::error::{Error, Result};

/// What wgpu's map callback left: the outcome, and who waits for it.
#[derive(Default)]
struct Slot {
    outcome: Option<std::result::Result<(), wgpu::BufferAsyncError>>,
    waker: Option<Waker>,
}

/// Ready once wgpu's map callback has run.
struct Mapped(Arc<Mutex<Slot>>);

impl Future for Mapped {
    type Output = std::result::Result<(), wgpu::BufferAsyncError>;

    fn poll(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<Self::Output> {
        let mut slot = self
            .0
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner());
        match slot.outcome.take() {
            Some(outcome) => Poll::Ready(outcome),
            None => {
                slot.waker = Some(cx.waker().clone());
                Poll::Pending
            }
        }
    }
}

/// Maps `slice` for reading once submission `after` (None: all submitted work) is done.
pub async fn map_read(
    gpu: &Gpu,
    slice: wgpu::BufferSlice<'_>,
    after: Option<wgpu::SubmissionIndex>,
) -> Result<()> {
    let slot = Arc::new(Mutex::new(Slot::default()));
    let done = slot.clone();
    slice.map_async(wgpu::MapMode::Read, move |outcome| {
        let mut slot = done.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        slot.outcome = Some(outcome);
        if let Some(waker) = slot.waker.take() {
            waker.wake();
        }
    });
    // Natively the callback runs inside this poll; on the web the browser calls it later.
    #[cfg(not(target_arch = "wasm32"))]
    gpu.wait_for(after)?;
    #[cfg(target_arch = "wasm32")]
    let _ = after;
    Mapped(slot)
        .await
        .map_err(|e| Error::Gpu(format!("readback failed: {e}")))?;
    gpu.check()
}
