// Decoded 8-bit RGBA image -> network input through a lens: each network pixel is a pixel of
// the crop of the enlarged undistorted pinhole image, sampled bilinearly in float at its
// position in the distorted source (zero outside, cv2.remap's constant border), BGR / 255.
//
// positions holds the source position of every network pixel, row-major
// (ops::preprocess::Undistort::positions: OpenCV's float undistortion maps, built once per
// camera in f64 on the CPU).

@group(0) @binding(2) var<storage, read> positions: array<vec2<f32>>;

@compute @workgroup_size(WG)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let idx = pixel_index(gid, nwg);
    if (idx >= p.out_w * p.out_h) {
        return;
    }
    let pos = positions[idx];
    let base = floor(pos);
    let frac = pos - base;  // exact in f32
    var acc = vec3<f32>(0.0);
    for (var dy = 0; dy < 2; dy++) {
        for (var dx = 0; dx < 2; dx++) {
            let xi = i32(base.x) + dx;
            let yi = i32(base.y) + dy;
            if (xi >= 0 && xi < i32(p.src_w) && yi >= 0 && yi < i32(p.src_h)) {
                let wx = select(1.0 - frac.x, frac.x, dx == 1);
                let wy = select(1.0 - frac.y, frac.y, dy == 1);
                acc += wx * wy * vec3<f32>(texel(u32(xi), u32(yi)));
            }
        }
    }
    store_bgr(idx, acc);
}
