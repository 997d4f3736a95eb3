// Input transform of Winograd F(2x2, 3x3) convolution (see winograd_gemm.wgsl): for each
// channel and tile, the 4x4 input patch d (rows and columns one dilation apart, zero outside
// the image) becomes V = B^T d B, stored as V[pos][channel][tile] with pos = 4 row + column.
// A tile covers output rows y, y + DIL and columns x, x + DIL, where y is a multiple of 2 DIL
// plus an offset below DIL (likewise x), so the tiles of one dilation interleave.

struct InputParams {
    c: u32,        // channels transformed
    h: u32,
    w: u32,
    src_off: u32,  // first value of the first source channel
    v_c: u32,      // channels of the V buffer: a position's slab is v_c * t_pad values
    v_off: u32,    // channel of V the first source channel goes to
    t_pad: u32,    // tiles per channel, padded (ops::winograd)
    tiles_x: u32,
    dil: u32,
    pos0: u32,     // positions stored by this dispatch: pos_n from pos0 on into v_a, the
    pos_n: u32,    // next pos_n into v_b (bindings of V starting at those positions' slabs)
    pad0: u32,
}

@group(0) @binding(0) var<uniform> p: InputParams;
@group(0) @binding(1) var<storage, read> src: array<f32>;
@group(0) @binding(2) var<storage, read_write> v_a: array<f32>;
@group(0) @binding(3) var<storage, read_write> v_b: array<f32>;

// Row y of the patch at columns x - d, x, x + d, x + 2d (zero outside the image).
fn patch_row(plane: u32, y: i32, x: i32, d: i32) -> vec4<f32> {
    if (y < 0 || y >= i32(p.h)) {
        return vec4<f32>(0.0);
    }
    let row = plane + u32(y) * p.w;
    let xs = vec4<i32>(x - d, x, x + d, x + 2 * d);
    let c = vec4<u32>(clamp(xs, vec4<i32>(0), vec4<i32>(i32(p.w) - 1)));
    let r = vec4<f32>(src[row + c.x], src[row + c.y], src[row + c.z], src[row + c.w]);
    return select(vec4<f32>(0.0), r, (xs >= vec4<i32>(0)) & (xs < vec4<i32>(i32(p.w))));
}

// Stores V at position pos of tile `base` (channel * t_pad + tile) if this dispatch has it.
fn put(pos: u32, base: u32, value: f32) {
    if (pos < p.pos0 || pos >= p.pos0 + 2u * p.pos_n) {
        return;
    }
    let k = pos - p.pos0;
    let slab = p.v_c * p.t_pad;
    if (k < p.pos_n) {
        v_a[k * slab + base] = value;
    } else {
        v_b[(k - p.pos_n) * slab + base] = value;
    }
}

// d B for one row of the patch: (d0 - d2, d1 + d2, d2 - d1, d1 - d3).
fn bt(r: vec4<f32>) -> vec4<f32> {
    return vec4<f32>(r.x - r.z, r.y + r.z, r.z - r.y, r.y - r.w);
}

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let idx = gid.x + gid.y * nwg.x * 64u;
    let ch = idx / p.t_pad;
    let t = idx % p.t_pad;
    if (ch >= p.c) {
        return;
    }
    let d = p.dil;
    let ty = t / p.tiles_x;
    let tx = t % p.tiles_x;
    let y = i32((ty / d) * 2u * d + ty % d);
    let x = i32((tx / d) * 2u * d + tx % d);
    let plane = p.src_off + ch * p.h * p.w;
    let di = i32(d);
    let r0 = bt(patch_row(plane, y - di, x, di));
    let r1 = bt(patch_row(plane, y, x, di));
    let r2 = bt(patch_row(plane, y + di, x, di));
    let r3 = bt(patch_row(plane, y + 2 * di, x, di));
    // B^T applied to the rows.
    let v0 = r0 - r2;
    let v1 = r1 + r2;
    let v2 = r2 - r1;
    let v3 = r1 - r3;
    let base = (p.v_off + ch) * p.t_pad + t;
    put(0u, base, v0.x);
    put(1u, base, v0.y);
    put(2u, base, v0.z);
    put(3u, base, v0.w);
    put(4u, base, v1.x);
    put(5u, base, v1.y);
    put(6u, base, v1.z);
    put(7u, base, v1.w);
    put(8u, base, v2.x);
    put(9u, base, v2.y);
    put(10u, base, v2.z);
    put(11u, base, v2.w);
    put(12u, base, v3.x);
    put(13u, base, v3.y);
    put(14u, base, v3.z);
    put(15u, base, v3.w);
}
