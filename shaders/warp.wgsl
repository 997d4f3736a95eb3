// PWC-Net backward warp: out[c, y, x] = bilinear sample of src[c] at (x + s fx, y + s fy), pixel
// centres at integers, zero outside; the whole pixel is zeroed unless the same sample of an
// all-ones image (the sum of in-image corner weights) is >= 0.9999.

override WG: u32 = 64u;  // invocations per workgroup (Kernel::workgroup_size)

// plane_common.wgsl (parameters and bindings) is prepended.

@compute @workgroup_size(WG)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let plane = p.h * p.w;
    let pix = gid.x;
    if (pix >= plane) {
        return;
    }
    let sx = f32(pix % p.w) + p.scale * second[p.second_off + pix];
    let sy = f32(pix / p.w) + p.scale * second[p.second_off + plane + pix];
    let fx0 = floor(sx);
    let fy0 = floor(sy);
    let ax = sx - fx0;
    let ay = sy - fy0;
    let x0 = i32(fx0);
    let y0 = i32(fy0);
    // Corner weights, zeroed for corners outside the image.
    let in_x0 = x0 >= 0 && x0 < i32(p.w);
    let in_x1 = x0 + 1 >= 0 && x0 + 1 < i32(p.w);
    let in_y0 = y0 >= 0 && y0 < i32(p.h);
    let in_y1 = y0 + 1 >= 0 && y0 + 1 < i32(p.h);
    let w00 = select(0.0, (1.0 - ax) * (1.0 - ay), in_x0 && in_y0);
    let w01 = select(0.0, ax * (1.0 - ay), in_x1 && in_y0);
    let w10 = select(0.0, (1.0 - ax) * ay, in_x0 && in_y1);
    let w11 = select(0.0, ax * ay, in_x1 && in_y1);
    let mask = w00 + w01 + w10 + w11;
    if (mask < 0.9999) {
        for (var c = 0u; c < p.c; c++) {
            dst[p.out_off + c * plane + pix] = 0.0;
        }
        return;
    }
    // Clamped indices are only read where their weight is non-zero.
    let cx0 = u32(clamp(x0, 0, i32(p.w) - 1));
    let cx1 = u32(clamp(x0 + 1, 0, i32(p.w) - 1));
    let cy0 = u32(clamp(y0, 0, i32(p.h) - 1));
    let cy1 = u32(clamp(y0 + 1, 0, i32(p.h) - 1));
    for (var c = 0u; c < p.c; c++) {
        let base = p.first_off + c * plane;
        let v = w00 * first[base + cy0 * p.w + cx0] + w01 * first[base + cy0 * p.w + cx1]
              + w10 * first[base + cy1 * p.w + cx0] + w11 * first[base + cy1 * p.w + cx1];
        dst[p.out_off + c * plane + pix] = v;
    }
}
