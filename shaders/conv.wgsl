// Direct 2-D convolution over CHW tensors (any k, stride, padding, dilation; bias, fused residual
// add and activation): the general path (strided convs, odd widths). conv_vec4.wgsl is the fast
// path for the stride-1 3x3 convs. Each invocation computes 8 output channels x 8 adjacent
// output pixels of one row; the output-channel group comes from the workgroup id, so the weight
// loads are the same for the whole workgroup. Weights are re-laid out at load to
// [ic][ky][kx][oc], oc padded to a multiple of 8, so the 8 channels are two vec4 loads (one when
// HALF: f16 pairs of channels in each u32).
//
// Tensors are views into larger buffers (`*_off` in elements), so a dense block writes its new
// channels straight into the slice of its concatenation buffer. All activation bindings are
// read_write because input, residual and output may be the same buffer (wgpu forbids mixing
// read-only and writable bindings of one buffer in a dispatch).

override WG: u32 = 64u;  // invocations per workgroup (Kernel::workgroup_size)

override HALF: bool = false;

struct Params {
    in_c: u32, in_h: u32, in_w: u32, in_off: u32,
    out_c: u32, out_h: u32, out_w: u32, out_off: u32,
    stride: u32, pad: u32, dil: u32, ksize: u32,
    act: u32,      // 0 none, 1 LeakyReLU(0.1), 2 ReLU
    oc_vec4: u32,  // padded output channels / 4 (row length of the weights in vec4)
    x_tiles: u32,  // ceil(out_w / 8)
    res_off: u32,  // residual view offset; u32 max = no residual
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read_write> src: array<f32>;
@group(0) @binding(3) var<storage, read> bias: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> res: array<f32>;
@group(0) @binding(5) var<storage, read_write> dst: array<f32>;

// epilogue.wgsl (activation) and conv_weights8.wgsl (the weights binding and weights8) are
// prepended.

fn load(row: u32, ix: i32) -> f32 {
    if (ix >= 0 && ix < i32(p.in_w)) {
        return src[row + u32(ix)];
    }
    return 0.0;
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

@compute @workgroup_size(WG)
fn main(@builtin(local_invocation_index) lid: u32, @builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let tile = lid + WG * (wid.y + wid.z * nwg.y);
    let oy = tile / p.x_tiles;
    if (oy >= p.out_h) {
        return;
    }
    let ox0 = (tile % p.x_tiles) * 8u;
    let og = wid.x;
    var a0_0 = vec4<f32>(0.0); var a0_1 = vec4<f32>(0.0);
    var a1_0 = vec4<f32>(0.0); var a1_1 = vec4<f32>(0.0);
    var a2_0 = vec4<f32>(0.0); var a2_1 = vec4<f32>(0.0);
    var a3_0 = vec4<f32>(0.0); var a3_1 = vec4<f32>(0.0);
    var a4_0 = vec4<f32>(0.0); var a4_1 = vec4<f32>(0.0);
    var a5_0 = vec4<f32>(0.0); var a5_1 = vec4<f32>(0.0);
    var a6_0 = vec4<f32>(0.0); var a6_1 = vec4<f32>(0.0);
    var a7_0 = vec4<f32>(0.0); var a7_1 = vec4<f32>(0.0);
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
                let w8 = weights8((ic * p.ksize + ky) * p.ksize + kx, og);
                let w0 = w8[0];
                let w1 = w8[1];
                let ix = ix0 + i32(kx * p.dil);
                let v0 = load(row, ix + 0 * s);
                let v1 = load(row, ix + 1 * s);
                let v2 = load(row, ix + 2 * s);
                let v3 = load(row, ix + 3 * s);
                let v4 = load(row, ix + 4 * s);
                let v5 = load(row, ix + 5 * s);
                let v6 = load(row, ix + 6 * s);
                let v7 = load(row, ix + 7 * s);
                a0_0 += v0 * w0; a0_1 += v0 * w1;
                a1_0 += v1 * w0; a1_1 += v1 * w1;
                a2_0 += v2 * w0; a2_1 += v2 * w1;
                a3_0 += v3 * w0; a3_1 += v3 * w1;
                a4_0 += v4 * w0; a4_1 += v4 * w1;
                a5_0 += v5 * w0; a5_1 += v5 * w1;
                a6_0 += v6 * w0; a6_1 += v6 * w1;
                a7_0 += v7 * w0; a7_1 += v7 * w1;
            }
        }
    }
    store(a0_0, (og * 2u + 0u) * 4u, oy, ox0 + 0u, bias[og * 2u + 0u]);
    store(a0_1, (og * 2u + 1u) * 4u, oy, ox0 + 0u, bias[og * 2u + 1u]);
    store(a1_0, (og * 2u + 0u) * 4u, oy, ox0 + 1u, bias[og * 2u + 0u]);
    store(a1_1, (og * 2u + 1u) * 4u, oy, ox0 + 1u, bias[og * 2u + 1u]);
    store(a2_0, (og * 2u + 0u) * 4u, oy, ox0 + 2u, bias[og * 2u + 0u]);
    store(a2_1, (og * 2u + 1u) * 4u, oy, ox0 + 2u, bias[og * 2u + 1u]);
    store(a3_0, (og * 2u + 0u) * 4u, oy, ox0 + 3u, bias[og * 2u + 0u]);
    store(a3_1, (og * 2u + 1u) * 4u, oy, ox0 + 3u, bias[og * 2u + 1u]);
    store(a4_0, (og * 2u + 0u) * 4u, oy, ox0 + 4u, bias[og * 2u + 0u]);
    store(a4_1, (og * 2u + 1u) * 4u, oy, ox0 + 4u, bias[og * 2u + 1u]);
    store(a5_0, (og * 2u + 0u) * 4u, oy, ox0 + 5u, bias[og * 2u + 0u]);
    store(a5_1, (og * 2u + 1u) * 4u, oy, ox0 + 5u, bias[og * 2u + 1u]);
    store(a6_0, (og * 2u + 0u) * 4u, oy, ox0 + 6u, bias[og * 2u + 0u]);
    store(a6_1, (og * 2u + 1u) * 4u, oy, ox0 + 6u, bias[og * 2u + 1u]);
    store(a7_0, (og * 2u + 0u) * 4u, oy, ox0 + 7u, bias[og * 2u + 0u]);
    store(a7_1, (og * 2u + 1u) * 4u, oy, ox0 + 7u, bias[og * 2u + 1u]);
}
