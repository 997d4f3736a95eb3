// Decoded 8-bit RGBA image -> network input: BGR / 255 of the centre crop of the (possibly
// enlarged) image, OpenCV's 8-bit INTER_LINEAR resize bit for bit (spec section 2: integer
// horizontal sums, then its vectorised vertical pass with its shifts), divided by 255.
//
// taps holds the crop's columns, then its rows (ops::preprocess::Crop::column_taps, row_taps):
// the two source pixels and 11-bit weights of each enlarged-image pixel (weight 2048 on the
// pixel itself without enlargement).

struct Tap {
    i0: u32,
    i1: u32,
    w0: i32,
    w1: i32,
}

@group(0) @binding(2) var<storage, read> taps: array<Tap>;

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

@compute @workgroup_size(WG)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let idx = pixel_index(gid, nwg);
    if (idx >= p.out_w * p.out_h) {
        return;
    }
    store_bgr(idx, resize_u8(taps[idx % p.out_w], taps[p.out_w + idx / p.out_w]));
}
