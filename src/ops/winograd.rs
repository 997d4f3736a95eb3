//! Winograd F(2x2, 3x3) convolution (shaders/winograd_*.wgsl), the 3x3 stride-1 convolutions
//! of 64 or more input channels on CPU adapters (decoder, context network, pyramid levels 3-6,
//! encoder): 16 multiplies per 2x2 output tile and input channel instead of 36.
//!
//! Three stages: [`transform_input`] turns activations into transformed tiles V (a
//! [`TileTensor`]), [`conv`] multiplies them with the transformed weights U of a layer
//! (built at load, see [`ConvWeights`]) into products M, and turns M into output pixels. A
//! dense block transforms each new channel once, since later convolutions read it again.
//!
//! Layouts: U[pos][ic][oc padded to 16], V[pos][channel][tile], M[pos][oc padded to 16][tile],
//! pos = 4 row + column of the 4x4 transform, tiles padded to 64 per channel (8 when fewer).
//! V is split by position into slabs, and a dispatch binds as many slabs as one binding holds.

use std::sync::Arc;

use super::{expect_shape, ConvWeights};
use crate::error::{Error, Result};
use crate::gpu::{groups_1d, Context, Gpu, GpuTensor, Kernel, Plan};
use crate::weights::Tensor;

/// Positions of the 4x4 transform.
const POSITIONS: u32 = 16;

/// Whether a layer can run as a Winograd convolution: 3x3, stride 1, "same" padding.
pub fn eligible(k: u32, stride: u32, pad: u32, dil: u32) -> bool {
    k == 3 && stride == 1 && pad == dil && dil > 0
}

/// Output channels padded to the product kernel's 16 per invocation.
fn padded(out_c: u32) -> u32 {
    out_c.div_ceil(16) * 16
}

/// U = G g G^T of every (output, input) channel pair of a PyTorch (out, in, 3, 3) weight,
/// laid out [pos][ic][oc padded to 16], computed in f64.
pub(crate) fn transform_weights(weight: &Tensor) -> Vec<f32> {
    const G: [[f64; 3]; 4] = [
        [1.0, 0.0, 0.0],
        [0.5, 0.5, 0.5],
        [0.5, -0.5, 0.5],
        [0.0, 0.0, 1.0],
    ];
    let [out_c, in_c, ..] = weight.shape[..] else {
        unreachable!("checked by ConvWeights::new")
    };
    let ocp = padded(out_c as u32) as usize;
    let mut u = vec![0f32; POSITIONS as usize * in_c * ocp];
    for o in 0..out_c {
        for i in 0..in_c {
            let g = &weight.data[(o * in_c + i) * 9..][..9];
            for (r, gr) in G.iter().enumerate() {
                for (c, gc) in G.iter().enumerate() {
                    let mut s = 0f64;
                    for a in 0..3 {
                        for b in 0..3 {
                            s += gr[a] * g[a * 3 + b] as f64 * gc[b];
                        }
                    }
                    u[((r * 4 + c) * in_c + i) * ocp + o] = s as f32;
                }
            }
        }
    }
    u
}

/// Tiles along a dimension of `n` pixels: tile i covers pixels s and s + dil with
/// s = (i / dil) 2 dil + i % dil.
fn tiles_along(n: u32, dil: u32) -> u32 {
    dil * n.div_ceil(2 * dil)
}

/// Tiles of an `h x w` image at dilation `dil`, padded: (padded count, tiles per row). Counts
/// from 64 on pad to a multiple of 64, smaller ones to a multiple of 8: groups of 8 position
/// slabs then start at multiples of 256 bytes, as binding offsets must.
fn tiles(h: u32, w: u32, dil: u32) -> (u32, u32) {
    let x = tiles_along(w, dil);
    let n = tiles_along(h, dil) * x;
    let unit = if n >= 64 { 64 } else { 8 };
    (n.div_ceil(unit) * unit, x)
}

/// Values of the transformed tiles of a `c x h x w` input at dilation `dil`.
fn tile_values(c: u32, h: u32, w: u32, dil: u32) -> u64 {
    POSITIONS as u64 * c as u64 * tiles(h, w, dil).0 as u64
}

