//! The kernels: which .wgsl entry point with which constants, and what each needs of a device
//! (bindings, workgroup memory, invocations), checked against its limits before a pipeline is
//! built.

use super::DeviceProfile;
use crate::error::{Error, Result};

/// The kernels: an entry point of a .wgsl file under shaders/, with its pipeline constants.
/// Which op runs which kernel is decided by each op's `select` (ops::conv, ops::deconv,
/// ops::mlp).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Kernel {
    /// `half`: the weights are packed f16 pairs (every conv kernel).
    Conv {
        half: bool,
    },
    /// The stride-1 3x3 "same" conv on widths of 4, specialised for a dilation.
    ConvVec4 {
        dil: u32,
        half: bool,
    },
    /// The same with weights broadcast between subgroup lanes (subgroups of at least 8).
    ConvVec4Subgroup {
        dil: u32,
        /// Row offset of a tile's second output row: `dil` where the two rows share input
        /// rows, else 1 (see the shader).
        second_row: u32,
        half: bool,
    },
    /// Implicit-GEMM convolution for GPUs, tiled by `tile`.
    ConvGemm {
        tile: GemmTile,
        half: bool,
    },
    /// The implicit-GEMM convolution on cooperative matrices (conv_matrix.wgsl): `tile.tm`
    /// (= `tile.tn`) is the matrix side, `workgroup` the subgroup size; weights f16.
    ConvMatrix {
        tile: GemmTile,
        workgroup: u32,
    },
    /// The partial sums of a split-K ConvGemm, with bias, residual and activation.
    ConvReduce,
    Deconv,
    /// `deconv` with weight rows broadcast between subgroup lanes.
    DeconvSubgroup,
    Corr,
    Warp,
    Preprocess,
    /// Preprocessing through a lens: bilinear sampling at a precomputed map.
    Undistort,
    Copy,
    Linear,
    /// `linear` with weights broadcast between subgroup lanes.
    LinearSubgroup,
    /// `linear` for GPUs: one neuron of one sample per invocation, coalesced weights.
    LinearGpu,
    Embed,
    HeadStep,
    /// The stages of a Winograd convolution (ops::conv::winograd); the product needs subgroups.
    WinogradInput,
    /// `channels`: output channels per invocation, 16 or (layers of up to 8) 8; `workgroup`:
    /// invocations per workgroup, a divisor of the layer's tile count where one fits.
    WinogradGemm {
        half: bool,
        channels: u32,
        workgroup: u32,
    },
    WinogradOutput,
}

/// The tile of a [`Kernel::ConvGemm`] workgroup: `bm` output channels x `bn` pixels, the
/// reduction `bk` at a time, `tm` x `tn` outputs per invocation. A tile of one invocation
/// column (`tm == bm`) shares nothing between invocations: it is not staged (see
/// [`GemmTile::staged`]) and takes K one element at a time (`bk` 1).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct GemmTile {
    pub bm: u32,
    pub bn: u32,
    pub bk: u32,
    pub tm: u32,
    pub tn: u32,
}

impl GemmTile {
    /// Invocations per workgroup.
    pub const fn invocations(self) -> u32 {
        (self.bm / self.tm) * (self.bn / self.tn)
    }

    /// Whether the workgroup stages its operands in workgroup memory (conv_gemm.wgsl). A tile
    /// whose invocations each hold all its channels reads the weights and the input straight
    /// from memory instead (conv_narrow.wgsl): staged, each patch element would feed only `bm`
    /// FMAs.
    pub const fn staged(self) -> bool {
        self.tm < self.bm
    }

    /// Bytes of workgroup memory: the BK x BM weight and BK x BN patch tiles of f32, if staged.
    pub const fn workgroup_bytes(self) -> u32 {
        match self.staged() {
            true => 4 * self.bk * (self.bm + self.bn),
            false => 0,
        }
    }

    /// Whether an adapter of `profile` can run a workgroup of this tile.
    pub fn fits(self, profile: &DeviceProfile) -> bool {
        self.workgroup_bytes() <= profile.max_workgroup_storage
            && self.invocations() <= profile.max_workgroup_invocations
    }

    /// `64x64/16 4x4`: channels x pixels / K step, per-invocation block (`4x512 4x8` where
    /// not staged).
    pub fn name(self) -> String {
        let GemmTile { bm, bn, bk, tm, tn } = self;
        match self.staged() {
            true => format!("{bm}x{bn}/{bk} {tm}x{tn}"),
            false => format!("{bm}x{bn} {tm}x{tn}"),
        }
    }
}

