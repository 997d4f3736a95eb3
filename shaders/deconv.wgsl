// Transposed convolution, kernel 4, stride 2, padding 1 (PWC-Net's deconv and upfeat):
// out[o, y, x] = bias[o] + sum_{i, ky, kx : y = 2 iy - 1 + ky, x = 2 ix - 1 + kx} w[i, o, ky, kx] in[i, iy, ix].
// Output (2a + r, 2b + c) takes ky in {1, 3} (rows a, a - 1) for r = 0 and {0, 2} (rows a + 1, a)
// for r = 1, and the same for columns. So each invocation computes the 2 x 2 block of input
// pixel (a, b) for 2 output channels from the 3 x 3 inputs around it: per input channel 9 input
// and 8 weight-row fetches for 32 multiply-adds (fetches dominate on CPU adapters).
// Weights stay in PyTorch layout (in, out, 4, 4): one vec4 per (i, o, ky) holds the 4 kx.

struct Params {
    in_c: u32, in_h: u32, in_w: u32, in_off: u32,
    out_c: u32, out_off: u32, _pad0: u32, _pad1: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> src: array<f32>;
@group(0) @binding(2) var<storage, read> wts: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read_write> dst: array<f32>;

// Input row iy at columns b - 1, b, b + 1 (zero outside the image).
fn row3(base: u32, iy: i32, b: i32) -> vec3<f32> {
    if (iy < 0 || iy >= i32(p.in_h)) {
        return vec3<f32>(0.0);
    }
    let r = base + u32(iy) * p.in_w;
    let l = select(0.0, src[r + u32(max(b - 1, 0))], b > 0);
    let m = src[r + u32(b)];
    let h = select(0.0, src[r + u32(min(b + 1, i32(p.in_w) - 1))], b + 1 < i32(p.in_w));
    return vec3<f32>(l, m, h);
}

// The 2 x 2 outputs (r, c) = (0, 0), (0, 1), (1, 0), (1, 1) of one channel from weight rows
// w[ky] and input rows above (a - 1), centre (a) and below (a + 1).
fn block(w: array<vec4<f32>, 4>, up: vec3<f32>, mid: vec3<f32>, down: vec3<f32>) -> vec4<f32> {
    return vec4<f32>(
        w[1].y * mid.y + w[1].w * mid.x + w[3].y * up.y + w[3].w * up.x,
        w[1].x * mid.z + w[1].z * mid.y + w[3].x * up.z + w[3].z * up.y,
        w[0].y * down.y + w[0].w * down.x + w[2].y * mid.y + w[2].w * mid.x,
        w[0].x * down.z + w[0].z * down.y + w[2].x * mid.z + w[2].z * mid.y);
}

fn weight_rows(i: u32, o: u32) -> array<vec4<f32>, 4> {
    let q = (i * p.out_c + o) * 4u;
    return array<vec4<f32>, 4>(wts[q], wts[q + 1u], wts[q + 2u], wts[q + 3u]);
}

fn store(o: u32, a: u32, b: u32, v: vec4<f32>) {
    let out_w = 2u * p.in_w;
    let at = p.out_off + o * 4u * p.in_h * p.in_w + 2u * a * out_w + 2u * b;
    dst[at] = v.x;
    dst[at + 1u] = v.y;
    dst[at + out_w] = v.z;
    dst[at + out_w + 1u] = v.w;
}

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let idx = gid.x + gid.y * nwg.x * 64u;
    let pixels = p.in_h * p.in_w;
    let pairs = (p.out_c + 1u) / 2u;
    if (idx >= pairs * pixels) {
        return;
    }
    let o0 = 2u * (idx / pixels);
    let o1 = min(o0 + 1u, p.out_c - 1u);
    let a = (idx % pixels) / p.in_w;
    let b = idx % p.in_w;
    var acc0 = vec4<f32>(bias[o0]);
    var acc1 = vec4<f32>(bias[o1]);
    for (var i = 0u; i < p.in_c; i++) {
        let base = p.in_off + i * pixels;
        let up = row3(base, i32(a) - 1, i32(b));
        let mid = row3(base, i32(a), i32(b));
        let down = row3(base, i32(a) + 1, i32(b));
        acc0 += block(weight_rows(i, o0), up, mid, down);
        acc1 += block(weight_rows(i, o1), up, mid, down);
    }
    store(o0, a, b, acc0);
    if (o1 != o0) {
        store(o1, a, b, acc1);
    }
}
