// conv_vec4.wgsl for adapters with subgroups of at least 8 lanes, chosen on CPU adapters
// (lavapipe): the same tile (2 rows x 4 pixels x 8 output channels per invocation), with three
// changes to the loads, which dominate there (the third is SECOND_ROW below).
//
// Why: inside a loop, lavapipe fetches every storage-buffer component lane by lane (about ten
// instructions per lane), even when the address is the same for all lanes. So each lane fetches
// a different one of the 8 output channels' weights of a tap, and subgroupBroadcast hands them
// to every lane (a register shuffle): 1 fetch instead of 8. The input row is fetched as the
// centre vec4 plus only the neighbouring components the taps use, not three whole vec4s.
// conv_vec4_common.wgsl is prepended.

override WG: u32 = 64u;  // invocations per workgroup (Kernel::workgroup_size)

// A tile's two output rows are y and y + SECOND_ROW. With SECOND_ROW == DIL (possible when the height is a
// multiple of 2 * DIL) they share two of their three input rows, so 4 rows are fetched, not 6.
override SECOND_ROW: u32 = 1u;

@group(0) @binding(2) var<storage, read> wts: array<u32>;  // f32 bits, or f16 pairs

// The weight of output channel `oc` at weight row `row` = ic * 9 + tap; `ocp` = padded channels.
fn weight(row: u32, oc: u32, ocp: u32) -> f32 {
    if (HALF) {
        let v = unpack2x16float(wts[(row * ocp + oc) / 2u]);
        return select(v.x, v.y, (oc & 1u) == 1u);
    }
    return bitcast<f32>(wts[row * ocp + oc]);
}

// The taps at x - DIL, x, x + DIL for the 4 pixels of vec4 x4, fetching only the components
// used (zero outside the row).
fn taps(row: u32, x4: i32) -> array<vec4<f32>, 3> {
    if (DIL % 4u == 0u) {
        let s = i32(DIL / 4u);
        return array<vec4<f32>, 3>(load4(row, x4 - s), load4(row, x4), load4(row, x4 + s));
    }
    let c = load4(row, x4);
    let l = u32(max(x4 - 1, 0));
    let r = u32(min(x4 + 1, i32(p.w4) - 1));
    let has_l = x4 > 0;
    let has_r = x4 + 1 < i32(p.w4);
    if (DIL == 1u) {
        let aw = select(0.0, src[row + l].w, has_l);
        let bx = select(0.0, src[row + r].x, has_r);
        return array<vec4<f32>, 3>(vec4<f32>(aw, c.x, c.y, c.z), c, vec4<f32>(c.y, c.z, c.w, bx));
    }
    if (DIL == 2u) {
        let az = select(0.0, src[row + l].z, has_l);
        let aw = select(0.0, src[row + l].w, has_l);
        let bx = select(0.0, src[row + r].x, has_r);
        let by = select(0.0, src[row + r].y, has_r);
        return array<vec4<f32>, 3>(vec4<f32>(az, aw, c.x, c.y), c, vec4<f32>(c.z, c.w, bx, by));
    }
    // DIL == 3
    let a = select(vec3<f32>(0.0), vec3<f32>(src[row + l].y, src[row + l].z, src[row + l].w), has_l);
    let b = select(vec3<f32>(0.0), vec3<f32>(src[row + r].x, src[row + r].y, src[row + r].z), has_r);
    return array<vec4<f32>, 3>(vec4<f32>(a.x, a.y, a.z, c.x), c, vec4<f32>(c.w, b.x, b.y, b.z));
}

