//! Implicit-GEMM convolution for GPUs (conv_gemm.wgsl, conv_narrow.wgsl for layers of a few
//! channels, and conv_reduce.wgsl after a split-K product): the tile is chosen from the output
//! channels, the split from how many workgroups the layer gives (see [`choose`]). Weights are laid out as for the direct kernels,
//! `[ic][ky][kx][oc padded to 8]`, i.e. K x output channels.

use super::workspace::{Workspace, WorkspaceSize};
use super::{direct, Conv, ConvAlgorithm, ConvSpec};
use crate::error::{Error, Result};
use crate::gpu::{uniform, Context, DeviceProfile, GemmTile, GpuTensor, Kernel, Plan, Workload};

/// 64 output channels x 64 pixels, 4 x 4 per invocation (256 invocations).
pub const WIDE: GemmTile = GemmTile {
    bm: 64,
    bn: 64,
    bk: 16,
    tm: 4,
    tn: 4,
};
/// 32 channels x 128 pixels, 4 x 4 per invocation (256).
pub const HALF_WIDE: GemmTile = GemmTile {
    bm: 32,
    bn: 128,
    bk: 16,
    tm: 4,
    tn: 4,
};
/// 16 channels x 128 pixels, 2 x 4 per invocation (256).
pub const MEDIUM: GemmTile = GemmTile {
    bm: 16,
    bn: 128,
    bk: 16,
    tm: 2,
    tn: 4,
};
/// 4 channels x 256 pixels, 4 x 4 per invocation (64), for layers of at most 4 channels
/// (predict_flow, dc_conv7): not staged (conv_narrow.wgsl). Staged through workgroup memory
/// (conv_gemm.wgsl, K steps of 8) each patch element fed 4 FMAs, and a K step cost 5.4
/// instructions per FMA on RADV navi31.
pub const NARROW: GemmTile = GemmTile {
    bm: 4,
    bn: 512,
    bk: 1,
    tm: 4,
    tn: 8,
};

/// Workgroups that keep a large GPU busy: 2 per multiprocessor of a 132-SM H100. Layers that
/// give fewer split their reduction until they reach it.
const TARGET_WORKGROUPS: u32 = 264;
/// The least reduction a split keeps (8 K-steps), so that splitting never costs more in partial
/// sums than it saves.
const MIN_K_PER_SPLIT: u32 = 128;

/// The tiles, widest first.
pub const TILES: [GemmTile; 4] = [WIDE, HALF_WIDE, MEDIUM, NARROW];

/// The GEMM algorithm for `spec` on `profile`: of the tiles the adapter's workgroup limits
/// allow, the unstaged one where it holds all the layer's channels; else the widest staged
/// tile whose channel padding wastes at most an eighth of the work (else the narrowest staged);
/// and the number of K ranges the reduction is split into. None where no tile fits.
pub fn choose(spec: &ConvSpec, profile: &DeviceProfile) -> Option<ConvAlgorithm> {
    let padded = |t: &GemmTile| spec.out_c.div_ceil(t.bm) * t.bm;
    let fitting = || TILES.into_iter().filter(|t| t.fits(profile));
    let staged = || fitting().filter(|t| t.staged());
    let tile = fitting()
        .find(|t| !t.staged() && spec.out_c <= t.bm)
        .or_else(|| staged().find(|t| 8 * padded(t) <= 9 * spec.out_c))
        .or_else(|| staged().next_back())?;
    Some(choose_with(spec, tile))
}

/// The GEMM algorithm for `spec` with `tile`, split as [`choose`] splits.
pub fn choose_with(spec: &ConvSpec, tile: GemmTile) -> ConvAlgorithm {
    let (oh, ow) = spec.out_size().unwrap_or((1, 1));
    let groups = spec.out_c.div_ceil(tile.bm) * (oh * ow).div_ceil(tile.bn);
    let k = k_total(spec);
    let wanted = TARGET_WORKGROUPS.div_ceil(groups.max(1));
    let splits = wanted.min((k / MIN_K_PER_SPLIT).max(1));
    // Ranges of whole K-steps, none empty.
    let splits = k.div_ceil(k_split(k, splits, granule(spec, tile)));
    ConvAlgorithm::Gemm { tile, splits }
}

