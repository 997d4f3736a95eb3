// Convolution for layers of a few output channels (predict_flow and dc_conv7 have 2), for GPUs:
// the GEMM tile of one invocation column (BM = TM; gpu::GemmTile::staged is false). Every
// invocation computes all BM (4) channels of the workgroup's tile for TN pixels, so no operand is
// shared between invocations and nothing goes through workgroup memory: conv_gemm.wgsl would
// stage each patch element for only BM FMAs. The weights of a step are the same for the whole
// workgroup (uniform loads: scalar registers on AMD); the input is read straight from memory,
// neighbouring invocations at neighbouring pixels. The loops run over taps, then input
// channels: a tap's bounds and offsets are worked out once per pixel, so the channel loop is,
// per pixel, one load, one select and BM FMAs (tests/compiler_verdict.rs counts it on RADV).
//
// Split-K as in conv_gemm.wgsl, by ranges of whole input channels: grid z is the range, of
// p.k_split / taps channels (ops::conv::gemm makes k_split a multiple of the taps for this
// tile); a partial range writes its sums to the workspace for conv_reduce.wgsl. BM, BN, TN are
// constants prepended per tile (gpu::Kernel::ConvGemm), then epilogue.wgsl and
// conv_gemm_common.wgsl.

override WG: u32 = 64u;  // BN / TN invocations per workgroup
override HALF: bool = false;  // weights as f16 pairs of output channels in each u32

const_assert BM == 4u && TM == BM;  // one group of 4 weights per step, every channel per invocation

// [K][oc_pad] as f32 bits, or f16 pairs, in pairs of u32: a BM = 4 channel group of a row is
// one element of f16 weights and two of f32, so that a step loads its weights at once.
@group(0) @binding(2) var<storage, read> wts: array<vec2<u32>>;

// The weights of channels 4 g .. 4 g + 3 of a row, g = (row oc_pad + channel) / 4.
fn weights4(g: u32) -> vec4<f32> {
    if (HALF) {
        let w = wts[g];
        return vec4(unpack2x16float(w.x), unpack2x16float(w.y));
    }
    return bitcast<vec4<f32>>(vec4(wts[2u * g], wts[2u * g + 1u]));
}

/// A pixel's y outside every image: the bounds test of its taps fails.
const NO_PIXEL: i32 = -0x40000000;

@compute @workgroup_size(WG)
fn main(@builtin(local_invocation_index) lid: u32, @builtin(workgroup_id) wid: vec3<u32>) {
    let taps = p.ksize * p.ksize;
    let pixels = p.out_h * p.out_w;
    let plane = p.in_h * p.in_w;
    let m0 = wid.x * BM;
    let c_begin = wid.z * (p.k_split / taps);
    let c_end = min(c_begin + p.k_split / taps, p.in_c);
    // This invocation's pixels n0 + j WG + lid: the input position of their tap (0, 0).
    let n0 = wid.y * BN + lid;
    var pix_y: array<i32, TN>;
    var pix_x: array<i32, TN>;
    for (var j = 0u; j < TN; j++) {
        let n = n0 + j * WG;
        let oy = n / p.out_w;
        pix_y[j] = select(NO_PIXEL, i32(oy * p.stride) - i32(p.pad), n < pixels);
        pix_x[j] = i32((n - oy * p.out_w) * p.stride) - i32(p.pad);
    }
    var acc: array<array<f32, TN>, BM>;
    for (var tap = 0u; tap < taps; tap++) {
        let dy = i32(tap / p.ksize * p.dil);
        let dx = i32(tap % p.ksize * p.dil);
        // Each pixel's element of this tap within a channel plane. Outside the image the load
        // reads the plane's first element, and zero is kept.
        var at: array<u32, TN>;
        var inside: array<bool, TN>;
        for (var j = 0u; j < TN; j++) {
            let iy = pix_y[j] + dy;
            let ix = pix_x[j] + dx;
            inside[j] = u32(iy) < p.in_h && u32(ix) < p.in_w;
            at[j] = select(0u, u32(iy) * p.in_w + u32(ix), inside[j]);
        }
        var channel = p.in_off + c_begin * plane;
        // The weights' group of row (channel, ky, kx) of K; rows are padded to 8 channels, so
        // all of m0 .. m0 + 3 are in range.
        var g = ((c_begin * taps + tap) * p.oc_pad + m0) / 4u;
        let g_step = taps * p.oc_pad / 4u;
        for (var c = c_begin; c < c_end; c++) {
            let w = weights4(g);
            for (var j = 0u; j < TN; j++) {
                let v = select(0.0, src[channel + at[j]], inside[j]);
                for (var i = 0u; i < BM; i++) {
                    acc[i][j] = fma(w[i], v, acc[i][j]);
                }
            }
            channel += plane;
            g += g_step;
        }
    }
    for (var i = 0u; i < BM; i++) {
        let oc = m0 + i;
        for (var j = 0u; j < TN; j++) {
            let n = n0 + j * WG;
            if (oc < p.out_c && n < pixels) {
                store_output(wid.z, oc, n, acc[i][j]);
            }
        }
    }
}
