//! The GPU context: adapter choice, device with the adapter's own limits, and error capture so
//! that wgpu validation or device loss becomes an `Error` instead of a panic.

use std::sync::{Arc, Mutex};

use wgpu::util::DeviceExt;

use super::{DeviceLimits, DeviceProfile, KernelSet, Options, Precision, ShaderChecks};
use crate::error::{Error, Result};

/// An opened GPU device and its queue.
pub struct Gpu {
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub info: wgpu::AdapterInfo,
    pub limits: wgpu::Limits,
    pub features: wgpu::Features,
    /// What kernel selection reads of the adapter.
    pub profile: DeviceProfile,
    /// wgpu's runtime checks in the kernels compiled here ([`super::Pipelines::get`]).
    pub shader_checks: ShaderChecks,
    /// A 16-byte storage buffer bound where a kernel's optional input is absent (a conv
    /// without a residual): WebGPU refuses one buffer bound twice in a dispatch where one
    /// binding is writable, so the output cannot stand in for it. Never read.
    pub absent: Arc<wgpu::Buffer>,
    errors: Arc<Mutex<Vec<String>>>,
    /// Set by wgpu's device-lost callback: the reason and message.
    lost: Arc<Mutex<Option<String>>>,
    /// Every long-lived buffer created, in order: (label, bytes).
    allocations: Mutex<Vec<(String, u64)>>,
    /// Bytes [`Gpu::buffer`] may allocate in all (a test's lower limit; None: no limit).
    memory_budget: Option<u64>,
    /// The first allocation that failed (out of memory, or over a limit or the budget).
    out_of_memory: Mutex<Option<String>>,
    /// A no-op twin ([`Gpu::sizing_twin`]): allocations are recorded, never refused.
    sizing: bool,
}

impl Gpu {
    /// Opens the adapter whose name contains `name` (case-insensitive), else the
    /// high-performance adapter, with `limits`.
    #[cfg(not(target_arch = "wasm32"))]
    pub fn new(name: Option<&str>, limits: DeviceLimits) -> Result<Self> {
        Self::with_options(&Options {
            adapter: name.map(str::to_string),
            limits,
            ..Options::default()
        })
    }

    /// Opens the adapter of `options` with its limits (and, in tests, its lower limits and
    /// memory budget).
    #[cfg(not(target_arch = "wasm32"))]
    pub fn with_options(options: &Options) -> Result<Self> {
        pollster::block_on(Self::open(options))
    }

    /// [`Gpu::with_options`] without blocking (the web's way).
    pub async fn open(options: &Options) -> Result<Self> {
        let name = options.adapter.as_deref();
        let instance =
            wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
        let adapter = match name.filter(|n| !n.is_empty()) {
            Some(wanted) => {
                let adapters = instance.enumerate_adapters(wgpu::Backends::all()).await;
                if adapters.is_empty() {
                    return Err(Error::NoAdapter);
                }
                let needle = wanted.to_lowercase();
                let names: Vec<String> = adapters.iter().map(describe).collect();
                adapters
                    .into_iter()
                    .find(|a| a.get_info().name.to_lowercase().contains(&needle))
                    .ok_or_else(|| Error::AdapterNotFound {
                        wanted: wanted.to_string(),
                        available: names.join(", "),
                    })?
            }
            None => instance
                .request_adapter(&wgpu::RequestAdapterOptions {
                    power_preference: wgpu::PowerPreference::HighPerformance,
                    ..Default::default()
                })
                .await
                .map_err(|_| Error::NoAdapter)?,
        };
        let limits = device_limits(&adapter, options);
        // Cooperative matrices only where asked for: they are an experimental feature of wgpu,
        // and a device opened for them is one a browser cannot be.
        let matrix = wgpu::Features::EXPERIMENTAL_COOPERATIVE_MATRIX | wgpu::Features::SHADER_F16;
        let wanted = match (options.precision, options.limits) {
            (Precision::F16Matrix, DeviceLimits::Adapter) => matrix,
            _ => wgpu::Features::empty(),
        };
        let mut features = adapter.features()
            & (wgpu::Features::TIMESTAMP_QUERY | wgpu::Features::SUBGROUP | wanted);
        // Lavapipe lists the feature at every vector width, but only 8-lane subgroups work:
        // with 4 lanes wgpu 30 panics opening the device ("Requested feature is not
        // available"), with 16 Mesa 26.1.6 crashes running the matrix kernel. On CPU adapters,
        // 8 lanes only.
        let info = adapter.get_info();
        let cpu_lanes_ok = info.device_type != wgpu::DeviceType::Cpu
            || (info.subgroup_min_size, info.subgroup_max_size) == (8, 8);
        let matrix_size = match features.contains(matrix) && cpu_lanes_ok {
            true => DeviceProfile::matrix_size_of(&adapter.cooperative_matrix_properties()),
            false => None,
        };
        if matrix_size.is_none() {
            features.remove(matrix);
        }
        let profile = DeviceProfile {
            matrix_size,
            ..DeviceProfile::new(&info, features, &limits)
        };
        let mut gpu = Self::on(
            &adapter,
            info,
            limits,
            features,
            profile,
            options.memory_budget,
        )
        .await?;
        gpu.shader_checks = options.shader_checks;
        Ok(gpu)
    }

