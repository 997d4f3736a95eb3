//! 2-D convolution. A layer ([`Conv`]) is built for the shape of its input ([`ConvSpec`]), and
//! [`select`] decides there, once, which algorithm it runs: the one place where convolution
//! kernels are chosen. Recording is one `match` over that choice.
//!
//! The algorithms, a file each: `direct` (conv.wgsl; conv_vec4.wgsl and conv_vec4_sg.wgsl for
//! the stride-1 3x3 convs), `winograd` (F(2x2, 3x3) in three stages, with a [`Workspace`]) and
//! [`gemm`] (implicit GEMM with split-K, the gpu set's). [`SharedInput`] is the input kind of the dense blocks: a concatenation buffer
//! that several convolutions read, prepared once per written channel range for those that need
//! it (Winograd transforms it into tiles).

mod direct;
pub mod gemm;
mod shared;
mod winograd;
mod workspace;

use std::sync::Arc;

use super::expect_shape;
use crate::error::{Error, Result};
use crate::gpu::{
    constant_buffer, Context, DeviceProfile, GemmTile, GpuTensor, KernelSet, Kernels, Plan,
    Precision,
};
use crate::weights::{Tensor, Weights};

pub use shared::SharedInput;
pub use winograd::TileTensor;
pub use workspace::{Workspace, WorkspaceSize};

/// Activation fused after bias (and residual).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Act {
    None = 0,
    Leaky = 1,
    Relu = 2,
}

/// How a layer's input reaches it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum InputKind {
    /// An activation tensor.
    Activation,
    /// A trailing channel range of a [`SharedInput`].
    Shared,
}

/// A convolution layer and the input it is built for: everything [`select`] reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ConvSpec {
    pub in_c: u32,
    pub out_c: u32,
    /// Kernel size (k x k).
    pub k: u32,
    pub stride: u32,
    pub pad: u32,
    pub dil: u32,
    pub act: Act,
    /// Input height and width.
    pub h: u32,
    pub w: u32,
    pub input: InputKind,
}

impl ConvSpec {
    /// Output height and width.
    pub fn out_size(&self) -> Result<(u32, u32)> {
        let span = self.dil * (self.k - 1) + 1;
        let (h, w) = (self.h + 2 * self.pad, self.w + 2 * self.pad);
        if self.k == 0 || self.stride == 0 || h < span || w < span {
            return Err(Error::Invalid(format!(
                "input {}x{} is smaller than the {span}x{span} kernel span (or k, stride is 0)",
                self.h, self.w
            )));
        }
        Ok(((h - span) / self.stride + 1, (w - span) / self.stride + 1))
    }

    /// Multiply-accumulates of a direct convolution (for GFLOP/s figures).
    pub fn macs(&self) -> u64 {
        let (oh, ow) = self.out_size().unwrap_or((0, 0));
        oh as u64 * ow as u64 * self.out_c as u64 * self.in_c as u64 * (self.k * self.k) as u64
    }

    /// 3x3, stride 1, output the size of the input.
    fn is_same_3x3(&self) -> bool {
        self.k == 3 && self.stride == 1 && self.pad == self.dil && self.dil > 0
    }
}

/// The algorithms a convolution layer can run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ConvAlgorithm {
    /// conv.wgsl: any kernel size, stride, padding and dilation.
    Direct,
    /// conv_vec4.wgsl: stride-1 3x3 on widths of 4 and even heights, 2 rows x 4 pixels x 8
    /// channels per invocation.
    Vec4,
    /// conv_vec4_sg.wgsl: Vec4 with the weights fetched once per subgroup and broadcast;
    /// `shared_rows`: a tile's two rows are one dilation apart and share input rows (heights
    /// that are multiples of 2 x dilation).
    Vec4Subgroup { shared_rows: bool },
    /// Winograd F(2x2, 3x3) (three dispatches, a [`Workspace`]): 16 multiplies per 2x2 output
    /// tile and input channel instead of 36.
    Winograd,
    /// conv_gemm.wgsl: implicit GEMM tiled through workgroup memory (conv_narrow.wgsl for the
    /// unstaged tile of layers of a few channels), the reduction split into `splits` ranges
    /// summed by conv_reduce.wgsl when there are several (see [`gemm::choose`]).
    Gemm { tile: GemmTile, splits: u32 },
    /// conv_matrix.wgsl: the same GEMM on cooperative matrices of side `tile.tm`, f16
    /// operands and f32 sums ([`crate::gpu::Precision::F16Matrix`]).
    MatrixGemm { tile: GemmTile, splits: u32 },
}

