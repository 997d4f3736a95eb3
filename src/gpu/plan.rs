//! Pipelines built once per kernel, and plans: a list of dispatches (pipeline, bind group,
//! workgroup counts) built once per model and shape, then recorded into one compute pass and
//! submitted at once for every forward.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use super::Gpu;
use crate::error::{Error, Result};

/// The kernels: an entry point of a .wgsl file under shaders/, with its pipeline constants.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Kernel {
    /// `half`: the weights are packed f16 pairs (every conv kernel).
    Conv {
        half: bool,
    },
    /// The stride-1 3x3 fast path, specialised for a dilation.
    ConvVec4 {
        dil: u32,
        half: bool,
    },
    /// The same on adapters with subgroups of at least 8 lanes (chosen on CPU adapters).
    ConvVec4Subgroup {
        dil: u32,
        /// Row offset of a tile's second output row (see the shader).
        pair: u32,
        half: bool,
    },
    Deconv,
    /// `deconv` on adapters with subgroups of at least 8 lanes (chosen on CPU adapters).
    DeconvSubgroup,
    Corr,
    Warp,
    Preprocess,
    Copy,
    Linear,
    /// `linear` on adapters with subgroups of at least 8 lanes (chosen on CPU adapters).
    LinearSubgroup,
    Embed,
    HeadStep,
    /// The stages of a Winograd convolution (ops::winograd); the product needs subgroups.
    WinogradInput,
    /// `wide`: 16 output channels per invocation, else 8 (layers of up to 8 channels).
    WinogradGemm {
        half: bool,
        wide: bool,
    },
    WinogradOutput,
}

impl Kernel {
    pub const ALL: [Kernel; 16] = [
        Kernel::Conv { half: false },
        Kernel::ConvVec4 {
            dil: 1,
            half: false,
        },
        Kernel::ConvVec4Subgroup {
            dil: 1,
            pair: 1,
            half: false,
        },
        Kernel::Deconv,
        Kernel::DeconvSubgroup,
        Kernel::Corr,
        Kernel::Warp,
        Kernel::Preprocess,
        Kernel::Copy,
        Kernel::Linear,
        Kernel::LinearSubgroup,
        Kernel::Embed,
        Kernel::HeadStep,
        Kernel::WinogradInput,
        Kernel::WinogradGemm {
            half: false,
            wide: true,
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
            Kernel::Deconv => &[DECONV_COMMON, wgsl!("deconv.wgsl")],
            Kernel::DeconvSubgroup => &[DECONV_COMMON, wgsl!("deconv_sg.wgsl")],
            Kernel::Corr => &[wgsl!("corr.wgsl")],
            Kernel::Warp => &[wgsl!("warp.wgsl")],
            Kernel::Preprocess => &[wgsl!("preprocess.wgsl")],
            Kernel::Copy => &[wgsl!("copy.wgsl")],
            Kernel::LinearSubgroup => &[LINEAR_COMMON, wgsl!("linear_sg.wgsl")],
            Kernel::WinogradInput => &[wgsl!("winograd_input.wgsl")],
            Kernel::WinogradGemm { .. } => &[wgsl!("winograd_gemm.wgsl")],
            Kernel::WinogradOutput => &[EPILOGUE, wgsl!("winograd_output.wgsl")],
            Kernel::Linear | Kernel::Embed | Kernel::HeadStep => {
                &[LINEAR_COMMON, wgsl!("mlp.wgsl")]
            }
        }
    }

