// Copies a run of floats between tensor views, e.g. first-image features into the decoder's
// concatenation buffer.

override WG: u32 = 64u;  // invocations per workgroup (Kernel::workgroup_size)

struct Params {
    n: u32, src_off: u32, dst_off: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> src: array<f32>;
@group(0) @binding(2) var<storage, read_write> dst: array<f32>;

@compute @workgroup_size(WG)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    if (i < p.n) {
        dst[p.dst_off + i] = src[p.src_off + i];
    }
}
