//! Direct convolution: conv.wgsl (any kernel size, stride, padding, dilation) and the stride-1
//! 3x3 kernels conv_vec4.wgsl and conv_vec4_sg.wgsl. Weights are laid out
//! [ic][ky][kx][oc padded to 8], so one workgroup's 8 output channels are adjacent.

use super::{Conv, ConvAlgorithm};
use crate::error::Result;
use crate::gpu::{uniform, Context, GpuTensor, Kernel, Plan, Workload};
use crate::weights::Tensor;

/// Output channels per workgroup: the weights' channel padding.
const CHANNELS: u32 = 8;

pub(super) fn padded(out_c: u32) -> u32 {
    out_c.div_ceil(CHANNELS) * CHANNELS
}

/// PyTorch (out, in, k, k) to [ic][ky][kx][oc padded to 8].
pub(super) fn relayout_weights(weight: &Tensor) -> Vec<f32> {
    let [out_c, in_c, k, _] = weight.shape[..] else {
        unreachable!("checked by Conv::with_algorithm")
    };
    let ocp = padded(out_c as u32) as usize;
    let mut w = vec![0f32; in_c * k * k * ocp];
    for o in 0..out_c {
        for i in 0..in_c {
            for t in 0..k * k {
                w[(i * k * k + t) * ocp + o] = weight.data[(o * in_c + i) * k * k + t];
            }
        }
    }
    w
}

/// Offset of "no residual" in the kernels' `res_off`.
const NO_RESIDUAL: u32 = u32::MAX;

uniform! {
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
}

uniform! {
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
    }
}

/// The bindings every direct kernel takes: input, weights, bias, residual (the context's
/// absent-input buffer when there is none), output; each view bound as its own bytes
/// ([`GpuTensor::binding`]), with its element offset there: input, output, residual.
fn bindings<'a>(
    ctx: &'a Context,
    conv: &'a Conv,
    input: &'a GpuTensor,
    out: &'a GpuTensor,
    residual: Option<&'a GpuTensor>,
) -> ([wgpu::BufferBinding<'a>; 5], [u32; 3]) {
    let (input, in_off) = input.binding(&ctx.gpu);
    let (out, out_off) = out.binding(&ctx.gpu);
    let (res, res_off) = residual.map_or(
        (ctx.gpu.absent.as_entire_buffer_binding(), NO_RESIDUAL),
        |r| r.binding(&ctx.gpu),
    );
    let (weights, bias) = (
        conv.weights.as_entire_buffer_binding(),
        conv.bias.as_entire_buffer_binding(),
    );
    ([input, weights, bias, res, out], [in_off, out_off, res_off])
}

/// Bytes a direct convolution reads and writes: input, weights, bias, residual, output.
fn bytes(conv: &Conv, input: &GpuTensor, out: &GpuTensor, residual: Option<&GpuTensor>) -> u64 {
    let w = (conv.spec.in_c * conv.spec.k * conv.spec.k * padded(conv.spec.out_c)) as u64;
    let res = residual.map_or(0, |r| r.len() as u64);
    4 * (input.len() as u64 + out.len() as u64 + res) + w * if conv.half { 2 } else { 4 }
}

/// conv.wgsl: 8 output channels x 8 pixels of a row per invocation.
pub(super) fn record(
    ctx: &Context,
    plan: &mut Plan,
    label: &str,
    conv: &Conv,
    input: &GpuTensor,
    out: &GpuTensor,
    residual: Option<&GpuTensor>,
) -> Result<()> {
    let s = &conv.spec;
    let (oh, ow) = conv.out_size();
    let x_tiles = ow.div_ceil(8);
    let (bufs, [in_off, out_off, res_off]) = bindings(ctx, conv, input, out, residual);
    let params = Params {
        in_c: s.in_c,
        in_h: s.h,
        in_w: s.w,
        in_off,
        out_c: s.out_c,
        out_h: oh,
        out_w: ow,
        out_off,
        stride: s.stride,
        pad: s.pad,
        dil: s.dil,
        ksize: s.k,
        act: s.act as u32,
        oc_vec4: padded(s.out_c) / 4,
        x_tiles,
        res_off,
    };
    let kernel = Kernel::Conv { half: conv.half };
    // Each invocation: 8 channels x 8 pixels of a row.
    let k = (s.in_c * s.k * s.k) as u64;
    let work = Workload::per_group(kernel, s.out_c.div_ceil(CHANNELS), oh * x_tiles).with_cost(
        padded(s.out_c) as u64 * (oh * x_tiles * 8) as u64 * k,
        64 * k,
        bytes(conv, input, out, residual),
    );
    plan.push_ranges(ctx, label, work, &params, &bufs)
}

/// conv_vec4.wgsl or conv_vec4_sg.wgsl: 2 rows x 4 pixels x 8 output channels per invocation.
pub(super) fn record_vec4(
    ctx: &Context,
    plan: &mut Plan,
    label: &str,
    conv: &Conv,
    input: &GpuTensor,
    out: &GpuTensor,
    residual: Option<&GpuTensor>,
) -> Result<()> {
    let s = &conv.spec;
    let (dil, half) = (s.dil, conv.half);
    let kernel = match conv.algorithm {
        ConvAlgorithm::Vec4Subgroup { shared_rows } => Kernel::ConvVec4Subgroup {
            dil,
            second_row: if shared_rows { dil } else { 1 },
            half,
        },
        _ => Kernel::ConvVec4 { dil, half },
    };
    // The kernels address the views in vec4s.
    for (what, off) in [("input", input.off), ("output", out.off)]
        .into_iter()
        .chain(residual.map(|r| ("residual", r.off)))
    {
        if !off.is_multiple_of(4) {
            return Err(crate::Error::Invalid(format!(
                "{label}: the {what} view starts at {off}, not a multiple of 4 floats as the {} algorithm needs",
                conv.algorithm.name()
            )));
        }
    }
    let (bufs, [in_off, out_off, res_off]) = bindings(ctx, conv, input, out, residual);
    let params = Vec4Params {
        in_c: s.in_c,
        h: s.h,
        w4: s.w / 4,
        in_off4: in_off / 4,
        out_c: s.out_c,
        out_off,
        act: s.act as u32,
        oc_vec4: padded(s.out_c) / 4,
        res_off,
    };
    // Each invocation: 8 channels x 2 rows x 4 pixels.
    let k = (s.in_c * 9) as u64;
    let work = Workload::per_group(kernel, s.out_c.div_ceil(CHANNELS), s.h / 2 * s.w / 4)
        .with_cost(
            padded(s.out_c) as u64 * (s.h * s.w) as u64 * k,
            64 * k,
            bytes(conv, input, out, residual),
        );
    plan.push_ranges(ctx, label, work, &params, &bufs)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gpu::uniform::check_layout;

    #[test]
    fn params_match_the_shaders() -> std::result::Result<(), String> {
        check_layout::<Params>(Kernel::Conv { half: false })?;
        let vec4 =
            |k: &Kernel| matches!(k, Kernel::ConvVec4 { .. } | Kernel::ConvVec4Subgroup { .. });
        for kernel in Kernel::ALL.into_iter().filter(vec4) {
            check_layout::<Vec4Params>(kernel)?;
        }
        Ok(())
    }
}
