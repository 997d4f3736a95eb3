//! What kernel selection needs to know of an adapter ([`DeviceProfile`]), the kernel sets, and
//! the options a context is opened with. Every op's `select` reads these; nothing else decides
//! which kernel runs.

use crate::error::{Error, Result};

/// Whether the adapter is a CPU (lavapipe, SwiftShader) or a GPU: the two want differently
/// shaped kernels (ARCHITECTURE.md, "Kernels on CPU adapters").
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DeviceClass {
    Cpu,
    Gpu,
}

/// The features and limits of an adapter that decide which kernels can run, and how well.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct DeviceProfile {
    pub class: DeviceClass,
    /// Lanes per subgroup (min, max), where the adapter has subgroup operations.
    pub subgroup_sizes: Option<(u32, u32)>,
    /// Timestamp queries (the benchmark's per-stage times, `--profile`).
    pub timestamps: bool,
    /// Bytes one storage binding may span.
    pub max_storage_binding: u64,
    /// Bytes a storage binding's offset must be a multiple of.
    pub storage_offset_alignment: u64,
    pub max_workgroups_per_dimension: u32,
    /// Bytes of workgroup memory one workgroup may use (16,384 at WebGPU's defaults).
    pub max_workgroup_storage: u32,
    /// Invocations of a one-dimensional workgroup: the lesser of the total and the x limit.
    pub max_workgroup_invocations: u32,
    /// The side of the square cooperative matrices (8 or 16) the device multiplies as f16
    /// times f16 plus f32, the largest where it has both, where the device was opened for
    /// them ([`Precision::F16Matrix`]).
    pub matrix_size: Option<u32>,
}

impl DeviceProfile {
    pub fn new(info: &wgpu::AdapterInfo, features: wgpu::Features, limits: &wgpu::Limits) -> Self {
        DeviceProfile {
            class: match info.device_type {
                wgpu::DeviceType::Cpu => DeviceClass::Cpu,
                _ => DeviceClass::Gpu,
            },
            subgroup_sizes: features
                .contains(wgpu::Features::SUBGROUP)
                .then_some((info.subgroup_min_size, info.subgroup_max_size)),
            timestamps: features.contains(wgpu::Features::TIMESTAMP_QUERY),
            max_storage_binding: limits.max_storage_buffer_binding_size,
            storage_offset_alignment: limits.min_storage_buffer_offset_alignment as u64,
            max_workgroups_per_dimension: limits.max_compute_workgroups_per_dimension,
            max_workgroup_storage: limits.max_compute_workgroup_storage_size,
            max_workgroup_invocations: limits
                .max_compute_invocations_per_workgroup
                .min(limits.max_compute_workgroup_size_x),
            matrix_size: None,
        }
    }

    /// The largest square shape of f16 operands and f32 sums among `properties` that WGSL has a
    /// type for (`coop_mat8x8`, `coop_mat16x16`).
    pub fn matrix_size_of(properties: &[wgpu::CooperativeMatrixProperties]) -> Option<u32> {
        use wgpu::CooperativeScalarType as T;
        properties
            .iter()
            .filter(|p| p.ab_type == T::F16 && p.cr_type == T::F32)
            .filter(|p| p.m_size == p.n_size && p.n_size == p.k_size)
            .map(|p| p.m_size)
            .filter(|s| [8, 16].contains(s))
            .max()
    }

    /// Whether every subgroup has at least `lanes` lanes.
    pub fn subgroups_of_at_least(&self, lanes: u32) -> bool {
        self.subgroup_sizes.is_some_and(|(min, _)| min >= lanes)
    }
}

/// A family of kernels shaped for one kind of adapter. Each op's `select` maps a layer's shape
/// and the set to the algorithm the layer runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum KernelSet {
    /// Shaped for CPU adapters: weights broadcast between subgroup lanes (subgroups of at least
    /// 8 lanes, assumed full as lavapipe keeps them) and Winograd convolutions where they pay.
    Cpu,
    /// Shaped for GPUs: implicit-GEMM convolutions tiled through workgroup memory, split-K
    /// for the small layers, coalesced linear layers; core WGSL, no subgroups.
    Gpu,
    /// Core WGSL only, no subgroups, no workgroup memory: the kernels before the GPU set.
    Portable,
}

