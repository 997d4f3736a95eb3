//! Winograd F(2x2, 3x3) convolution (shaders/winograd_*.wgsl): 16 multiplies per 2x2 output
//! tile and input channel instead of 36. [`super::select`] says where it runs.
//!
//! Three stages: [`transform_input`] turns activations into transformed tiles V (a
//! [`TileTensor`]), [`record`] multiplies them with the transformed weights U of a layer
//! (computed at load by [`transform_weights`]) into products M, and turns M into output pixels.
//! A [`super::SharedInput`] transforms each new channel once, since several convolutions read it.
//!
//! Layouts: U[pos][ic][oc padded to 16], V[pos][channel][tile], M[pos][oc padded to 16][tile],
//! pos = 4 row + column of the 4x4 transform, tiles padded to 64 per channel (8 when fewer).
//! V is split by position into slabs, and a dispatch binds as many slabs as one binding holds.

use std::sync::Arc;

use super::workspace::{Workspace, WorkspaceSize};
use super::{Conv, ConvSpec, InputKind};
use crate::error::{Error, Result};
use crate::gpu::{uniform, Context, DeviceProfile, GpuTensor, Kernel, Plan, Workload};
use crate::ops::expect_shape;
use crate::weights::Tensor;

/// Positions of the 4x4 transform.
const POSITIONS: u32 = 16;

/// Output channels padded to the product kernel's 16 per invocation.
pub(super) fn padded(out_c: u32) -> u32 {
    out_c.div_ceil(16) * 16
}

/// U = G g G^T of every (output, input) channel pair of a PyTorch (out, in, 3, 3) weight,
/// laid out [pos][ic][oc padded to 16], computed in f64 (exactly, but for weights more than
/// 2^25 apart within a kernel: G's entries are 0, 1 and halves). Output channels innermost, so
/// that the 16 positions are written as 16 sequential runs.
pub(super) fn transform_weights(weight: &Tensor) -> Vec<f32> {
    /// G x for G = [1 0 0; 1/2 1/2 1/2; 1/2 -1/2 1/2; 0 0 1].
    fn g_times(x: [f64; 3]) -> [f64; 4] {
        [
            x[0],
            0.5 * (x[0] + x[1] + x[2]),
            0.5 * (x[0] - x[1] + x[2]),
            x[2],
        ]
    }
    let [out_c, in_c, ..] = weight.shape[..] else {
        unreachable!("checked by Conv::with_algorithm")
    };
    let ocp = padded(out_c as u32) as usize;
    let mut u = vec![0f32; POSITIONS as usize * in_c * ocp];
    for i in 0..in_c {
        for o in 0..out_c {
            let g = &weight.data[(o * in_c + i) * 9..][..9];
            // G g, one column of g at a time: gg[b][r].
            let gg = [0, 1, 2].map(|b| g_times([0, 1, 2].map(|a| g[a * 3 + b] as f64)));
            for r in 0..4 {
                // Row r of (G g) G^T = G applied to row r of G g.
                let row = g_times([0, 1, 2].map(|b| gg[b][r]));
                for (c, v) in row.into_iter().enumerate() {
                    u[((r * 4 + c) * in_c + i) * ocp + o] = v as f32;
                }
            }
        }
    }
    u
}

/// Tiles along a dimension of `n` pixels: tile i covers pixels s and s + dil with
/// s = (i / dil) 2 dil + i % dil.
fn tiles_along(n: u32, dil: u32) -> u32 {
    dil * n.div_ceil(2 * dil)
}

/// Tiles of an `h x w` image at dilation `dil`, padded: (padded count, tiles per row). Counts
/// from 64 on pad to a multiple of 64, smaller ones to a multiple of 8: groups of 8 position
/// slabs then start at multiples of 256 bytes, as binding offsets must.
fn tiles(h: u32, w: u32, dil: u32) -> (u32, u32) {
    let x = tiles_along(w, dil);
    let n = tiles_along(h, dil) * x;
    let unit = if n >= 64 { 64 } else { 8 };
    (n.div_ceil(unit) * unit, x)
}

/// Values of the transformed tiles of a `c x h x w` input at dilation `dil`.
pub(super) fn tile_values(c: u32, h: u32, w: u32, dil: u32) -> u64 {
    POSITIONS as u64 * c as u64 * tiles(h, w, dil).0 as u64
}

/// Values of the products of a convolution to `out_c` channels at `h x w`, dilation `dil`.
fn product_values(out_c: u32, h: u32, w: u32, dil: u32) -> u64 {
    POSITIONS as u64 * padded(out_c) as u64 * tiles(h, w, dil).0 as u64
}

/// The workspace of a Winograd layer: its products, and for an activation input the tiles.
pub(super) fn workspace(spec: &ConvSpec) -> WorkspaceSize {
    let (c, h, w, dil) = (spec.in_c, spec.h, spec.w, spec.dil);
    WorkspaceSize {
        tiles: match spec.input {
            InputKind::Activation => tile_values(c, h, w, dil),
            InputKind::Shared => 0,
        },
        products: product_values(spec.out_c, h, w, dil),
        partials: 0,
    }
}

