// Decoded 8-bit RGBA image -> network input: BGR / 255 of the centre crop of the (possibly
// enlarged) image, optionally undistorting it on the way.
//
// taps holds the crop's columns, then its rows (ops::preprocess::Crop::column_taps, row_taps):
// the position in the original image of each enlarged-image pixel, and the two source pixels
// and 11-bit weights of OpenCV's 8-bit INTER_LINEAR resize there (weight 2048 on the pixel
// itself without enlargement).
//
// Without a lens model the output is OpenCV's 8-bit resize bit for bit (spec section 2: integer
// horizontal sums, then its vectorised vertical pass with its shifts), divided by 255.
// With one, the position is a pixel of the undistorted pinhole image; it goes through the lens
// model (OpenCV's rational polynomial, which contains radial-tangential, or cv::fisheye's
// equidistant model) to the source image, sampled there bilinearly in float, zero outside.

override WG: u32 = 64u;  // invocations per workgroup (Kernel::workgroup_size)

const LENS_NONE: u32 = 0u;
const LENS_RATIONAL: u32 = 1u;
const LENS_EQUIDISTANT: u32 = 2u;

struct Params {
    src_w: u32, src_h: u32, out_w: u32, out_h: u32,
    out_off: u32, lens_model: u32,
    pinhole_fx: f32, pinhole_fy: f32, pinhole_cx: f32, pinhole_cy: f32,
    fx: f32, fy: f32, cx: f32, cy: f32,
    // The lens model's coefficients in OpenCV's order: k1 k2 p1 p2 k3 k4 k5 k6 (rational) or
    // k1 k2 k3 k4 (equidistant).
    d0: f32, d1: f32, d2: f32, d3: f32, d4: f32, d5: f32, d6: f32, d7: f32,
}

