// mlp.wgsl's `linear` for adapters with subgroups of at least 8 lanes, chosen on CPU adapters:
//   y[s, o] = act(b[o] + sum_i w[o, i] x[s, i])
// Each invocation computes one output neuron for 8 samples. The lanes of a subgroup are
// neighbouring neurons: each fetches its own weights (laid out [in / 4][out][4] so the lanes'
// vec4s are adjacent), and lanes 0..7 fetch the input rows of the 8 samples (wider subgroups
// repeat them), which subgroupBroadcast hands to the others. On lavapipe a fetch inside a loop
// costs about ten instructions per lane and component, so this is 2 vec4 fetches per 4 inputs
// and 8 samples instead of 10 in mlp.wgsl.

override WG: u32 = 64u;  // invocations per workgroup (Kernel::workgroup_size)

// linear_common.wgsl (parameters, bindings, store) is prepended.

@compute @workgroup_size(WG)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(subgroup_invocation_id) lane: u32) {
    // No early return: every lane takes part in the broadcasts; lanes past the end compute a
    // clamped neuron and store nothing.
    let o = min(gid.x, lp.out_n - 1u);
    let s0 = gid.y * 8u;
    let xrow = lp.x_off4 + min(s0 + (lane & 7u), lp.m - 1u) * lp.x_stride4;
    var acc = array<f32, 8>();
    for (var i = 0u; i < lp.in4; i++) {
        let w = lin_w[i * lp.out_n + o];
        let x = lin_x[xrow + i];
        acc[0] += dot(w, vec4<f32>(subgroupBroadcast(x.x, 0u), subgroupBroadcast(x.y, 0u), subgroupBroadcast(x.z, 0u), subgroupBroadcast(x.w, 0u)));
        acc[1] += dot(w, vec4<f32>(subgroupBroadcast(x.x, 1u), subgroupBroadcast(x.y, 1u), subgroupBroadcast(x.z, 1u), subgroupBroadcast(x.w, 1u)));
        acc[2] += dot(w, vec4<f32>(subgroupBroadcast(x.x, 2u), subgroupBroadcast(x.y, 2u), subgroupBroadcast(x.z, 2u), subgroupBroadcast(x.w, 2u)));
        acc[3] += dot(w, vec4<f32>(subgroupBroadcast(x.x, 3u), subgroupBroadcast(x.y, 3u), subgroupBroadcast(x.z, 3u), subgroupBroadcast(x.w, 3u)));
        acc[4] += dot(w, vec4<f32>(subgroupBroadcast(x.x, 4u), subgroupBroadcast(x.y, 4u), subgroupBroadcast(x.z, 4u), subgroupBroadcast(x.w, 4u)));
        acc[5] += dot(w, vec4<f32>(subgroupBroadcast(x.x, 5u), subgroupBroadcast(x.y, 5u), subgroupBroadcast(x.z, 5u), subgroupBroadcast(x.w, 5u)));
        acc[6] += dot(w, vec4<f32>(subgroupBroadcast(x.x, 6u), subgroupBroadcast(x.y, 6u), subgroupBroadcast(x.z, 6u), subgroupBroadcast(x.w, 6u)));
        acc[7] += dot(w, vec4<f32>(subgroupBroadcast(x.x, 7u), subgroupBroadcast(x.y, 7u), subgroupBroadcast(x.z, 7u), subgroupBroadcast(x.w, 7u)));
    }
    if (gid.x >= lp.out_n) {
        return;
    }
    for (var j = 0u; j < 8u; j++) {
        let s = s0 + j;
        if (s < lp.m) {
            store_linear(o, s, acc[j]);
        }
    }
}
