// Declarations shared by preprocess.wgsl and undistort.wgsl (prepended to each): one invocation
// per network pixel, reading a decoded 8-bit RGBA image (one u32 per pixel) and writing the
// 3 x out_h x out_w network input in BGR / 255. Binding 2 is each kernel's own table.

override WG: u32 = 64u;  // invocations per workgroup (Kernel::workgroup_size)

struct Params {
    src_w: u32, src_h: u32, out_w: u32, out_h: u32,
    out_off: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> img: array<u32>;
@group(0) @binding(3) var<storage, read_write> dst: array<f32>;

fn texel(x: u32, y: u32) -> vec3<i32> {
    let v = img[y * p.src_w + x];
    return vec3<i32>(i32(v & 0xffu), i32((v >> 8u) & 0xffu), i32((v >> 16u) & 0xffu));
}

// The pixel index of an invocation, or p.out_w * p.out_h past the last.
fn pixel_index(gid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return min(gid.x + gid.y * nwg.x * WG, p.out_w * p.out_h);
}

fn store_bgr(idx: u32, rgb: vec3<f32>) {
    let plane = p.out_w * p.out_h;
    dst[p.out_off + idx] = rgb.z / 255.0;
    dst[p.out_off + plane + idx] = rgb.y / 255.0;
    dst[p.out_off + 2u * plane + idx] = rgb.x / 255.0;
}
