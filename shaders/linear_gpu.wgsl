// mlp.wgsl's `linear` for GPUs (the gpu kernel set):
//   y[s, o] = act(b[o] + sum_i w[o, i] x[s, i])
// One output neuron of one sample per invocation: a chain of in / 4 vec4 dot products. The
// weights are laid out [in / 4][out][4], so neighbouring invocations (neighbouring neurons) read
// neighbouring vec4s; every invocation of a workgroup reads the same input row (grid y is the
// sample). linear_common.wgsl is prepended.

override WG: u32 = 64u;  // invocations per workgroup (Kernel::workgroup_size)

@compute @workgroup_size(WG)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let o = gid.x;
    let s = gid.y;
    if (o >= lp.out_n || s >= lp.m) {
        return;
    }
    let xrow = lp.x_off4 + s * lp.x_stride4;
    var acc = 0.0;
    for (var i = 0u; i < lp.in4; i++) {
        acc += dot(lin_w[i * lp.out_n + o], lin_x[xrow + i]);
    }
    store_linear(o, s, acc);
}
