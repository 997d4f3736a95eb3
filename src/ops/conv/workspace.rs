//! A plan's workspace: storage its convolutions need besides their tensors, reused by each
//! convolution in turn: the Winograd tiles (V) and products (M), and the partial sums of
//! split-K GEMM convolutions.

use std::sync::Arc;

use crate::error::{Error, Result};
use crate::gpu::Gpu;

/// What a plan's convolutions need of its [`Workspace`], in values. Convolutions run one at a
/// time, so needs combine by their maximum.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct WorkspaceSize {
    pub tiles: u64,
    pub products: u64,
    pub partials: u64,
}

impl WorkspaceSize {
    pub fn max(self, other: Self) -> Self {
        WorkspaceSize {
            tiles: self.tiles.max(other.tiles),
            products: self.products.max(other.products),
            partials: self.partials.max(other.partials),
        }
    }
}

/// Storage for the convolutions of a plan. Views of it are inputs of the Winograd and split-K
/// stages.
#[derive(Clone)]
pub struct Workspace {
    /// Bytes one dispatch binds at most (the adapter's storage binding limit).
    pub(super) max_binding: u64,
    /// The adapter's storage binding offset alignment.
    pub(super) align: u64,
    pub(super) tiles: Arc<wgpu::Buffer>,
    pub(super) tile_len: u64,
    pub(super) products: Arc<wgpu::Buffer>,
    pub(super) product_len: u64,
    pub(super) partials: Arc<wgpu::Buffer>,
    pub(super) partial_len: u64,
}

fn storage(gpu: &Gpu, label: &str, values: u64) -> Arc<wgpu::Buffer> {
    // A size over the adapter's buffer limit is told by the engine's memory plan.
    Arc::new(gpu.buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size: 4 * values.max(1),
        // COPY_SRC: a capture (gpu::Capture) reads every buffer of a plan back.
        usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
        mapped_at_creation: false,
    }))
}

impl Workspace {
    /// A workspace of `size` (4 bytes for each part nothing needs).
    pub fn new(gpu: &Gpu, size: WorkspaceSize) -> Result<Self> {
        let max = gpu.profile.max_storage_binding;
        for (what, values) in [
            ("Winograd products", size.products),
            ("split-K partial sums", size.partials),
        ] {
            if 4 * values > max {
                return Err(Error::Limit {
                    what: what.into(),
                    limit: "max_storage_buffer_binding_size",
                    needed: 4 * values,
                    value: max,
                    adapter: gpu.info.name.clone(),
                });
            }
        }
        Ok(Workspace {
            max_binding: max,
            align: gpu.profile.storage_offset_alignment,
            tiles: storage(gpu, "winograd tiles", size.tiles),
            tile_len: size.tiles,
            products: storage(gpu, "winograd products", size.products),
            product_len: size.products,
            partials: storage(gpu, "split-K partial sums", size.partials),
            partial_len: size.partials,
        })
    }

    /// The same workspace with at most `bytes` bound per dispatch (a smaller binding limit
    /// than the adapter's, to exercise the Winograd position groups at small sizes).
    pub fn with_max_binding(self, bytes: u64) -> Self {
        Workspace {
            max_binding: bytes.min(self.max_binding),
            ..self
        }
    }
}
