// Convolution as an implicit GEMM, for GPUs (the gpu kernel set): the output is an
// out_c x (out_h out_w) matrix, the product of the weights (out_c x K, K = in_c k k) and the
// input patches (K x pixels, im2col built on the fly while loading). Each workgroup computes a
// BM x BN tile of the output. The K reduction goes through workgroup memory BK at a time: both
// operands are staged once per step (coalesced: neighbouring invocations load neighbouring
// output channels and pixels) and read by every invocation from there; each invocation keeps
// TM x TN outputs in registers, indexed by constants only (the loops have constant bounds and
// unroll). Any kernel size, stride, padding and dilation.
//
// Split-K: grid z is the K range; when a dispatch covers only part of K (p.k_split < K) each
// workgroup writes its sums to the partial-sum workspace ([split][oc][pixel]) and
// conv_reduce.wgsl adds the ranges, the bias, residual and activation. Otherwise this kernel
// applies them. BM, BN, BK, TM, TN are constants prepended per tile (gpu::Kernel::ConvGemm),
// then epilogue.wgsl.

override WG: u32 = 256u;  // (BM / TM) (BN / TN) invocations per workgroup
override HALF: bool = false;  // weights as f16 pairs of output channels in each u32


@group(0) @binding(2) var<storage, read> wts: array<u32>;  // [K][oc_pad]: f32 bits, or f16 pairs

var<workgroup> a_tile: array<f32, BK * BM>;  // weights [k][m]
var<workgroup> b_tile: array<f32, BK * BN>;  // patches [k][n]

fn weight(k: u32, oc: u32) -> f32 {
    let i = k * p.oc_pad + oc;
    if (HALF) {
        let x = unpack2x16float(wts[i / 2u]);
        return select(x.x, x.y, (oc & 1u) == 1u);
    }
    return bitcast<f32>(wts[i]);
}

// The staging loops have constant trip counts, and what an element's position needs that does
// not change with the K step is computed once, so that a K step compiles to straight-line
// loads and FMAs (tests/compiler_verdict.rs counts it on RADV). Invocation lid stages weight
// elements lid + r WG_SIZE of the BK x BM tile, and one row of the BK x BN patch tile: row
// lid / B_LANES, pixels c B_LANES + lid % B_LANES (neighbouring invocations, neighbouring
// pixels), the same pixels in every step.
const WG_SIZE = (BM / TM) * (BN / TN);  // = WG
const A_LOADS = (BK * BM + WG_SIZE - 1u) / WG_SIZE;
const B_LANES = WG_SIZE / BK;  // invocations per patch row
const B_COLS = BN / B_LANES;  // pixels each stages
/// A pixel's y outside every image: the bounds test of its taps fails.
const NO_PIXEL: i32 = -0x40000000;

@compute @workgroup_size(WG)
fn main(@builtin(local_invocation_index) lid: u32, @builtin(workgroup_id) wid: vec3<u32>) {
    let taps = p.ksize * p.ksize;
    let k_total = p.in_c * taps;
    let pixels = p.out_h * p.out_w;
    let plane = p.in_h * p.in_w;
    let m0 = wid.x * BM;
    let n0 = wid.y * BN;
    let k_begin = wid.z * p.k_split;
    let k_end = min(k_begin + p.k_split, k_total);
    // This invocation's outputs: channels m0 + tm TM + i, pixels n0 + tn TN + j.
    let tm = lid % (BM / TM);
    let tn = lid / (BM / TM);
    // Its patch pixels: the input position of tap (0, 0) (NO_PIXEL past the last pixel).
    let row = lid / B_LANES;
    let lane = lid % B_LANES;
    var pix_y: array<i32, B_COLS>;
    var pix_x: array<i32, B_COLS>;
    for (var c = 0u; c < B_COLS; c++) {
        let n = n0 + c * B_LANES + lane;
        let oy = n / p.out_w;
        pix_y[c] = select(NO_PIXEL, i32(oy * p.stride) - i32(p.pad), n < pixels);
        pix_x[c] = i32((n - oy * p.out_w) * p.stride) - i32(p.pad);
    }
    // Its patch row k = k0 + row: the tap's offset (dy, dx) from tap (0, 0) and the input
    // channel's offset, carried from step to step by adding BK in mixed radix (channel, ky,
    // kx), so that no step divides.
    let span = p.ksize * p.dil;  // dy and dx stay below it
    let k = k_begin + row;
    var dy = k % taps / p.ksize * p.dil;
    var dx = k % taps % p.ksize * p.dil;
    var channel = p.in_off + k / taps * plane;
    let step_dy = BK % taps / p.ksize * p.dil;
    let step_dx = BK % taps % p.ksize * p.dil;
    let step_channel = BK / taps * plane;
    var acc: array<array<f32, TN>, TM>;
    for (var k0 = k_begin; k0 < k_end; k0 += BK) {
        for (var r = 0u; r < A_LOADS; r++) {
            let i = lid + r * WG_SIZE;
            let k = k0 + i / BM;
            let m = m0 + i % BM;
            var v = 0.0;
            if (k < k_end && m < p.out_c) {
                v = weight(k, m);
            }
            if (i < BK * BM) {
                a_tile[i] = v;
            }
        }
        let k_ok = k0 + row < k_end;
        for (var c = 0u; c < B_COLS; c++) {
            let iy = pix_y[c] + i32(dy);
            let ix = pix_x[c] + i32(dx);
            let inside = k_ok && u32(iy) < p.in_h && u32(ix) < p.in_w;
            // Outside the image the load reads element 0 of the input, and zero is kept.
            let at = channel + u32(iy) * p.in_w + u32(ix);
            let v = src[select(0u, at, inside)];
            b_tile[row * BN + c * B_LANES + lane] = select(0.0, v, inside);
        }
        // The next step's row: k + BK.
        dx += step_dx;
        dy += step_dy;
        channel += step_channel;
        if (dx >= span) {
            dx -= span;
            dy += p.dil;
        }
        if (dy >= span) {
            dy -= span;
            channel += plane;
        }
        workgroupBarrier();
        for (var kk = 0u; kk < BK; kk++) {
            var a: array<f32, TM>;
            var b: array<f32, TN>;
            for (var i = 0u; i < TM; i++) {
                a[i] = a_tile[kk * BM + tm * TM + i];
            }
            for (var j = 0u; j < TN; j++) {
                b[j] = b_tile[kk * BN + tn * TN + j];
            }
            for (var i = 0u; i < TM; i++) {
                for (var j = 0u; j < TN; j++) {
                    acc[i][j] = fma(a[i], b[j], acc[i][j]);
                }
            }
        }
        workgroupBarrier();
    }
    for (var i = 0u; i < TM; i++) {
        let oc = m0 + tm * TM + i;
        for (var j = 0u; j < TN; j++) {
            let n = n0 + tn * TN + j;
            if (oc < p.out_c && n < pixels) {
                store_output(wid.z, oc, n, acc[i][j]);
            }
        }
    }
}
