// Declarations shared by conv_vec4.wgsl and conv_vec4_sg.wgsl (prepended to each): parameters,
// bindings but the weights (whose type differs), and the row loads and stores (epilogue.wgsl,
// the activation, is prepended before it).
// Each variant defines `taps(row, x4)`, its weight fetch and `main`.

override DIL: u32 = 1u;
override HALF: bool = false;  // weights as f16 pairs of output channels in each u32

struct Params {
    in_c: u32, h: u32, w4: u32, in_off4: u32,   // input view: channels, rows, width / 4, offset / 4
    out_c: u32, out_off: u32, act: u32, oc_vec4: u32,
    res_off: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read_write> src: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> bias: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> res: array<f32>;
@group(0) @binding(5) var<storage, read_write> dst: array<f32>;

// vec4 number x4 of a row (in units of 4 pixels), zero outside the row.
fn load4(row: u32, x4: i32) -> vec4<f32> {
    let inside = x4 >= 0 && x4 < i32(p.w4);
    let v = src[row + u32(clamp(x4, 0, i32(p.w4) - 1))];
    return select(vec4<f32>(0.0), v, inside);
}

fn store(acc: vec4<f32>, oc: u32, pix: u32, b: f32, valid: bool) {
    if (oc >= p.out_c || !valid) {
        return;
    }
    let i = oc * p.h * p.w4 * 4u + pix;
    var v = acc + b;
    if (p.res_off != NO_RESIDUAL) {
        let r = p.res_off + i;
        v += vec4<f32>(res[r], res[r + 1u], res[r + 2u], res[r + 3u]);
    }
    v = activate4(v);
    let o = p.out_off + i;
    dst[o] = v.x;
    dst[o + 1u] = v.y;
    dst[o + 2u] = v.z;
    dst[o + 3u] = v.w;
}

// The three taps of input row iy (zero outside the image).
fn row_taps(base: u32, iy: i32, x4: i32) -> array<vec4<f32>, 3> {
    let t = taps(base + u32(clamp(iy, 0, i32(p.h) - 1)) * p.w4, x4);
    if (iy < 0 || iy >= i32(p.h)) {
        return array<vec4<f32>, 3>(vec4<f32>(0.0), vec4<f32>(0.0), vec4<f32>(0.0));
    }
    return t;
}
