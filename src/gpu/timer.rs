//! GPU timestamps around compute passes (where the adapter has TIMESTAMP_QUERY), for the
//! benchmark's per-stage times. Each timed pass takes two queries: its start and its end.

use super::Gpu;
use crate::error::{Error, Result};

pub struct Timer {
    set: wgpu::QuerySet,
    resolve: wgpu::Buffer,
    readback: wgpu::Buffer,
    capacity: u32,
    labels: Vec<String>,
    period_ns: f64,
}

impl Timer {
    /// A timer for up to `passes` passes per submission; None without timestamp support.
    pub fn new(gpu: &Gpu, passes: u32) -> Option<Self> {
        if !gpu.features.contains(wgpu::Features::TIMESTAMP_QUERY) {
            return None;
        }
        let capacity = 2 * passes;
        let set = gpu.device.create_query_set(&wgpu::QuerySetDescriptor {
            label: Some("timestamps"),
            ty: wgpu::QueryType::Timestamp,
            count: capacity,
        });
        let size = 8 * capacity as u64;
        let resolve = gpu.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("timestamps resolve"),
            size,
            usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        });
        let readback = gpu.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("timestamps readback"),
            size,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        Some(Timer {
            set,
            resolve,
            readback,
            capacity,
            labels: Vec::new(),
            period_ns: gpu.queue.get_timestamp_period() as f64,
        })
    }

    /// Timestamp writes for the next pass, named `label`; None when full.
    pub fn pass(&mut self, label: &str) -> Option<wgpu::ComputePassTimestampWrites<'_>> {
        let i = 2 * self.labels.len() as u32;
        if i + 2 > self.capacity {
            return None;
        }
        self.labels.push(label.to_string());
        Some(wgpu::ComputePassTimestampWrites {
            query_set: &self.set,
            beginning_of_pass_write_index: Some(i),
            end_of_pass_write_index: Some(i + 1),
        })
    }

    /// Resolves this submission's queries; call after the last timed pass.
    pub fn resolve(&self, enc: &mut wgpu::CommandEncoder) {
        let n = 2 * self.labels.len() as u32;
        if n > 0 {
            enc.resolve_query_set(&self.set, 0..n, &self.resolve, 0);
            enc.copy_buffer_to_buffer(&self.resolve, 0, &self.readback, 0, 8 * n as u64);
        }
    }

    /// (label, milliseconds) of every timed pass since the last read; waits for the GPU.
    pub fn read(&mut self, gpu: &Gpu) -> Result<Vec<(String, f64)>> {
        pollster::block_on(self.read_async(gpu))
    }

    /// [`Timer::read`] without blocking (the web's way: the browser maps the buffer).
    pub async fn read_async(&mut self, gpu: &Gpu) -> Result<Vec<(String, f64)>> {
        let n = 2 * self.labels.len();
        if n == 0 {
            return Ok(Vec::new());
        }
        super::mapping::map_read(gpu, self.readback.slice(..8 * n as u64), None).await?;
        let ticks: Vec<u64> = {
            let view = self
                .readback
                .slice(..8 * n as u64)
                .get_mapped_range()
                .map_err(|e| Error::Gpu(format!("timestamp mapping: {e}")))?;
            bytemuck::cast_slice(&view).to_vec()
        };
        self.readback.unmap();
        let out = self
            .labels
            .drain(..)
            .enumerate()
            .map(|(i, l)| {
                (
                    l,
                    ticks[2 * i + 1].saturating_sub(ticks[2 * i]) as f64 * self.period_ns / 1e6,
                )
            })
            .collect();
        Ok(out)
    }
}