/// Whether a position's tiles (of the input's own channels; a shared input checks its own) and
/// the products fit in one storage binding.
pub(super) fn fits(spec: &ConvSpec, profile: &DeviceProfile) -> bool {
    let (h, w, dil) = (spec.h, spec.w, spec.dil);
    let slab = 4 * tile_values(spec.in_c, h, w, dil) / POSITIONS as u64;
    slab <= profile.max_storage_binding
        && 4 * product_values(spec.out_c, h, w, dil) <= profile.max_storage_binding
}

impl Workspace {
    /// The transformed tiles of a `c x h x w` activation at dilation `dil`, over the start of
    /// the workspace (what was there before is overwritten by the next transform).
    pub fn tiles(&self, c: u32, h: u32, w: u32, dil: u32) -> Result<TileTensor> {
        let need = tile_values(c, h, w, dil);
        if need > self.tile_len {
            return Err(Error::Invalid(format!(
                "Winograd tiles of {c}x{h}x{w} at dilation {dil} need {need} values, the workspace holds {}",
                self.tile_len
            )));
        }
        Ok(TileTensor {
            buf: self.tiles.clone(),
            max_binding: self.max_binding,
            align: self.align,
            c_total: c,
            off: 0,
            c,
            h,
            w,
            dil,
        })
    }
}

/// Transformed input tiles V of channels `off..off + c` of a `c_total`-channel activation.
#[derive(Clone, Debug)]
pub struct TileTensor {
    buf: Arc<wgpu::Buffer>,
    /// Bytes one dispatch binds at most (the adapter's storage binding limit).
    max_binding: u64,
    /// The adapter's storage binding offset alignment.
    align: u64,
    c_total: u32,
    pub(crate) off: u32,
    pub(crate) c: u32,
    pub(crate) h: u32,
    pub(crate) w: u32,
    pub(crate) dil: u32,
}

impl TileTensor {
    /// Channels `start..start + count` of this view.
    pub fn channels(&self, start: u32, count: u32) -> Self {
        assert!(
            start + count <= self.c,
            "channel view {start}+{count} beyond {} channels",
            self.c
        );
        TileTensor {
            off: self.off + start,
            c: count,
            ..self.clone()
        }
    }

    /// Bytes of one position's slab.
    pub fn slab_bytes(&self) -> u64 {
        4 * self.c_total as u64 * tiles(self.h, self.w, self.dil).0 as u64
    }

    /// Groups of at most `most` positions, one binding each: (first position, positions,
    /// byte range).
    fn groups(&self, label: &str, most: u32) -> Result<Vec<(u32, u32, wgpu::BufferBinding<'_>)>> {
        let slab = self.slab_bytes();
        let max = self.max_binding;
        if slab > max {
            return Err(Error::Gpu(format!(
                "{label}: a position of the Winograd tiles needs {slab} bytes, over the adapter's {max}-byte storage binding limit"
            )));
        }
        let mut n = most;
        while n as u64 * slab > max {
            n /= 2;
        }
        if n < POSITIONS && !(n as u64 * slab).is_multiple_of(self.align) {
            return Err(Error::Gpu(format!(
                "{label}: groups of {n} Winograd tile slabs of {slab} bytes do not start at the adapter's {}-byte binding alignment",
                self.align
            )));
        }
        Ok((0..POSITIONS / n)
            .map(|g| {
                let pos0 = g * n;
                let binding = wgpu::BufferBinding {
                    buffer: &self.buf,
                    offset: pos0 as u64 * slab,
                    size: wgpu::BufferSize::new(n as u64 * slab),
                };
                (pos0, n, binding)
            })
            .collect())
    }
}

uniform! {
    struct InputParams {
        c: u32,
        h: u32,
        w: u32,
        src_off: u32,
        v_c: u32,
        v_off: u32,
        t_pad: u32,
        tiles_x: u32,
        dil: u32,
        pos0: u32,
        pos_n: u32,
    }
}

/// V = transformed tiles of `src` (same channels, size) into `dst`.
pub(super) fn transform_input(
    ctx: &Context,
    plan: &mut Plan,
    label: &str,
    src: &GpuTensor,
    dst: &TileTensor,
) -> Result<()> {
    expect_shape(label, "input", src, dst.c, dst.h, dst.w)?;
    let (t_pad, tiles_x) = tiles(dst.h, dst.w, dst.dil);
    // Two groups of at most 8 positions per dispatch: all 16 positions at once unless
    // 8 positions are more than one binding holds.
    let groups = dst.groups(label, POSITIONS / 2)?;
    for pair in groups.chunks_exact(2) {
        let ((pos0, pos_n, a), (_, _, b)) = (&pair[0], &pair[1]);
        let params = InputParams {
            c: dst.c,
            h: dst.h,
            w: dst.w,
            src_off: src.off,
            v_c: dst.c_total,
            v_off: dst.off,
            t_pad,
            tiles_x,
            dil: dst.dil,
            pos0: *pos0,
            pos_n: *pos_n,
        };
        let values = (dst.c * t_pad) as u64 * *pos_n as u64 * 2;
        let work = Workload::linear(Kernel::WinogradInput, dst.c * t_pad / 4).with_cost(
            0,
            0,
            4 * (src.len() as u64 + values),
        );
        let bindings = [src.buf.as_entire_buffer_binding(), a.clone(), b.clone()];
        plan.push_ranges(ctx, label, work, &params, &bindings)?;
    }
    Ok(())
}

