// Transposed convolution, kernel 4, stride 2, padding 1 (PWC-Net's deconv and upfeat):
// out[o, y, x] = bias[o] + sum_{i, ky, kx : y = 2 iy - 1 + ky, x = 2 ix - 1 + kx} w[i, o, ky, kx] in[i, iy, ix].
// Only ky = (y + 1) mod 2 and that + 2 can contribute, so each output reads 2 x 2 taps per channel.
// Weights stay in PyTorch layout (in, out, 4, 4).

struct Params {
    in_c: u32, in_h: u32, in_w: u32, in_off: u32,
    out_c: u32, out_off: u32, _pad0: u32, _pad1: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> src: array<f32>;
@group(0) @binding(2) var<storage, read> wts: array<f32>;
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read_write> dst: array<f32>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let idx = gid.x + gid.y * nwg.x * 64u;
    let out_h = 2u * p.in_h;
    let out_w = 2u * p.in_w;
    let plane = out_h * out_w;
    if (idx >= p.out_c * plane) {
        return;
    }
    let o = idx / plane;
    let y = i32((idx % plane) / out_w);
    let x = i32(idx % out_w);
    let ky0 = (y + 1) % 2;
    let kx0 = (x + 1) % 2;
    var acc = bias[o];
    for (var ty = 0; ty < 2; ty++) {
        let ky = ky0 + 2 * ty;
        let iy = (y + 1 - ky) / 2;
        if (iy < 0 || iy >= i32(p.in_h)) {
            continue;
        }
        for (var tx = 0; tx < 2; tx++) {
            let kx = kx0 + 2 * tx;
            let ix = (x + 1 - kx) / 2;
            if (ix < 0 || ix >= i32(p.in_w)) {
                continue;
            }
            let pix = u32(iy) * p.in_w + u32(ix);
            let tap = u32(ky * 4 + kx);
            for (var i = 0u; i < p.in_c; i++) {
                acc += wts[(i * p.out_c + o) * 16u + tap] * src[p.in_off + i * p.in_h * p.in_w + pix];
            }
        }
    }
    dst[p.out_off + idx] = acc;
}
