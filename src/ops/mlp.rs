//! The vector field's fully connected layers (shaders/mlp.wgsl): batched linear layers, the
//! folded first embedding layer, and the heads' tail fused with the midpoint update.

use std::sync::Arc;

use crate::error::{Error, Result};
use crate::gpu::{
    constant_buffer, uniform, Context, DeviceProfile, GpuTensor, Kernel, KernelSet, Kernels, Plan,
    Workload,
};
use crate::weights::{Tensor, Weights};

/// A Linear layer: widths (multiples of 4, true of every layer here) and ReLU.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LinearSpec {
    pub in_n: u32,
    pub out_n: u32,
    pub relu: bool,
}

/// The algorithms a linear layer can run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LinearAlgorithm {
    /// mlp.wgsl's `linear`: one neuron for 4 samples per invocation, weights (out, in) row-major.
    RowMajor,
    /// linear_sg.wgsl: one neuron for 8 samples, weights laid out `[in / 4][out][4]`, the samples'
    /// input rows broadcast between subgroup lanes.
    Subgroup,
    /// linear_gpu.wgsl: one neuron of one sample per invocation, weights `[in / 4][out][4]` so that
    /// neighbouring invocations read neighbouring vec4s.
    Gpu,
}

impl LinearAlgorithm {
    pub fn name(self) -> &'static str {
        match self {
            LinearAlgorithm::RowMajor => "row-major",
            LinearAlgorithm::Subgroup => "subgroup",
            LinearAlgorithm::Gpu => "gpu",
        }
    }

    fn supports(self, profile: &DeviceProfile) -> bool {
        self != LinearAlgorithm::Subgroup || profile.subgroups_of_at_least(8)
    }
}

/// The algorithm a linear layer runs: the subgroup kernel in the CPU set (2x faster than
/// row-major there), the coalesced one in the GPU set, row-major in the portable set. The shape
/// does not matter yet.
pub fn select(_spec: &LinearSpec, profile: &DeviceProfile, kernels: &Kernels) -> LinearAlgorithm {
    match kernels.set {
        KernelSet::Cpu if LinearAlgorithm::Subgroup.supports(profile) => LinearAlgorithm::Subgroup,
        KernelSet::Gpu => LinearAlgorithm::Gpu,
        _ => LinearAlgorithm::RowMajor,
    }
}

/// A linear layer on the GPU, weights laid out for its algorithm.
pub struct Linear {
    pub spec: LinearSpec,
    pub algorithm: LinearAlgorithm,
    w: Arc<wgpu::Buffer>,
    b: Arc<wgpu::Buffer>,
}

impl Linear {
    /// `weight` is PyTorch (out, in) row-major, `bias` (out,); [`select`]'s algorithm.
    pub fn new(
        ctx: &Context,
        name: &str,
        weight: &[f32],
        bias: &[f32],
        spec: LinearSpec,
    ) -> Result<Self> {
        let algorithm = select(&spec, ctx.profile(), &ctx.kernels);
        Self::with_algorithm(ctx, name, weight, bias, spec, algorithm)
    }

    /// The same running `algorithm`.
    pub fn with_algorithm(
        ctx: &Context,
        name: &str,
        weight: &[f32],
        bias: &[f32],
        spec: LinearSpec,
        algorithm: LinearAlgorithm,
    ) -> Result<Self> {
        let (in_n, out_n) = (spec.in_n as usize, spec.out_n as usize);
        if !in_n.is_multiple_of(4) || weight.len() != out_n * in_n || bias.len() != out_n {
            return Err(Error::Invalid(format!(
                "{name}: linear layer of {} weights and {} biases for {out_n}x{in_n} (the input width must be a multiple of 4)",
                weight.len(),
                bias.len()
            )));
        }
        if !algorithm.supports(ctx.profile()) {
            return Err(Error::Invalid(format!(
                "{name}: the {} linear kernel needs subgroups of at least 8 lanes",
                algorithm.name()
            )));
        }
        let w = match algorithm {
            LinearAlgorithm::Subgroup | LinearAlgorithm::Gpu => {
                let mut t = vec![0f32; weight.len()];
                for o in 0..out_n {
                    for i in 0..in_n {
                        t[((i / 4) * out_n + o) * 4 + i % 4] = weight[o * in_n + i];
                    }
                }
                constant_buffer(&ctx.gpu, name, &t)
            }
            LinearAlgorithm::RowMajor => constant_buffer(&ctx.gpu, name, weight),
        };
        Ok(Linear {
            spec,
            algorithm,
            w,
            b: constant_buffer(&ctx.gpu, name, bias),
        })
    }

    /// The layer `name` of a checkpoint (PyTorch (out, in) weight).
    pub fn load(ctx: &Context, w: &Weights, name: &str, relu: bool) -> Result<Self> {
        let (weight, bias) = w.layer(name)?;
        let spec = LinearSpec {
            in_n: weight.shape.get(1).copied().unwrap_or(0) as u32,
            out_n: bias.shape.first().copied().unwrap_or(0) as u32,
            relu,
        };
        Self::new(ctx, name, &weight.data, &bias.data, spec)
    }