// acc[j] += taps[kx] * weight(ky, kx) of output channel 8 og + j, for the three kx of row ky;
// lane j of the subgroup holds that channel's 9 weights in w.
fn accumulate(acc: ptr<function, array<vec4<f32>, 8>>, t: array<vec4<f32>, 3>, w: array<f32, 9>, ky: u32) {
    for (var kx = 0u; kx < 3u; kx++) {
        let q = w[ky * 3u + kx];
        let u = t[kx];
        (*acc)[0] = fma(u, vec4<f32>(subgroupBroadcast(q, 0u)), (*acc)[0]);
        (*acc)[1] = fma(u, vec4<f32>(subgroupBroadcast(q, 1u)), (*acc)[1]);
        (*acc)[2] = fma(u, vec4<f32>(subgroupBroadcast(q, 2u)), (*acc)[2]);
        (*acc)[3] = fma(u, vec4<f32>(subgroupBroadcast(q, 3u)), (*acc)[3]);
        (*acc)[4] = fma(u, vec4<f32>(subgroupBroadcast(q, 4u)), (*acc)[4]);
        (*acc)[5] = fma(u, vec4<f32>(subgroupBroadcast(q, 5u)), (*acc)[5]);
        (*acc)[6] = fma(u, vec4<f32>(subgroupBroadcast(q, 6u)), (*acc)[6]);
        (*acc)[7] = fma(u, vec4<f32>(subgroupBroadcast(q, 7u)), (*acc)[7]);
    }
}

@compute @workgroup_size(WG)
fn main(@builtin(local_invocation_index) lid: u32, @builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(subgroup_invocation_id) lane: u32) {
    // No early return: invocations past the end compute a clamped tile and skip only the store,
    // so every lane takes part in the broadcasts.
    let tiles = (p.h / 2u) * p.w4;
    let tile = lid + WG * (wid.y + wid.z * nwg.y);
    let valid = tile < tiles;
    let t_c = min(tile, tiles - 1u);
    let row_pair = t_c / p.w4;
    let y = (row_pair / SECOND_ROW) * 2u * SECOND_ROW + row_pair % SECOND_ROW;
    let x4 = i32(t_c % p.w4);
    let og = wid.x;
    let ocp = p.oc_vec4 * 4u;
    let slot = og * 8u + (lane & 7u);  // the output channel whose weights this lane fetches
    var a = array<vec4<f32>, 8>();  // row y
    var b = array<vec4<f32>, 8>();  // row y + SECOND_ROW
    let plane4 = p.h * p.w4;
    let d = i32(DIL);
    for (var ic = 0u; ic < p.in_c; ic++) {
        let base = p.in_off4 + ic * plane4;
        let r = ic * 9u;
        let w = array<f32, 9>(weight(r, slot, ocp), weight(r + 1u, slot, ocp), weight(r + 2u, slot, ocp),
                              weight(r + 3u, slot, ocp), weight(r + 4u, slot, ocp), weight(r + 5u, slot, ocp),
                              weight(r + 6u, slot, ocp), weight(r + 7u, slot, ocp), weight(r + 8u, slot, ocp));
        let iy = i32(y) - d;
        if (SECOND_ROW == DIL) {
            // Input row r feeds row y through ky = r and row y + DIL through ky = r - 1.
            let t0 = row_taps(base, iy, x4);
            accumulate(&a, t0, w, 0u);
            let t1 = row_taps(base, iy + d, x4);
            accumulate(&a, t1, w, 1u);
            accumulate(&b, t1, w, 0u);
            let t2 = row_taps(base, iy + 2 * d, x4);
            accumulate(&a, t2, w, 2u);
            accumulate(&b, t2, w, 1u);
            let t3 = row_taps(base, iy + 3 * d, x4);
            accumulate(&b, t3, w, 2u);
        } else {
            for (var ky = 0u; ky < 3u; ky++) {
                let ry = iy + i32(ky) * d;
                accumulate(&a, row_taps(base, ry, x4), w, ky);
                accumulate(&b, row_taps(base, ry + i32(SECOND_ROW), x4), w, ky);
            }
        }
    }
    let oc = og * 8u;
    let pa = y * p.w4 * 4u + u32(x4) * 4u;
    let pb = pa + SECOND_ROW * p.w4 * 4u;
    let bl = bias[og * 2u];
    let bh = bias[og * 2u + 1u];
    let bs = array<f32, 8>(bl.x, bl.y, bl.z, bl.w, bh.x, bh.y, bh.z, bh.w);
    for (var j = 0u; j < 8u; j++) {
        store(a[j], oc + j, pa, bs[j], valid);
        store(b[j], oc + j, pb, bs[j], valid);
    }
}