impl KernelSet {
    pub const ALL: [KernelSet; 3] = [KernelSet::Cpu, KernelSet::Gpu, KernelSet::Portable];

    pub fn name(self) -> &'static str {
        match self {
            KernelSet::Cpu => "cpu",
            KernelSet::Gpu => "gpu",
            KernelSet::Portable => "portable",
        }
    }

    pub fn parse(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|s| s.name() == name)
    }

    /// The set `auto` takes: on GPUs the GPU set; on CPU adapters the CPU set where it runs,
    /// else the portable set, which SwiftShader (4-lane subgroups) ran 4.6x faster than the GPU
    /// set (ARCHITECTURE.md, "Kernels on CPU adapters").
    pub fn auto(profile: &DeviceProfile) -> Self {
        match profile.class {
            DeviceClass::Gpu => KernelSet::Gpu,
            DeviceClass::Cpu if Self::Cpu.runs_on(profile) => KernelSet::Cpu,
            DeviceClass::Cpu => KernelSet::Portable,
        }
    }

    /// Whether the adapter has what this set's kernels use.
    pub fn runs_on(self, profile: &DeviceProfile) -> bool {
        match self {
            KernelSet::Cpu => profile.subgroups_of_at_least(8),
            KernelSet::Gpu | KernelSet::Portable => true,
        }
    }
}

/// The kernel choices of a context, read when layers are built (set them before
/// [`crate::Engine::new`]; each layer keeps the algorithm it was built with).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Kernels {
    pub set: KernelSet,
    /// Winograd convolutions where the set uses them (the CPU set); off, those layers run the
    /// set's direct kernels.
    pub winograd: bool,
    /// Convolution weights stored as f16 (arithmetic stays f32): half their memory.
    pub half_weights: bool,
    /// The arithmetic of the convolutions.
    pub precision: Precision,
}

/// The arithmetic of the convolutions, a choice the user makes as PyTorch's users make TF32.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum Precision {
    /// f32 operands and sums (weights stored f16 with `half_weights`, widened to f32).
    #[default]
    F32,
    /// Cooperative matrices (tensor cores, matrix cores): operands rounded to f16 (weights
    /// stored f16, activations rounded as they are staged), f32 sums, bias, residual and
    /// activation. Needs a device with f16 x f16 + f32 cooperative matrices
    /// ([`DeviceProfile::matrix_size`]). Not the default: it is outside the goldens'
    /// tolerance, as TF32 is (on the test frames the flow moves by up to 0.034 px, TF32's by
    /// 0.031 px in PyTorch; ARCHITECTURE.md, "Convolutions on cooperative matrices").
    F16Matrix,
}

impl Precision {
    pub const ALL: [Precision; 2] = [Precision::F32, Precision::F16Matrix];

    pub fn name(self) -> &'static str {
        match self {
            Precision::F32 => "f32",
            Precision::F16Matrix => "f16-matrix",
        }
    }

    pub fn parse(name: &str) -> Result<Self> {
        Self::ALL
            .into_iter()
            .find(|p| p.name() == name)
            .ok_or_else(|| Error::Invalid(format!("unknown precision '{name}' (f32, f16-matrix)")))
    }
}

impl Kernels {
    /// The name `posefm bench` reports for the convolution kernels: "matrix" (cooperative
    /// matrices, [`Precision::F16Matrix`]), "winograd" (the CPU set with Winograd), "subgroup"
    /// (the CPU set's direct kernels), "gemm" (the GPU set) or "portable".
    pub fn conv_name(&self) -> &'static str {
        if self.precision == Precision::F16Matrix {
            return "matrix";
        }
        match (self.set, self.winograd) {
            (KernelSet::Cpu, true) => "winograd",
            (KernelSet::Cpu, false) => "subgroup",
            (KernelSet::Gpu, _) => "gemm",
            (KernelSet::Portable, _) => "portable",
        }
    }
}

/// The limits a device is opened with.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum DeviceLimits {
    /// Everything the adapter offers.
    #[default]
    Adapter,
    /// Exactly WebGPU's defaults (`wgpu::Limits::default()`), what a browser gives a page
    /// unless it asks for more: 16 KiB of workgroup memory, 8 storage buffers per stage,
    /// 128 MiB per binding.
    WebGpuDefault,
}

