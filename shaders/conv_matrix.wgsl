// Convolution as an implicit GEMM on cooperative matrices (tensor cores, matrix cores), for
// gpu::Precision::F16Matrix: conv_gemm.wgsl with the product done by the subgroup as MS x MS
// matrix multiply-adds, f16 operands and f32 sums. A workgroup is one subgroup (WG is the
// adapter's subgroup size; a device that splits it in two computes the tile twice, with the
// same result) and computes a BM x BN tile of the output as (BM / MS) x (BN / MS) matrices.
// Each K step of BK stages the weights (stored f16) and the patches (rounded to f16 as they are
// staged) in workgroup memory, and the matrices load from there; the sums go through workgroup
// memory once at the end, for the bias, residual and activation. Any kernel size, stride,
// padding and dilation; split-K as in conv_gemm.wgsl. BM, BN, BK, MS and the matrix types
// MatA, MatB and Acc are prepended per tile (gpu::Kernel::ConvMatrix), then epilogue.wgsl and
// conv_gemm_common.wgsl.

override WG: u32 = 32u;  // the subgroup size

@group(0) @binding(2) var<storage, read> wts: array<f16>;  // [K][oc_pad]

var<workgroup> a_tile: array<f16, BK * BM>;  // weights [k][m]: A (m x k), column by column
var<workgroup> b_tile: array<f16, BK * BN>;  // patches [k][n]: B (k x n), row by row
var<workgroup> c_tile: array<f32, BM * BN>;  // sums [m][n]

const TILES_M = BM / MS;
const TILES_N = BN / MS;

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
    var acc: array<array<Acc, TILES_N>, TILES_M>;
    for (var i = 0u; i < TILES_M; i++) {
        for (var j = 0u; j < TILES_N; j++) {
            acc[i][j] = Acc();
        }
    }
    for (var k0 = k_begin; k0 < k_end; k0 += BK) {
        for (var i = lid; i < BK * BM; i += WG) {
            let k = k0 + i / BM;
            let m = m0 + i % BM;
            var v = f16(0.0);
            if (k < k_end && m < p.out_c) {
                v = wts[k * p.oc_pad + m];
            }
            a_tile[i] = v;
        }
        for (var i = lid; i < BK * BN; i += WG) {
            let k = k0 + i / BN;
            let n = n0 + i % BN;
            var v = 0.0;
            if (k < k_end && n < pixels) {
                let tap = k % taps;
                let oy = n / p.out_w;
                let iy = i32(oy * p.stride + tap / p.ksize * p.dil) - i32(p.pad);
                let ix = i32((n - oy * p.out_w) * p.stride + tap % p.ksize * p.dil) - i32(p.pad);
                if (u32(iy) < p.in_h && u32(ix) < p.in_w) {
                    v = src[p.in_off + k / taps * plane + u32(iy) * p.in_w + u32(ix)];
                }
            }
            b_tile[i] = f16(v);
        }
        workgroupBarrier();
        for (var kk = 0u; kk < BK; kk += MS) {
            var a: array<MatA, TILES_M>;
            for (var i = 0u; i < TILES_M; i++) {
                a[i] = coopLoad<MatA>(&a_tile[kk * BM + i * MS], BM);
            }
            for (var j = 0u; j < TILES_N; j++) {
                let b = coopLoadT<MatB>(&b_tile[kk * BN + j * MS], BN);
                for (var i = 0u; i < TILES_M; i++) {
                    acc[i][j] = coopMultiplyAdd(a[i], b, acc[i][j]);
                }
            }
        }
        workgroupBarrier();
    }
    for (var i = 0u; i < TILES_M; i++) {
        for (var j = 0u; j < TILES_N; j++) {
            coopStoreT(acc[i][j], &c_tile[i * MS * BN + j * MS], BN);
        }
    }
    workgroupBarrier();
    for (var i = lid; i < BM * BN; i += WG) {
        let oc = m0 + i / BN;
        let n = n0 + i % BN;
        if (oc < p.out_c && n < pixels) {
            store_output(wid.z, oc, n, c_tile[i]);
        }
    }
}
