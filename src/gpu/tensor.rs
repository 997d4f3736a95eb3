//! Device tensors: CHW views (element offset + shape) into shared storage buffers, so that a
//! channel range of a concatenation buffer is itself a tensor.

use std::sync::Arc;

use super::Gpu;
use crate::error::{Error, Result};

/// A C x H x W float tensor living in `buf` from element `off` on.
#[derive(Clone, Debug)]
pub struct GpuTensor {
    pub buf: Arc<wgpu::Buffer>,
    pub off: u32,
    pub c: u32,
    pub h: u32,
    pub w: u32,
}

impl GpuTensor {
    /// A new zeroed tensor with its own buffer.
    pub fn new(gpu: &Gpu, label: &str, c: u32, h: u32, w: u32) -> Result<Self> {
        let bytes = 4 * c as u64 * h as u64 * w as u64;
        let max = gpu.limits.max_storage_buffer_binding_size;
        if bytes > max {
            return Err(Error::Limit {
                what: format!("tensor {label} ({c}x{h}x{w}, {bytes} bytes)"),
                limit: "max_storage_buffer_binding_size",
                needed: bytes,
                value: max,
                adapter: gpu.info.name.clone(),
            });
        }
        let buf = gpu.buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size: bytes.max(4),
            usage: wgpu::BufferUsages::STORAGE
                | wgpu::BufferUsages::COPY_SRC
                | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        Ok(GpuTensor {
            buf: Arc::new(buf),
            off: 0,
            c,
            h,
            w,
        })
    }

    /// Channels `start..start + count` of this tensor.
    pub fn channels(&self, start: u32, count: u32) -> Self {
        assert!(
            start + count <= self.c,
            "channel view {start}+{count} beyond {} channels",
            self.c
        );
        GpuTensor {
            off: self.off + start * self.plane(),
            c: count,
            ..self.clone()
        }
    }

    /// This view as a binding of its own bytes: from its first element, rounded down to the
    /// device's storage offset alignment (and a whole vec4, for the kernels that read vec4s),
    /// to its last (rounded up to a whole vec4 where the
    /// buffer has it), and the view's element offset within that binding. Two views of one
    /// buffer (a dense block's input and output channels) then bind disjoint ranges, as
    /// WebGPU needs of a buffer bound writable twice in one dispatch.
    pub fn binding(&self, gpu: &Gpu) -> (wgpu::BufferBinding<'_>, u32) {
        let align = (gpu.limits.min_storage_buffer_offset_alignment as u64).max(16);
        let start = 4 * self.off as u64;
        let offset = start - start % align;
        let end = (start + 4 * self.len().max(1) as u64)
            .next_multiple_of(16)
            .min(self.buf.size());
        let binding = wgpu::BufferBinding {
            buffer: &self.buf,
            offset,
            size: wgpu::BufferSize::new(end - offset),
        };
        (binding, ((start - offset) / 4) as u32)
    }

    pub fn plane(&self) -> u32 {
        self.h * self.w
    }

    pub fn len(&self) -> u32 {
        self.c * self.plane()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Uploads `data` (exactly `len()` values) into this view.
    pub fn write(&self, gpu: &Gpu, data: &[f32]) -> Result<()> {
        if data.len() != self.len() as usize {
            return Err(Error::Invalid(format!(
                "upload of {} values into a {}x{}x{} tensor",
                data.len(),
                self.c,
                self.h,
                self.w
            )));
        }
        gpu.queue
            .write_buffer(&self.buf, self.off as u64 * 4, bytemuck::cast_slice(data));
        Ok(())
    }

    /// Copies this view back to the CPU (waits for the GPU).
    #[cfg(not(target_arch = "wasm32"))]
    pub fn read(&self, gpu: &Gpu) -> Result<Vec<f32>> {
        pollster::block_on(self.read_async(gpu))
    }

    /// Copies this view back to the CPU once the GPU is done with it.
    pub async fn read_async(&self, gpu: &Gpu) -> Result<Vec<f32>> {
        let bytes = read_bytes(gpu, &self.buf, self.off as u64 * 4, self.len() as u64 * 4).await?;
        Ok(bytemuck::cast_slice(&bytes).to_vec())
    }
}

/// Copies `bytes` of `buf` from byte `offset` back to the CPU once the GPU is done with it;
/// `buf` needs COPY_SRC.
pub(super) async fn read_bytes(
    gpu: &Gpu,
    buf: &wgpu::Buffer,
    offset: u64,
    bytes: u64,
) -> Result<Vec<u8>> {
    let staging = gpu.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("readback"),
        size: bytes.max(4),
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let mut enc = gpu.device.create_command_encoder(&Default::default());
    enc.copy_buffer_to_buffer(buf, offset, &staging, 0, bytes);
    let submission = gpu.queue.submit([enc.finish()]);
    super::mapping::map_read(gpu, staging.slice(..), Some(submission)).await?;
    let view = staging
        .slice(..)
        .get_mapped_range()
        .map_err(|e| Error::Gpu(format!("readback mapping failed: {e}")))?;
    let out = view[..bytes as usize].to_vec();
    drop(view);
    staging.unmap();
    Ok(out)
}

/// A read-only storage buffer holding `data` (weights, biases).
pub fn constant_buffer<T: bytemuck::Pod>(gpu: &Gpu, label: &str, data: &[T]) -> Arc<wgpu::Buffer> {
    let contents: &[u8] = if data.is_empty() {
        &[0; 4]
    } else {
        bytemuck::cast_slice(data)
    };
    Arc::new(gpu.buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some(label),
        contents,
        // COPY_SRC: a capture (gpu::Capture) reads the weights back.
        usage: wgpu::BufferUsages::STORAGE
            | wgpu::BufferUsages::COPY_DST
            | wgpu::BufferUsages::COPY_SRC,
    }))
}
