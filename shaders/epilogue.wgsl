// The convolution kernels' epilogue (prepended to conv.wgsl, conv_vec4_common.wgsl and
// winograd_output.wgsl): the activation fused after bias and residual, chosen by the kernel's
// `p.act` (0 none, 1 LeakyReLU(0.1), 2 ReLU), and `p.res_off`'s value for no residual.

const NO_RESIDUAL: u32 = 0xffffffffu;

fn activate(v: f32) -> f32 {
    if (p.act == 1u) {
        return select(0.1 * v, v, v > 0.0);
    }
    if (p.act == 2u) {
        return max(v, 0.0);
    }
    return v;
}

fn activate4(v: vec4<f32>) -> vec4<f32> {
    if (p.act == 1u) {
        return select(0.1 * v, v, v > vec4<f32>(0.0));
    }
    if (p.act == 2u) {
        return max(v, vec4<f32>(0.0));
    }
    return v;
}
