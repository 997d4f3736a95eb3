// deconv.wgsl for adapters with subgroups of at least 8 lanes, chosen on CPU adapters: the same
// 2 x 2 block of one input pixel for 2 output channels per invocation, but the 8 weight rows of
// an input channel (2 channels x 4 rows of 4 taps) are fetched one per lane and handed to every
// lane by subgroupBroadcast: 1 vec4 fetch per lane and input channel instead of 8 (on lavapipe
// a fetch in a loop goes lane by lane). The channel pair comes from the workgroup, so all lanes
// of a subgroup share it. deconv_common.wgsl is prepended.

override WG: u32 = 64u;  // invocations per workgroup (Kernel::workgroup_size)

@compute @workgroup_size(WG)
fn main(@builtin(local_invocation_index) lid: u32, @builtin(workgroup_id) wid: vec3<u32>, @builtin(subgroup_invocation_id) lane: u32) {
    // No early return: invocations past the last pixel compute a clamped one and skip only the
    // store, so the broadcasts run in subgroup-uniform control flow, whatever the subgroup size.
    let pixels = p.in_h * p.in_w;
    let idx = lid + WG * wid.y;
    let px = min(idx, pixels - 1u);
    let o0 = 2u * wid.x;
    let o1 = min(o0 + 1u, p.out_c - 1u);
    let a = px / p.in_w;
    let b = px % p.in_w;
    // Lane j fetches weight row j % 4 of channel o0 + j / 4 (o1 for j >= 4).
    let j = lane & 7u;
    let o = select(o0, o1, j >= 4u);
    var acc0 = vec4<f32>(bias[o0]);
    var acc1 = vec4<f32>(bias[o1]);
    for (var i = 0u; i < p.in_c; i++) {
        let mine = wts[(i * p.out_c + o) * 4u + (j & 3u)];
        let w0 = array<vec4<f32>, 4>(subgroupBroadcast(mine, 0u), subgroupBroadcast(mine, 1u),
                                     subgroupBroadcast(mine, 2u), subgroupBroadcast(mine, 3u));
        let w1 = array<vec4<f32>, 4>(subgroupBroadcast(mine, 4u), subgroupBroadcast(mine, 5u),
                                     subgroupBroadcast(mine, 6u), subgroupBroadcast(mine, 7u));
        let base = p.in_off + i * pixels;
        let up = row3(base, i32(a) - 1, i32(b));
        let mid = row3(base, i32(a), i32(b));
        let down = row3(base, i32(a) + 1, i32(b));
        acc0 += block(w0, up, mid, down);
        acc1 += block(w1, up, mid, down);
    }
    if (idx >= pixels) {
        return;
    }
    store(o0, a, b, acc0);
    if (o1 != o0) {
        store(o1, a, b, acc1);
    }
}
