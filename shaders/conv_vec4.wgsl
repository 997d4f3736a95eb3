// Fast path of the 3x3 convolution for stride 1, widths a multiple of 4, even heights and view
// offsets a multiple of 4 (every dense-block, predict and context conv of PWC-Net at 448x640
// but level 6). Each invocation computes 2 rows x 4 adjacent pixels (one vec4) x 8 output
// channels, so every weight broadcast feeds 8 pixels.
//
// Why this shape: on CPU adapters (lavapipe) a storage-buffer load costs a loop over the SIMD
// lanes (inside a loop even at an address uniform over the workgroup). Loading the input row as
// whole vec4s makes one such loop fetch 4 pixels, and the three taps of a row are recombined
// from at most three vec4s for free; each weight vec4 feeds 8 pixels. Dilation is a pipeline
// constant so the tap recombination folds away. conv_vec4_sg.wgsl is the variant CPU adapters
// take. conv_vec4_common.wgsl and conv_weights8.wgsl (the weights binding and weights8) are
// prepended.

override WG: u32 = 64u;  // invocations per workgroup (Kernel::workgroup_size)

// The taps at x - DIL, x, x + DIL for the 4 pixels of vec4 x4.
fn taps(row: u32, x4: i32) -> array<vec4<f32>, 3> {
    if (DIL % 4u == 0u) {
        let s = i32(DIL / 4u);
        return array<vec4<f32>, 3>(load4(row, x4 - s), load4(row, x4), load4(row, x4 + s));
    }
    let a = load4(row, x4 - 1);
    let c = load4(row, x4);
    let b = load4(row, x4 + 1);
    if (DIL == 1u) {
        return array<vec4<f32>, 3>(vec4<f32>(a.w, c.x, c.y, c.z), c, vec4<f32>(c.y, c.z, c.w, b.x));
    }
    if (DIL == 2u) {
        return array<vec4<f32>, 3>(vec4<f32>(a.z, a.w, c.x, c.y), c, vec4<f32>(c.z, c.w, b.x, b.y));
    }
    return array<vec4<f32>, 3>(vec4<f32>(a.y, a.z, a.w, c.x), c, vec4<f32>(c.w, b.x, b.y, b.z));
}

@compute @workgroup_size(WG)
fn main(@builtin(local_invocation_index) lid: u32, @builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    // No early return: invocations past the end compute a clamped tile and skip only the store,
    // so control flow stays uniform.
    let tiles = (p.h / 2u) * p.w4;
    let tile = lid + WG * (wid.y + wid.z * nwg.y);
    let valid = tile < tiles;
    let t_c = min(tile, tiles - 1u);
    let y = 2u * (t_c / p.w4);
    let x4 = i32(t_c % p.w4);
    let og = wid.x;  // the same for the workgroup, so are its weight loads
    var a0 = vec4<f32>(0.0); var a1 = vec4<f32>(0.0); var a2 = vec4<f32>(0.0); var a3 = vec4<f32>(0.0);
    var a4 = vec4<f32>(0.0); var a5 = vec4<f32>(0.0); var a6 = vec4<f32>(0.0); var a7 = vec4<f32>(0.0);
    var b0 = vec4<f32>(0.0); var b1 = vec4<f32>(0.0); var b2 = vec4<f32>(0.0); var b3 = vec4<f32>(0.0);
    var b4 = vec4<f32>(0.0); var b5 = vec4<f32>(0.0); var b6 = vec4<f32>(0.0); var b7 = vec4<f32>(0.0);
    let plane4 = p.h * p.w4;
    for (var ic = 0u; ic < p.in_c; ic++) {
        let base = p.in_off4 + ic * plane4;
        for (var ky = 0u; ky < 3u; ky++) {
            let iy = i32(y) + (i32(ky) - 1) * i32(DIL);
            let ta = row_taps(base, iy, x4);
            let tb = row_taps(base, iy + 1, x4);
            for (var kx = 0u; kx < 3u; kx++) {
                let w8 = weights8(ic * 9u + ky * 3u + kx, og);
                let lo = w8[0];
                let hi = w8[1];
                let u = ta[kx];
                let v = tb[kx];
                a0 = fma(u, vec4<f32>(lo.x), a0); a1 = fma(u, vec4<f32>(lo.y), a1); a2 = fma(u, vec4<f32>(lo.z), a2); a3 = fma(u, vec4<f32>(lo.w), a3);
                a4 = fma(u, vec4<f32>(hi.x), a4); a5 = fma(u, vec4<f32>(hi.y), a5); a6 = fma(u, vec4<f32>(hi.z), a6); a7 = fma(u, vec4<f32>(hi.w), a7);
                b0 = fma(v, vec4<f32>(lo.x), b0); b1 = fma(v, vec4<f32>(lo.y), b1); b2 = fma(v, vec4<f32>(lo.z), b2); b3 = fma(v, vec4<f32>(lo.w), b3);
                b4 = fma(v, vec4<f32>(hi.x), b4); b5 = fma(v, vec4<f32>(hi.y), b5); b6 = fma(v, vec4<f32>(hi.z), b6); b7 = fma(v, vec4<f32>(hi.w), b7);
            }
        }
    }
    let oc = og * 8u;
    let pa = y * p.w4 * 4u + u32(x4) * 4u;
    let pb = pa + p.w4 * 4u;
    let bl = bias[og * 2u];
    let bh = bias[og * 2u + 1u];
    store(a0, oc, pa, bl.x, valid); store(a1, oc + 1u, pa, bl.y, valid); store(a2, oc + 2u, pa, bl.z, valid); store(a3, oc + 3u, pa, bl.w, valid);
    store(a4, oc + 4u, pa, bh.x, valid); store(a5, oc + 5u, pa, bh.y, valid); store(a6, oc + 6u, pa, bh.z, valid); store(a7, oc + 7u, pa, bh.w, valid);
    store(b0, oc, pb, bl.x, valid); store(b1, oc + 1u, pb, bl.y, valid); store(b2, oc + 2u, pb, bl.z, valid); store(b3, oc + 3u, pb, bl.w, valid);
    store(b4, oc + 4u, pb, bh.x, valid); store(b5, oc + 5u, pb, bh.y, valid); store(b6, oc + 6u, pb, bh.z, valid); store(b7, oc + 7u, pb, bh.w, valid);
}
