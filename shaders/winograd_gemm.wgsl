// The batched product of Winograd F(2x2, 3x3) convolution, for adapters with subgroups of at
// least 8 lanes (chosen on CPU adapters): for each of the 16 transform positions,
//   M[pos][oc][t] = sum_ic U[pos][ic][oc] V[pos][ic][t]
// U holds the transformed weights, V the transformed input tiles (winograd_input.wgsl) and M
// the products that winograd_output.wgsl turns into output pixels. That is 16 multiplies per
// 2x2 output tile and input channel instead of 36.
//
// Each invocation computes 16 output channels (CHANNELS: 8 for layers of up to 8) for 4 tiles (a vec4) at one
// position. As in conv_vec4_sg.wgsl, each lane fetches the weights of one or two of the
// channels and subgroupBroadcast hands them to the others, because lavapipe fetches
// storage-buffer values lane by lane in a loop. 16 channels x 4 tiles measured 12% faster than
// 8 channels x 8 tiles (fewer tile fetches per multiply, the same 64 accumulators).

override WG: u32 = 64u;  // invocations per workgroup (Kernel::workgroup_size)

override HALF: bool = false;  // U as f16 pairs of output channels in each u32
override CHANNELS: u32 = 16u;  // output channels per invocation: 16, or 8 (layers of up to 8)

struct GemmParams {
    in_c: u32,    // input channels of the convolution
    v_c: u32,     // channels of the V buffer: a position's slab holds v_c * tile_vec4s vec4s
    v_off: u32,   // first input channel within V
    tile_vec4s: u32,  // tiles / 4
    oc_pad: u32,  // output channels padded to 16: U's and M's channel count
    pos0: u32,    // first position of this dispatch; the V binding starts at its slab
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

// acc[j] += x * (the weight lane j fetched), for the 8 channels of one fetch. subgroupBroadcast
// takes a constant lane, hence the unrolled lines.
fn accumulate(acc: ptr<function, array<vec4<f32>, 8>>, x: vec4<f32>, q: f32) {
    (*acc)[0] = fma(x, vec4<f32>(subgroupBroadcast(q, 0u)), (*acc)[0]);
    (*acc)[1] = fma(x, vec4<f32>(subgroupBroadcast(q, 1u)), (*acc)[1]);
    (*acc)[2] = fma(x, vec4<f32>(subgroupBroadcast(q, 2u)), (*acc)[2]);
    (*acc)[3] = fma(x, vec4<f32>(subgroupBroadcast(q, 3u)), (*acc)[3]);
    (*acc)[4] = fma(x, vec4<f32>(subgroupBroadcast(q, 4u)), (*acc)[4]);
    (*acc)[5] = fma(x, vec4<f32>(subgroupBroadcast(q, 5u)), (*acc)[5]);
    (*acc)[6] = fma(x, vec4<f32>(subgroupBroadcast(q, 6u)), (*acc)[6]);
    (*acc)[7] = fma(x, vec4<f32>(subgroupBroadcast(q, 7u)), (*acc)[7]);
}

@compute @workgroup_size(WG)
fn main(@builtin(local_invocation_index) lid: u32, @builtin(workgroup_id) wid: vec3<u32>, @builtin(subgroup_invocation_id) lane: u32) {
    // No early return: invocations past the end compute a clamped vec4 of tiles and skip only
    // the store, so the broadcasts run in subgroup-uniform control flow. WG divides the tile
    // count where it can (ops::conv::winograd), so few invocations are past the end.
    let idx = lid + WG * wid.y;
    let t = min(idx, p.tile_vec4s - 1u);
    let oc0 = wid.x * CHANNELS;
    let pos = p.pos0 + wid.z;
    let slot = oc0 + (lane & 7u);  // the output channel whose weight this lane fetches (and slot + 8)
    var a = array<vec4<f32>, 8>();  // channels oc0 .. oc0 + 7
    var b = array<vec4<f32>, 8>();  // channels oc0 + 8 .. oc0 + 15 (CHANNELS == 16)
    var i = (wid.z * p.v_c + p.v_off) * p.tile_vec4s + t;
    let row = pos * p.in_c;
    for (var ic = 0u; ic < p.in_c; ic++) {
        let x = v[i];
        i += p.tile_vec4s;
        let q = weight(row + ic, slot);
        accumulate(&a, x, q);
        if (CHANNELS == 16) {
            let r = weight(row + ic, slot + 8u);
            accumulate(&b, x, r);
        }
    }
    if (idx >= p.tile_vec4s) {
        return;
    }
    for (var j = 0u; j < 8u; j++) {
        let o = (pos * p.oc_pad + oc0 + j) * p.tile_vec4s + t;
        m[o] = a[j];
        if (CHANNELS == 16) {
            m[o + 8u * p.tile_vec4s] = b[j];
        }
    }
}
