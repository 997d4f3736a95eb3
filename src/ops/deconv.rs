//! Transposed convolution 4x4, stride 2, padding 1 (shaders/deconv.wgsl, deconv_sg.wgsl).

use std::sync::Arc;

use super::expect_shape;
use crate::error::{Error, Result};
use crate::gpu::{
    constant_buffer, uniform, Context, DeviceProfile, GpuTensor, Kernel, KernelSet, Kernels, Plan,
    Workload,
};
use crate::weights::{Tensor, Weights};

/// A ConvTranspose2d(k=4, s=2, p=1) layer and the input it is built for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct DeconvSpec {
    pub in_c: u32,
    pub out_c: u32,
    /// Input height and width (the output is twice both).
    pub h: u32,
    pub w: u32,
}

/// The algorithms a deconv layer can run: each invocation computes the 2x2 output block of one
/// input pixel for 2 channels.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DeconvAlgorithm {
    /// deconv.wgsl.
    Direct,
    /// deconv_sg.wgsl: an input channel's 8 weight rows fetched one per lane and broadcast.
    Subgroup,
}

impl DeconvAlgorithm {
    pub fn name(self) -> &'static str {
        match self {
            DeconvAlgorithm::Direct => "direct",
            DeconvAlgorithm::Subgroup => "subgroup",
        }
    }

    fn supports(self, profile: &DeviceProfile) -> bool {
        self == DeconvAlgorithm::Direct || profile.subgroups_of_at_least(8)
    }
}

/// The algorithm a deconv layer runs: the subgroup kernel in the CPU set (upfeat 95 -> 31 ms
/// per frame on lavapipe), the direct one elsewhere. The shape does not matter yet.
pub fn select(_spec: &DeconvSpec, profile: &DeviceProfile, kernels: &Kernels) -> DeconvAlgorithm {
    match kernels.set {
        KernelSet::Cpu if DeconvAlgorithm::Subgroup.supports(profile) => DeconvAlgorithm::Subgroup,
        _ => DeconvAlgorithm::Direct,
    }
}

/// A deconv layer; weights stay in PyTorch (in, out, 4, 4) layout.
pub struct Deconv {
    pub spec: DeconvSpec,
    pub algorithm: DeconvAlgorithm,
    weights: Arc<wgpu::Buffer>,
    bias: Arc<wgpu::Buffer>,
}

uniform! {
    struct Params {
        in_c: u32,
        in_h: u32,
        in_w: u32,
        in_off: u32,
        out_c: u32,
        out_off: u32,
    }
}

impl Deconv {
    /// The layer `name` of a checkpoint, with [`select`]'s algorithm.
    pub fn load(ctx: &Context, w: &Weights, name: &str, spec: DeconvSpec) -> Result<Self> {
        let (weight, bias) = w.layer(name)?;
        let algorithm = select(&spec, ctx.profile(), &ctx.kernels);
        Self::with_algorithm(ctx, name, weight, bias, spec, algorithm)
    }

    /// A layer from PyTorch tensors, weight (in, out, 4, 4) and bias (out,), running
    /// `algorithm`.
    pub fn with_algorithm(
        ctx: &Context,
        name: &str,
        weight: &Tensor,
        bias: &Tensor,
        spec: DeconvSpec,
        algorithm: DeconvAlgorithm,
    ) -> Result<Self> {
        let (i, o) = (spec.in_c as usize, spec.out_c as usize);
        if weight.shape != [i, o, 4, 4] || bias.shape != [o] {
            return Err(Error::Invalid(format!(
                "{name}: deconv weight {:?} / bias {:?}, the layer needs [{i}, {o}, 4, 4] / [{o}]",
                weight.shape, bias.shape
            )));
        }
        if !algorithm.supports(ctx.profile()) {
            return Err(Error::Invalid(format!(
                "{name}: the {} deconv needs subgroups of at least 8 lanes",
                algorithm.name()
            )));
        }
        Ok(Deconv {
            spec,
            algorithm,
            weights: constant_buffer(&ctx.gpu, name, &weight.data),
            bias: constant_buffer(&ctx.gpu, name, &bias.data),
        })
    }

    /// out (out_c x 2h x 2w) = deconv(input (in_c x h x w)).
    pub fn record(
        &self,
        ctx: &Context,
        plan: &mut Plan,
        label: &str,
        input: &GpuTensor,
        out: &GpuTensor,
    ) -> Result<()> {
        let s = &self.spec;
        expect_shape(label, "input", input, s.in_c, s.h, s.w)?;
        expect_shape(label, "output", out, s.out_c, 2 * s.h, 2 * s.w)?;
        let params = Params {
            in_c: s.in_c,
            in_h: s.h,
            in_w: s.w,
            in_off: input.off,
            out_c: s.out_c,
            out_off: out.off,
        };
        let (pairs, pixels) = (s.out_c.div_ceil(2), s.h * s.w);
        let work = match self.algorithm {
            DeconvAlgorithm::Subgroup => {
                let kernel = Kernel::DeconvSubgroup;
                let groups = pixels.div_ceil(kernel.workgroup_size());
                Workload::new(kernel, [pairs, groups, 1])
            }
            DeconvAlgorithm::Direct => Workload::linear(Kernel::Deconv, pairs * pixels),
        };
        // Each invocation: the 2x2 block of one input pixel for 2 channels, 4 taps each.
        let in_c = s.in_c as u64;
        let weights = 16 * in_c * s.out_c as u64;
        let work = work.with_cost(
            (2 * pairs * pixels) as u64 * 16 * in_c,
            32 * in_c,
            4 * (in_c * pixels as u64 + weights + 4 * s.out_c as u64 * pixels as u64),
        );
        let bufs = [&*input.buf, &*self.weights, &*self.bias, &*out.buf];
        plan.push(ctx, label, work, &params, &bufs)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gpu::uniform::check_layout;

    #[test]
    fn params_match_the_shaders() -> std::result::Result<(), String> {
        for kernel in [Kernel::Deconv, Kernel::DeconvSubgroup] {
            check_layout::<Params>(kernel)?;
        }
        Ok(())
    }
}
