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

struct Params {
    in_c: u32, in_h: u32, in_w: u32, in_off: u32,
    out_c: u32, out_h: u32, out_w: u32, out_off: u32,
    stride: u32, pad: u32, dil: u32, ksize: u32,
    act: u32,
    oc_pad: u32,   // the weights' row length: output channels padded to 8
    res_off: u32,  // NO_RESIDUAL for none
    k_split: u32,  // K per split (a multiple of BK)
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read_write> src: array<f32>;
@group(0) @binding(2) var<storage, read> wts: array<u32>;  // [K][oc_pad]: f32 bits, or f16 pairs
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read_write> res: array<f32>;
@group(0) @binding(5) var<storage, read_write> dst: array<f32>;  // the output, or partial sums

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

// Row k, column n of the patch matrix: input channel k / (ksize ksize) at tap k % (ksize
// ksize) of output pixel n; zero outside the image.
fn im2col(k: u32, n: u32) -> f32 {
    let taps = p.ksize * p.ksize;
    let ic = k / taps;
    let t = k % taps;
    let oy = n / p.out_w;
    let ox = n % p.out_w;
    let iy = i32(oy * p.stride + (t / p.ksize) * p.dil) - i32(p.pad);
    let ix = i32(ox * p.stride + (t % p.ksize) * p.dil) - i32(p.pad);
    if (iy < 0 || iy >= i32(p.in_h) || ix < 0 || ix >= i32(p.in_w)) {
        return 0.0;
    }
    return src[p.in_off + (ic * p.in_h + u32(iy)) * p.in_w + u32(ix)];
}

@compute @workgroup_size(WG)
fn main(@builtin(local_invocation_index) lid: u32, @builtin(workgroup_id) wid: vec3<u32>) {
    let k_total = p.in_c * p.ksize * p.ksize;
    let pixels = p.out_h * p.out_w;
    let m0 = wid.x * BM;
    let n0 = wid.y * BN;
    let k_begin = wid.z * p.k_split;
    let k_end = min(k_begin + p.k_split, k_total);
    // This invocation's outputs: channels m0 + tm TM + i, pixels n0 + tn TN + j.
    let tm = lid % (BM / TM);
    let tn = lid / (BM / TM);
    var acc: array<array<f32, TN>, TM>;
    for (var k0 = k_begin; k0 < k_end; k0 += BK) {
        for (var i = lid; i < BK * BM; i += WG) {
            let k = k0 + i / BM;
            let m = m0 + i % BM;
            var v = 0.0;
            if (k < k_end && m < p.out_c) {
                v = weight(k, m);
            }
            a_tile[i] = v;
        }
        for (var i = lid; i < BK * BN; i += WG) {
            let k = k0 + i / BN;
            let n = n0 + i % BN;
            var v = 0.0;
            if (k < k_end && n < pixels) {
                v = im2col(k, n);
            }
            b_tile[i] = v;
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
    let partial = p.k_split < k_total;
    for (var i = 0u; i < TM; i++) {
        let oc = m0 + tm * TM + i;
        for (var j = 0u; j < TN; j++) {
            let n = n0 + tn * TN + j;
            if (oc < p.out_c && n < pixels) {
                if (partial) {
                    dst[(wid.z * p.out_c + oc) * pixels + n] = acc[i][j];
                } else {
                    var v = acc[i][j] + bias[oc];
                    if (p.res_off != NO_RESIDUAL) {
                        v += res[p.res_off + oc * pixels + n];
                    }
                    dst[p.out_off + oc * pixels + n] = activate(v);
                }
            }
        }
    }
}
