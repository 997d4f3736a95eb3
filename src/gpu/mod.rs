//! GPU plumbing: device context, tensors, pipelines and dispatch plans.

mod context;
mod plan;
mod tensor;
mod timer;

pub use context::{list_adapters, subgroups_of_8, Gpu, ADAPTER_ENV};
pub use plan::{groups_1d, Kernel, Pipelines, Plan};
pub use tensor::{constant_buffer, GpuTensor};
pub use timer::Timer;

/// A device plus its compiled pipelines: what every op needs.
pub struct Context {
    pub gpu: Gpu,
    pub pipelines: Pipelines,
    /// Store convolution weights as packed f16 (arithmetic stays f32). Read when layers are
    /// built: set it before [`crate::Engine::new`].
    pub half_weights: bool,
    /// Build 3x3 stride-1 layers with Winograd weights too, and run those convolutions as
    /// Winograd convolutions where they pay (ops::winograd). Set on adapters that take the
    /// subgroup kernels ([`Gpu::subgroup_kernels`]) unless `POSEFM_WINOGRAD=0`; read when
    /// layers and buffers are built.
    pub winograd: bool,
}

impl Context {
    /// Opens a GPU (see [`Gpu::new`] for how `adapter` is matched).
    pub fn new(adapter: Option<&str>) -> crate::Result<Self> {
        let gpu = Gpu::new(adapter)?;
        let winograd =
            gpu.subgroup_kernels && std::env::var("POSEFM_WINOGRAD").map_or(true, |v| v != "0");
        Ok(Context {
            gpu,
            pipelines: Pipelines::default(),
            half_weights: false,
            winograd,
        })
    }
}