impl DeviceLimits {
    pub const ALL: [DeviceLimits; 2] = [DeviceLimits::Adapter, DeviceLimits::WebGpuDefault];

    pub fn name(self) -> &'static str {
        match self {
            DeviceLimits::Adapter => "adapter",
            DeviceLimits::WebGpuDefault => "webgpu",
        }
    }

    pub fn parse(name: &str) -> Result<Self> {
        Self::ALL
            .into_iter()
            .find(|l| l.name() == name)
            .ok_or_else(|| Error::Invalid(format!("unknown limits '{name}' (adapter, webgpu)")))
    }
}

/// Which of wgpu's runtime checks posefm's own kernels are compiled with on native back ends
/// (WebGPU in a browser keeps the browser's checks whatever this says).
///
/// wgpu's defaults are for shaders it cannot trust: every array index clamped, every loop given
/// a 64-bit iteration counter (so the compiler can never know a trip count, and constant loops
/// neither unroll nor lose their compare and branch), and every integer division guarded.
/// RADV's compiler counts ~29 instructions per FMA in the gpu set's conv GEMM tile with them
/// and ~2 without (ARCHITECTURE.md, "The kernels as a GPU compiler sees them").
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum ShaderChecks {
    /// None of the three: posefm's kernels have loops that end, indices in range and nonzero
    /// divisors by construction. tests/kernels.rs holds every kernel's output bit-equal to
    /// its output with [`ShaderChecks::All`], for every kernel set; storage buffers stay
    /// bounded where the driver has robust buffer access (wgpu asks for it).
    #[default]
    Trusted,
    /// All of wgpu's checks, as for any shader (POSEFM_SHADER_CHECKS=all).
    All,
}

impl ShaderChecks {
    pub const ALL: [ShaderChecks; 2] = [ShaderChecks::Trusted, ShaderChecks::All];

    pub fn name(self) -> &'static str {
        match self {
            ShaderChecks::Trusted => "trusted",
            ShaderChecks::All => "all",
        }
    }

    pub fn parse(name: &str) -> Result<Self> {
        Self::ALL
            .into_iter()
            .find(|c| c.name() == name)
            .ok_or_else(|| Error::Invalid(format!("unknown shader checks '{name}' (trusted, all)")))
    }

    /// wgpu's runtime checks for this choice.
    pub fn runtime_checks(self) -> wgpu::ShaderRuntimeChecks {
        match self {
            ShaderChecks::Trusted => wgpu::ShaderRuntimeChecks {
                bounds_checks: false,
                force_loop_bounding: false,
                int_div_checks: false,
                ..wgpu::ShaderRuntimeChecks::checked()
            },
            ShaderChecks::All => wgpu::ShaderRuntimeChecks::checked(),
        }
    }
}

/// How to open a [`super::Context`]. The library reads no environment variable: the command
/// line turns its flags and `POSEFM_*` variables into these.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Options {
    /// The adapter whose name contains this (case-insensitive); None: the high-performance one.
    pub adapter: Option<String>,
    /// The kernel set; None: [`KernelSet::auto`] for the adapter.
    pub kernels: Option<KernelSet>,
    /// See [`Kernels::winograd`].
    pub winograd: bool,
    /// See [`Kernels::half_weights`].
    pub half_weights: bool,
    /// The adapter's limits, or WebGPU's defaults (to check that posefm runs in a browser).
    pub limits: DeviceLimits,
    /// wgpu's runtime checks in posefm's kernels: none by default.
    pub shader_checks: ShaderChecks,
    /// The convolutions' arithmetic: f32 by default.
    pub precision: Precision,
    /// Tests only: open the device with these limits (each at most the adapter's), to play
    /// an adapter that is too small.
    #[doc(hidden)]
    pub custom_limits: Option<wgpu::Limits>,
    /// Tests only: bytes the engine may allocate, beyond which an allocation fails as out of
    /// memory (memory is never exhausted for real).
    #[doc(hidden)]
    pub memory_budget: Option<u64>,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            adapter: None,
            kernels: None,
            winograd: true,
            half_weights: false,
            limits: DeviceLimits::Adapter,
            shader_checks: ShaderChecks::Trusted,
            precision: Precision::F32,
            custom_limits: None,
            memory_budget: None,
        }
    }
}

