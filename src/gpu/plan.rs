//! Pipelines built once per kernel, and plans: a list of dispatches (pipeline, bind group,
//! workgroup counts) built once per model and shape, then recorded into one compute pass and
//! submitted at once for every forward.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use super::{Context, Gpu, Uniform};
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
    /// `channels`: output channels per invocation, 16 or (layers of up to 8) 8.
    WinogradGemm {
        half: bool,
        channels: u32,
    },
    WinogradOutput,
}

/// The tile of a [`Kernel::ConvGemm`] workgroup: `bm` output channels x `bn` pixels, the
/// reduction `bk` at a time, `tm` x `tn` outputs per invocation.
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

    /// `64x64/16 4x4`: channels x pixels / K step, per-invocation block.
    pub fn name(self) -> String {
        let GemmTile { bm, bn, bk, tm, tn } = self;
        format!("{bm}x{bn}/{bk} {tm}x{tn}")
    }
}

impl Kernel {
    pub const ALL: [Kernel; 20] = [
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
            Kernel::ConvGemm { .. } => &[EPILOGUE, wgsl!("conv_gemm.wgsl")],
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
        let enable = match self.uses_subgroups() {
            true => format!("{ENABLE_SUBGROUPS}\n"),
            false => String::new(),
        };
        let prelude = match self {
            Kernel::ConvGemm { tile, .. } => {
                let GemmTile { bm, bn, bk, tm, tn } = tile;
                format!(
                    "const BM: u32 = {bm}u;\nconst BN: u32 = {bn}u;\nconst BK: u32 = {bk}u;\nconst TM: u32 = {tm}u;\nconst TN: u32 = {tn}u;\n\n"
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
            _ => 64,
        }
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
            Kernel::WinogradGemm { half, channels } => {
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
        if let Kernel::ConvGemm { tile, .. } = self {
            s += &format!(" {}", tile.name());
        }
        for (name, value) in self.constants().into_iter().skip(1) {
            s += &format!(" {name}={value}");
        }
        s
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

/// The work of one dispatch, for `posefm bench --plan`'s lower bound: multiply-adds executed
/// (padding included), the longest chain of them in one invocation, and the bytes it must read
/// and write in device memory (each operand once).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Cost {
    pub macs: u64,
    pub chain: u64,
    pub bytes: u64,
}

/// A kernel, the workgroups of one dispatch of it, and the dispatch's cost.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Workload {
    pub kernel: Kernel,
    pub groups: [u32; 3],
    pub cost: Cost,
}

impl Workload {
    pub fn new(kernel: Kernel, groups: [u32; 3]) -> Self {
        Workload {
            kernel,
            groups,
            cost: Cost::default(),
        }
    }

    pub fn with_cost(self, macs: u64, chain: u64, bytes: u64) -> Self {
        Workload {
            cost: Cost { macs, chain, bytes },
            ..self
        }
    }

    /// Workgroups in all.
    pub fn workgroups(&self) -> u64 {
        self.groups.iter().map(|g| *g as u64).product()
    }

    /// `items` invocations of a 1-D problem, split over x and y so that neither exceeds 65535
    /// workgroups; the shader rebuilds the index as gid.x + gid.y * num_workgroups.x * WG.
    pub fn linear(kernel: Kernel, items: u32) -> Self {
        let [x, y] = split(items.div_ceil(kernel.workgroup_size()));
        Workload::new(kernel, [x, y, 1])
    }

    /// `groups_x` workgroups along x (an output-channel group each), and `items` invocations
    /// along y and z, split as [`Workload::linear`] splits them (the shader's index is
    /// local_invocation_index + WG (wid.y + wid.z num_workgroups.y)).
    pub fn per_group(kernel: Kernel, groups_x: u32, items: u32) -> Self {
        let [y, z] = split(items.div_ceil(kernel.workgroup_size()));
        Workload::new(kernel, [groups_x, y, z])
    }
}

/// `n` workgroups (at least one) over two dimensions of at most 65535.
fn split(n: u32) -> [u32; 2] {
    let n = n.max(1);
    let x = n.min(65535);
    [x, n.div_ceil(x)]
}

/// Compiled pipelines, created on first use and shared by every plan.
#[derive(Default)]
pub struct Pipelines {
    cache: Mutex<HashMap<Kernel, Arc<wgpu::ComputePipeline>>>,
}

impl Pipelines {
    pub fn get(&self, gpu: &Gpu, kernel: Kernel) -> Result<Arc<wgpu::ComputePipeline>> {
        let mut cache = self
            .cache
            .lock()
            .map_err(|_| Error::Gpu("pipeline cache poisoned".into()))?;
        if let Some(p) = cache.get(&kernel) {
            return Ok(p.clone());
        }
        let (name, src) = kernel.source();
        let constants = kernel.constants();
        let module = gpu
            .device
            .create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some(name),
                source: wgpu::ShaderSource::Wgsl(for_naga(&src).into()),
            });
        let pipeline = Arc::new(gpu.device.create_compute_pipeline(
            &wgpu::ComputePipelineDescriptor {
                label: Some(name),
                layout: None,
                module: &module,
                entry_point: Some(kernel.entry()),
                compilation_options: wgpu::PipelineCompilationOptions {
                    constants: &constants,
                    ..Default::default()
                },
                cache: None,
            },
        ));
        gpu.check()
            .map_err(|e| Error::Gpu(format!("{name}: {e}")))?;
        cache.insert(kernel, pipeline.clone());
        Ok(pipeline)
    }
}

struct Dispatch {
    label: String,
    work: Workload,
    pipeline: Arc<wgpu::ComputePipeline>,
    bind_group: wgpu::BindGroup,
}

/// A recorded sequence of dispatches with their bind groups and parameters, built once.
#[derive(Default)]
pub struct Plan {
    dispatches: Vec<Dispatch>,
}

impl Plan {
    /// Adds a dispatch of `work`: binding 0 is a uniform holding `params`, bindings 1.. are
    /// `buffers` in order.
    pub fn push<P: Uniform>(
        &mut self,
        ctx: &Context,
        label: impl Into<String>,
        work: Workload,
        params: &P,
        buffers: &[&wgpu::Buffer],
    ) -> Result<()> {
        let bindings: Vec<_> = buffers
            .iter()
            .map(|b| b.as_entire_buffer_binding())
            .collect();
        self.push_ranges(ctx, label, work, params, &bindings)
    }

