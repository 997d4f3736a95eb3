// What conv_gemm.wgsl and conv_narrow.wgsl share: the parameters, the bindings other than the
// weights (each lays them out for its loads), and how an output is stored.

struct Params {
    in_c: u32, in_h: u32, in_w: u32, in_off: u32,
    out_c: u32, out_h: u32, out_w: u32, out_off: u32,
    stride: u32, pad: u32, dil: u32, ksize: u32,
    act: u32,
    oc_pad: u32,   // the weights' row length: output channels padded to 8
    res_off: u32,  // NO_RESIDUAL for none
    k_split: u32,  // K per split (whole K steps; for conv_narrow.wgsl, whole channels)
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read_write> src: array<f32>;
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read_write> res: array<f32>;
@group(0) @binding(5) var<storage, read_write> dst: array<f32>;  // the output, or partial sums

// The sum of channel oc at pixel n: where the dispatch covers only part of K, its partial sum
// for K range z (conv_reduce.wgsl finishes it); else with bias, residual and activation.
fn store_output(z: u32, oc: u32, n: u32, sum: f32) {
    let pixels = p.out_h * p.out_w;
    if (p.k_split < p.in_c * p.ksize * p.ksize) {
        dst[(z * p.out_c + oc) * pixels + n] = sum;
        return;
    }
    var v = sum + bias[oc];
    if (p.res_off != NO_RESIDUAL) {
        v += res[p.res_off + oc * pixels + n];
    }
    dst[p.out_off + oc * pixels + n] = activate(v);
}
