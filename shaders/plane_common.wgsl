// Declarations shared by corr.wgsl and warp.wgsl (prepended to each): one invocation per pixel
// of c x h x w views; `first` and `second` are the two inputs (corr: the two images' features;
// warp: the features and the flow), `dst` the output view.

struct Params {
    c: u32, h: u32, w: u32,
    first_off: u32, second_off: u32, out_off: u32,
    scale: f32,  // warp: flow scale (corr ignores it)
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> first: array<f32>;
@group(0) @binding(2) var<storage, read> second: array<f32>;
@group(0) @binding(3) var<storage, read_write> dst: array<f32>;