/// The cooperative-matrix tile of `size` x `size` matrices (conv_matrix.wgsl): 4 x 4 of them
/// per subgroup, K steps of 16.
pub const fn matrix_tile(size: u32) -> GemmTile {
    GemmTile {
        bm: 4 * size,
        bn: 4 * size,
        bk: 16,
        tm: size,
        tn: size,
    }
}

/// Bytes of workgroup memory of a matrix tile: the f16 weight and patch tiles and the f32 sums.
pub const fn matrix_workgroup_bytes(tile: GemmTile) -> u32 {
    2 * tile.bk * (tile.bm + tile.bn) + 4 * tile.bm * tile.bn
}

/// The cooperative-matrix algorithm for `spec` on `profile` (where it has matrices, and a
/// subgroup size to make its workgroup of), split as [`choose`] splits.
pub fn choose_matrix(spec: &ConvSpec, profile: &DeviceProfile) -> Option<ConvAlgorithm> {
    let tile = matrix_tile(profile.matrix_size?);
    let ConvAlgorithm::Gemm { splits, .. } = choose_with(spec, tile) else {
        unreachable!("choose_with makes a GEMM")
    };
    let algorithm = ConvAlgorithm::MatrixGemm { tile, splits };
    algorithm.supports(spec, profile).then_some(algorithm)
}

/// Whether a matrix tile runs on `profile`: its matrices, a workgroup of one subgroup, its
/// workgroup memory, and `splits` as for [`supports`].
pub(super) fn supports_matrix(
    spec: &ConvSpec,
    tile: GemmTile,
    splits: u32,
    profile: &DeviceProfile,
) -> bool {
    profile.matrix_size == Some(tile.tm)
        && profile
            .subgroup_sizes
            .is_some_and(|(_, lanes)| lanes <= profile.max_workgroup_invocations)
        && matrix_workgroup_bytes(tile) <= profile.max_workgroup_storage
        && splits_fit(spec, tile, splits, profile)
}

/// Whether `splits` K ranges of whole steps ([`granule`]) are all non-empty (the kernel tells a
/// split product by its K range) and their partial sums fit one binding.
pub(super) fn supports(
    spec: &ConvSpec,
    tile: GemmTile,
    splits: u32,
    profile: &DeviceProfile,
) -> bool {
    tile.fits(profile) && splits_fit(spec, tile, splits, profile)
}

fn splits_fit(spec: &ConvSpec, tile: GemmTile, splits: u32, profile: &DeviceProfile) -> bool {
    let k = k_total(spec);
    let (oh, ow) = spec.out_size().unwrap_or((0, 0));
    let partials = 4 * splits as u64 * spec.out_c as u64 * (oh * ow) as u64;
    splits >= 1
        && tile.bm.is_multiple_of(tile.tm)
        && tile.bn.is_multiple_of(tile.tn)
        && k.div_ceil(k_split(k, splits, granule(spec, tile))) == splits
        && (splits == 1 || partials <= profile.max_storage_binding)
}

fn k_total(spec: &ConvSpec) -> u32 {
    spec.in_c * spec.k * spec.k
}

/// What a K range is a whole number of: the tile's K step, or for an unstaged tile (split by
/// input channels) a channel's taps.
fn granule(spec: &ConvSpec, tile: GemmTile) -> u32 {
    match tile.staged() {
        true => tile.bk,
        false => spec.k * spec.k,
    }
}

/// K per split: `k` in `splits` ranges of whole `granule`s.
fn k_split(k: u32, splits: u32, granule: u32) -> u32 {
    k.div_ceil(splits.max(1)).div_ceil(granule) * granule
}

/// The partial sums of a split layer.
pub(super) fn workspace(spec: &ConvSpec, splits: u32) -> WorkspaceSize {
    let (oh, ow) = spec.out_size().unwrap_or((0, 0));
    WorkspaceSize {
        partials: if splits > 1 {
            splits as u64 * spec.out_c as u64 * (oh * ow) as u64
        } else {
            0
        },
        ..WorkspaceSize::default()
    }
}

uniform! {
    struct GemmParams {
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
        oc_pad: u32,
        res_off: u32,
        k_split: u32,
    }
}

uniform! {
    struct ReduceParams {
        out_c: u32,
        pixels: u32,
        out_off: u32,
        res_off: u32,
        splits: u32,
        act: u32,
    }
}

