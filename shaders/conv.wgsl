// Direct 2-D convolution over CHW tensors (k x k, stride, padding, dilation, bias, fused residual
// add and activation). Each invocation computes 8 output channels x 4 adjacent output pixels of
// one row: 12 loads per 32 FMAs. Weights are re-laid out at load to [ic][ky][kx][oc], oc padded
// to a multiple of 8, so the 8 channels are two vec4 loads.
//
// Tensors are views into larger buffers (`*_off` in elements), so a dense block writes its new
// channels straight into the slice of its concatenation buffer. All activation bindings are
// read_write because input, residual and output may be the same buffer (wgpu forbids mixing
// read-only and writable bindings of one buffer in a dispatch).

struct Params {
    in_c: u32, in_h: u32, in_w: u32, in_off: u32,
    out_c: u32, out_h: u32, out_w: u32, out_off: u32,
    stride: u32, pad: u32, dil: u32, ksize: u32,
    act: u32,      // 0 none, 1 LeakyReLU(0.1), 2 ReLU
    oc_vec4: u32,  // padded output channels / 4 (row length of the weights in vec4)
    x_tiles: u32,  // ceil(out_w / 4)
    res_off: u32,  // residual view offset; u32 max = no residual
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read_write> src: array<f32>;
@group(0) @binding(2) var<storage, read> wts: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> bias: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> res: array<f32>;
@group(0) @binding(5) var<storage, read_write> dst: array<f32>;

const NO_RESIDUAL: u32 = 0xffffffffu;

fn load(row: u32, ix: i32) -> f32 {
    if (ix >= 0 && ix < i32(p.in_w)) {
        return src[row + u32(ix)];
    }
    return 0.0;
}

fn activate(v: f32) -> f32 {
    if (p.act == 1u) {
        return select(0.1 * v, v, v > 0.0);
    }
    if (p.act == 2u) {
        return max(v, 0.0);
    }
    return v;
}

fn store(acc: vec4<f32>, oc0: u32, oy: u32, ox: u32, b: vec4<f32>) {
    if (ox >= p.out_w) {
        return;
    }
    let plane = p.out_h * p.out_w;
    let pix = oy * p.out_w + ox;
    for (var l = 0u; l < 4u; l++) {
        let oc = oc0 + l;
        if (oc < p.out_c) {
            var v = acc[l] + b[l];
            if (p.res_off != NO_RESIDUAL) {
                v += res[p.res_off + oc * plane + pix];
            }
            dst[p.out_off + oc * plane + pix] = activate(v);
        }
    }
}

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let tile = gid.x + gid.z * nwg.x * 64u;
    let oy = tile / p.x_tiles;
    if (oy >= p.out_h) {
        return;
    }
    let ox0 = (tile % p.x_tiles) * 4u;
    let og = gid.y;
    var a0 = vec4<f32>(0.0); var b0 = vec4<f32>(0.0);
    var a1 = vec4<f32>(0.0); var b1 = vec4<f32>(0.0);
    var a2 = vec4<f32>(0.0); var b2 = vec4<f32>(0.0);
    var a3 = vec4<f32>(0.0); var b3 = vec4<f32>(0.0);
    let plane = p.in_h * p.in_w;
    let iy0 = i32(oy * p.stride) - i32(p.pad);
    let ix0 = i32(ox0 * p.stride) - i32(p.pad);
    let s = i32(p.stride);
    for (var ic = 0u; ic < p.in_c; ic++) {
        let base = p.in_off + ic * plane;
        for (var ky = 0u; ky < p.ksize; ky++) {
            let iy = iy0 + i32(ky * p.dil);
            if (iy < 0 || iy >= i32(p.in_h)) {
                continue;
            }
            let row = base + u32(iy) * p.in_w;
            for (var kx = 0u; kx < p.ksize; kx++) {
                let wi = ((ic * p.ksize + ky) * p.ksize + kx) * p.oc_vec4 + og * 2u;
                let w0 = wts[wi];
                let w1 = wts[wi + 1u];
                let ix = ix0 + i32(kx * p.dil);
                let v0 = load(row, ix);
                let v1 = load(row, ix + s);
                let v2 = load(row, ix + 2 * s);
                let v3 = load(row, ix + 3 * s);
                a0 += v0 * w0; b0 += v0 * w1;
                a1 += v1 * w0; b1 += v1 * w1;
                a2 += v2 * w0; b2 += v2 * w1;
                a3 += v3 * w0; b3 += v3 * w1;
            }
        }
    }
    let oc0 = og * 8u;
    let bl = bias[og * 2u];
    let bh = bias[og * 2u + 1u];
    store(a0, oc0, oy, ox0, bl); store(b0, oc0 + 4u, oy, ox0, bh);
    store(a1, oc0, oy, ox0 + 1u, bl); store(b1, oc0 + 4u, oy, ox0 + 1u, bh);
    store(a2, oc0, oy, ox0 + 2u, bl); store(b2, oc0 + 4u, oy, ox0 + 2u, bh);
    store(a3, oc0, oy, ox0 + 3u, bl); store(b3, oc0 + 4u, oy, ox0 + 3u, bh);
}