impl ConvAlgorithm {
    pub fn name(self) -> &'static str {
        match self {
            ConvAlgorithm::Direct => "direct",
            ConvAlgorithm::Vec4 => "vec4",
            ConvAlgorithm::Vec4Subgroup { shared_rows: true } => "vec4-subgroup/shared-rows",
            ConvAlgorithm::Vec4Subgroup { shared_rows: false } => "vec4-subgroup",
            ConvAlgorithm::Winograd => "winograd",
            ConvAlgorithm::Gemm { .. } => "gemm",
            ConvAlgorithm::MatrixGemm { .. } => "matrix-gemm",
        }
    }

    /// Whether this algorithm computes `spec` on an adapter of `profile`.
    pub fn supports(self, spec: &ConvSpec, profile: &DeviceProfile) -> bool {
        let vec4 = spec.is_same_3x3()
            && (spec.dil < 4 || spec.dil.is_multiple_of(4))
            && spec.w.is_multiple_of(4)
            && spec.h.is_multiple_of(2);
        let subgroups = profile.subgroups_of_at_least(8);
        match self {
            ConvAlgorithm::Direct => true,
            ConvAlgorithm::Vec4 => vec4,
            ConvAlgorithm::Vec4Subgroup { shared_rows } => {
                vec4 && subgroups && (!shared_rows || spec.h.is_multiple_of(2 * spec.dil))
            }
            ConvAlgorithm::Winograd => {
                spec.is_same_3x3() && subgroups && winograd::fits(spec, profile)
            }
            ConvAlgorithm::Gemm { tile, splits } => gemm::supports(spec, tile, splits, profile),
            ConvAlgorithm::MatrixGemm { tile, splits } => {
                gemm::supports_matrix(spec, tile, splits, profile)
            }
        }
    }
}

/// Input channels from which the CPU set runs 3x3 stride-1 convs as Winograd convolutions.
/// Measured on lavapipe (`cargo bench --bench conv_variants`): from 64 on, 1.2-3.0x faster than
/// the direct subgroup kernels at every size of the model (2x3 to 112x160 pixels); at 32
/// channels 0.9-1.1x, at 16 0.65x (the transforms cost more than they save).
pub const WINOGRAD_MIN_IN_CHANNELS: u32 = 64;

/// The algorithm a layer of `spec` runs with the kernel choices `kernels` on `profile`.
pub fn select(spec: &ConvSpec, profile: &DeviceProfile, kernels: &Kernels) -> ConvAlgorithm {
    let pick = |a: ConvAlgorithm| a.supports(spec, profile).then_some(a);
    // Cooperative matrices where the precision asks for them, in every set; the set's own
    // kernels where the device cannot run a matrix tile.
    let matrix = match kernels.precision {
        Precision::F16Matrix => gemm::choose_matrix(spec, profile),
        Precision::F32 => None,
    };
    if let Some(algorithm) = matrix {
        return algorithm;
    }
    let candidates = match kernels.set {
        KernelSet::Cpu => [
            (kernels.winograd && spec.in_c >= WINOGRAD_MIN_IN_CHANNELS)
                .then_some(ConvAlgorithm::Winograd),
            Some(ConvAlgorithm::Vec4Subgroup {
                shared_rows: spec.h.is_multiple_of(2 * spec.dil),
            }),
        ],
        KernelSet::Gpu => [gemm::choose(spec, profile), None],
        KernelSet::Portable => [Some(ConvAlgorithm::Vec4), None],
    };
    candidates
        .into_iter()
        .flatten()
        .find_map(pick)
        .unwrap_or(ConvAlgorithm::Direct)
}

/// What a convolution reads.
#[derive(Clone, Copy)]
pub enum ConvInput<'a> {
    /// An activation, and the workspace of the plan (Winograd transforms the activation there).
    Activation(&'a GpuTensor, &'a Workspace),
    /// Channels `start..` of a shared input.
    Shared(&'a SharedInput, u32),
}

/// A convolution layer on the GPU: its spec, the algorithm chosen for it, and the weights laid
/// out for that algorithm (f32, or with [`Kernels::half_weights`] f16 pairs of neighbouring
/// output channels in a u32).
pub struct Conv {
    pub spec: ConvSpec,
    pub algorithm: ConvAlgorithm,
    half: bool,
    weights: Arc<wgpu::Buffer>,
    bias: Arc<wgpu::Buffer>,
}

impl Conv {
    /// The layer `name` of a checkpoint (`name.weight`, `name.bias`), with [`select`]'s
    /// algorithm.
    pub fn load(ctx: &Context, w: &Weights, name: &str, spec: ConvSpec) -> Result<Self> {
        let (weight, bias) = w.layer(name)?;
        let algorithm = select(&spec, ctx.profile(), &ctx.kernels);
        Self::with_algorithm(ctx, name, weight, bias, spec, algorithm)
    }

