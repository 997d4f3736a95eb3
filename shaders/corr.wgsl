// PWC-Net cost volume, max displacement 4: channel k = (dy + 4) * 9 + (dx + 4) holds
// LeakyReLU_0.1((1/C) sum_c a[c, y, x] b[c, y + dy, x + dx]), zero where b is sampled outside.
// One invocation per (pixel, dy) accumulates the 9 dx values of that row of displacements.

override WG: u32 = 64u;  // invocations per workgroup (Kernel::workgroup_size)

// plane_common.wgsl (parameters and bindings) is prepended.

@compute @workgroup_size(WG)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let plane = p.h * p.w;
    let pix = gid.x;
    if (pix >= plane) {
        return;
    }
    let dyi = gid.y;  // 0..8
    let y = i32(pix / p.w);
    let x = i32(pix % p.w);
    let yy = y + i32(dyi) - 4;
    var acc: array<f32, 9>;
    if (yy >= 0 && yy < i32(p.h)) {
        for (var c = 0u; c < p.c; c++) {
            let av = first[p.first_off + c * plane + pix];
            let row = p.second_off + c * plane + u32(yy) * p.w;
            for (var d = 0; d < 9; d++) {
                let xx = x + d - 4;
                if (xx >= 0 && xx < i32(p.w)) {
                    acc[d] += av * second[row + u32(xx)];
                }
            }
        }
    }
    let inv_c = 1.0 / f32(p.c);
    for (var d = 0u; d < 9u; d++) {
        let v = acc[d] * inv_c;
        dst[p.out_off + (dyi * 9u + d) * plane + pix] = select(0.1 * v, v, v > 0.0);
    }
}
