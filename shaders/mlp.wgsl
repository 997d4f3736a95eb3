// The flow-matching vector field for m samples at once (spec section 4), as three entry points:
//   linear:    y[s, o] = act(b[o] + sum_i w[o, i] x[s, i])            (emb_map.1/2, heads' first layer)
//   embed:     h[s, o] = relu(g[o] + tau a[o] + sum_k c[o, k] x[s, k])  (emb_map.0 with the feature
//              part g computed once per pair and the time/noise embeddings folded in at load)
//   head_step: the heads' last two layers for one sample per workgroup, fused with the midpoint
//              update target = base + coef * u (or u itself when coef is NaN-free "output" mode).
// Widths are multiples of 4 so rows load as vec4.

override WG: u32 = 64u;  // invocations per workgroup (Kernel::workgroup_size)

// linear_common.wgsl (parameters, bindings, store) is prepended.

// One output neuron for 4 samples per invocation: each weight row is read ceil(m / 4) times.
@compute @workgroup_size(WG)
fn linear(@builtin(global_invocation_id) gid: vec3<u32>) {
    let o = gid.x;
    if (o >= lp.out_n) {
        return;
    }
    let s0 = gid.y * 4u;
    let last = lp.m - 1u;
    let r0 = lp.x_off4 + min(s0, last) * lp.x_stride4;
    let r1 = lp.x_off4 + min(s0 + 1u, last) * lp.x_stride4;
    let r2 = lp.x_off4 + min(s0 + 2u, last) * lp.x_stride4;
    let r3 = lp.x_off4 + min(s0 + 3u, last) * lp.x_stride4;
    var acc = vec4<f32>(0.0);
    let wrow = o * lp.in4;
    for (var i = 0u; i < lp.in4; i++) {
        let w = lin_w[wrow + i];
        acc += vec4<f32>(dot(w, lin_x[r0 + i]), dot(w, lin_x[r1 + i]), dot(w, lin_x[r2 + i]), dot(w, lin_x[r3 + i]));
    }
    for (var j = 0u; j < 4u; j++) {
        let s = s0 + j;
        if (s < lp.m) {
            store_linear(o, s, acc[j]);
        }
    }
}

struct EmbedParams {
    out_n: u32,
    m: u32,
    x_off: u32,  // ODE state (m x 6) offset in the state buffer
    tau: f32,
}

@group(0) @binding(0) var<uniform> ep: EmbedParams;
@group(0) @binding(1) var<storage, read> emb_state: array<f32>;
@group(0) @binding(2) var<storage, read> emb_g: array<f32>;   // per-pair constant, out_n
@group(0) @binding(3) var<storage, read> emb_ac: array<f32>;  // out_n x 7: [a, c0..c5]
@group(0) @binding(4) var<storage, read_write> emb_h: array<f32>;

@compute @workgroup_size(WG)
fn embed(@builtin(global_invocation_id) gid: vec3<u32>) {
    let o = gid.x;
    let s = gid.y;
    if (o >= ep.out_n || s >= ep.m) {
        return;
    }
    var v = emb_g[o] + ep.tau * emb_ac[o * 7u];
    for (var k = 0u; k < 6u; k++) {
        v += emb_ac[o * 7u + 1u + k] * emb_state[ep.x_off + s * 6u + k];
    }
    emb_h[s * ep.out_n + o] = max(v, 0.0);
}

struct StepParams {
    m: u32,
    base_off: u32,    // state read as x (ignored in output mode)
    target_off: u32,  // where base + coef * u (or u) is written
    output_mode: u32, // 1: write u itself (regression); 0: midpoint update
    coef: f32,
}

// Packed tail weights: w2t (32x128), w2r (32x128), b2t (32), b2r (32), w3t (3x32), w3r (3x32), b3t (3), b3r (3).
const W2R: u32 = 4096u;
const B2T: u32 = 8192u;
const B2R: u32 = 8224u;
const W3T: u32 = 8256u;
const W3R: u32 = 8352u;
const B3T: u32 = 8448u;
const B3R: u32 = 8451u;

@group(0) @binding(0) var<uniform> sp: StepParams;
@group(0) @binding(1) var<storage, read> step_h1: array<f32>;  // m x 256: trans hidden | rot hidden
@group(0) @binding(2) var<storage, read> step_w: array<f32>;
@group(0) @binding(3) var<storage, read_write> step_state: array<f32>;

var<workgroup> hidden: array<f32, 64>;

@compute @workgroup_size(WG)
fn head_step(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) t: u32) {
    let s = wid.x;
    // Second head layer: 32 trans rows then 32 rot rows, ReLU.
    let rot = t >= 32u;
    let row = t % 32u;
    let w_off = select(0u, W2R, rot) + row * 128u;
    let h_off = s * 256u + select(0u, 128u, rot);
    var acc = step_w[select(B2T, B2R, rot) + row];
    for (var i = 0u; i < 128u; i++) {
        acc += step_w[w_off + i] * step_h1[h_off + i];
    }
    hidden[t] = max(acc, 0.0);
    workgroupBarrier();
    if (t < 6u) {
        let r = t >= 3u;
        let k = t % 3u;
        var u = step_w[select(B3T, B3R, r) + k];
        let w3 = select(W3T, W3R, r) + k * 32u;
        let hb = select(0u, 32u, r);
        for (var i = 0u; i < 32u; i++) {
            u += step_w[w3 + i] * hidden[hb + i];
        }
        if (sp.output_mode == 1u) {
            step_state[sp.target_off + s * 6u + t] = u;
        } else {
            step_state[sp.target_off + s * 6u + t] = step_state[sp.base_off + s * 6u + t] + sp.coef * u;
        }
    }
}
