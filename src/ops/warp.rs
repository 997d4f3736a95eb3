//! Backward warp with validity mask (shaders/warp.wgsl).

use super::corr::PlaneParams;
use super::expect_shape;
use crate::error::Result;
use crate::gpu::{Context, GpuTensor, Kernel, Plan, Workload};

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
    let params = PlaneParams::new(src, flow, out, scale);
    let groups = [src.plane().div_ceil(Kernel::Warp.workgroup_size()), 1, 1];
    // Each invocation: one pixel, 4 corners of every channel.
    let (c, pixels) = (src.c as u64, src.plane() as u64);
    let work = Workload::new(Kernel::Warp, groups).with_cost(
        4 * c * pixels,
        4 * c,
        4 * (2 * c + 2) * pixels,
    );
    plan.push(ctx, label, work, &params, &[&src.buf, &flow.buf, &out.buf])
}
