// Decoded 8-bit RGBA image -> network input: BGR / 255, centre crop of the (possibly enlarged)
// image, optionally undistorting it on the way.
//
// Enlargement by s = num / den is bilinear with half-pixel centres:
// src = (dst + 0.5) / s - 0.5 = ((2 dst + 1) den - num) / (2 num), clamped to the image, which
// this integer form computes with a single rounding.
//
// With distortion (OpenCV's radial-tangential model, same camera matrix), the network pixel's
// undistorted position is pushed through the model and the source sampled there, zero outside.

override WG: u32 = 64u;  // invocations per workgroup (Kernel::workgroup_size)

struct Params {
    src_w: u32, src_h: u32, x1: u32, y1: u32,
    out_w: u32, out_h: u32, num: u32, den: u32,
    enlarge: u32, out_off: u32, distort: u32,
    fx: f32, fy: f32, cx: f32, cy: f32,
    k1: f32, k2: f32, p1: f32, p2: f32,
    k3: f32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> img: array<u32>;
@group(0) @binding(2) var<storage, read_write> dst: array<f32>;

fn texel(x: u32, y: u32) -> vec3<f32> {
    let v = img[y * p.src_w + x];
    return vec3<f32>(f32(v & 0xffu), f32((v >> 8u) & 0xffu), f32((v >> 16u) & 0xffu));
}

// Position in the original image of enlarged-image index d (identity without enlargement).
fn source_coord(d: u32) -> f32 {
    if (p.enlarge == 0u) {
        return f32(d);
    }
    let num = i32((2u * d + 1u) * p.den) - i32(p.num);
    return f32(num) / f32(2u * p.num);
}

// Bilinear sample with clamped coordinates (the enlargement rule).
fn sample_clamped(sx: f32, sy: f32) -> vec3<f32> {
    let cx = clamp(sx, 0.0, f32(p.src_w - 1u));
    let cy = clamp(sy, 0.0, f32(p.src_h - 1u));
    let x0 = u32(floor(cx));
    let y0 = u32(floor(cy));
    let x1 = min(x0 + 1u, p.src_w - 1u);
    let y1 = min(y0 + 1u, p.src_h - 1u);
    let fx = cx - floor(cx);
    let fy = cy - floor(cy);
    let top = mix(texel(x0, y0), texel(x1, y0), fx);
    let bottom = mix(texel(x0, y1), texel(x1, y1), fx);
    return mix(top, bottom, fy);
}

// Bilinear sample with zeros outside the image (the undistortion rule).
fn sample_zero(sx: f32, sy: f32) -> vec3<f32> {
    let fx0 = floor(sx);
    let fy0 = floor(sy);
    var acc = vec3<f32>(0.0);
    for (var dy = 0; dy < 2; dy++) {
        for (var dx = 0; dx < 2; dx++) {
            let xi = i32(fx0) + dx;
            let yi = i32(fy0) + dy;
            if (xi >= 0 && xi < i32(p.src_w) && yi >= 0 && yi < i32(p.src_h)) {
                let w = (1.0 - abs(sx - f32(xi))) * (1.0 - abs(sy - f32(yi)));
                acc += w * texel(u32(xi), u32(yi));
            }
        }
    }
    return acc;
}

@compute @workgroup_size(WG)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let idx = gid.x + gid.y * nwg.x * WG;
    let plane = p.out_w * p.out_h;
    if (idx >= plane) {
        return;
    }
    let sx = source_coord(idx % p.out_w + p.x1);
    let sy = source_coord(idx / p.out_w + p.y1);
    var rgb: vec3<f32>;
    if (p.distort == 0u) {
        rgb = sample_clamped(sx, sy);
    } else {
        let xn = (sx - p.cx) / p.fx;
        let yn = (sy - p.cy) / p.fy;
        let r2 = xn * xn + yn * yn;
        let radial = 1.0 + r2 * (p.k1 + r2 * (p.k2 + r2 * p.k3));
        let xd = xn * radial + 2.0 * p.p1 * xn * yn + p.p2 * (r2 + 2.0 * xn * xn);
        let yd = yn * radial + p.p1 * (r2 + 2.0 * yn * yn) + 2.0 * p.p2 * xn * yn;
        rgb = sample_zero(p.fx * xd + p.cx, p.fy * yd + p.cy);
    }
    dst[p.out_off + idx] = rgb.z / 255.0;
    dst[p.out_off + plane + idx] = rgb.y / 255.0;
    dst[p.out_off + 2u * plane + idx] = rgb.x / 255.0;
}
