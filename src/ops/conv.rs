//! 2-D convolution (shaders/conv.wgsl).

use std::sync::Arc;

use super::expect_shape;
use crate::error::{Error, Result};
use crate::gpu::{constant_buffer, Context, GpuTensor, Kernel, Plan};
use crate::weights::{Tensor, Weights};

/// Activation fused after bias (and residual).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Act {
    None = 0,
    Leaky = 1,
    Relu = 2,
}

/// A convolution layer on the GPU: weights re-laid out to [ic][ky][kx][oc padded to 8], as f32
/// or (with [`Context::half_weights`]) as f16 pairs of neighbouring output channels in a u32.
pub struct ConvWeights {
    w: Arc<wgpu::Buffer>,
    /// The Winograd-transformed weights U (same precision), for [`super::winograd::conv`]:
    /// built with [`Context::winograd`] for every 3x3 stride-1 layer, so any of them can run it (the
    /// kernel goldens do); the model runs it only where [`super::winograd::pays`].
    pub(crate) winograd: Option<Arc<wgpu::Buffer>>,
    pub half: bool,
    /// Whether the 3x3 fast path takes its subgroup variant ([`crate::gpu::Gpu::subgroup_kernels`]
    /// when the layer was built).
    pub subgroup: bool,
    pub(crate) b: Arc<wgpu::Buffer>,
    pub in_c: u32,
    pub out_c: u32,
    pub k: u32,
    pub stride: u32,
    pub pad: u32,
    pub dil: u32,
    pub act: Act,
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Params {
    in_c: u32,
    in_h: u32,
    in_w: u32,
    in_off: u32,
    out_c: u32,
    out_h: u32,
    out_w: u32,
    out_off: u32,
    stride: u32,
    pad: u32,
    dil: u32,
    ksize: u32,
    act: u32,
    oc_vec4: u32,
    x_tiles: u32,
    res_off: u32,
}

impl ConvWeights {
    /// `weight` is PyTorch (out, in, k, k), `bias` (out,).
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        ctx: &Context,
        name: &str,
        weight: &Tensor,
        bias: &Tensor,
        stride: u32,
        pad: u32,
        dil: u32,
        act: Act,
    ) -> Result<Self> {
        let [out_c, in_c, k, k2] = weight.shape[..] else {
            return Err(Error::Invalid(format!(
                "{name}: weight shape {:?} is not 4-D",
                weight.shape
            )));
        };
        if k != k2 || bias.shape != [out_c] || stride == 0 || dil == 0 {
            return Err(Error::Invalid(format!(
                "{name}: unsupported conv weight {:?} / bias {:?}",
                weight.shape, bias.shape
            )));
        }
        let ocp = out_c.div_ceil(8) * 8;
        let mut w = vec![0f32; in_c * k * k * ocp];
        for o in 0..out_c {
            for i in 0..in_c {
                for t in 0..k * k {
                    w[(i * k * k + t) * ocp + o] = weight.data[(o * in_c + i) * k * k + t];
                }
            }
        }
        let w = upload(ctx, name, &w);
        let winograd = (ctx.winograd && super::winograd::eligible(k as u32, stride, pad, dil))
            .then(|| upload(ctx, name, &super::winograd::transform_weights(weight)));
        let mut b = bias.data.clone();
        b.resize(ocp, 0.0);
        Ok(ConvWeights {
            w,
            winograd,
            half: ctx.half_weights,
            subgroup: ctx.gpu.subgroup_kernels,
            b: constant_buffer(&ctx.gpu, name, &b),
            in_c: in_c as u32,
            out_c: out_c as u32,
            k: k as u32,
            stride,
            pad,
            dil,
            act,
        })
    }

    /// The layer `name` of a checkpoint (`name.weight`, `name.bias`).
    pub fn load(
        ctx: &Context,
        w: &Weights,
        name: &str,
        stride: u32,
        pad: u32,
        dil: u32,
        act: Act,
    ) -> Result<Self> {
        let weight = w.get(&format!("{name}.weight"))?;
        let bias = w.get(&format!("{name}.bias"))?;
        Self::new(ctx, name, weight, bias, stride, pad, dil, act)
    }

    /// Whether the layer has Winograd weights, for [`super::winograd::conv`].
    pub fn has_winograd(&self) -> bool {
        self.winograd.is_some()
    }

    /// Output height and width for an `h x w` input.
    pub fn out_size(&self, h: u32, w: u32) -> Result<(u32, u32)> {
        let span = self.dil * (self.k - 1) + 1;
        if h + 2 * self.pad < span || w + 2 * self.pad < span {
            return Err(Error::Invalid(format!(
                "input {h}x{w} is smaller than the {span}x{span} kernel span"
            )));
        }
        Ok((
            (h + 2 * self.pad - span) / self.stride + 1,
            (w + 2 * self.pad - span) / self.stride + 1,
        ))
    }