impl Kernel {
    /// One of each kernel file (a GEMM tile of each kind: staged, not staged, on matrices).
    pub const ALL: [Kernel; 22] = [
        Kernel::Conv { half: false },
        Kernel::ConvVec4 {
            dil: 1,
            half: false,
        },
        Kernel::ConvVec4Subgroup {
            dil: 1,
            second_row: 1,
            half: false,
        },
        Kernel::ConvGemm {
            tile: GemmTile {
                bm: 64,
                bn: 64,
                bk: 16,
                tm: 4,
                tn: 4,
            },
            half: false,
        },
        Kernel::ConvGemm {
            tile: GemmTile {
                bm: 4,
                bn: 512,
                bk: 1,
                tm: 4,
                tn: 8,
            },
            half: false,
        },
        Kernel::ConvMatrix {
            tile: GemmTile {
                bm: 32,
                bn: 32,
                bk: 16,
                tm: 8,
                tn: 8,
            },
            workgroup: 8,
        },
        Kernel::ConvReduce,
        Kernel::Deconv,
        Kernel::DeconvSubgroup,
        Kernel::Corr,
        Kernel::Warp,
        Kernel::Preprocess,
        Kernel::Undistort,
        Kernel::Copy,
        Kernel::Linear,
        Kernel::LinearSubgroup,
        Kernel::LinearGpu,
        Kernel::Embed,
        Kernel::HeadStep,
        Kernel::WinogradInput,
        Kernel::WinogradGemm {
            half: false,
            channels: 16,
            workgroup: 64,
        },
        Kernel::WinogradOutput,
    ];

