//! The GPU context: adapter choice, device with the adapter's own limits, and error capture so
//! that wgpu validation or device loss becomes an `Error` instead of a panic.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use wgpu::util::DeviceExt;

use super::{DeviceLimits, DeviceProfile, KernelSet};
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
    errors: Arc<Mutex<Vec<String>>>,
    allocated: AtomicU64,
}

impl Gpu {
    /// Opens the adapter whose name contains `name` (case-insensitive), else the
    /// high-performance adapter, with `limits`.
    pub fn new(name: Option<&str>, limits: DeviceLimits) -> Result<Self> {
        pollster::block_on(Self::open(name, limits))
    }

    async fn open(name: Option<&str>, limits: DeviceLimits) -> Result<Self> {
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
        let info = adapter.get_info();
        let limits = match limits {
            DeviceLimits::Adapter => adapter.limits(),
            DeviceLimits::WebGpuDefault => wgpu::Limits::default(),
        };
        let features =
            adapter.features() & (wgpu::Features::TIMESTAMP_QUERY | wgpu::Features::SUBGROUP);
        let (device, queue) = adapter
            .request_device(&wgpu::DeviceDescriptor {
                label: Some("posefm"),
                required_features: features,
                required_limits: limits.clone(),
                experimental_features: wgpu::ExperimentalFeatures::disabled(),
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
        let lost = errors.clone();
        device.set_device_lost_callback(move |reason, msg| {
            if let Ok(mut v) = lost.lock() {
                v.push(format!("device lost ({reason:?}): {msg}"));
            }
        });
        let profile = DeviceProfile::new(&info, features, &limits);
        Ok(Gpu {
            device,
            queue,
            info,
            limits,
            features,
            profile,
            errors,
            allocated: AtomicU64::new(0),
        })
    }

    /// "name (backend, type)", as shown by `posefm --help` examples and errors.
    pub fn describe(&self) -> String {
        format!(
            "{} ({:?}, {:?})",
            self.info.name, self.info.backend, self.info.device_type
        )
    }

    /// Creates a long-lived buffer and counts it in [`Gpu::allocated_bytes`].
    pub fn buffer(&self, desc: &wgpu::BufferDescriptor<'_>) -> wgpu::Buffer {
        self.allocated.fetch_add(desc.size, Ordering::Relaxed);
        self.device.create_buffer(desc)
    }

    /// Creates and fills a long-lived buffer, counted like [`Gpu::buffer`].
    pub fn buffer_init(&self, desc: &wgpu::util::BufferInitDescriptor<'_>) -> wgpu::Buffer {
        self.allocated
            .fetch_add(desc.contents.len() as u64, Ordering::Relaxed);
        self.device.create_buffer_init(desc)
    }

    /// Bytes of all long-lived buffers created so far (weights, activations, uniforms).
    pub fn allocated_bytes(&self) -> u64 {
        self.allocated.load(Ordering::Relaxed)
    }

    /// Returns the first GPU error recorded since the last check.
    pub fn check(&self) -> Result<()> {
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
pub fn adapter_reports() -> Vec<String> {
    adapters()
        .iter()
        .map(|a| {
            let (info, features, limits) = (a.get_info(), a.features(), a.limits());
            let profile = DeviceProfile::new(&info, features, &limits);
            let has = |f: wgpu::Features| if features.contains(f) { "yes" } else { "no" };
            let subgroups = match profile.subgroup_sizes {
                Some((min, max)) => format!("{min}-{max} lanes"),
                None => "none".into(),
            };
            let mut report = format!(
                "{}\n  backend {:?}, type {:?}, driver {} ({})\n  subgroups {subgroups}; timestamps {}, f16 shaders {}\n  storage binding {} MiB, buffer {} MiB, {} storage buffers per stage, workgroup memory {} KiB, {} invocations per workgroup\n  kernel set auto: {}\n",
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
                KernelSet::auto(&profile).name(),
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
