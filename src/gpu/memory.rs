//! The engine's memory plan: every long-lived buffer it will allocate (label, bytes), known
//! before it allocates any. The plan is measured, not modelled: the engine is built once on a
//! no-op twin of the device ([`Gpu::sizing_twin`]), which runs the same code (kernel choice,
//! weight layouts, activations, workspaces, per-dispatch uniforms) and keeps the buffers in
//! host memory, so the plan cannot drift from what the real build allocates.

use super::Gpu;
#[cfg(not(target_arch = "wasm32"))]
use super::{Context, Pipelines};
use crate::error::{Error, Result};

/// A buffer limit that no build of the engine comes near (its largest buffer is 38.6 MiB:
/// PoseFM, m = 10, 448x640), from which [`MemoryPlan::worth_measuring`] says no.
pub const ROOMY_BUFFER_LIMIT: u64 = 1 << 30;

/// What a build allocates, in order: (label, bytes).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct MemoryPlan {
    pub buffers: Vec<(String, u64)>,
}

impl MemoryPlan {
    /// Whether a build on `gpu` is measured on the twin before it allocates (`Engine::new`):
    /// where a memory budget is set or the adapter's buffer limit is under
    /// [`ROOMY_BUFFER_LIMIT`] (WebGPU's default is 256 MiB), so that a build that does not fit
    /// is refused before a byte is allocated. Elsewhere the twin would find nothing to refuse
    /// and cost nearly half of `Engine::new` (the no-op backend zeroes and copies every
    /// buffer in host memory); the real build still checks each buffer against the limits
    /// before allocating it and names the first that does not fit, and its plan is what it
    /// allocated.
    pub fn worth_measuring(gpu: &Gpu) -> bool {
        gpu.memory_budget().is_some() || gpu.limits.max_buffer_size < ROOMY_BUFFER_LIMIT
    }

    /// The buffers `build` allocates on `ctx`'s device, learned by running it on the device's
    /// no-op twin with `ctx`'s kernels and options. The build's own errors (a binding over a
    /// limit, a kernel the adapter cannot run) come out of it before anything is allocated.
    #[cfg(not(target_arch = "wasm32"))]
    pub fn measure<T>(ctx: &Context, build: impl FnOnce(&Context) -> Result<T>) -> Result<Self> {
        let twin = Context {
            gpu: ctx.gpu.sizing_twin()?,
            pipelines: Pipelines::default(),
            kernels: ctx.kernels,
            options: ctx.options.clone(),
        };
        drop(build(&twin)?);
        Ok(MemoryPlan {
            buffers: twin.gpu.allocations(),
        })
    }

    /// The buffers `gpu` holds: the plan of a build already made (the web, which has no no-op
    /// backend to measure on).
    pub fn allocated(gpu: &Gpu) -> Self {
        MemoryPlan {
            buffers: gpu.allocations(),
        }
    }

    pub fn total_bytes(&self) -> u64 {
        self.buffers.iter().map(|(_, bytes)| bytes).sum()
    }

    /// The largest buffer (label, bytes).
    pub fn largest(&self) -> Option<&(String, u64)> {
        self.buffers.iter().max_by_key(|(_, bytes)| *bytes)
    }

    /// Checks the plan against `gpu`'s buffer limit, per buffer, and its memory budget, in all,
    /// before anything is allocated: the error names the buffer or the total and what to try.
    pub fn check(&self, gpu: &Gpu) -> Result<()> {
        let summary = format!(
            "the engine's {} buffers need {} bytes ({}) and none was allocated; try --half-weights (convolution weights in half the memory) or another adapter",
            self.buffers.len(),
            self.total_bytes(),
            mib(self.total_bytes()),
        );
        let max = gpu.limits.max_buffer_size;
        if let Some((label, bytes)) = self.buffers.iter().find(|(_, bytes)| *bytes > max) {
            return Err(Error::OutOfMemory(format!(
                "buffer '{label}' of {bytes} bytes is over the adapter's max_buffer_size of {max}; {summary}"
            )));
        }
        match gpu.memory_budget() {
            Some(budget) if self.total_bytes() > budget => {
                let (label, bytes) = self.largest().cloned().unwrap_or_default();
                Err(Error::OutOfMemory(format!(
                    "over the memory budget of {budget} bytes (the largest buffer is '{label}', {bytes} bytes): {summary}"
                )))
            }
            _ => Ok(()),
        }
    }
}

/// Bytes in MiB with one decimal, for messages and the plan's summary.
pub fn mib(bytes: u64) -> String {
    format!("{:.1} MiB", bytes as f64 / (1u64 << 20) as f64)
}
