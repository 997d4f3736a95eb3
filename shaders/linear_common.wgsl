// Declarations shared by mlp.wgsl, linear_sg.wgsl and linear_gpu.wgsl (prepended to each): the
// linear layer's parameters and bindings, and its output store. The weights are (out, in) row-major for
// mlp.wgsl and [in / 4][out][4] for linear_sg.wgsl and linear_gpu.wgsl.

struct LinearParams {
    in4: u32,       // input width / 4
    out_n: u32,
    m: u32,         // samples
    act: u32,       // 0 none, 2 ReLU
    x_off4: u32,    // offsets and sample strides in vec4 (x) and floats (y)
    x_stride4: u32,
    y_off: u32,
    y_stride: u32,
}

@group(0) @binding(0) var<uniform> lp: LinearParams;
@group(0) @binding(1) var<storage, read> lin_x: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> lin_w: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> lin_b: array<f32>;
@group(0) @binding(4) var<storage, read_write> lin_y: array<f32>;

// y[s, o] = act(acc + b[o]) for sample s of output neuron o.
fn store_linear(o: u32, s: u32, acc: f32) {
    var v = acc + lin_b[o];
    if (lp.act == 2u) {
        v = max(v, 0.0);
    }
    lin_y[lp.y_off + s * lp.y_stride + o] = v;
}
