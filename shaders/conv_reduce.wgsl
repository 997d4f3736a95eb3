// The second step of a split-K convolution (conv_gemm.wgsl): the sum of the K ranges' partial
// sums ([split][oc][pixel]) plus bias and residual, activated, into the output view. One
// invocation per output value. epilogue.wgsl is prepended.

override WG: u32 = 64u;  // invocations per workgroup (Kernel::workgroup_size)

struct Params {
    out_c: u32, pixels: u32, out_off: u32, res_off: u32,
    splits: u32, act: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> partial: array<f32>;
@group(0) @binding(2) var<storage, read> bias: array<f32>;
@group(0) @binding(3) var<storage, read_write> res: array<f32>;
@group(0) @binding(4) var<storage, read_write> dst: array<f32>;

@compute @workgroup_size(WG)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    let values = p.out_c * p.pixels;
    if (i >= values) {
        return;
    }
    var v = 0.0;
    for (var s = 0u; s < p.splits; s++) {
        v += partial[s * values + i];
    }
    v += bias[i / p.pixels];
    if (p.res_off != NO_RESIDUAL) {
        v += res[p.res_off + i];
    }
    dst[p.out_off + i] = activate(v);
}