    /// The .wgsl files (name, text) this kernel's module is made of, in order: shared
    /// declarations first where kernels share them, then the kernel's own file.
    pub fn files(self) -> &'static [(&'static str, &'static str)] {
        macro_rules! wgsl {
            ($name:literal) => {
                ($name, include_str!(concat!("../../shaders/", $name)))
            };
        }
        const CONV_VEC4_COMMON: (&str, &str) = wgsl!("conv_vec4_common.wgsl");
        const CONV_WEIGHTS8: (&str, &str) = wgsl!("conv_weights8.wgsl");
        const LINEAR_COMMON: (&str, &str) = wgsl!("linear_common.wgsl");
        const DECONV_COMMON: (&str, &str) = wgsl!("deconv_common.wgsl");
        const EPILOGUE: (&str, &str) = wgsl!("epilogue.wgsl");
        const CONV_GEMM_COMMON: (&str, &str) = wgsl!("conv_gemm_common.wgsl");
        const PLANE_COMMON: (&str, &str) = wgsl!("plane_common.wgsl");
        const IMAGE_COMMON: (&str, &str) = wgsl!("image_common.wgsl");
        match self {
            Kernel::Conv { .. } => &[EPILOGUE, CONV_WEIGHTS8, wgsl!("conv.wgsl")],
            Kernel::ConvVec4 { .. } => &[
                EPILOGUE,
                CONV_VEC4_COMMON,
                CONV_WEIGHTS8,
                wgsl!("conv_vec4.wgsl"),
            ],
            Kernel::ConvVec4Subgroup { .. } => {
                &[EPILOGUE, CONV_VEC4_COMMON, wgsl!("conv_vec4_sg.wgsl")]
            }
            Kernel::ConvGemm { tile, .. } if !tile.staged() => {
                &[EPILOGUE, CONV_GEMM_COMMON, wgsl!("conv_narrow.wgsl")]
            }
            Kernel::ConvGemm { .. } => &[EPILOGUE, CONV_GEMM_COMMON, wgsl!("conv_gemm.wgsl")],
            Kernel::ConvMatrix { .. } => &[EPILOGUE, CONV_GEMM_COMMON, wgsl!("conv_matrix.wgsl")],
            Kernel::ConvReduce => &[EPILOGUE, wgsl!("conv_reduce.wgsl")],
            Kernel::Deconv => &[DECONV_COMMON, wgsl!("deconv.wgsl")],
            Kernel::DeconvSubgroup => &[DECONV_COMMON, wgsl!("deconv_sg.wgsl")],
            Kernel::Corr => &[PLANE_COMMON, wgsl!("corr.wgsl")],
            Kernel::Warp => &[PLANE_COMMON, wgsl!("warp.wgsl")],
            Kernel::Preprocess => &[IMAGE_COMMON, wgsl!("preprocess.wgsl")],
            Kernel::Undistort => &[IMAGE_COMMON, wgsl!("undistort.wgsl")],
            Kernel::Copy => &[wgsl!("copy.wgsl")],
            Kernel::LinearSubgroup => &[LINEAR_COMMON, wgsl!("linear_sg.wgsl")],
            Kernel::LinearGpu => &[LINEAR_COMMON, wgsl!("linear_gpu.wgsl")],
            Kernel::WinogradInput => &[wgsl!("winograd_input.wgsl")],
            Kernel::WinogradGemm { .. } => &[wgsl!("winograd_gemm.wgsl")],
            Kernel::WinogradOutput => &[EPILOGUE, wgsl!("winograd_output.wgsl")],
            Kernel::Linear | Kernel::Embed | Kernel::HeadStep => {
                &[LINEAR_COMMON, wgsl!("mlp.wgsl")]
            }
        }
    }

    /// (name of the kernel's own file, WGSL source of its whole module) as standard WGSL, what
    /// Tint and browsers take: `enable subgroups;` for the subgroup kernels, the constants some
    /// kernels are generated with (a GEMM's tile), then [`Kernel::files`]. wgpu's own compiler
    /// gets it through [`for_naga`].
    pub fn source(self) -> (&'static str, String) {
        let files = self.files();
        let name = files[files.len() - 1].0;
        let enable = match (self.uses_subgroups(), self.uses_matrices()) {
            (true, _) => format!("{ENABLE_SUBGROUPS}\n"),
            (_, true) => "enable f16;\nenable wgpu_cooperative_matrix;\n".into(),
            _ => String::new(),
        };
        let prelude = match self {
            Kernel::ConvGemm { tile, .. } => {
                let GemmTile { bm, bn, bk, tm, tn } = tile;
                format!(
                    "const BM: u32 = {bm}u;\nconst BN: u32 = {bn}u;\nconst BK: u32 = {bk}u;\nconst TM: u32 = {tm}u;\nconst TN: u32 = {tn}u;\n\n"
                )
            }
            Kernel::ConvMatrix { tile, .. } => {
                let GemmTile { bm, bn, bk, tm, .. } = tile;
                let mat = |t: &str, role: &str| format!("coop_mat{tm}x{tm}<{t}, {role}>");
                format!(
                    "const BM: u32 = {bm}u;\nconst BN: u32 = {bn}u;\nconst BK: u32 = {bk}u;\nconst MS: u32 = {tm}u;\nalias MatA = {};\nalias MatB = {};\nalias Acc = {};\n\n",
                    mat("f16", "A"),
                    mat("f16", "B"),
                    mat("f32", "C")
                )
            }
            _ => String::new(),
        };
        (
            name,
            enable + &prelude + &files.iter().map(|(_, text)| *text).collect::<String>(),
        )
    }

    /// The kernel's module as naga reads it (the text of [`for_naga`]).
    pub fn parse(self) -> std::result::Result<naga::Module, String> {
        let (name, src) = self.source();
        let src = for_naga(&src);
        naga::front::wgsl::parse_str(src).map_err(|e| format!("{name}: {}", e.emit_to_string(src)))
    }

    /// Whether each binding of group 0 (by binding number) is a storage buffer the kernel may
    /// write (`read_write`): WebGPU refuses a dispatch that binds one buffer both writable and
    /// read-only, or writable twice at overlapping ranges ([`super::Plan::push_ranges`]).
    pub fn writable_bindings(self) -> std::result::Result<Vec<bool>, String> {
        let module = self.parse()?;
        let mut writable = Vec::new();
        for (_, global) in module.global_variables.iter() {
            let (Some(binding), naga::AddressSpace::Storage { access }) =
                (&global.binding, global.space)
            else {
                continue;
            };
            let i = binding.binding as usize;
            if writable.len() <= i {
                writable.resize(i + 1, false);
            }
            writable[i] = access.contains(naga::StorageAccess::STORE);
        }
        Ok(writable)
    }

    /// What this kernel's entry point needs of the device's limits.
    pub fn requirements(self) -> std::result::Result<Requirements, String> {
        use naga::valid::{Capabilities, ShaderStages, SubgroupOperationSet, ValidationFlags};
        let module = self.parse()?;
        let name = self.describe();
        let info = naga::valid::Validator::new(ValidationFlags::all(), Capabilities::all())
            .subgroup_stages(ShaderStages::COMPUTE)
            .subgroup_operations(SubgroupOperationSet::all())
            .validate(&module)
            .map_err(|e| format!("{name}: {e:?}"))?;
        let entry = module
            .entry_points
            .iter()
            .position(|e| e.name == self.entry())
            .ok_or(format!("{name}: no entry point {}", self.entry()))?;
        let mut layouter = naga::proc::Layouter::default();
        layouter
            .update(module.to_ctx())
            .map_err(|e| format!("{name}: {e}"))?;
        let used = info.get_entry_point(entry);
        let mut needs = Requirements {
            storage_buffers: 0,
            uniform_buffers: 0,
            workgroup_bytes: 0,
            invocations: self.workgroup_size(),
        };
        for (handle, global) in module.global_variables.iter() {
            if used[handle].is_empty() {
                continue;
            }
            match global.space {
                naga::AddressSpace::Storage { .. } => needs.storage_buffers += 1,
                naga::AddressSpace::Uniform => needs.uniform_buffers += 1,
                naga::AddressSpace::WorkGroup => needs.workgroup_bytes += layouter[global.ty].size,
                _ => {}
            }
        }
        Ok(needs)
    }

    /// Fails with the first of the device's `limits` below what this kernel needs.
    pub fn check_limits(self, limits: &wgpu::Limits, adapter: &str) -> Result<()> {
        let needs = self.requirements().map_err(Error::Gpu)?;
        match needs
            .against(limits)
            .into_iter()
            .find(|(_, need, has)| need > has)
        {
            Some((limit, needed, value)) => Err(Error::Limit {
                what: format!("kernel {}", self.describe()),
                limit,
                needed: needed as u64,
                value: value as u64,
                adapter: adapter.to_string(),
            }),
            None => Ok(()),
        }
    }

    /// Entry point of this kernel in its file.
    pub fn entry(self) -> &'static str {
        match self {
            Kernel::Linear => "linear",
            Kernel::Embed => "embed",
            Kernel::HeadStep => "head_step",
            _ => "main",
        }
    }

    /// Invocations per workgroup (the shaders' `WG`, set as a pipeline constant).
    pub fn workgroup_size(self) -> u32 {
        match self {
            Kernel::ConvGemm { tile, .. } => tile.invocations(),
            Kernel::WinogradGemm { workgroup, .. } | Kernel::ConvMatrix { workgroup, .. } => {
                workgroup
            }
            _ => 64,
        }
    }

    /// Whether the kernel uses cooperative matrices (and f16): only on a device opened for
    /// them ([`super::DeviceProfile::matrix_size`]).
    pub fn uses_matrices(self) -> bool {
        matches!(self, Kernel::ConvMatrix { .. })
    }

    /// Whether the kernel uses subgroup operations.
    pub fn uses_subgroups(self) -> bool {
        matches!(
            self,
            Kernel::ConvVec4Subgroup { .. }
                | Kernel::LinearSubgroup
                | Kernel::WinogradGemm { .. }
                | Kernel::DeconvSubgroup
        )
    }

    /// Values of the file's `override` constants for this kernel.
    pub fn constants(self) -> Vec<(&'static str, f64)> {
        let mut c = vec![("WG", self.workgroup_size() as f64)];
        match self {
            Kernel::Conv { half } | Kernel::ConvGemm { half, .. } => {
                c.push(("HALF", half as u8 as f64))
            }
            Kernel::WinogradGemm { half, channels, .. } => {
                c.extend([("HALF", half as u8 as f64), ("CHANNELS", channels as f64)])
            }
            Kernel::ConvVec4 { dil, half } => {
                c.extend([("DIL", dil as f64), ("HALF", half as u8 as f64)])
            }
            Kernel::ConvVec4Subgroup {
                dil,
                second_row,
                half,
            } => c.extend([
                ("DIL", dil as f64),
                ("SECOND_ROW", second_row as f64),
                ("HALF", half as u8 as f64),
            ]),
            _ => {}
        }
        c
    }

    /// The kernel's file and constants, e.g. `conv_vec4_sg.wgsl DIL=2 SECOND_ROW=2 HALF=0`
    /// (`posefm bench --profile`).
    pub fn describe(self) -> String {
        let mut s = self.files()[self.files().len() - 1].0.to_string();
        if let Kernel::ConvGemm { tile, .. } | Kernel::ConvMatrix { tile, .. } = self {
            s += &format!(" {}", tile.name());
        }
        // A GEMM tile implies its workgroup size; other kernels name theirs unless it is 64.
        for (name, value) in self.constants() {
            let implied =
                name == "WG" && (value == 64.0 || matches!(self, Kernel::ConvGemm { .. }));
            if !implied {
                s += &format!(" {name}={value}");
            }
        }
        s
    }
}