/// Values of the products of a convolution to `out_c` channels at `h x w`, dilation `dil`.
fn product_values(out_c: u32, h: u32, w: u32, dil: u32) -> u64 {
    POSITIONS as u64 * padded(out_c) as u64 * tiles(h, w, dil).0 as u64
}

/// The shape of a Winograd convolution, for sizing a [`Workspace`]: input channels, output
/// channels, height, width, dilation.
pub type ConvShape = (u32, u32, u32, u32, u32);

/// Storage for the Winograd stages of a plan, sized for its largest convolution: the
/// transformed tiles (V) and the products (M). Views of it are the inputs of [`conv`].
pub struct Workspace {
    max_binding: u64,
    align: u64,
    tiles: Arc<wgpu::Buffer>,
    tile_len: u64,
    products: Arc<wgpu::Buffer>,
    product_len: u64,
}

fn storage(gpu: &Gpu, label: &str, values: u64) -> Result<Arc<wgpu::Buffer>> {
    let bytes = 4 * values.max(1);
    if bytes > gpu.limits.max_buffer_size {
        return Err(Error::Gpu(format!(
            "{label} needs {bytes} bytes, over the adapter's {}-byte buffer limit",
            gpu.limits.max_buffer_size
        )));
    }
    Ok(Arc::new(gpu.buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size: bytes,
        usage: wgpu::BufferUsages::STORAGE,
        mapped_at_creation: false,
    })))
}

impl Workspace {
    /// A workspace large enough for each of the convolutions `convs`, one at a time.
    pub fn new(gpu: &Gpu, convs: impl IntoIterator<Item = ConvShape>) -> Result<Self> {
        let (mut tile_len, mut product_len) = (0, 0);
        for (in_c, out_c, h, w, dil) in convs {
            tile_len = tile_len.max(tile_values(in_c, h, w, dil));
            product_len = product_len.max(product_values(out_c, h, w, dil));
        }
        let max = gpu.limits.max_storage_buffer_binding_size;
        if 4 * product_len > max {
            return Err(Error::Gpu(format!(
                "Winograd products need {} bytes, over the adapter's {max}-byte storage binding limit",
                4 * product_len
            )));
        }
        Ok(Workspace {
            max_binding: max,
            align: gpu.limits.min_storage_buffer_offset_alignment as u64,
            tiles: storage(gpu, "winograd tiles", tile_len)?,
            tile_len,
            products: storage(gpu, "winograd products", product_len)?,
            product_len,
        })
    }

    /// The transformed tiles of a `c x h x w` activation at dilation `dil`, over the start of
    /// the workspace (what was there before is overwritten by the next transform).
    pub fn tiles(&self, c: u32, h: u32, w: u32, dil: u32) -> Result<TileTensor> {
        let need = tile_values(c, h, w, dil);
        if need > self.tile_len {
            return Err(Error::Invalid(format!(
                "Winograd tiles of {c}x{h}x{w} at dilation {dil} need {need} values, the workspace holds {}",
                self.tile_len
            )));
        }
        Ok(TileTensor {
            buf: self.tiles.clone(),
            max_binding: self.max_binding,
            align: self.align,
            c_total: c,
            off: 0,
            c,
            h,
            w,
            dil,
        })
    }
}

/// Transformed input tiles V of channels `off..off + c` of a `c_total`-channel activation.
#[derive(Clone, Debug)]
pub struct TileTensor {
    buf: Arc<wgpu::Buffer>,
    /// Bytes one dispatch binds at most (the adapter's storage binding limit).
    max_binding: u64,
    /// The adapter's storage binding offset alignment.
    align: u64,
    c_total: u32,
    pub(crate) off: u32,
    pub(crate) c: u32,
    pub(crate) h: u32,
    pub(crate) w: u32,
    pub(crate) dil: u32,
}

impl TileTensor {
    /// Channels `start..start + count` of this view.
    pub fn channels(&self, start: u32, count: u32) -> Self {
        assert!(
            start + count <= self.c,
            "channel view {start}+{count} beyond {} channels",
            self.c
        );
        TileTensor {
            off: self.off + start,
            c: count,
            ..self.clone()
        }
    }

    /// The same view with at most `bytes` bound per dispatch (a smaller binding limit than
    /// the adapter's, to exercise the position groups at small sizes).
    pub fn with_max_binding(self, bytes: u64) -> Self {
        TileTensor {
            max_binding: bytes.min(self.max_binding),
            ..self
        }
    }

