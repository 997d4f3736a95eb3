// Declarations shared by deconv.wgsl and deconv_sg.wgsl (prepended to each): parameters,
// bindings, the input rows, the 2 x 2 block of one channel, and the store. See deconv.wgsl.

struct Params {
    in_c: u32, in_h: u32, in_w: u32, in_off: u32,
    out_c: u32, out_off: u32,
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

fn store(o: u32, a: u32, b: u32, v: vec4<f32>) {
    let out_w = 2u * p.in_w;
    let at = p.out_off + o * 4u * p.in_h * p.in_w + 2u * a * out_w + 2u * b;
    dst[at] = v.x;
    dst[at + 1u] = v.y;
    dst[at + out_w] = v.z;
    dst[at + out_w + 1u] = v.w;
}
