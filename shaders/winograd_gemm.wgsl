// The batched product of Winograd F(2x2, 3x3) convolution, for adapters with subgroups of at
// least 8 lanes (chosen on CPU adapters): for each of the 16 transform positions,
//   M[pos][oc][t] = sum_ic U[pos][ic][oc] V[pos][ic][t]
// U holds the transformed weights, V the transformed input tiles (winograd_input.wgsl) and M
// the products that winograd_output.wgsl turns into output pixels. That is 16 multiplies per
// 2x2 output tile and input channel instead of 36.
//
// Each invocation computes 16 output channels (8 without WIDE) for 4 tiles (a vec4) at one
// position. As in conv_vec4_sg.wgsl, each lane fetches the weights of one or two of the
// channels and subgroupBroadcast hands them to the others, because lavapipe fetches
// storage-buffer values lane by lane in a loop. 16 channels x 4 tiles measured 12% faster than
// 8 channels x 8 tiles (fewer tile fetches per multiply, the same 64 accumulators).

override HALF: bool = false;  // U as f16 pairs of output channels in each u32
override WIDE: bool = true;   // 16 output channels per invocation, else 8 (layers of up to 8)

struct GemmParams {
    in_c: u32,    // input channels of the convolution
    v_c: u32,     // channels of the V buffer: a position's slab holds v_c * t4 vec4s
    v_off: u32,   // first input channel within V
    t4: u32,      // tiles / 4
    oc_pad: u32,  // output channels padded to 16: U's and M's channel count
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
    // Invocations past the end compute a clamped vec4 of tiles and skip only the store, so
    // every lane takes part in the broadcasts; only subgroups wholly past the end return at once.
    let idx = lid + 64u * wid.y;
    if (subgroupAll(idx >= p.t4)) {
        return;
    }
    let t = min(idx, p.t4 - 1u);
    let oc0 = wid.x * select(8u, 16u, WIDE);
    let pos = p.pos0 + wid.z;
    let slot = oc0 + (lane & 7u);  // the output channel whose weight this lane fetches (and slot + 8)
    var a = array<vec4<f32>, 8>();  // channels oc0 .. oc0 + 7
    var b = array<vec4<f32>, 8>();  // channels oc0 + 8 .. oc0 + 15 (WIDE)
    var i = (wid.z * p.v_c + p.v_off) * p.t4 + t;
    let row = pos * p.in_c;
    for (var ic = 0u; ic < p.in_c; ic++) {
        let x = v[i];
        i += p.t4;
        let q = weight(row + ic, slot);
        a[0] = fma(x, vec4<f32>(subgroupBroadcast(q, 0u)), a[0]);
        a[1] = fma(x, vec4<f32>(subgroupBroadcast(q, 1u)), a[1]);
        a[2] = fma(x, vec4<f32>(subgroupBroadcast(q, 2u)), a[2]);
        a[3] = fma(x, vec4<f32>(subgroupBroadcast(q, 3u)), a[3]);
        a[4] = fma(x, vec4<f32>(subgroupBroadcast(q, 4u)), a[4]);
        a[5] = fma(x, vec4<f32>(subgroupBroadcast(q, 5u)), a[5]);
        a[6] = fma(x, vec4<f32>(subgroupBroadcast(q, 6u)), a[6]);
        a[7] = fma(x, vec4<f32>(subgroupBroadcast(q, 7u)), a[7]);
        if (WIDE) {
            let r = weight(row + ic, slot + 8u);
            b[0] = fma(x, vec4<f32>(subgroupBroadcast(r, 0u)), b[0]);
            b[1] = fma(x, vec4<f32>(subgroupBroadcast(r, 1u)), b[1]);
            b[2] = fma(x, vec4<f32>(subgroupBroadcast(r, 2u)), b[2]);
            b[3] = fma(x, vec4<f32>(subgroupBroadcast(r, 3u)), b[3]);
            b[4] = fma(x, vec4<f32>(subgroupBroadcast(r, 4u)), b[4]);
            b[5] = fma(x, vec4<f32>(subgroupBroadcast(r, 5u)), b[5]);
            b[6] = fma(x, vec4<f32>(subgroupBroadcast(r, 6u)), b[6]);
            b[7] = fma(x, vec4<f32>(subgroupBroadcast(r, 7u)), b[7]);
        }
    }
    if (idx >= p.t4) {
        return;
    }
    for (var j = 0u; j < 8u; j++) {
        let o = (pos * p.oc_pad + oc0 + j) * p.t4 + t;
        m[o] = a[j];
        if (WIDE) {
            m[o + 8u * p.t4] = b[j];
        }
    }
}
