//! GPU plumbing: device context, adapter profile and kernel sets, kernels and their needs,
//! tensors, uniform parameter blocks, pipelines and dispatch plans.

mod capture;
mod context;
mod kernel;
mod mapping;
mod memory;
mod plan;
mod profile;
mod tensor;
mod timer;
pub(crate) mod uniform;

#[doc(hidden)]
pub use capture::{kernel_json, Capture, Expected, Tolerance};
pub use context::{adapter_reports, list_adapters, Gpu};
pub use mapping::map_read;
pub use memory::{mib, MemoryPlan, ROOMY_BUFFER_LIMIT};
// The plumbing of the ops: public for the tests and benchmarks, not the API.
#[doc(hidden)]
pub use kernel::{for_naga, GemmTile, Kernel, Requirements, ENABLE_SUBGROUPS};
#[doc(hidden)]
pub use plan::{Compiled, Cost, Pipelines, Plan, Workload};
pub use profile::{
    parse_kernels, DeviceClass, DeviceLimits, DeviceProfile, KernelSet, Kernels, Options,
    Precision, ShaderChecks,
};
#[doc(hidden)]
pub use tensor::{constant_buffer, GpuTensor};
#[doc(hidden)]
pub use timer::Timer;
pub(crate) use uniform::uniform;
#[doc(hidden)]
pub use uniform::{Uniform, UniformField};

/// A device, its compiled pipelines and the kernel choices: what every op needs.
pub struct Context {
    pub gpu: Gpu,
    pub pipelines: Pipelines,
    /// Read when layers are built: change it before [`crate::Engine::new`] to build for
    /// another kernel set (the tests do, to run every set on one adapter).
    pub kernels: Kernels,
    /// What it was opened with: a rebuild after a lost device opens the same.
    pub options: Options,
}

impl Context {
    /// Opens the adapter whose name contains `adapter` (else the high-performance one) with the
    /// default [`Options`].
    #[cfg(not(target_arch = "wasm32"))]
    pub fn new(adapter: Option<&str>) -> crate::Result<Self> {
        Self::with_options(&Options {
            adapter: adapter.map(str::to_string),
            ..Options::default()
        })
    }

    #[cfg(not(target_arch = "wasm32"))]
    pub fn with_options(options: &Options) -> crate::Result<Self> {
        pollster::block_on(Self::open(options))
    }

    /// [`Context::with_options`] without blocking (the web's way).
    pub async fn open(options: &Options) -> crate::Result<Self> {
        let gpu = Gpu::open(options).await?;
        let kernels = options.kernels_for(&gpu.profile, &gpu.describe())?;
        Ok(Context {
            gpu,
            pipelines: Pipelines::default(),
            kernels,
            options: options.clone(),
        })
    }

    pub fn profile(&self) -> &DeviceProfile {
        &self.gpu.profile
    }

    /// Every kernel this context has built a pipeline for, in the order they were built.
    pub fn built_kernels(&self) -> Vec<Kernel> {
        self.pipelines.built()
    }
}
