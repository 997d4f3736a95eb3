//! Correlation cost volume (shaders/corr.wgsl) and view-to-view copies (shaders/copy.wgsl).

use super::expect_shape;
use crate::error::{Error, Result};
use crate::gpu::{uniform, Context, GpuTensor, Kernel, Plan, Workload};

/// Largest displacement of the cost volume, in pixels along each axis.
pub const MAX_DISPLACEMENT: u32 = 4;
/// Channels of the cost volume: one per displacement, (2 x 4 + 1)^2.
pub const CHANNELS: u32 = (2 * MAX_DISPLACEMENT + 1) * (2 * MAX_DISPLACEMENT + 1);

uniform! {
    /// Parameters of the per-pixel kernels over two input views (corr.wgsl, warp.wgsl;
    /// shaders/plane_common.wgsl).
    pub(super) struct PlaneParams {
        c: u32,
        h: u32,
        w: u32,
        first_off: u32,
        second_off: u32,
        out_off: u32,
        scale: f32,
    }
}

impl PlaneParams {
    /// `c x h x w` views `first` and `second` into `out`; `scale` for warp.
    pub(super) fn new(first: &GpuTensor, second: &GpuTensor, out: &GpuTensor, scale: f32) -> Self {
        PlaneParams {
            c: first.c,
            h: first.h,
            w: first.w,
            first_off: first.off,
            second_off: second.off,
            out_off: out.off,
            scale,
        }
    }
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
    expect_shape(label, "output", out, CHANNELS, a.h, a.w)?;
    if a.c == 0 {
        return Err(Error::Invalid(format!(
            "{label}: correlation of zero channels"
        )));
    }
    let params = PlaneParams::new(a, b, out, 0.0);
    // One invocation per pixel and row of displacements.
    let rows = 2 * MAX_DISPLACEMENT + 1;
    let groups = [a.plane().div_ceil(Kernel::Corr.workgroup_size()), rows, 1];
    let (c, pixels) = (a.c as u64, a.plane() as u64);
    let work = Workload::new(Kernel::Corr, groups).with_cost(
        CHANNELS as u64 * c * pixels,
        9 * c,
        4 * (2 * c + CHANNELS as u64) * pixels,
    );
    plan.push(ctx, label, work, &params, &[&a.buf, &b.buf, &out.buf])
}

uniform! {
    struct CopyParams {
        n: u32,
        src_off: u32,
        dst_off: u32,
    }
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
    };
    let work = Workload::linear(Kernel::Copy, src.len()).with_cost(0, 0, 8 * src.len() as u64);
    plan.push(ctx, label, work, &params, &[&src.buf, &dst.buf])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gpu::uniform::check_layout;

    #[test]
    fn params_match_the_shaders() -> std::result::Result<(), String> {
        for kernel in [Kernel::Corr, Kernel::Warp] {
            check_layout::<PlaneParams>(kernel)?;
        }
        check_layout::<CopyParams>(Kernel::Copy)?;
        Ok(())
    }
}