    /// A layer from PyTorch tensors, weight (out, in, k, k) and bias (out,), running
    /// `algorithm` (tests and benchmarks compare algorithms this way).
    pub fn with_algorithm(
        ctx: &Context,
        name: &str,
        weight: &Tensor,
        bias: &Tensor,
        spec: ConvSpec,
        algorithm: ConvAlgorithm,
    ) -> Result<Self> {
        let (o, i, k) = (spec.out_c as usize, spec.in_c as usize, spec.k as usize);
        if weight.shape != [o, i, k, k] || bias.shape != [o] {
            return Err(Error::Invalid(format!(
                "{name}: weight {:?} / bias {:?}, the layer needs [{o}, {i}, {k}, {k}] / [{o}]",
                weight.shape, bias.shape
            )));
        }
        spec.out_size()
            .map_err(|e| Error::Invalid(format!("{name}: {e}")))?;
        if !algorithm.supports(&spec, ctx.profile()) {
            return Err(Error::Invalid(format!(
                "{name}: the {} algorithm cannot run {spec:?} on {}",
                algorithm.name(),
                ctx.gpu.describe()
            )));
        }
        // The matrix kernel multiplies f16 weights as they are stored.
        let half =
            ctx.kernels.half_weights || matches!(algorithm, ConvAlgorithm::MatrixGemm { .. });
        let (weights, bias_len) = match algorithm {
            ConvAlgorithm::Winograd => (
                winograd::transform_weights(weight),
                winograd::padded(spec.out_c),
            ),
            _ => (direct::relayout_weights(weight), direct::padded(spec.out_c)),
        };
        let mut b = bias.data.clone();
        b.resize(bias_len as usize, 0.0);
        Ok(Conv {
            spec,
            algorithm,
            half,
            weights: upload(ctx, name, &weights, half),
            bias: constant_buffer(&ctx.gpu, name, &b),
        })
    }

    /// Output height and width.
    pub fn out_size(&self) -> (u32, u32) {
        self.spec.out_size().unwrap_or((0, 0))
    }

    /// What the layer needs of its plan's [`Workspace`].
    pub fn workspace(&self) -> WorkspaceSize {
        match self.algorithm {
            ConvAlgorithm::Winograd => winograd::workspace(&self.spec),
            ConvAlgorithm::Gemm { splits, .. } | ConvAlgorithm::MatrixGemm { splits, .. } => {
                gemm::workspace(&self.spec, splits)
            }
            _ => WorkspaceSize::default(),
        }
    }

    /// Records out = act(conv(input) + bias [+ residual]).
    pub fn record(
        &self,
        ctx: &Context,
        plan: &mut Plan,
        label: &str,
        input: ConvInput<'_>,
        out: &GpuTensor,
        residual: Option<&GpuTensor>,
    ) -> Result<()> {
        let s = &self.spec;
        let kind = match input {
            ConvInput::Activation(..) => InputKind::Activation,
            ConvInput::Shared(..) => InputKind::Shared,
        };
        if kind != s.input {
            return Err(Error::Invalid(format!(
                "{label}: the layer was built for a {:?} input, given a {kind:?} one",
                s.input
            )));
        }
        let x = match input {
            ConvInput::Activation(x, _) => x.clone(),
            ConvInput::Shared(shared, start) => shared.trailing(label, start)?,
        };
        expect_shape(label, "input", &x, s.in_c, s.h, s.w)?;
        let (oh, ow) = self.out_size();
        expect_shape(label, "output", out, s.out_c, oh, ow)?;
        if let Some(r) = residual {
            expect_shape(label, "residual", r, s.out_c, oh, ow)?;
        }
        match (self.algorithm, input) {
            (ConvAlgorithm::Direct, _) => direct::record(ctx, plan, label, self, &x, out, residual),
            (ConvAlgorithm::Vec4 | ConvAlgorithm::Vec4Subgroup { .. }, _) => {
                direct::record_vec4(ctx, plan, label, self, &x, out, residual)
            }
            (
                ConvAlgorithm::Gemm { .. } | ConvAlgorithm::MatrixGemm { .. },
                ConvInput::Activation(_, ws),
            ) => gemm::record(ctx, plan, label, self, &x, ws, out, residual),
            (
                ConvAlgorithm::Gemm { .. } | ConvAlgorithm::MatrixGemm { .. },
                ConvInput::Shared(shared, _),
            ) => {
                let ws = shared.workspace();
                gemm::record(ctx, plan, label, self, &x, ws, out, residual)
            }
            (ConvAlgorithm::Winograd, ConvInput::Activation(_, ws)) => {
                let tiles = ws.tiles(s.in_c, s.h, s.w, s.dil)?;
                winograd::transform_input(ctx, plan, &format!("{label}.tiles"), &x, &tiles)?;
                winograd::record(ctx, plan, label, self, &tiles, ws, out, residual)
            }
            (ConvAlgorithm::Winograd, ConvInput::Shared(shared, start)) => {
                let tiles = shared.trailing_tiles(label, start)?;
                winograd::record(
                    ctx,
                    plan,
                    label,
                    self,
                    &tiles,
                    shared.workspace(),
                    out,
                    residual,
                )
            }
        }
    }
}

/// Uploads weights whose fastest index is the output channel: as f32, or with `as_f16` as f16
/// pairs of neighbouring output channels in a u32.
fn upload(ctx: &Context, name: &str, w: &[f32], as_f16: bool) -> Arc<wgpu::Buffer> {
    if as_f16 {
        let packed: Vec<u32> = w
            .chunks_exact(2)
            .map(|p| {
                let h = |v: f32| half::f16::from_f32(v).to_bits() as u32;
                h(p[0]) | h(p[1]) << 16
            })
            .collect();
        constant_buffer(&ctx.gpu, name, &packed)
    } else {
        constant_buffer(&ctx.gpu, name, w)
    }
}