    /// [`Plan::push`] with byte ranges of buffers, for buffers larger than one binding may be.
    pub fn push_ranges<P: Uniform>(
        &mut self,
        ctx: &Context,
        label: impl Into<String>,
        work: Workload,
        params: &P,
        buffers: &[wgpu::BufferBinding<'_>],
    ) -> Result<()> {
        let (gpu, label) = (&ctx.gpu, label.into());
        let pipeline = ctx.pipelines.get(gpu, work.kernel)?;
        let max = gpu.profile.max_workgroups_per_dimension;
        if work.groups.iter().any(|g| *g > max) {
            return Err(Error::Gpu(format!(
                "{label}: dispatch {:?} exceeds the adapter's {max} workgroups per dimension",
                work.groups
            )));
        }
        let mut contents = bytemuck::bytes_of(params).to_vec();
        contents.resize(contents.len().next_multiple_of(16), 0);
        let uniform = gpu.buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some(&label),
            contents: &contents,
            usage: wgpu::BufferUsages::UNIFORM,
        });
        let mut entries = vec![wgpu::BindGroupEntry {
            binding: 0,
            resource: uniform.as_entire_binding(),
        }];
        entries.extend(
            buffers
                .iter()
                .enumerate()
                .map(|(i, b)| wgpu::BindGroupEntry {
                    binding: i as u32 + 1,
                    resource: wgpu::BindingResource::Buffer(b.clone()),
                }),
        );
        let bind_group = gpu.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some(&label),
            layout: &pipeline.get_bind_group_layout(0),
            entries: &entries,
        });
        gpu.check()
            .map_err(|e| Error::Gpu(format!("{label}: {e}")))?;
        self.dispatches.push(Dispatch {
            label,
            work,
            pipeline,
            bind_group,
        });
        Ok(())
    }

    pub fn len(&self) -> usize {
        self.dispatches.len()
    }

    /// (label, workload) of every dispatch, in order.
    pub fn dispatches(&self) -> impl Iterator<Item = (&str, &Workload)> {
        self.dispatches.iter().map(|d| (d.label.as_str(), &d.work))
    }

    pub fn is_empty(&self) -> bool {
        self.dispatches.is_empty()
    }

    /// Records every dispatch into `pass`.
    pub fn record(&self, pass: &mut wgpu::ComputePass<'_>) {
        for d in &self.dispatches {
            pass.set_pipeline(&d.pipeline);
            pass.set_bind_group(0, &d.bind_group, &[]);
            let [x, y, z] = d.work.groups;
            pass.dispatch_workgroups(x, y, z);
        }
    }

    /// Records, submits and waits.
    pub fn run(&self, gpu: &Gpu) -> Result<()> {
        let mut enc = gpu.device.create_command_encoder(&Default::default());
        {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("posefm"),
                timestamp_writes: None,
            });
            self.record(&mut pass);
        }
        gpu.queue.submit([enc.finish()]);
        gpu.wait()
    }

    /// Runs every dispatch in a pass of its own with timestamps: (label, kernel, ms) per
    /// dispatch. For profiling only: the passes serialise what one pass would overlap.
    pub fn profile(&self, gpu: &Gpu) -> Result<Vec<(String, Kernel, f64)>> {
        let mut timer = super::Timer::new(gpu, self.dispatches.len() as u32)
            .ok_or_else(|| Error::Gpu("the adapter has no timestamp queries".into()))?;
        let mut enc = gpu.device.create_command_encoder(&Default::default());
        for d in &self.dispatches {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some(&d.label),
                timestamp_writes: timer.pass(&d.label),
            });
            pass.set_pipeline(&d.pipeline);
            pass.set_bind_group(0, &d.bind_group, &[]);
            let [x, y, z] = d.work.groups;
            pass.dispatch_workgroups(x, y, z);
        }
        timer.resolve(&mut enc);
        gpu.queue.submit([enc.finish()]);
        gpu.wait()?;
        let times = timer.read(gpu)?;
        Ok(self
            .dispatches
            .iter()
            .zip(times)
            .map(|(d, (_, ms))| (d.label.clone(), d.work.kernel, ms))
            .collect())
    }
}