uniform! {
    struct GemmParams {
        in_c: u32,
        v_c: u32,
        v_off: u32,
        tile_vec4s: u32,
        oc_pad: u32,
        pos0: u32,
    }
}

uniform! {
    struct OutputParams {
        out_c: u32,
        h: u32,
        w: u32,
        out_off: u32,
        oc_pad: u32,
        t_pad: u32,
        tiles_x: u32,
        dil: u32,
        act: u32,
        res_off: u32,
    }
}

/// Invocations per workgroup of the product for `vec4s` vec4s of tiles: 64, or for fewer the
/// power of two that covers them (at least 8, a subgroup on lavapipe). Every lane of a workgroup
/// takes part in the broadcasts (subgroup-uniform control flow), so the lanes past the last
/// tile cost as much as the others: the small levels would compute mostly padding.
fn product_workgroup(vec4s: u32) -> u32 {
    vec4s.next_power_of_two().clamp(8, 64)
}

/// out = act(conv(input) + bias [+ residual]) from the transformed tiles of the input, with the
/// products in `ws`.
#[allow(clippy::too_many_arguments)]
pub(super) fn record(
    ctx: &Context,
    plan: &mut Plan,
    label: &str,
    conv: &Conv,
    input: &TileTensor,
    ws: &Workspace,
    out: &GpuTensor,
    residual: Option<&GpuTensor>,
) -> Result<()> {
    let s = &conv.spec;
    if input.c != s.in_c || input.dil != s.dil {
        return Err(Error::Invalid(format!(
            "{label}: tiles of {} channels at dilation {}, the layer takes {} at dilation {}",
            input.c, input.dil, s.in_c, s.dil
        )));
    }
    let (h, w) = (input.h, input.w);
    let need = product_values(s.out_c, h, w, s.dil);
    if need > ws.product_len {
        return Err(Error::Invalid(format!(
            "{label}: the products need {need} values, the workspace holds {}",
            ws.product_len
        )));
    }
    let (t_pad, tiles_x) = tiles(h, w, s.dil);
    let oc_pad = padded(s.out_c);
    let channels = if s.out_c > 8 { 16 } else { 8 };
    let kernel = Kernel::WinogradGemm {
        half: conv.half,
        channels,
        workgroup: product_workgroup(t_pad / 4),
    };
    let channel_groups = if channels == 16 { oc_pad / 16 } else { 1 };
    for (pos0, pos_n, binding) in input.groups(label, POSITIONS)? {
        let params = GemmParams {
            in_c: s.in_c,
            v_c: input.c_total,
            v_off: input.off,
            tile_vec4s: t_pad / 4,
            oc_pad,
            pos0,
        };
        let groups = [
            channel_groups,
            (t_pad / 4).div_ceil(kernel.workgroup_size()),
            pos_n,
        ];
        let bindings = [
            binding,
            conv.weights.as_entire_buffer_binding(),
            ws.products.as_entire_buffer_binding(),
        ];
        // Each invocation: `channels` output channels x 4 tiles.
        let (in_c, t) = (s.in_c as u64, t_pad as u64);
        let work = Workload::new(kernel, groups).with_cost(
            (oc_pad * t_pad * pos_n) as u64 * in_c,
            4 * channels as u64 * in_c,
            4 * pos_n as u64 * (in_c * t + oc_pad as u64 * (in_c + t)),
        );
        plan.push_ranges(ctx, label, work, &params, &bindings)?;
    }
    let params = OutputParams {
        out_c: s.out_c,
        h,
        w,
        out_off: out.off,
        oc_pad,
        t_pad,
        tiles_x,
        dil: s.dil,
        act: s.act as u32,
        res_off: residual.map_or(u32::MAX, |r| r.off),
    };
    let res = residual.map_or(&ctx.gpu.absent, |r| &r.buf);
    let out_values = (s.out_c * h * w) as u64;
    let res_values = residual.map_or(0, |_| out_values);
    let work = Workload::linear(Kernel::WinogradOutput, s.out_c * t_pad).with_cost(
        0,
        0,
        4 * (POSITIONS as u64 * (s.out_c * t_pad) as u64 + out_values + res_values),
    );
    let bufs = [&*ws.products, &*conv.bias, res, &*out.buf];
    plan.push(ctx, format!("{label}.out"), work, &params, &bufs)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gpu::uniform::check_layout;

    #[test]
    fn params_match_the_shaders() -> std::result::Result<(), String> {
        check_layout::<InputParams>(Kernel::WinogradInput)?;
        let gemm = Kernel::WinogradGemm {
            half: false,
            channels: 16,
            workgroup: 64,
        };
        check_layout::<GemmParams>(gemm)?;
        check_layout::<OutputParams>(Kernel::WinogradOutput)?;
        Ok(())
    }
}
