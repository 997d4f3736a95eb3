//! Backward warp with validity mask (shaders/warp.wgsl).

use super::expect_shape;
use crate::error::Result;
use crate::gpu::{Context, GpuTensor, Kernel, Plan};

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Params {
    c: u32,
    h: u32,
    w: u32,
    src_off: u32,
    flow_off: u32,
    out_off: u32,
    scale: f32,
    _pad: u32,
}

/// out = warp(src, scale * flow); `flow` is 2 x h x w in pixels (channel 0 = x).
pub fn warp(
    ctx: &Context,
    plan: &mut Plan,
    label: &str,
    src: &GpuTensor,
    flow: &GpuTensor,
    scale: f32,
    out: &GpuTensor,
) -> Result<()> {
    expect_shape(label, "flow", flow, 2, src.h, src.w)?;
    expect_shape(label, "output", out, src.c, src.h, src.w)?;
    let params = Params {
        c: src.c,
        h: src.h,
        w: src.w,
        src_off: src.off,
        flow_off: flow.off,
        out_off: out.off,
        scale,
        _pad: 0,
    };
    plan.push(
        &ctx.gpu,
        &ctx.pipelines,
        Kernel::Warp,
        label,
        bytemuck::bytes_of(&params),
        &[&src.buf, &flow.buf, &out.buf],
        [src.plane().div_ceil(64), 1, 1],
    )
}