    /// Bytes of one position's slab.
    pub fn slab_bytes(&self) -> u64 {
        4 * self.c_total as u64 * tiles(self.h, self.w, self.dil).0 as u64
    }

    /// Groups of at most `most` positions, one binding each: (first position, positions,
    /// byte range).
    fn groups(&self, label: &str, most: u32) -> Result<Vec<(u32, u32, wgpu::BufferBinding<'_>)>> {
        let slab = self.slab_bytes();
        let max = self.max_binding;
        if slab > max {
            return Err(Error::Gpu(format!(
                "{label}: a position of the Winograd tiles needs {slab} bytes, over the adapter's {max}-byte storage binding limit"
            )));
        }
        let mut n = most;
        while n as u64 * slab > max {
            n /= 2;
        }
        if n < POSITIONS && !(n as u64 * slab).is_multiple_of(self.align) {
            return Err(Error::Gpu(format!(
                "{label}: groups of {n} Winograd tile slabs of {slab} bytes do not start at the adapter's {}-byte binding alignment",
                self.align
            )));
        }
        Ok((0..POSITIONS / n)
            .map(|g| {
                let pos0 = g * n;
                let binding = wgpu::BufferBinding {
                    buffer: &self.buf,
                    offset: pos0 as u64 * slab,
                    size: wgpu::BufferSize::new(n as u64 * slab),
                };
                (pos0, n, binding)
            })
            .collect())
    }
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct InputParams {
    c: u32,
    h: u32,
    w: u32,
    src_off: u32,
    v_c: u32,
    v_off: u32,
    t_pad: u32,
    tiles_x: u32,
    dil: u32,
    pos0: u32,
    pos_n: u32,
    _pad: u32,
}

/// V = transformed tiles of `src` (same channels, size) into `dst`.
pub fn transform_input(
    ctx: &Context,
    plan: &mut Plan,
    label: &str,
    src: &GpuTensor,
    dst: &TileTensor,
) -> Result<()> {
    expect_shape(label, "input", src, dst.c, dst.h, dst.w)?;
    let (t_pad, tiles_x) = tiles(dst.h, dst.w, dst.dil);
    // Two groups of at most 8 positions per dispatch: all 16 positions at once unless
    // 8 positions are more than one binding holds.
    let groups = dst.groups(label, POSITIONS / 2)?;
    for pair in groups.chunks_exact(2) {
        let ((pos0, pos_n, a), (_, _, b)) = (&pair[0], &pair[1]);
        let params = InputParams {
            c: dst.c,
            h: dst.h,
            w: dst.w,
            src_off: src.off,
            v_c: dst.c_total,
            v_off: dst.off,
            t_pad,
            tiles_x,
            dil: dst.dil,
            pos0: *pos0,
            pos_n: *pos_n,
            _pad: 0,
        };
        plan.push_ranges(
            &ctx.gpu,
            &ctx.pipelines,
            Kernel::WinogradInput,
            label,
            bytemuck::bytes_of(&params),
            &[src.buf.as_entire_buffer_binding(), a.clone(), b.clone()],
            groups_1d(dst.c * t_pad / 4),
        )?;
    }
    Ok(())
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct GemmParams {
    in_c: u32,
    v_c: u32,
    v_off: u32,
    t4: u32,
    oc_pad: u32,
    pos0: u32,
    _pad: [u32; 2],
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct OutputParams {
    out_c: u32,
    h: u32,
    w: u32,
    out_off: u32,
    oc_pad: u32,
    t_pad: u32,
    tiles_x: u32,
    dil: u32,
    act: u32,
    res_off: u32,
    _pad: [u32; 2],
}

/// out = act(conv(input) + bias [+ residual]) from the transformed tiles of the input, with the
/// products in `ws`. The layer must have been built with Winograd weights.
#[allow(clippy::too_many_arguments)]
pub fn conv(
    ctx: &Context,
    plan: &mut Plan,
    label: &str,
    cw: &ConvWeights,
    input: &TileTensor,
    ws: &Workspace,
    out: &GpuTensor,
    residual: Option<&GpuTensor>,
) -> Result<()> {
    let Some(u) = &cw.winograd else {
        return Err(Error::Invalid(format!(
            "{label}: the layer has no Winograd weights (built without Context::winograd, or not a 3x3 stride-1 conv)"
        )));
    };
    if input.c != cw.in_c || input.dil != cw.dil {
        return Err(Error::Invalid(format!(
            "{label}: tiles of {} channels at dilation {}, the layer takes {} at dilation {}",
            input.c, input.dil, cw.in_c, cw.dil
        )));
    }
    let (h, w) = (input.h, input.w);
    expect_shape(label, "output", out, cw.out_c, h, w)?;
    if let Some(r) = residual {
        expect_shape(label, "residual", r, cw.out_c, h, w)?;
    }
    let need = product_values(cw.out_c, h, w, cw.dil);
    if need > ws.product_len {
        return Err(Error::Invalid(format!(
            "{label}: the products need {need} values, the workspace holds {}",
            ws.product_len
        )));
    }
    let (t_pad, tiles_x) = tiles(h, w, cw.dil);
    let oc_pad = padded(cw.out_c);
    let wide = cw.out_c > 8;
    let kernel = Kernel::WinogradGemm {
        half: cw.half,
        wide,
    };
    let channel_groups = if wide { oc_pad / 16 } else { 1 };
    for (pos0, pos_n, binding) in input.groups(label, POSITIONS)? {
        let params = GemmParams {
            in_c: cw.in_c,
            v_c: input.c_total,
            v_off: input.off,
            t4: t_pad / 4,
            oc_pad,
            pos0,
            _pad: [0; 2],
        };
        plan.push_ranges(
            &ctx.gpu,
            &ctx.pipelines,
            kernel,
            label,
            bytemuck::bytes_of(&params),
            &[
                binding,
                u.as_entire_buffer_binding(),
                ws.products.as_entire_buffer_binding(),
            ],
            [channel_groups, (t_pad / 4).div_ceil(64), pos_n],
        )?;
    }
    let params = OutputParams {
        out_c: cw.out_c,
        h,
        w,
        out_off: out.off,
        oc_pad,
        t_pad,
        tiles_x,
        dil: cw.dil,
        act: cw.act as u32,
        res_off: residual.map_or(u32::MAX, |r| r.off),
        _pad: [0; 2],
    };
    let res_buf = residual.map_or(&out.buf, |r| &r.buf);
    plan.push(
        &ctx.gpu,
        &ctx.pipelines,
        Kernel::WinogradOutput,
        format!("{label}.out"),
        bytemuck::bytes_of(&params),
        &[&ws.products, &cw.b, res_buf, &out.buf],
        groups_1d(cw.out_c * t_pad),
    )
}

/// Whether a Winograd convolution beats the direct kernels for a 3x3 stride-1 layer of `in_c`
/// input channels. Measured on lavapipe (`cargo bench --bench conv_variants`): from 64 input
/// channels on it is 1.2-3.0x faster, at every size the model has (2x3 to 112x160 pixels); at
/// 32 channels 0.9-1.1x and at 16 0.65x (the transforms cost more than they save).
pub fn pays(in_c: u32) -> bool {
    in_c >= 64
}

/// out = act(conv(input) + bias [+ residual]) of an activation that no other convolution
/// reads: with a workspace, and where it pays, [`transform_input`] into the start of `ws` then
/// [`conv`]; otherwise the direct kernels ([`super::conv()`]). See [`pays`].
#[allow(clippy::too_many_arguments)]
pub fn conv_activation(
    ctx: &Context,
    plan: &mut Plan,
    label: &str,
    cw: &ConvWeights,
    input: &GpuTensor,
    ws: Option<&Workspace>,
    out: &GpuTensor,
    residual: Option<&GpuTensor>,
) -> Result<()> {
    match ws {
        Some(ws) if cw.has_winograd() && pays(cw.in_c) => {
            let tiles = ws.tiles(input.c, input.h, input.w, cw.dil)?;
            transform_input(ctx, plan, &format!("{label}.tiles"), input, &tiles)?;
            conv(ctx, plan, label, cw, &tiles, ws, out, residual)
        }
        _ => super::conv(ctx, plan, label, cw, input, out, residual),
    }
}