    /// (name of the kernel's own file, WGSL source of its whole module).
    pub fn source(self) -> (&'static str, String) {
        let files = self.files();
        let name = files[files.len() - 1].0;
        (name, files.iter().map(|(_, text)| *text).collect())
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

    /// Values of the file's `override` constants for this kernel.
    pub fn constants(self) -> Vec<(&'static str, f64)> {
        match self {
            Kernel::Conv { half } => vec![("HALF", half as u8 as f64)],
            Kernel::WinogradGemm { half, wide } => {
                vec![("HALF", half as u8 as f64), ("WIDE", wide as u8 as f64)]
            }
            Kernel::ConvVec4 { dil, half } => {
                vec![("DIL", dil as f64), ("HALF", half as u8 as f64)]
            }
            Kernel::ConvVec4Subgroup { dil, pair, half } => vec![
                ("DIL", dil as f64),
                ("PAIR", pair as f64),
                ("HALF", half as u8 as f64),
            ],
            _ => vec![],
        }
    }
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
                source: wgpu::ShaderSource::Wgsl(src.into()),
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
    pipeline: Arc<wgpu::ComputePipeline>,
    bind_group: wgpu::BindGroup,
    groups: [u32; 3],
}

/// A recorded sequence of dispatches with their bind groups and parameters, built once.
#[derive(Default)]
pub struct Plan {
    dispatches: Vec<Dispatch>,
}

impl Plan {
    /// Adds a dispatch of `kernel`: binding 0 is a uniform holding `params`, bindings 1.. are
    /// `buffers` in order.
    #[allow(clippy::too_many_arguments)]
    pub fn push(
        &mut self,
        gpu: &Gpu,
        pipelines: &Pipelines,
        kernel: Kernel,
        label: impl Into<String>,
        params: &[u8],
        buffers: &[&wgpu::Buffer],
        groups: [u32; 3],
    ) -> Result<()> {
        let bindings: Vec<_> = buffers
            .iter()
            .map(|b| b.as_entire_buffer_binding())
            .collect();
        self.push_ranges(gpu, pipelines, kernel, label, params, &bindings, groups)
    }

    /// [`Plan::push`] with byte ranges of buffers, for buffers larger than one binding may be.
    #[allow(clippy::too_many_arguments)]
    pub fn push_ranges(
        &mut self,
        gpu: &Gpu,
        pipelines: &Pipelines,
        kernel: Kernel,
        label: impl Into<String>,
        params: &[u8],
        buffers: &[wgpu::BufferBinding<'_>],
        groups: [u32; 3],
    ) -> Result<()> {
        let label = label.into();
        let pipeline = pipelines.get(gpu, kernel)?;
        let max = gpu.limits.max_compute_workgroups_per_dimension;
        if groups.iter().any(|g| *g > max) {
            return Err(Error::Gpu(format!(
                "{label}: dispatch {groups:?} exceeds the adapter's {max} workgroups per dimension"
            )));
        }
        let uniform = gpu.buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some(&label),
            contents: params,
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
            pipeline,
            bind_group,
            groups,
        });
        Ok(())
    }

    pub fn len(&self) -> usize {
        self.dispatches.len()
    }

    pub fn is_empty(&self) -> bool {
        self.dispatches.is_empty()
    }

    /// Records every dispatch into `pass`.
    pub fn record(&self, pass: &mut wgpu::ComputePass<'_>) {
        for d in &self.dispatches {
            pass.set_pipeline(&d.pipeline);
            pass.set_bind_group(0, &d.bind_group, &[]);
            pass.dispatch_workgroups(d.groups[0], d.groups[1], d.groups[2]);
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

    /// Runs every dispatch in a pass of its own with timestamps: (label, ms) per dispatch.
    /// For profiling only: the passes serialise what one pass would overlap.
    pub fn profile(&self, gpu: &Gpu) -> Result<Vec<(String, f64)>> {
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
            pass.dispatch_workgroups(d.groups[0], d.groups[1], d.groups[2]);
        }
        timer.resolve(&mut enc);
        gpu.queue.submit([enc.finish()]);
        gpu.wait()?;
        timer.read(gpu)
    }
}

/// Splits `n` workgroups of a 1-D problem over x and y so neither exceeds 65535; shaders
/// rebuild the linear index as gid.x + gid.y * num_workgroups.x * 64.
pub fn groups_1d(items: u32) -> [u32; 3] {
    let n = items.div_ceil(64).max(1);
    let x = n.min(65535);
    [x, n.div_ceil(x), 1]
}
