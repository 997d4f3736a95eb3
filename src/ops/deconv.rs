//! Transposed convolution 4x4, stride 2, padding 1 (shaders/deconv.wgsl, deconv_sg.wgsl).

use std::sync::Arc;

use super::expect_shape;
use crate::error::{Error, Result};
use crate::gpu::{constant_buffer, groups_1d, Context, GpuTensor, Kernel, Plan};
use crate::weights::Tensor;

/// A ConvTranspose2d(k=4, s=2, p=1) layer; weights stay in PyTorch (in, out, 4, 4) layout.
pub struct DeconvWeights {
    w: Arc<wgpu::Buffer>,
    b: Arc<wgpu::Buffer>,
    /// Whether it runs deconv_sg.wgsl ([`crate::gpu::Gpu::subgroup_kernels`] when built).
    pub subgroup: bool,
    pub in_c: u32,
    pub out_c: u32,
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Params {
    in_c: u32,
    in_h: u32,
    in_w: u32,
    in_off: u32,
    out_c: u32,
    out_off: u32,
    _pad: [u32; 2],
}

impl DeconvWeights {
    pub fn new(ctx: &Context, name: &str, weight: &Tensor, bias: &Tensor) -> Result<Self> {
        let [in_c, out_c, 4, 4] = weight.shape[..] else {
            return Err(Error::Invalid(format!(
                "{name}: deconv weight shape {:?} is not (in, out, 4, 4)",
                weight.shape
            )));
        };
        if bias.shape != [out_c] {
            return Err(Error::Invalid(format!(
                "{name}: bias shape {:?}, expected [{out_c}]",
                bias.shape
            )));
        }
        Ok(DeconvWeights {
            w: constant_buffer(&ctx.gpu, name, &weight.data),
            b: constant_buffer(&ctx.gpu, name, &bias.data),
            subgroup: ctx.gpu.subgroup_kernels,
            in_c: in_c as u32,
            out_c: out_c as u32,
        })
    }
}

/// out (out_c x 2h x 2w) = deconv(input (in_c x h x w)).
pub fn deconv(
    ctx: &Context,
    plan: &mut Plan,
    label: &str,
    dw: &DeconvWeights,
    input: &GpuTensor,
    out: &GpuTensor,
) -> Result<()> {
    expect_shape(label, "input", input, dw.in_c, input.h, input.w)?;
    expect_shape(label, "output", out, dw.out_c, 2 * input.h, 2 * input.w)?;
    let params = Params {
        in_c: dw.in_c,
        in_h: input.h,
        in_w: input.w,
        in_off: input.off,
        out_c: dw.out_c,
        out_off: out.off,
        _pad: [0; 2],
    };
    let pairs = dw.out_c.div_ceil(2);
    let pixels = input.h * input.w;
    let (kernel, groups) = match dw.subgroup {
        true => (Kernel::DeconvSubgroup, [pairs, pixels.div_ceil(64), 1]),
        false => (Kernel::Deconv, groups_1d(pairs * pixels)),
    };
    plan.push(
        &ctx.gpu,
        &ctx.pipelines,
        kernel,
        label,
        bytemuck::bytes_of(&params),
        &[&input.buf, &dw.w, &dw.b, &out.buf],
        groups,
    )
}