    /// A device of wgpu's no-op backend that passes for this one: its limits, features, adapter
    /// info and profile, so that a build there chooses the same kernels and allocates the same
    /// buffers, without touching this GPU ([`super::MemoryPlan::measure`]). It allocates
    /// whatever it is asked (the plan's check tells what would not fit), keeping each buffer
    /// in host memory until the twin is dropped.
    #[cfg(not(target_arch = "wasm32"))]
    pub(super) fn sizing_twin(&self) -> Result<Gpu> {
        let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
        desc.backends = wgpu::Backends::NOOP;
        desc.backend_options.noop = wgpu::NoopBackendOptions {
            enable: true,
            // Any buffer size: a buffer over this adapter's limit is the plan's to tell.
            limits: Some(wgpu::Limits {
                max_buffer_size: u64::MAX,
                ..self.limits.clone()
            }),
            features: Some(self.features),
            device_type: Some(self.info.device_type),
            subgroup_min_size: Some(self.info.subgroup_min_size),
            subgroup_max_size: Some(self.info.subgroup_max_size),
        };
        let instance = wgpu::Instance::new(desc);
        let adapter = pollster::block_on(instance.request_adapter(&Default::default()))
            .map_err(|e| Error::Gpu(format!("wgpu's no-op backend did not open: {e}")))?;
        let mut twin = pollster::block_on(Self::on(
            &adapter,
            self.info.clone(),
            adapter.limits(),
            self.features,
            self.profile.clone(),
            None,
        ))?;
        twin.limits = self.limits.clone();
        twin.shader_checks = self.shader_checks;
        twin.sizing = true;
        Ok(twin)
    }

