//! The device flags every command that runs on the GPU shares.

use clap::builder::NonEmptyStringValueParser;
use posefm::gpu::{self, Context};
use posefm::Result;

#[derive(clap::Args)]
pub struct GpuArgs {
    /// Use the adapter whose name contains NAME (case-insensitive); default: the environment
    /// variable POSEFM_ADAPTER, else the high-performance adapter. See `posefm adapters`.
    #[arg(long, value_name = "NAME", value_parser = NonEmptyStringValueParser::new())]
    adapter: Option<String>,
    /// Kernel set: auto (cpu on CPU adapters with 8-lane subgroups such as lavapipe, portable
    /// on other CPU adapters such as SwiftShader, gpu on GPUs), cpu (weights
    /// broadcast between subgroup lanes and Winograd convolutions; needs subgroups of at least 8
    /// lanes), gpu (implicit-GEMM convolutions tiled through workgroup memory, split-K for small
    /// layers; any adapter) or portable (the simple kernels, any adapter). Default: the
    /// environment variable POSEFM_KERNELS, else auto. All sets compute the same function (the
    /// goldens run each).
    #[arg(long, value_name = "SET", value_parser = ["auto", "cpu", "gpu", "portable"])]
    kernels: Option<String>,
    /// Run the cpu set's 3x3 convolutions directly instead of as Winograd convolutions (to
    /// compare them; POSEFM_WINOGRAD=0 does the same).
    #[arg(long)]
    no_winograd: bool,
    /// Store the convolution weights as f16 (arithmetic stays f32): half their memory. On
    /// the synthetic test weights the flow moves by at most 1e-3 (in flow/20 units) and the
    /// samples by 5e-4 of their range; no faster on lavapipe (docs/performance.md).
    #[arg(long)]
    half_weights: bool,
    /// Open the device with exactly WebGPU's default limits (16 KiB of workgroup memory, 8
    /// storage buffers per stage, 128 MiB per binding) instead of the adapter's: what a browser
    /// gives, to check that a run fits there (POSEFM_LIMITS=webgpu does the same).
    #[arg(long)]
    webgpu_limits: bool,
    /// Compile the kernels with all of wgpu's runtime checks (index clamps, forced loop bounds,
    /// guarded integer division), as for a shader it cannot trust, instead of none: the same
    /// bits, slower (POSEFM_SHADER_CHECKS=all does the same). A browser keeps its own checks.
    #[arg(long)]
    all_shader_checks: bool,
    /// Convolution arithmetic: f32, or f16-matrix (cooperative matrices, the tensor or matrix
    /// cores: operands rounded to f16, f32 sums; a TF32-like choice, about 10x TF32's error;
    /// needs a device with them). Default: POSEFM_PRECISION, else f32
    #[arg(long, value_name = "PRECISION", value_parser = ["f32", "f16-matrix"])]
    precision: Option<String>,
}

impl GpuArgs {
    /// The flags over the POSEFM_* environment variables.
    pub fn options(&self) -> Result<gpu::Options> {
        let mut options = gpu::Options::from_vars(|name| std::env::var(name).ok())?;
        if let Some(name) = &self.adapter {
            options.adapter = Some(name.clone());
        }
        if let Some(set) = &self.kernels {
            options.kernels = gpu::parse_kernels(set)?;
        }
        options.winograd &= !self.no_winograd;
        options.half_weights = self.half_weights;
        if self.webgpu_limits {
            options.limits = gpu::DeviceLimits::WebGpuDefault;
        }
        if self.all_shader_checks {
            options.shader_checks = gpu::ShaderChecks::All;
        }
        if let Some(name) = &self.precision {
            options.precision = gpu::Precision::parse(name)
                .map_err(|e| posefm::Error::Invalid(format!("--precision: {e}")))?;
        }
        Ok(options)
    }

    pub fn ctx(&self) -> Result<Context> {
        Context::with_options(&self.options()?)
    }
}
