//! The vector field's fully connected layers (shaders/mlp.wgsl): batched linear layers, the
//! folded first embedding layer, and the heads' tail fused with the midpoint update.

use std::sync::Arc;

use crate::error::{Error, Result};
use crate::gpu::{constant_buffer, Context, Kernel, Plan};
use crate::weights::Tensor;

/// A Linear layer with optional ReLU; widths must be multiples of 4 (true of every layer here).
/// The weights stay (out, in) row-major for mlp.wgsl, or with [`crate::gpu::Gpu::subgroup_kernels`]
/// are laid out [in / 4][out][4] for linear_sg.wgsl.
pub struct LinearWeights {
    w: Arc<wgpu::Buffer>,
    subgroup: bool,
    b: Arc<wgpu::Buffer>,
    pub in_n: u32,
    pub out_n: u32,
    pub relu: bool,
}

impl LinearWeights {
    /// `weight` is PyTorch (out, in) row-major.
    pub fn new(
        ctx: &Context,
        name: &str,
        weight: &[f32],
        bias: &[f32],
        in_n: usize,
        relu: bool,
    ) -> Result<Self> {
        let out_n = bias.len();
        if !in_n.is_multiple_of(4) || weight.len() != out_n * in_n {
            return Err(Error::Invalid(format!(
                "{name}: linear layer {out_n}x{in_n} (input width must be a multiple of 4)"
            )));
        }
        let subgroup = ctx.gpu.subgroup_kernels;
        let w = if subgroup {
            let mut t = vec![0f32; weight.len()];
            for o in 0..out_n {
                for i in 0..in_n {
                    t[((i / 4) * out_n + o) * 4 + i % 4] = weight[o * in_n + i];
                }
            }
            constant_buffer(&ctx.gpu, name, &t)
        } else {
            constant_buffer(&ctx.gpu, name, weight)
        };
        Ok(LinearWeights {
            w,
            subgroup,
            b: constant_buffer(&ctx.gpu, name, bias),
            in_n: in_n as u32,
            out_n: out_n as u32,
            relu,
        })
    }

    pub fn from_tensors(
        ctx: &Context,
        name: &str,
        weight: &Tensor,
        bias: &Tensor,
        relu: bool,
    ) -> Result<Self> {
        Self::new(
            ctx,
            name,
            &weight.data,
            &bias.data,
            weight.shape.get(1).copied().unwrap_or(0),
            relu,
        )
    }
}