    /// Opens `adapter`'s device with `limits` and `features`, its errors and loss captured.
    async fn on(
        adapter: &wgpu::Adapter,
        info: wgpu::AdapterInfo,
        limits: wgpu::Limits,
        features: wgpu::Features,
        profile: DeviceProfile,
        memory_budget: Option<u64>,
    ) -> Result<Self> {
        let (device, queue) = adapter
            .request_device(&wgpu::DeviceDescriptor {
                label: Some("posefm"),
                required_features: features,
                required_limits: limits.clone(),
                experimental_features: match features
                    .contains(wgpu::Features::EXPERIMENTAL_COOPERATIVE_MATRIX)
                {
                    // SAFETY: wgpu's experimental features may be unsound where misused;
                    // posefm uses only cooperative matrices, in conv_matrix.wgsl, which
                    // tests/kernels.rs holds to its goldens on a driver that runs it.
                    true => unsafe { wgpu::ExperimentalFeatures::enabled() },
                    false => wgpu::ExperimentalFeatures::disabled(),
                },
                memory_hints: wgpu::MemoryHints::Performance,
                trace: wgpu::Trace::Off,
            })
            .await
            .map_err(|e| Error::Device {
                adapter: info.name.clone(),
                reason: e.to_string(),
            })?;

        let errors = Arc::new(Mutex::new(Vec::new()));
        let sink = errors.clone();
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            if let Ok(mut v) = sink.lock() {
                v.push(e.to_string());
            }
        }));
        // The flag a lost device is told by (wgpu's errors carry no "lost" variant); the
        // message also goes to the error log, as the first error of the calls that failed.
        let (log, lost) = (errors.clone(), Arc::new(Mutex::new(None)));
        let flag = lost.clone();
        device.set_device_lost_callback(move |reason, msg| {
            let m = match msg.is_empty() {
                true => format!("{reason:?}"),
                false => format!("{reason:?}: {msg}"),
            };
            if let Ok(mut v) = log.lock() {
                v.push(format!("device lost ({m})"));
            }
            if let Ok(mut f) = flag.lock() {
                f.get_or_insert(m);
            }
        });
        let absent = Arc::new(device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("absent input"),
            size: 16,
            // COPY_SRC: a capture reads every bound buffer back.
            usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        }));
        Ok(Gpu {
            device,
            queue,
            info,
            limits,
            features,
            profile,
            shader_checks: ShaderChecks::default(),
            absent,
            errors,
            lost,
            allocations: Mutex::new(Vec::new()),
            memory_budget,
            out_of_memory: Mutex::new(None),
            sizing: false,
        })
    }

    /// Why the device was lost (wgpu's reason, and its message where it has one), once wgpu's
    /// device-lost callback has said so (wgpu calls it while polling); a lost device never
    /// comes back.
    pub fn lost(&self) -> Option<String> {
        // A poll runs wgpu's maintenance, which calls the callback of a device destroyed since.
        let _ = self.device.poll(wgpu::PollType::Poll);
        self.lost.lock().ok().and_then(|l| l.clone())
    }

    /// Whether a call that failed did so because the device is gone: waits for the work in
    /// flight (wgpu tells a destroyed device's loss once its queue is empty; a pipelined pair
    /// takes seconds on a busy CPU adapter, and a reset GPU fails the wait at once), then asks
    /// [`Gpu::lost`].
    pub fn lost_after_failure(&self) -> Option<String> {
        let _ = self.device.poll(wgpu::PollType::Wait {
            submission_index: None,
            timeout: Some(std::time::Duration::from_secs(120)),
        });
        self.lost()
    }

    /// Destroys the device, as a driver reset or an unplugged GPU loses it: for the tests of
    /// recovery (`Odometry::inject_fault`).
    #[doc(hidden)]
    pub fn destroy(&self) {
        self.device.destroy();
    }

    /// "name (backend, type)", as shown by `posefm --help` examples and errors.
    pub fn describe(&self) -> String {
        format!(
            "{} ({:?}, {:?})",
            self.info.name, self.info.backend, self.info.device_type
        )
    }

    /// Creates a long-lived buffer and counts it in [`Gpu::allocated_bytes`]. One that cannot
    /// be had (over a limit or the memory budget, or out of memory) is noted, and
    /// [`Gpu::check`] reports it first.
    pub fn buffer(&self, desc: &wgpu::BufferDescriptor<'_>) -> wgpu::Buffer {
        self.allocating(desc.label, desc.size, || self.device.create_buffer(desc))
    }

    /// Creates and fills a long-lived buffer, counted like [`Gpu::buffer`].
    pub fn buffer_init(&self, desc: &wgpu::util::BufferInitDescriptor<'_>) -> wgpu::Buffer {
        let bytes = desc.contents.len() as u64;
        if self.sizing {
            // A twin's buffers are never read: their size is all it needs.
            return self.buffer(&wgpu::BufferDescriptor {
                label: desc.label,
                size: bytes,
                usage: desc.usage,
                mapped_at_creation: false,
            });
        }
        self.allocating(desc.label, bytes, || self.device.create_buffer_init(desc))
    }

    /// Checks `bytes` against the limits before `create` allocates them, and catches wgpu's
    /// out-of-memory error when it does.
    fn allocating(
        &self,
        label: Option<&str>,
        bytes: u64,
        create: impl FnOnce() -> wgpu::Buffer,
    ) -> wgpu::Buffer {
        let before = self.allocated_bytes();
        lock(&self.allocations).push((label.unwrap_or("unnamed").to_string(), bytes));
        if self.sizing {
            return create();
        }
        let over = if bytes > self.limits.max_buffer_size {
            Some(format!(
                "over the adapter's max_buffer_size of {}",
                self.limits.max_buffer_size
            ))
        } else {
            self.memory_budget
                .filter(|budget| before + bytes > *budget)
                .map(|budget| format!("over the memory budget of {budget} bytes"))
        };
        #[cfg(not(target_arch = "wasm32"))]
        let (buffer, failed) = {
            let scope = self.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
            let buffer = create();
            (
                buffer,
                pollster::block_on(scope.pop()).map(|e| e.to_string()),
            )
        };
        // The web cannot wait for the scope: an out-of-memory error there reaches the error
        // log as an uncaptured one, which the next check reports.
        #[cfg(target_arch = "wasm32")]
        let (buffer, failed) = (create(), None::<String>);
        if let Some(why) = over.or(failed) {
            lock(&self.out_of_memory).get_or_insert_with(|| {
                format!(
                    "buffer '{}' of {bytes} bytes could not be allocated ({why}) with {before} bytes allocated so far; try --half-weights (convolution weights in half the memory) or another adapter",
                    label.unwrap_or("unnamed")
                )
            });
        }
        buffer
    }

    /// Bytes of all long-lived buffers created so far (weights, activations, uniforms).
    pub fn allocated_bytes(&self) -> u64 {
        lock(&self.allocations).iter().map(|(_, bytes)| bytes).sum()
    }

    /// Every long-lived buffer created so far, in order: (label, bytes).
    pub fn allocations(&self) -> Vec<(String, u64)> {
        lock(&self.allocations).clone()
    }

    /// The bytes a test's memory budget allows (None: no budget).
    pub(super) fn memory_budget(&self) -> Option<u64> {
        self.memory_budget
    }

    /// Returns the first GPU error recorded since the last check; an allocation that failed
    /// comes first, as the cause of what failed after it.
    pub fn check(&self) -> Result<()> {
        if let Some(why) = self.lost() {
            return Err(Error::DeviceLost(why));
        }
        if let Some(oom) = self.out_of_memory.lock().ok().and_then(|o| o.clone()) {
            return Err(Error::OutOfMemory(oom));
        }
        let mut v = self
            .errors
            .lock()
            .map_err(|_| Error::Gpu("error log poisoned".into()))?;
        if v.is_empty() {
            Ok(())
        } else {
            let first = v.remove(0);
            v.clear();
            Err(Error::Gpu(first))
        }
    }

    /// Waits for all submitted work.
    pub fn wait(&self) -> Result<()> {
        self.wait_for(None)
    }

    /// Waits for `submission` (None: all submitted work) and the callbacks it triggers.
    pub fn wait_for(&self, submission: Option<wgpu::SubmissionIndex>) -> Result<()> {
        let poll = wgpu::PollType::Wait {
            submission_index: submission,
            timeout: None,
        };
        self.device
            .poll(poll)
            .map_err(|e| Error::Gpu(format!("waiting for the GPU failed: {e}")))?;
        self.check()
    }
}