struct Tap {
    pos: f32,
    i0: u32,
    i1: u32,
    w0: i32,
    w1: i32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> img: array<u32>;
@group(0) @binding(2) var<storage, read> taps: array<Tap>;
@group(0) @binding(3) var<storage, read_write> dst: array<f32>;

fn texel(x: u32, y: u32) -> vec3<i32> {
    let v = img[y * p.src_w + x];
    return vec3<i32>(i32(v & 0xffu), i32((v >> 8u) & 0xffu), i32((v >> 16u) & 0xffu));
}

// OpenCV's horizontal pass: the 11-bit weighted sum of a source row at one output column.
fn row_sum(y: u32, col: Tap) -> vec3<i32> {
    return texel(col.i0, y) * col.w0 + texel(col.i1, y) * col.w1;
}

// OpenCV's 8-bit resize at one output pixel (VResizeLinearVec_32s8u's arithmetic).
fn resize_u8(col: Tap, row: Tap) -> vec3<f32> {
    let top = ((row_sum(row.i0, col) >> vec3<u32>(4u)) * row.w0) >> vec3<u32>(16u);
    let bottom = ((row_sum(row.i1, col) >> vec3<u32>(4u)) * row.w1) >> vec3<u32>(16u);
    return vec3<f32>(clamp((top + bottom + 2) >> vec3<u32>(2u), vec3<i32>(0), vec3<i32>(255)));
}

// atan for x >= 0 (Cephes atanf, relative error about 1e-7): the builtin's accuracy is left to
// the driver (WGSL allows 4096 ulp), too loose for fisheye positions within 1e-3 px.
fn atan_pos(x: f32) -> f32 {
    var base = 0.0;
    var t = x;
    if (x > 2.414213562373095) {
        base = 1.5707963267948966;
        t = -1.0 / x;
    } else if (x > 0.4142135623730950) {
        base = 0.7853981633974483;
        t = (x - 1.0) / (x + 1.0);
    }
    let z = t * t;
    let poly = ((8.05374449538e-2 * z - 1.38776856032e-1) * z + 1.99777106478e-1) * z
        - 3.33329491539e-1;
    return base + t + t * z * poly;
}

// a + b as the nearest f32 and the rounding error of that sum (Fast2Sum): a source position
// of 100 px loses 4e-6 px in f32, as much as the f32 maps OpenCV is checked against.
fn exact_sum(a: f32, b: f32) -> vec2<f32> {
    let s = a + b;
    let a_larger = abs(a) >= abs(b);
    return vec2<f32>(s, (select(b, a, a_larger) - s) + select(a, b, a_larger));
}

// The source-image position (x and y, each as exact_sum) of normalised pinhole coordinates
// (x, y) through the lens model, as cv::initUndistortRectifyMap and
// cv::fisheye::initUndistortRectifyMap compute it.
fn distort(x: f32, y: f32) -> mat2x2<f32> {
    if (p.lens_model == LENS_EQUIDISTANT) {
        let r = sqrt(x * x + y * y);
        let theta = atan_pos(r);
        let t2 = theta * theta;
        let theta_d = theta * (1.0 + t2 * (p.d0 + t2 * (p.d1 + t2 * (p.d2 + t2 * p.d3))));
        var scale = 1.0;
        if (r > 0.0) {
            scale = theta_d / r;
        }
        return mat2x2<f32>(exact_sum(p.cx, p.fx * x * scale), exact_sum(p.cy, p.fy * y * scale));
    }
    let x2 = x * x;
    let y2 = y * y;
    let r2 = x2 + y2;
    let xy2 = 2.0 * x * y;
    let kr = (1.0 + ((p.d4 * r2 + p.d1) * r2 + p.d0) * r2) / (1.0 + ((p.d7 * r2 + p.d6) * r2 + p.d5) * r2);
    let xd = x * kr + p.d2 * xy2 + p.d3 * (r2 + 2.0 * x2);
    let yd = y * kr + p.d2 * (r2 + 2.0 * y2) + p.d3 * xy2;
    return mat2x2<f32>(exact_sum(p.cx, p.fx * xd), exact_sum(p.cy, p.fy * yd));
}

// The pixel left of (or above) a position given as exact_sum, and the fraction past it.
fn split_position(s: vec2<f32>) -> vec2<f32> {
    let base = floor(s.x);
    let frac = (s.x - base) + s.y;
    let step = floor(frac);  // -1, 0 or 1 when the rounding error crosses a pixel boundary
    return vec2<f32>(base + step, frac - step);
}

// Bilinear sample with zeros outside the image (cv2.remap's constant border).
fn sample_zero(pos: mat2x2<f32>) -> vec3<f32> {
    let sx = split_position(pos[0]);
    let sy = split_position(pos[1]);
    var acc = vec3<f32>(0.0);
    for (var dy = 0; dy < 2; dy++) {
        for (var dx = 0; dx < 2; dx++) {
            let xi = i32(sx.x) + dx;
            let yi = i32(sy.x) + dy;
            if (xi >= 0 && xi < i32(p.src_w) && yi >= 0 && yi < i32(p.src_h)) {
                let wx = select(1.0 - sx.y, sx.y, dx == 1);
                let wy = select(1.0 - sy.y, sy.y, dy == 1);
                acc += wx * wy * vec3<f32>(texel(u32(xi), u32(yi)));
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
    let col = taps[idx % p.out_w];
    let row = taps[p.out_w + idx / p.out_w];
    var rgb: vec3<f32>;
    if (p.lens_model == LENS_NONE) {
        rgb = resize_u8(col, row);
    } else {
        let x = (col.pos - p.pinhole_cx) / p.pinhole_fx;
        let y = (row.pos - p.pinhole_cy) / p.pinhole_fy;
        rgb = sample_zero(distort(x, y));
    }
    dst[p.out_off + idx] = rgb.z / 255.0;
    dst[p.out_off + plane + idx] = rgb.y / 255.0;
    dst[p.out_off + 2u * plane + idx] = rgb.x / 255.0;
}
