//! Correlation cost volume (shaders/corr.wgsl) and view-to-view copies (shaders/copy.wgsl).

use super::expect_shape;
use crate::error::{Error, Result};
use crate::gpu::{groups_1d, Context, GpuTensor, Kernel, Plan};
use crate::model::arch::CORR_CHANNELS;

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct CorrParams {
    c: u32,
    h: u32,
    w: u32,
    a_off: u32,
    b_off: u32,
    out_off: u32,
    _pad: [u32; 2],
}

/// out (81 x h x w) = LeakyReLU(corr(a, b) / C), displacements up to 4.
pub fn corr(
    ctx: &Context,
    plan: &mut Plan,
    label: &str,
    a: &GpuTensor,
    b: &GpuTensor,
    out: &GpuTensor,
) -> Result<()> {
    expect_shape(label, "second features", b, a.c, a.h, a.w)?;
    expect_shape(label, "output", out, CORR_CHANNELS as u32, a.h, a.w)?;
    if a.c == 0 {
        return Err(Error::Invalid(format!(
            "{label}: correlation of zero channels"
        )));
    }
    let params = CorrParams {
        c: a.c,
        h: a.h,
        w: a.w,
        a_off: a.off,
        b_off: b.off,
        out_off: out.off,
        _pad: [0; 2],
    };
    plan.push(
        &ctx.gpu,
        &ctx.pipelines,
        Kernel::Corr,
        label,
        bytemuck::bytes_of(&params),
        &[&a.buf, &b.buf, &out.buf],
        [a.plane().div_ceil(64), 9, 1],
    )
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct CopyParams {
    n: u32,
    src_off: u32,
    dst_off: u32,
    _pad: u32,
}

/// dst = src (same shape, different buffers).
pub fn copy(
    ctx: &Context,
    plan: &mut Plan,
    label: &str,
    src: &GpuTensor,
    dst: &GpuTensor,
) -> Result<()> {
    expect_shape(label, "destination", dst, src.c, src.h, src.w)?;
    let params = CopyParams {
        n: src.len(),
        src_off: src.off,
        dst_off: dst.off,
        _pad: 0,
    };
    plan.push(
        &ctx.gpu,
        &ctx.pipelines,
        Kernel::Copy,
        label,
        bytemuck::bytes_of(&params),
        &[&src.buf, &dst.buf],
        groups_1d(src.len()),
    )
}
