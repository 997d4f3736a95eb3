// Output transform of Winograd F(2x2, 3x3) convolution (see winograd_gemm.wgsl): for each
// output channel and tile, the 4x4 products M become the 2x2 outputs Y = A^T M A, plus bias
// (and a residual), then the activation. Tiles as in winograd_input.wgsl. epilogue.wgsl
// (activation) is prepended.

override WG: u32 = 64u;  // invocations per workgroup (Kernel::workgroup_size)

struct OutputParams {
    out_c: u32,
    h: u32,
    w: u32,
    out_off: u32,
    oc_pad: u32,   // M's channel count
    t_pad: u32,
    tiles_x: u32,
    dil: u32,
    act: u32,
    res_off: u32,  // NO_RESIDUAL for none
}

@group(0) @binding(0) var<uniform> p: OutputParams;
@group(0) @binding(1) var<storage, read> m: array<f32>;
@group(0) @binding(2) var<storage, read> bias: array<f32>;
@group(0) @binding(3) var<storage, read_write> res: array<f32>;
@group(0) @binding(4) var<storage, read_write> dst: array<f32>;

fn store(y: u32, x: u32, plane: u32, v: f32) {
    if (y >= p.h || x >= p.w) {
        return;
    }
    let i = plane + y * p.w + x;
    var r = v;
    if (p.res_off != NO_RESIDUAL) {
        r += res[p.res_off + i];
    }
    dst[p.out_off + i] = activate(r);
}

@compute @workgroup_size(WG)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let idx = gid.x + gid.y * nwg.x * WG;
    let oc = idx / p.t_pad;
    let t = idx % p.t_pad;
    if (oc >= p.out_c) {
        return;
    }
    let slab = p.oc_pad * p.t_pad;
    let i = oc * p.t_pad + t;
    var rows: array<vec4<f32>, 4>;
    for (var r = 0u; r < 4u; r++) {
        let k = 4u * r * slab + i;
        rows[r] = vec4<f32>(m[k], m[k + slab], m[k + 2u * slab], m[k + 3u * slab]);
    }
    // A^T applied to the rows, then to the columns.
    let t0 = rows[0] + rows[1] + rows[2];
    let t1 = rows[1] - rows[2] - rows[3];
    let b = bias[oc];
    let d = p.dil;
    let ty = t / p.tiles_x;
    let tx = t % p.tiles_x;
    let y = (ty / d) * 2u * d + ty % d;
    let x = (tx / d) * 2u * d + tx % d;
    let plane = oc * p.h * p.w;
    store(y, x, plane, t0.x + t0.y + t0.z + b);
    store(y, x + d, plane, t0.y - t0.z - t0.w + b);
    store(y + d, x, plane, t1.x + t1.y + t1.z + b);
    store(y + d, x + d, plane, t1.y - t1.z - t1.w + b);
}