/// A lock whose holder's panic left nothing half-written (a push or an insert).
fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

fn describe(a: &wgpu::Adapter) -> String {
    let i = a.get_info();
    format!("'{}' ({:?}, {:?})", i.name, i.backend, i.device_type)
}

/// Names of all adapters wgpu can see, for `posefm adapters` and error messages.
pub fn list_adapters() -> Vec<String> {
    adapters().iter().map(describe).collect()
}

fn adapters() -> Vec<wgpu::Adapter> {
    let instance =
        wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
    pollster::block_on(instance.enumerate_adapters(wgpu::Backends::all()))
}

/// What `posefm adapters --verbose` says of every adapter: what it is, what kernel selection
/// reads of it, and the kernel set `auto` takes there; for lavapipe, the Mesa version with a
/// hint when it is older than 25 (25.x ran compute 1.7x faster than 22.3 here).
/// The limits a device of `adapter` is opened with under `options`.
fn device_limits(adapter: &wgpu::Adapter, options: &Options) -> wgpu::Limits {
    match (&options.custom_limits, options.limits) {
        (Some(custom), _) => custom.clone(),
        (None, DeviceLimits::Adapter) => adapter.limits(),
        (None, DeviceLimits::WebGpuDefault) => wgpu::Limits::default(),
    }
}

