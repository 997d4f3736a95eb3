// The batched product of Winograd F(2x2, 3x3) convolution, for adapters with subgroups of at
// least 8 lanes (chosen on CPU adapters): for each of the 16 transform positions,
//   M[pos][oc][t] = sum_ic U[pos][ic][oc] V[pos][ic][t]
// U holds the transformed weights, V the transformed input tiles (winograd_input.wgsl) and M
// the products that winograd_output.wgsl turns into output pixels. That is 16 multiplies per
// 2x2 output tile and input channel instead of 36.
//
// Each invocation computes 8 output channels for 8 tiles (two vec4s) at one position. As in
// conv_vec4_sg.wgsl, each lane fetches the weight of one of the 8 channels and subgroupBroadcast
// hands it to the others, because lavapipe fetches storage-buffer values lane by lane in a loop.

override HALF: bool = false;  // U as f16 pairs of output channels in each u32

struct GemmParams {
    in_c: u32,    // input channels of the convolution
    v_c: u32,     // channels of the V buffer: a position's slab holds v_c * t4 vec4s
    v_off: u32,   // first input channel within V
    t4: u32,      // tiles / 4, even
    oc_pad: u32,  // output channels padded to 8: U's and M's channel count
    pos0: u32,    // first position of this dispatch; the V binding starts at its slab
    pad0: u32,
    pad1: u32,
}

@group(0) @binding(0) var<uniform> p: GemmParams;
@group(0) @binding(1) var<storage, read> v: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> u: array<u32>;  // f32 bits, or f16 pairs
@group(0) @binding(3) var<storage, read_write> m: array<vec4<f32>>;

// U at row = pos * in_c + ic for output channel oc.
fn weight(row: u32, oc: u32) -> f32 {
    if (HALF) {
        let x = unpack2x16float(u[(row * p.oc_pad + oc) / 2u]);
        return select(x.x, x.y, (oc & 1u) == 1u);
    }
    return bitcast<f32>(u[row * p.oc_pad + oc]);
}

@compute @workgroup_size(64)
fn main(@builtin(local_invocation_index) lid: u32, @builtin(workgroup_id) wid: vec3<u32>, @builtin(subgroup_invocation_id) lane: u32) {
    // Invocations past the end compute clamped tiles and skip only the store, so every lane
    // takes part in the broadcasts; only subgroups wholly past the end return at once.
    let pairs = p.t4 / 2u;
    let idx = lid + 64u * wid.y;
    if (subgroupAll(idx >= pairs)) {
        return;
    }
    let t = min(idx, pairs - 1u) * 2u;
    let og = wid.x;
    let pos = p.pos0 + wid.z;
    let slot = og * 8u + (lane & 7u);
    var a = array<vec4<f32>, 8>();
    var b = array<vec4<f32>, 8>();
    var i = (wid.z * p.v_c + p.v_off) * p.t4 + t;
    let row = pos * p.in_c;
    for (var ic = 0u; ic < p.in_c; ic++) {
        let q = weight(row + ic, slot);
        let x = v[i];
        let y = v[i + 1u];
        i += p.t4;
        let q0 = vec4<f32>(subgroupBroadcast(q, 0u));
        let q1 = vec4<f32>(subgroupBroadcast(q, 1u));
        let q2 = vec4<f32>(subgroupBroadcast(q, 2u));
        let q3 = vec4<f32>(subgroupBroadcast(q, 3u));
        let q4 = vec4<f32>(subgroupBroadcast(q, 4u));
        let q5 = vec4<f32>(subgroupBroadcast(q, 5u));
        let q6 = vec4<f32>(subgroupBroadcast(q, 6u));
        let q7 = vec4<f32>(subgroupBroadcast(q, 7u));
        a[0] = fma(x, q0, a[0]);
        a[1] = fma(x, q1, a[1]);
        a[2] = fma(x, q2, a[2]);
        a[3] = fma(x, q3, a[3]);
        a[4] = fma(x, q4, a[4]);
        a[5] = fma(x, q5, a[5]);
        a[6] = fma(x, q6, a[6]);
        a[7] = fma(x, q7, a[7]);
        b[0] = fma(y, q0, b[0]);
        b[1] = fma(y, q1, b[1]);
        b[2] = fma(y, q2, b[2]);
        b[3] = fma(y, q3, b[3]);
        b[4] = fma(y, q4, b[4]);
        b[5] = fma(y, q5, b[5]);
        b[6] = fma(y, q6, b[6]);
        b[7] = fma(y, q7, b[7]);
    }
    if (idx >= pairs) {
        return;
    }
    for (var j = 0u; j < 8u; j++) {
        let o = (pos * p.oc_pad + og * 8u + j) * p.t4 + t;
        m[o] = a[j];
        m[o + 1u] = b[j];
    }
}