impl Options {
    /// The environment variables [`Options::from_vars`] reads.
    pub const VARS: [&'static str; 6] = [
        "POSEFM_ADAPTER",
        "POSEFM_KERNELS",
        "POSEFM_WINOGRAD",
        "POSEFM_LIMITS",
        "POSEFM_SHADER_CHECKS",
        "POSEFM_PRECISION",
    ];

    /// Options from `POSEFM_ADAPTER` (an adapter name), `POSEFM_KERNELS` (auto, cpu, gpu,
    /// portable), `POSEFM_WINOGRAD` (0: off), `POSEFM_LIMITS` (adapter, webgpu) and
    /// `POSEFM_SHADER_CHECKS` (trusted, all) and `POSEFM_PRECISION` (f32, f16-matrix), looked up
    /// with `var`: the command line passes a lookup of the process environment; the library
    /// itself reads none.
    pub fn from_vars(var: impl Fn(&str) -> Option<String>) -> Result<Self> {
        let mut options = Options {
            adapter: var("POSEFM_ADAPTER").filter(|s| !s.is_empty()),
            ..Options::default()
        };
        if let Some(name) = var("POSEFM_KERNELS").filter(|s| !s.is_empty()) {
            options.kernels =
                parse_kernels(&name).map_err(|e| Error::Invalid(format!("POSEFM_KERNELS: {e}")))?;
        }
        options.winograd = var("POSEFM_WINOGRAD").is_none_or(|v| v != "0");
        if let Some(name) = var("POSEFM_LIMITS").filter(|s| !s.is_empty()) {
            options.limits = DeviceLimits::parse(&name)
                .map_err(|e| Error::Invalid(format!("POSEFM_LIMITS: {e}")))?;
        }
        if let Some(name) = var("POSEFM_SHADER_CHECKS").filter(|s| !s.is_empty()) {
            options.shader_checks = ShaderChecks::parse(&name)
                .map_err(|e| Error::Invalid(format!("POSEFM_SHADER_CHECKS: {e}")))?;
        }
        if let Some(name) = var("POSEFM_PRECISION").filter(|s| !s.is_empty()) {
            options.precision = Precision::parse(&name)
                .map_err(|e| Error::Invalid(format!("POSEFM_PRECISION: {e}")))?;
        }
        Ok(options)
    }

    /// The kernel choices for an adapter of `profile` called `adapter`: fails when the set asked
    /// for needs what the adapter lacks.
    pub fn kernels_for(&self, profile: &DeviceProfile, adapter: &str) -> Result<Kernels> {
        let set = self.kernels.unwrap_or_else(|| KernelSet::auto(profile));
        if !set.runs_on(profile) {
            return Err(Error::Invalid(format!(
                "the {} kernel set needs subgroups of at least 8 lanes; {adapter} has {}",
                set.name(),
                match profile.subgroup_sizes {
                    Some((min, max)) => format!("{min}-{max} lanes"),
                    None => "no subgroup operations".into(),
                }
            )));
        }
        if self.precision == Precision::F16Matrix && profile.matrix_size.is_none() {
            return Err(Error::Invalid(format!(
                "--precision f16-matrix needs f16 cooperative matrices (Vulkan's VK_KHR_cooperative_matrix with 8x8 or 16x16 f16 x f16 + f32, and f16 shaders); {adapter} has none{}",
                match self.limits {
                    DeviceLimits::WebGpuDefault => " at WebGPU's limits",
                    DeviceLimits::Adapter => "",
                }
            )));
        }
        Ok(Kernels {
            set,
            winograd: self.winograd,
            half_weights: self.half_weights,
            precision: self.precision,
        })
    }
}

/// A kernel set by name: `auto` (None), `cpu`, `gpu` or `portable`.
pub fn parse_kernels(name: &str) -> Result<Option<KernelSet>> {
    match name {
        "auto" => Ok(None),
        _ => KernelSet::parse(name).map(Some).ok_or_else(|| {
            Error::Invalid(format!(
                "unknown kernel set '{name}' (auto, {})",
                KernelSet::ALL.map(KernelSet::name).join(", ")
            ))
        }),
    }
}
