// Transposed convolution, kernel 4, stride 2, padding 1 (PWC-Net's deconv and upfeat):
// out[o, y, x] = bias[o] + sum_{i, ky, kx : y = 2 iy - 1 + ky, x = 2 ix - 1 + kx} w[i, o, ky, kx] in[i, iy, ix].
// Output (2a + r, 2b + c) takes ky in {1, 3} (rows a, a - 1) for r = 0 and {0, 2} (rows a + 1, a)
// for r = 1, and the same for columns. So each invocation computes the 2 x 2 block of input
// pixel (a, b) for 2 output channels from the 3 x 3 inputs around it: per input channel 9 input
// and 8 weight-row fetches for 32 multiply-adds (fetches dominate on CPU adapters).
// Weights stay in PyTorch layout (in, out, 4, 4): one vec4 per (i, o, ky) holds the 4 kx.

override WG: u32 = 64u;  // invocations per workgroup (Kernel::workgroup_size)

// deconv_common.wgsl is prepended.

fn weight_rows(i: u32, o: u32) -> array<vec4<f32>, 4> {
    let q = (i * p.out_c + o) * 4u;
    return array<vec4<f32>, 4>(wts[q], wts[q + 1u], wts[q + 2u], wts[q + 3u]);
}

@compute @workgroup_size(WG)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let idx = gid.x + gid.y * nwg.x * WG;
    let pixels = p.in_h * p.in_w;
    let pairs = (p.out_c + 1u) / 2u;
    if (idx >= pairs * pixels) {
        return;
    }
    let o0 = 2u * (idx / pixels);
    let o1 = min(o0 + 1u, p.out_c - 1u);
    let a = (idx % pixels) / p.in_w;
    let b = idx % p.in_w;
    var acc0 = vec4<f32>(bias[o0]);
    var acc1 = vec4<f32>(bias[o1]);
    for (var i = 0u; i < p.in_c; i++) {
        let base = p.in_off + i * pixels;
        let up = row3(base, i32(a) - 1, i32(b));
        let mid = row3(base, i32(a), i32(b));
        let down = row3(base, i32(a) + 1, i32(b));
        acc0 += block(weight_rows(i, o0), up, mid, down);
        acc1 += block(weight_rows(i, o1), up, mid, down);
    }
    store(o0, a, b, acc0);
    if (o1 != o0) {
        store(o1, a, b, acc1);
    }
}
