// Decoded 8-bit RGBA image -> network input: BGR / 255, centre crop of the (possibly enlarged)
// image. Enlargement by s = num / den is bilinear with half-pixel centres:
// src = (dst + 0.5) / s - 0.5 = ((2 dst + 1) den - num) / (2 num), clamped to the image, which
// this integer form computes with a single rounding.

struct Params {
    src_w: u32, src_h: u32, x1: u32, y1: u32,
    out_w: u32, out_h: u32, num: u32, den: u32,
    enlarge: u32, out_off: u32, _pad0: u32, _pad1: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> img: array<u32>;
@group(0) @binding(2) var<storage, read_write> dst: array<f32>;

fn texel(x: u32, y: u32) -> vec3<f32> {
    let v = img[y * p.src_w + x];
    return vec3<f32>(f32(v & 0xffu), f32((v >> 8u) & 0xffu), f32((v >> 16u) & 0xffu));
}

fn source_coord(d: u32, size: u32) -> f32 {
    let num = i32(((2u * d + 1u) * p.den)) - i32(p.num);
    let s = f32(num) / f32(2u * p.num);
    return clamp(s, 0.0, f32(size - 1u));
}

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let idx = gid.x + gid.y * nwg.x * 64u;
    let plane = p.out_w * p.out_h;
    if (idx >= plane) {
        return;
    }
    let ex = idx % p.out_w + p.x1;
    let ey = idx / p.out_w + p.y1;
    var rgb: vec3<f32>;
    if (p.enlarge == 0u) {
        rgb = texel(ex, ey);
    } else {
        let sx = source_coord(ex, p.src_w);
        let sy = source_coord(ey, p.src_h);
        let x0 = u32(floor(sx));
        let y0 = u32(floor(sy));
        let x1 = min(x0 + 1u, p.src_w - 1u);
        let y1 = min(y0 + 1u, p.src_h - 1u);
        let fx = sx - floor(sx);
        let fy = sy - floor(sy);
        let top = mix(texel(x0, y0), texel(x1, y0), fx);
        let bottom = mix(texel(x0, y1), texel(x1, y1), fx);
        rgb = mix(top, bottom, fy);
    }
    dst[p.out_off + idx] = rgb.z / 255.0;
    dst[p.out_off + plane + idx] = rgb.y / 255.0;
    dst[p.out_off + 2u * plane + idx] = rgb.x / 255.0;
}
