//! Pipelines built once per kernel, and plans: a list of dispatches (pipeline, bind group,
//! workgroup counts) built once per model and shape, then recorded into one compute pass and
//! submitted at once for every forward.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use super::{for_naga, Context, Gpu, Kernel, Uniform};
use crate::error::{Error, Result};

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

/// A kernel's pipeline and which of its bindings it may write.
pub struct Compiled {
    pub pipeline: wgpu::ComputePipeline,
    /// By binding number: see [`Kernel::writable_bindings`].
    pub writable: Vec<bool>,
}

/// Compiled pipelines, created on first use and shared by every plan.
#[derive(Default)]
pub struct Pipelines {
    cache: Mutex<HashMap<Kernel, Arc<Compiled>>>,
    /// The kernels of `cache` in the order they were built: what `posefm kernels` lists.
    built: Mutex<Vec<Kernel>>,
}

impl Pipelines {
    /// Every kernel built so far, in the order it was first built.
    pub fn built(&self) -> Vec<Kernel> {
        // A panic elsewhere cannot leave the list half-written: a push is its only change.
        self.built
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
            .clone()
    }

    pub fn get(&self, gpu: &Gpu, kernel: Kernel) -> Result<Arc<Compiled>> {
        let mut cache = self
            .cache
            .lock()
            .map_err(|_| Error::Gpu("pipeline cache poisoned".into()))?;
        if let Some(p) = cache.get(&kernel) {
            return Ok(p.clone());
        }
        kernel.check_limits(&gpu.limits, &gpu.info.name)?;
        let (name, src) = kernel.source();
        let constants = kernel.constants();
        let desc = wgpu::ShaderModuleDescriptor {
            label: Some(name),
            source: wgpu::ShaderSource::Wgsl(for_naga(&src).into()),
        };
        // SAFETY: wgpu's checks are left out only for posefm's own kernels, whose loops end
        // and whose indices and divisors are in range by construction; tests/kernels.rs holds
        // every kernel's output bit-equal to its fully checked output (ShaderChecks).
        let module = unsafe {
            gpu.device
                .create_shader_module_trusted(desc, gpu.shader_checks.runtime_checks())
        };
        let writable = kernel.writable_bindings().map_err(Error::Gpu)?;
        let pipeline = gpu
            .device
            .create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(name),
                layout: None,
                module: &module,
                entry_point: Some(kernel.entry()),
                compilation_options: wgpu::PipelineCompilationOptions {
                    constants: &constants,
                    ..Default::default()
                },
                cache: None,
            });
        gpu.check().map_err(|e| match e {
            Error::Gpu(m) => Error::Gpu(format!("{name}: {m}")),
            other => other,
        })?;
        let compiled = Arc::new(Compiled { pipeline, writable });
        cache.insert(kernel, compiled.clone());
        self.built
            .lock()
            .map_err(|_| Error::Gpu("pipeline list poisoned".into()))?
            .push(kernel);
        Ok(compiled)
    }
}

/// Refuses what WebGPU refuses in one dispatch (the "writable resource aliasing" and usage
/// scope rules): a buffer bound writable and read-only, or writable twice at overlapping
/// byte ranges. `buffers[i]` is binding i + 1; `writable` is indexed by binding number.
fn check_aliasing(
    label: &str,
    writable: &[bool],
    buffers: &[wgpu::BufferBinding<'_>],
) -> Result<()> {
    let is_writable = |i: usize| writable.get(i + 1).copied().unwrap_or(false);
    let range = |b: &wgpu::BufferBinding<'_>| {
        let end = b.size.map_or(b.buffer.size(), |s| b.offset + s.get());
        b.offset..end
    };
    for (i, a) in buffers.iter().enumerate() {
        for (j, b) in buffers.iter().enumerate().skip(i + 1) {
            if a.buffer != b.buffer || !(is_writable(i) || is_writable(j)) {
                continue;
            }
            let (ra, rb) = (range(a), range(b));
            let overlap = ra.start < rb.end && rb.start < ra.end;
            if is_writable(i) != is_writable(j) || overlap {
                return Err(Error::Gpu(format!(
                    "{label}: bindings {} (bytes {ra:?}{}) and {} (bytes {rb:?}{}) are one buffer{}: WebGPU refuses such a dispatch",
                    i + 1,
                    if is_writable(i) { ", writable" } else { ", read-only" },
                    j + 1,
                    if is_writable(j) { ", writable" } else { ", read-only" },
                    if overlap { ", overlapping" } else { "" },
                )));
            }
        }
    }
    Ok(())
}

pub(super) struct Dispatch {
    pub(super) label: String,
    pub(super) work: Workload,
    compiled: Arc<Compiled>,
    bind_group: wgpu::BindGroup,
    /// What `bind_group` binds, binding 0 (the parameters) first: kept for
    /// [`super::Capture`].
    pub(super) bindings: Vec<Binding>,
}

/// A byte range of a buffer bound to a dispatch; `size` None: to the buffer's end.
#[derive(Clone, Debug)]
pub(super) struct Binding {
    pub(super) buffer: wgpu::Buffer,
    pub(super) offset: u64,
    pub(super) size: Option<u64>,
}

/// A recorded sequence of dispatches with their bind groups and parameters, built once.
#[derive(Default)]
pub struct Plan {
    pub(super) dispatches: Vec<Dispatch>,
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
        let compiled = ctx.pipelines.get(gpu, work.kernel)?;
        let limit = |limit, needed: u64, value: u64| Error::Limit {
            what: label.clone(),
            limit,
            needed,
            value,
            adapter: gpu.info.name.clone(),
        };
        let max = gpu.limits.max_compute_workgroups_per_dimension;
        if let Some(most) = work.groups.into_iter().max().filter(|g| *g > max) {
            return Err(limit(
                "max_compute_workgroups_per_dimension",
                most as u64,
                max as u64,
            ));
        }
        let max_binding = gpu.limits.max_storage_buffer_binding_size;
        if let Some(most) = buffers
            .iter()
            .map(|b| b.size.map_or(b.buffer.size() - b.offset, |s| s.get()))
            .max()
            .filter(|s| *s > max_binding)
        {
            return Err(limit("max_storage_buffer_binding_size", most, max_binding));
        }
        check_aliasing(&label, &compiled.writable, buffers)?;
        let mut contents = bytemuck::bytes_of(params).to_vec();
        contents.resize(contents.len().next_multiple_of(16), 0);
        let uniform = gpu.buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some(&label),
            contents: &contents,
            // COPY_SRC: a capture reads the parameters back.
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_SRC,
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
            layout: &compiled.pipeline.get_bind_group_layout(0),
            entries: &entries,
        });
        gpu.check().map_err(|e| match e {
            Error::Gpu(m) => Error::Gpu(format!("{label}: {m}")),
            other => other,
        })?;
        let bindings = std::iter::once(Binding {
            buffer: uniform,
            offset: 0,
            size: None,
        })
        .chain(buffers.iter().map(|b| Binding {
            buffer: b.buffer.clone(),
            offset: b.offset,
            size: b.size.map(|s| s.get()),
        }))
        .collect();
        self.dispatches.push(Dispatch {
            label,
            work,
            compiled,
            bind_group,
            bindings,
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
            pass.set_pipeline(&d.compiled.pipeline);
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
            pass.set_pipeline(&d.compiled.pipeline);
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