    /// `y[s] = act(W x[s] + b)` for `m` samples.
    pub fn record(
        &self,
        ctx: &Context,
        plan: &mut Plan,
        label: &str,
        x: &Rows,
        y: &Rows,
        m: u32,
    ) -> Result<()> {
        if !x.off.is_multiple_of(4) || !x.stride.is_multiple_of(4) {
            return Err(Error::Invalid(format!(
                "{label}: input rows must be vec4-aligned"
            )));
        }
        let s = &self.spec;
        let params = LinearParams {
            in4: s.in_n / 4,
            out_n: s.out_n,
            m,
            act: if s.relu { 2 } else { 0 },
            x_off4: x.off / 4,
            x_stride4: x.stride / 4,
            y_off: y.off,
            y_stride: y.stride,
        };
        let (kernel, samples_per_invocation) = match self.algorithm {
            LinearAlgorithm::Subgroup => (Kernel::LinearSubgroup, 8),
            LinearAlgorithm::RowMajor => (Kernel::Linear, 4),
            LinearAlgorithm::Gpu => (Kernel::LinearGpu, 1),
        };
        let rows = m.div_ceil(samples_per_invocation);
        let groups = [s.out_n.div_ceil(kernel.workgroup_size()), rows, 1];
        let (i, o) = (s.in_n as u64, s.out_n as u64);
        let work = Workload::new(kernel, groups).with_cost(
            o * (rows * samples_per_invocation) as u64 * i,
            i * samples_per_invocation as u64,
            4 * (o * i + o + m as u64 * (i + o)),
        );
        let bufs = [&*x.buf, &*self.w, &*self.b, &*y.buf];
        plan.push(ctx, label, work, &params, &bufs)
    }
}

/// Rows of `m` samples inside a buffer: sample s starts at `off + s * stride` (floats).
#[derive(Clone, Debug)]
pub struct Rows {
    pub buf: Arc<wgpu::Buffer>,
    pub off: u32,
    pub stride: u32,
}

impl Rows {
    /// Rows of `stride` floats from the start of `buf`.
    pub fn new(buf: &Arc<wgpu::Buffer>, stride: u32) -> Self {
        Rows {
            buf: buf.clone(),
            off: 0,
            stride,
        }
    }

    /// One row of `t.len()` floats: `t` itself (the encoder's flattened features).
    pub fn of(t: &GpuTensor) -> Self {
        Rows {
            buf: t.buf.clone(),
            off: t.off,
            stride: t.len(),
        }
    }
}

uniform! {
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
}

uniform! {
    struct EmbedParams {
        out_n: u32,
        m: u32,
        x_off: u32,
        tau: f32,
    }
}

/// `h[s, o] = relu(g[o] + tau a[o] + c[o] . x[s])`; `ac` holds `[a, c0..c5]` per output.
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
    let groups = [out_n.div_ceil(Kernel::Embed.workgroup_size()), m, 1];
    let (o, n) = (out_n as u64, m as u64);
    let work =
        Workload::new(Kernel::Embed, groups).with_cost(7 * o * n, 7, 4 * (8 * o + n * (6 + o)));
    plan.push(ctx, label, work, &params, &[state, g, ac, h])
}

uniform! {
    struct StepParams {
        m: u32,
        base_off: u32,
        target_off: u32,
        output_mode: u32,
        coef: f32,
    }
}

/// What the fused head tail does with the 6 outputs u of each sample.
#[derive(Clone, Copy, Debug)]
pub enum StepMode {
    /// `state[target] = u` (regression output).
    Output { target: u32 },
    /// `state[target] = state[base] + coef * u` (a midpoint half or full step).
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
        },
        StepMode::Update { base, target, coef } => StepParams {
            m,
            base_off: base,
            target_off: target,
            output_mode: 0,
            coef,
        },
    };
    // Per sample: 256 -> 2 x 32 -> 2 x 3, the heads' last two layers.
    let macs = 2 * 128 * 32 + 2 * 32 * 3;
    let work = Workload::new(Kernel::HeadStep, [m, 1, 1]).with_cost(
        m as u64 * macs,
        128 + 32,
        4 * (8454 + m as u64 * (256 + 12)),
    );
    plan.push(ctx, label, work, &params, &[h1, tail, state])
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gpu::uniform::check_layout;

    #[test]
    fn params_match_the_shaders() -> std::result::Result<(), String> {
        for kernel in [Kernel::Linear, Kernel::LinearSubgroup, Kernel::LinearGpu] {
            check_layout::<LinearParams>(kernel)?;
        }
        check_layout::<EmbedParams>(Kernel::Embed)?;
        check_layout::<StepParams>(Kernel::HeadStep)?;
        Ok(())
    }
}