/// What a kernel needs of the device's limits, read from its module by naga: the bindings its
/// entry point uses, its workgroup memory and invocations.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Requirements {
    pub storage_buffers: u32,
    pub uniform_buffers: u32,
    pub workgroup_bytes: u32,
    pub invocations: u32,
}

impl Requirements {
    /// (wgpu's name of the limit, what is needed, what the device has) for every limit.
    fn against(&self, limits: &wgpu::Limits) -> [(&'static str, u32, u32); 5] {
        [
            (
                "max_storage_buffers_per_shader_stage",
                self.storage_buffers,
                limits.max_storage_buffers_per_shader_stage,
            ),
            (
                "max_uniform_buffers_per_shader_stage",
                self.uniform_buffers,
                limits.max_uniform_buffers_per_shader_stage,
            ),
            (
                "max_compute_workgroup_storage_size",
                self.workgroup_bytes,
                limits.max_compute_workgroup_storage_size,
            ),
            (
                "max_compute_invocations_per_workgroup",
                self.invocations,
                limits.max_compute_invocations_per_workgroup,
            ),
            (
                "max_compute_workgroup_size_x",
                self.invocations,
                limits.max_compute_workgroup_size_x,
            ),
        ]
    }
}

/// The directive standard WGSL needs before subgroup builtins.
pub const ENABLE_SUBGROUPS: &str = "enable subgroups;";

/// `source` as naga takes it: naga 30 refuses `enable subgroups;` ("not yet supported",
/// gfx-rs/wgpu#5555) and enables subgroups from the device's features instead, so the directive
/// is dropped here, the one place that knows it (tests/shaders.rs fails once naga accepts it).
pub fn for_naga(source: &str) -> &str {
    source
        .strip_prefix(ENABLE_SUBGROUPS)
        .map_or(source, |rest| rest.trim_start_matches('\n'))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ops::conv::gemm::TILES;

    fn every_tile() -> impl Iterator<Item = Kernel> {
        TILES
            .into_iter()
            .flat_map(|tile| [false, true].map(|half| Kernel::ConvGemm { tile, half }))
    }

    #[test]
    fn tiles_need_the_workgroup_memory_they_are_priced_with() {
        for kernel in every_tile() {
            let Kernel::ConvGemm { tile, .. } = kernel else {
                unreachable!()
            };
            let needs = kernel.requirements().unwrap();
            assert_eq!(
                needs.workgroup_bytes,
                tile.workgroup_bytes(),
                "{}",
                tile.name()
            );
            assert_eq!(needs.invocations, tile.invocations(), "{}", tile.name());
        }
    }

    #[test]
    fn every_kernel_fits_webgpu_default_limits() {
        let defaults = wgpu::Limits::default();
        for kernel in Kernel::ALL.into_iter().chain(every_tile()) {
            kernel.check_limits(&defaults, "WebGPU").unwrap();
        }
    }

    #[test]
    fn a_limit_below_a_kernels_need_is_named() {
        let small = wgpu::Limits {
            max_compute_workgroup_storage_size: 4096,
            ..wgpu::Limits::default()
        };
        let wide = Kernel::ConvGemm {
            tile: TILES[0],
            half: false,
        };
        let err = wide.check_limits(&small, "tiny").unwrap_err().to_string();
        assert_eq!(
            err,
            "kernel conv_gemm.wgsl 64x64/16 4x4 HALF=0 needs max_compute_workgroup_storage_size of at least 8192; the device on 'tiny' has 4096"
        );
        let few = wgpu::Limits {
            max_storage_buffers_per_shader_stage: 3,
            ..wgpu::Limits::default()
        };
        let err = Kernel::Embed
            .check_limits(&few, "tiny")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("needs max_storage_buffers_per_shader_stage of at least"),
            "{err}"
        );
    }
}