/// Rows of `m` samples inside a buffer: sample s starts at `off + s * stride` (floats).
#[derive(Clone, Debug)]
pub struct Rows {
    pub buf: Arc<wgpu::Buffer>,
    pub off: u32,
    pub stride: u32,
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct LinearParams {
    in4: u32,
    out_n: u32,
    m: u32,
    act: u32,
    x_off4: u32,
    x_stride4: u32,
    y_off: u32,
    y_stride: u32,
}

/// y[s] = act(W x[s] + b) for `m` samples.
pub fn linear(
    ctx: &Context,
    plan: &mut Plan,
    label: &str,
    l: &LinearWeights,
    x: &Rows,
    y: &Rows,
    m: u32,
) -> Result<()> {
    if !x.off.is_multiple_of(4) || !x.stride.is_multiple_of(4) {
        return Err(Error::Invalid(format!(
            "{label}: input rows must be vec4-aligned"
        )));
    }
    let params = LinearParams {
        in4: l.in_n / 4,
        out_n: l.out_n,
        m,
        act: if l.relu { 2 } else { 0 },
        x_off4: x.off / 4,
        x_stride4: x.stride / 4,
        y_off: y.off,
        y_stride: y.stride,
    };
    let (kernel, samples_per_invocation) = if l.subgroup {
        (Kernel::LinearSubgroup, 8)
    } else {
        (Kernel::Linear, 4)
    };
    plan.push(
        &ctx.gpu,
        &ctx.pipelines,
        kernel,
        label,
        bytemuck::bytes_of(&params),
        &[&x.buf, &l.w, &l.b, &y.buf],
        [l.out_n.div_ceil(64), m.div_ceil(samples_per_invocation), 1],
    )
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct EmbedParams {
    out_n: u32,
    m: u32,
    x_off: u32,
    tau: f32,
}

/// h[s, o] = relu(g[o] + tau a[o] + c[o] . x[s]); `ac` holds [a, c0..c5] per output.
#[allow(clippy::too_many_arguments)]
pub fn embed(
    ctx: &Context,
    plan: &mut Plan,
    label: &str,
    state: &wgpu::Buffer,
    x_off: u32,
    g: &wgpu::Buffer,
    ac: &wgpu::Buffer,
    h: &wgpu::Buffer,
    out_n: u32,
    m: u32,
    tau: f32,
) -> Result<()> {
    let params = EmbedParams {
        out_n,
        m,
        x_off,
        tau,
    };
    plan.push(
        &ctx.gpu,
        &ctx.pipelines,
        Kernel::Embed,
        label,
        bytemuck::bytes_of(&params),
        &[state, g, ac, h],
        [out_n.div_ceil(64), m, 1],
    )
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct StepParams {
    m: u32,
    base_off: u32,
    target_off: u32,
    output_mode: u32,
    coef: f32,
    _pad: [u32; 3],
}

/// What the fused head tail does with the 6 outputs u of each sample.
#[derive(Clone, Copy, Debug)]
pub enum StepMode {
    /// state[target] = u (regression output).
    Output { target: u32 },
    /// state[target] = state[base] + coef * u (a midpoint half or full step).
    Update { base: u32, target: u32, coef: f32 },
}

/// Heads' layers 2 and 3 (trans and rot, packed by [`pack_head_tail`]) from the 256-wide hidden
/// rows `h1`, fused with the ODE update, one workgroup per sample.
#[allow(clippy::too_many_arguments)]
pub fn head_step(
    ctx: &Context,
    plan: &mut Plan,
    label: &str,
    h1: &wgpu::Buffer,
    tail: &wgpu::Buffer,
    state: &wgpu::Buffer,
    m: u32,
    mode: StepMode,
) -> Result<()> {
    let params = match mode {
        StepMode::Output { target } => StepParams {
            m,
            base_off: 0,
            target_off: target,
            output_mode: 1,
            coef: 0.0,
            _pad: [0; 3],
        },
        StepMode::Update { base, target, coef } => StepParams {
            m,
            base_off: base,
            target_off: target,
            output_mode: 0,
            coef,
            _pad: [0; 3],
        },
    };
    plan.push(
        &ctx.gpu,
        &ctx.pipelines,
        Kernel::HeadStep,
        label,
        bytemuck::bytes_of(&params),
        &[h1, tail, state],
        [m, 1, 1],
    )
}

/// Packs the heads' last two layers in the order shaders/mlp.wgsl reads them.
pub fn pack_head_tail(
    t1: (&Tensor, &Tensor),
    r1: (&Tensor, &Tensor),
    t2: (&Tensor, &Tensor),
    r2: (&Tensor, &Tensor),
) -> Result<Vec<f32>> {
    let shapes = [
        (t1.0, [32, 128]),
        (r1.0, [32, 128]),
        (t2.0, [3, 32]),
        (r2.0, [3, 32]),
    ];
    if let Some((t, want)) = shapes.iter().find(|(t, want)| t.shape != want) {
        return Err(Error::Invalid(format!(
            "head layer of shape {:?}, expected {want:?}",
            t.shape
        )));
    }
    let mut v = Vec::with_capacity(8454);
    for part in [
        &t1.0.data, &r1.0.data, &t1.1.data, &r1.1.data, &t2.0.data, &r2.0.data, &t2.1.data,
        &r2.1.data,
    ] {
        v.extend_from_slice(part);
    }
    Ok(v)
}