    /// Multiply-accumulates for one `h x w` input (for GFLOP/s figures).
    pub fn macs(&self, h: u32, w: u32) -> u64 {
        let (oh, ow) = self.out_size(h, w).unwrap_or((0, 0));
        oh as u64 * ow as u64 * self.out_c as u64 * self.in_c as u64 * (self.k * self.k) as u64
    }
}

/// Uploads weights whose fastest index is the output channel (padded to 8): as f32, or with
/// [`Context::half_weights`] as f16 pairs of neighbouring output channels in a u32.
fn upload(ctx: &Context, name: &str, w: &[f32]) -> Arc<wgpu::Buffer> {
    if ctx.half_weights {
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

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Vec4Params {
    in_c: u32,
    h: u32,
    w4: u32,
    in_off4: u32,
    out_c: u32,
    out_off: u32,
    act: u32,
    oc_vec4: u32,
    res_off: u32,
    _pad: [u32; 3],
}

/// The kernel a convolution runs on: conv_vec4.wgsl (or its subgroup variant when the layer
/// was built for it) for stride-1 3x3 "same" convs on widths and views aligned to 4 and even
/// heights, conv.wgsl otherwise.
pub fn kernel_for(
    cw: &ConvWeights,
    input: &GpuTensor,
    out: &GpuTensor,
    residual: Option<&GpuTensor>,
) -> Kernel {
    match vec4_path(cw, input, out, residual) {
        true if cw.subgroup => Kernel::ConvVec4Subgroup {
            dil: cw.dil,
            pair: if input.h.is_multiple_of(2 * cw.dil) {
                cw.dil
            } else {
                1
            },
            half: cw.half,
        },
        true => Kernel::ConvVec4 {
            dil: cw.dil,
            half: cw.half,
        },
        false => Kernel::Conv { half: cw.half },
    }
}

fn vec4_path(
    cw: &ConvWeights,
    input: &GpuTensor,
    out: &GpuTensor,
    residual: Option<&GpuTensor>,
) -> bool {
    cw.k == 3
        && cw.stride == 1
        && cw.pad == cw.dil
        && (cw.dil < 4 || cw.dil.is_multiple_of(4))
        && input.w.is_multiple_of(4)
        && input.h.is_multiple_of(2)
        && input.off.is_multiple_of(4)
        && out.off.is_multiple_of(4)
        && residual.is_none_or(|r| r.off.is_multiple_of(4))
}

/// out = act(conv(input) + bias [+ residual]).
pub fn conv(
    ctx: &Context,
    plan: &mut Plan,
    label: &str,
    cw: &ConvWeights,
    input: &GpuTensor,
    out: &GpuTensor,
    residual: Option<&GpuTensor>,
) -> Result<()> {
    let (oh, ow) = cw
        .out_size(input.h, input.w)
        .map_err(|e| Error::Invalid(format!("{label}: {e}")))?;
    expect_shape(label, "input", input, cw.in_c, input.h, input.w)?;
    expect_shape(label, "output", out, cw.out_c, oh, ow)?;
    if let Some(r) = residual {
        expect_shape(label, "residual", r, cw.out_c, oh, ow)?;
    }
    let res_buf = residual.map_or(&out.buf, |r| &r.buf);
    let res_off = residual.map_or(u32::MAX, |r| r.off);
    let kernel = kernel_for(cw, input, out, residual);
    if !matches!(kernel, Kernel::Conv { .. }) {
        let params = Vec4Params {
            in_c: cw.in_c,
            h: input.h,
            w4: input.w / 4,
            in_off4: input.off / 4,
            out_c: cw.out_c,
            out_off: out.off,
            act: cw.act as u32,
            oc_vec4: cw.out_c.div_ceil(8) * 2,
            res_off,
            _pad: [0; 3],
        };
        let [gy, gz, _] = crate::gpu::groups_1d(oh / 2 * ow / 4);
        return plan.push(
            &ctx.gpu,
            &ctx.pipelines,
            kernel,
            label,
            bytemuck::bytes_of(&params),
            &[&input.buf, &cw.w, &cw.b, res_buf, &out.buf],
            [cw.out_c.div_ceil(8), gy, gz],
        );
    }
    let x_tiles = ow.div_ceil(8);
    let params = Params {
        in_c: cw.in_c,
        in_h: input.h,
        in_w: input.w,
        in_off: input.off,
        out_c: cw.out_c,
        out_h: oh,
        out_w: ow,
        out_off: out.off,
        stride: cw.stride,
        pad: cw.pad,
        dil: cw.dil,
        ksize: cw.k,
        act: cw.act as u32,
        oc_vec4: cw.out_c.div_ceil(8) * 2,
        x_tiles,
        res_off,
    };
    let [gy, gz, _] = crate::gpu::groups_1d(oh * x_tiles);
    plan.push(
        &ctx.gpu,
        &ctx.pipelines,
        kernel,
        label,
        bytemuck::bytes_of(&params),
        &[&input.buf, &cw.w, &cw.b, res_buf, &out.buf],
        [cw.out_c.div_ceil(8), gy, gz],
    )
}