/// out = act(conv(input) + bias [+ residual]): one GEMM dispatch, or a split one into the
/// workspace's partial sums and the reduction.
#[allow(clippy::too_many_arguments)]
pub(super) fn record(
    ctx: &Context,
    plan: &mut Plan,
    label: &str,
    conv: &Conv,
    input: &GpuTensor,
    ws: &Workspace,
    out: &GpuTensor,
    residual: Option<&GpuTensor>,
) -> Result<()> {
    let (tile, splits, kernel) = match conv.algorithm {
        ConvAlgorithm::Gemm { tile, splits } => (
            tile,
            splits,
            Kernel::ConvGemm {
                tile,
                half: conv.half,
            },
        ),
        ConvAlgorithm::MatrixGemm { tile, splits } => {
            let (_, lanes) = ctx.profile().subgroup_sizes.unwrap_or((32, 32));
            let workgroup = lanes;
            (tile, splits, Kernel::ConvMatrix { tile, workgroup })
        }
        _ => unreachable!("Conv::record matches the algorithm"),
    };
    let s = &conv.spec;
    let (oh, ow) = conv.out_size();
    let (k, pixels) = (k_total(s), oh * ow);
    let k_split = k_split(k, splits, granule(s, tile));
    let split = splits > 1;
    // Each view bound as its own bytes, with its element offset there.
    let gpu = &ctx.gpu;
    let (in_binding, in_off) = input.binding(gpu);
    let (out_binding, out_off) = out.binding(gpu);
    let (res_binding, res_off) = residual
        .map_or((gpu.absent.as_entire_buffer_binding(), u32::MAX), |r| {
            r.binding(gpu)
        });
    let need = workspace(s, splits).partials;
    if need > ws.partial_len {
        return Err(Error::Invalid(format!(
            "{label}: the partial sums need {need} values, the workspace holds {}",
            ws.partial_len
        )));
    }
    let params = GemmParams {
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
        oc_pad: direct::padded(s.out_c),
        res_off,
        k_split,
    };
    let (gm, gn) = (s.out_c.div_ceil(tile.bm), pixels.div_ceil(tile.bn));
    let weight_bytes = (k * direct::padded(s.out_c)) as u64 * if conv.half { 2 } else { 4 };
    let (in_bytes, out_bytes) = (4 * input.len() as u64, 4 * (s.out_c * pixels) as u64);
    let res_bytes = if residual.is_some() { out_bytes } else { 0 };
    let work = Workload::new(kernel, [gm, gn, splits]).with_cost(
        (gm * tile.bm) as u64 * (gn * tile.bn) as u64 * (splits * k_split) as u64,
        // The longest chain: an invocation's TM x TN outputs, or a subgroup's matrices on one
        // tensor core, which does 512 f16 multiply-adds a cycle on an H100.
        match kernel.uses_matrices() {
            true => (k_split * tile.bm * tile.bn).div_ceil(512),
            false => k_split * tile.tm * tile.tn,
        } as u64,
        in_bytes + weight_bytes + splits as u64 * out_bytes + if split { 0 } else { res_bytes },
    );
    let target = match split {
        true => ws.partials.as_entire_buffer_binding(),
        false => out_binding.clone(),
    };
    let (weights, bias) = (
        conv.weights.as_entire_buffer_binding(),
        conv.bias.as_entire_buffer_binding(),
    );
    let bufs = [
        in_binding,
        weights,
        bias.clone(),
        res_binding.clone(),
        target,
    ];
    plan.push_ranges(ctx, label, work, &params, &bufs)?;
    if !split {
        return Ok(());
    }
    let params = ReduceParams {
        out_c: s.out_c,
        pixels,
        out_off,
        res_off,
        splits,
        act: s.act as u32,
    };
    let work = Workload::linear(Kernel::ConvReduce, s.out_c * pixels).with_cost(
        0,
        splits as u64,
        (splits as u64 + 1) * out_bytes + res_bytes,
    );
    let bufs = [
        ws.partials.as_entire_buffer_binding(),
        bias,
        res_binding,
        out_binding,
    ];
    plan.push_ranges(ctx, format!("{label}.reduce"), work, &params, &bufs)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gpu::uniform::check_layout;

    #[test]
    fn params_match_the_shaders() -> std::result::Result<(), String> {
        for tile in TILES {
            check_layout::<GemmParams>(Kernel::ConvGemm { tile, half: false })?;
        }
        check_layout::<ReduceParams>(Kernel::ConvReduce)?;
        Ok(())
    }
}