/// Per adapter, what the engine reads of it when opened with `options`: the limits the device
/// gets (the adapter's, or WebGPU's defaults), the subgroups, the cooperative-matrix shapes and
/// the kernel set `options` chooses there.
pub fn adapter_reports(options: &Options) -> Vec<String> {
    adapters()
        .iter()
        .map(|a| {
            let (info, features) = (a.get_info(), a.features());
            let limits = device_limits(a, options);
            let profile = DeviceProfile::new(&info, features, &limits);
            let set = options.kernels.unwrap_or_else(|| KernelSet::auto(&profile));
            let which_limits = match (&options.custom_limits, options.limits) {
                (Some(_), _) => "custom limits",
                (None, DeviceLimits::Adapter) => "the adapter's limits",
                (None, DeviceLimits::WebGpuDefault) => "WebGPU's default limits",
            };
            let matrices = match features.contains(wgpu::Features::EXPERIMENTAL_COOPERATIVE_MATRIX) {
                true => match DeviceProfile::matrix_size_of(&a.cooperative_matrix_properties()) {
                    Some(n) => format!("{n}x{n}x{n} f16 (--precision f16-matrix)"),
                    None => "none of the shapes posefm uses".into(),
                },
                false => "none".into(),
            };
            let has = |f: wgpu::Features| if features.contains(f) { "yes" } else { "no" };
            let subgroups = match profile.subgroup_sizes {
                Some((min, max)) => format!("{min}-{max} lanes"),
                None => "none".into(),
            };
            let mut report = format!(
                "{}\n  backend {:?}, type {:?}, driver {} ({})\n  subgroups {subgroups}; timestamps {}, f16 shaders {}; cooperative matrices {matrices}\n  {which_limits}: storage binding {} MiB, buffer {} MiB, {} storage buffers per stage, workgroup memory {} KiB, {} invocations per workgroup\n  kernel set {}: {}\n",
                describe(a),
                info.backend,
                info.device_type,
                info.driver,
                info.driver_info,
                has(wgpu::Features::TIMESTAMP_QUERY),
                has(wgpu::Features::SHADER_F16),
                limits.max_storage_buffer_binding_size >> 20,
                limits.max_buffer_size >> 20,
                limits.max_storage_buffers_per_shader_stage,
                limits.max_compute_workgroup_storage_size >> 10,
                limits.max_compute_invocations_per_workgroup,
                match options.kernels {
                    Some(_) => "(--kernels)",
                    None => "auto",
                },
                set.name(),
            );
            if let Some(major) = mesa_major(&info) {
                if major < 25 && info.name.contains("llvmpipe") {
                    report += "  hint: Mesa 25 (Debian 12: bookworm-backports, as .ci/install-lavapipe installs it) runs posefm about 1.7x faster than older lavapipe\n";
                }
            }
            report
        })
        .collect()
}

/// The major version of a Mesa driver ("Mesa 25.0.7 ..." in its driver info).
fn mesa_major(info: &wgpu::AdapterInfo) -> Option<u32> {
    let rest = info.driver_info.split("Mesa ").nth(1)?;
    rest.split('.').next()?.trim().parse().ok()
}
