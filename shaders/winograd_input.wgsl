// Input transform of Winograd F(2x2, 3x3) convolution (see winograd_gemm.wgsl): for each
// channel and tile, the 4x4 input patch d (rows and columns one dilation apart, zero outside
// the image) becomes V = B^T d B, stored as V[pos][channel][tile] with pos = 4 row + column.
// A tile covers output rows y, y + DIL and columns x, x + DIL, where y is a multiple of 2 DIL
// plus an offset below DIL (likewise x), so the tiles of one dilation interleave.
// Each invocation transforms 4 consecutive tiles of one channel and stores each position as a
// vec4: the stores are most of the cost on lavapipe, and vec4 stores measured 10-20% less
// time than scalar ones.

override WG: u32 = 64u;  // invocations per workgroup (Kernel::workgroup_size)

struct InputParams {
    c: u32,        // channels transformed
    h: u32,
    w: u32,
    src_off: u32,  // first value of the first source channel
    v_c: u32,      // channels of the V buffer: a position's slab is v_c * t_pad values
    v_off: u32,    // channel of V the first source channel goes to
    t_pad: u32,    // tiles per channel, padded (ops::conv::winograd)
    tiles_x: u32,
    dil: u32,
    pos0: u32,     // positions stored by this dispatch: pos_n from pos0 on into v_a, the
    pos_n: u32,    // next pos_n into v_b (bindings of V starting at those positions' slabs)
}

@group(0) @binding(0) var<uniform> p: InputParams;
@group(0) @binding(1) var<storage, read> src: array<f32>;
@group(0) @binding(2) var<storage, read_write> v_a: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> v_b: array<vec4<f32>>;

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

// Stores the V of 4 consecutive tiles at position pos (base: their vec4 index in a slab) if
// this dispatch has that position.
fn put(pos: u32, base: u32, value: vec4<f32>) {
    if (pos < p.pos0 || pos >= p.pos0 + 2u * p.pos_n) {
        return;
    }
    let k = pos - p.pos0;
    let slab = p.v_c * p.t_pad / 4u;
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

// V = B^T d B of tile t of a channel plane, as its 4 rows (positions 4 row + column).
fn transform(plane: u32, t: u32) -> array<vec4<f32>, 4> {
    let d = p.dil;
    let ty = t / p.tiles_x;
    let tx = t % p.tiles_x;
    let y = i32((ty / d) * 2u * d + ty % d);
    let x = i32((tx / d) * 2u * d + tx % d);
    let di = i32(d);
    let r0 = bt(patch_row(plane, y - di, x, di));
    let r1 = bt(patch_row(plane, y, x, di));
    let r2 = bt(patch_row(plane, y + di, x, di));
    let r3 = bt(patch_row(plane, y + 2 * di, x, di));
    // B^T applied to the rows.
    return array<vec4<f32>, 4>(r0 - r2, r1 + r2, r2 - r1, r1 - r3);
}

@compute @workgroup_size(WG)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    // 4 consecutive tiles of one channel per invocation, stored as vec4s.
    let idx = gid.x + gid.y * nwg.x * WG;
    let tile_vec4s = p.t_pad / 4u;
    let ch = idx / tile_vec4s;
    let t = (idx % tile_vec4s) * 4u;
    if (ch >= p.c) {
        return;
    }
    let plane = p.src_off + ch * p.h * p.w;
    let a = transform(plane, t);
    let b = transform(plane, t + 1u);
    let c = transform(plane, t + 2u);
    let e = transform(plane, t + 3u);
    let base = (p.v_off + ch) * tile_vec4s + t / 4u;
    put(0u, base, vec4<f32>(a[0].x, b[0].x, c[0].x, e[0].x));
    put(1u, base, vec4<f32>(a[0].y, b[0].y, c[0].y, e[0].y));
    put(2u, base, vec4<f32>(a[0].z, b[0].z, c[0].z, e[0].z));
    put(3u, base, vec4<f32>(a[0].w, b[0].w, c[0].w, e[0].w));
    put(4u, base, vec4<f32>(a[1].x, b[1].x, c[1].x, e[1].x));
    put(5u, base, vec4<f32>(a[1].y, b[1].y, c[1].y, e[1].y));
    put(6u, base, vec4<f32>(a[1].z, b[1].z, c[1].z, e[1].z));
    put(7u, base, vec4<f32>(a[1].w, b[1].w, c[1].w, e[1].w));
    put(8u, base, vec4<f32>(a[2].x, b[2].x, c[2].x, e[2].x));
    put(9u, base, vec4<f32>(a[2].y, b[2].y, c[2].y, e[2].y));
    put(10u, base, vec4<f32>(a[2].z, b[2].z, c[2].z, e[2].z));
    put(11u, base, vec4<f32>(a[2].w, b[2].w, c[2].w, e[2].w));
    put(12u, base, vec4<f32>(a[3].x, b[3].x, c[3].x, e[3].x));
    put(13u, base, vec4<f32>(a[3].y, b[3].y, c[3].y, e[3].y));
    put(14u, base, vec4<f32>(a[3].z, b[3].z, c[3].z, e[3].z));
    put(15u, base, vec4<f32>(a[3].w, b[3].w, c[3].w, e[3].w));
}
