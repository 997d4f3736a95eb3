// The weight fetch shared by conv.wgsl and conv_vec4.wgsl (prepended to each): both lay the
// weights out [ic][ky][kx][oc padded to 8] and read the 8 output channels of a workgroup as two
// vec4s, or as one vec4 of f16 pairs when the kernel's HALF is set.

@group(0) @binding(2) var<storage, read> wts: array<vec4<u32>>;  // f32 bits, or f16 pairs

// The weights of output channels 8 og .. 8 og + 7 at weight row `row` = (ic * k + ky) * k + kx
// (k = 3 in conv_vec4.wgsl).
fn weights8(row: u32, og: u32) -> array<vec4<f32>, 2> {
    if (HALF) {
        let q = wts[row * (p.oc_vec4 / 2u) + og];
        return array<vec4<f32>, 2>(vec4<f32>(unpack2x16float(q.x), unpack2x16float(q.y)),
                                   vec4<f32>(unpack2x16float(q.z), unpack2x16float(q.w)));
    }
    let i = row * p.oc_vec4 + og * 2u;
    return array<vec4<f32>, 2>(bitcast<vec4<f32>>(wts[i]), bitcast<vec4<f32>>(wts[i + 1u]));
}
