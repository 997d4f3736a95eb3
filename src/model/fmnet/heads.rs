//! What reads the encoder's features: PoseFM's flow-matching vector field, recorded for m
//! samples at once, and TartanVO's regression heads.

use std::sync::Arc;

use crate::arch::FEATURE_DIM;
use crate::error::{Error, Result};
use crate::gpu::{constant_buffer, Context, GpuTensor, Plan};
use crate::ops::mlp::{self, Linear, LinearSpec, Rows, StepMode};
use crate::weights::Weights;

const D: u32 = FEATURE_DIM as u32;
/// emb_map.0's feature part W0_f f + b0' (see [`VectorField`]).
const FEATURE_PART: LinearSpec = LinearSpec {
    in_n: D,
    out_n: D,
    relu: false,
};
/// emb_map.1 and emb_map.2.
const EMBEDDING: LinearSpec = LinearSpec {
    in_n: D,
    out_n: D,
    relu: true,
};
/// The heads' first layers, trans and rot stacked.
const HEADS_FIRST: LinearSpec = LinearSpec {
    in_n: D,
    out_n: 256,
    relu: true,
};

/// The linear layers that run as [`Linear`] layers (the selection table test): the vector
/// field's with `embedding` (PoseFM), and the heads' first layer of `prefix`.
pub fn linear_layers(prefix: &str, embedding: bool) -> Vec<(String, LinearSpec)> {
    let mut layers = Vec::new();
    if embedding {
        layers.push((format!("{prefix}.emb_map.0.features"), FEATURE_PART));
        layers.push((format!("{prefix}.emb_map.1.0"), EMBEDDING));
        layers.push((format!("{prefix}.emb_map.2.0"), EMBEDDING));
    }
    layers.push((format!("{prefix}.heads.0"), HEADS_FIRST));
    layers
}

/// The heads' first layer (trans and rot stacked: 256 x 1536, ReLU) and the packed tail.
struct Heads {
    first: Linear,
    tail: Arc<wgpu::Buffer>,
}

impl Heads {
    fn new(ctx: &Context, w: &Weights, prefix: &str) -> Result<Self> {
        let g = |n: &str| w.get(&format!("{prefix}.{n}"));
        let mut wt = g("voflow_trans.0.0.weight")?.data.clone();
        wt.extend_from_slice(&g("voflow_rot.0.0.weight")?.data);
        let mut bt = g("voflow_trans.0.0.bias")?.data.clone();
        bt.extend_from_slice(&g("voflow_rot.0.0.bias")?.data);
        let first = Linear::new(ctx, &format!("{prefix}.heads.0"), &wt, &bt, HEADS_FIRST)?;
        let tail = mlp::pack_head_tail(
            (g("voflow_trans.1.0.weight")?, g("voflow_trans.1.0.bias")?),
            (g("voflow_rot.1.0.weight")?, g("voflow_rot.1.0.bias")?),
            (g("voflow_trans.2.weight")?, g("voflow_trans.2.bias")?),
            (g("voflow_rot.2.weight")?, g("voflow_rot.2.bias")?),
        )?;
        Ok(Heads {
            first,
            tail: constant_buffer(&ctx.gpu, &format!("{prefix}.heads.tail"), &tail),
        })
    }
}

/// The flow-matching vector field u(f, x, tau) with emb_map.0 split as
/// W0 [f; e_t; e_x] + b0 = (W0_f f + b0') + tau a + C x, where a = W0_t w_t, C = W0_x W_n and
/// b0' = b0 + W0_t b_t + W0_x b_n are folded at load (in f64) and W0_f f + b0' is computed once
/// per image pair: it depends on neither the sample nor the step.
pub struct VectorField {
    feature_part: Linear,
    time_noise: Arc<wgpu::Buffer>,
    emb: [Linear; 2],
    heads: Heads,
}

impl VectorField {
    pub fn new(ctx: &Context, w: &Weights) -> Result<Self> {
        let d = FEATURE_DIM;
        let w0 = &w.get("poseNet.emb_map.0.0.weight")?.data;
        let b0 = &w.get("poseNet.emb_map.0.0.bias")?.data;
        let (wt, bt) = (
            &w.get("poseNet.time_emb.weight")?.data,
            &w.get("poseNet.time_emb.bias")?.data,
        );
        let (wn, bn) = (
            &w.get("poseNet.noise_emb.weight")?.data,
            &w.get("poseNet.noise_emb.bias")?.data,
        );
        let mut wf = Vec::with_capacity(d * d);
        let mut bias = vec![0f32; d];
        let mut ac = vec![0f32; d * 7];
        for o in 0..d {
            let row = &w0[o * 3 * d..(o + 1) * 3 * d];
            wf.extend_from_slice(&row[..d]);
            let (rt, rn) = (&row[d..2 * d], &row[2 * d..]);
            let dot = |a: &[f32], b: &dyn Fn(usize) -> f32| {
                a.iter()
                    .enumerate()
                    .map(|(j, v)| *v as f64 * b(j) as f64)
                    .sum::<f64>()
            };
            bias[o] = (b0[o] as f64 + dot(rt, &|j| bt[j]) + dot(rn, &|j| bn[j])) as f32;
            ac[o * 7] = dot(rt, &|j| wt[j]) as f32;
            for k in 0..6 {
                ac[o * 7 + 1 + k] = dot(rn, &|j| wn[j * 6 + k]) as f32;
            }
        }
        let lin = |i: usize| {
            let name = format!("poseNet.emb_map.{i}.0");
            let (weight, bias) = w.layer(&name)?;
            Linear::new(ctx, &name, &weight.data, &bias.data, EMBEDDING)
        };
        let feature_part = "poseNet.emb_map.0.features";
        Ok(VectorField {
            feature_part: Linear::new(ctx, feature_part, &wf, &bias, FEATURE_PART)?,
            time_noise: constant_buffer(&ctx.gpu, "poseNet.emb_map.0.time_noise", &ac),
            emb: [lin(1)?, lin(2)?],
            heads: Heads::new(ctx, w, "poseNet")?,
        })
    }
}

/// The TartanVO regression heads on the features.
pub struct Regression {
    heads: Heads,
}

impl Regression {
    pub fn new(ctx: &Context, w: &Weights) -> Result<Self> {
        Ok(Regression {
            heads: Heads::new(ctx, w, "flowPoseNet")?,
        })
    }
}

/// Buffers of the sampler for m samples.
pub struct SamplerBuffers {
    pub m: u32,
    /// [x (m x 6) | x_mid (m x 6)]; x holds x0 before and the result after a run.
    pub state: Arc<wgpu::Buffer>,
    feature_part: Arc<wgpu::Buffer>,
    hidden: [Arc<wgpu::Buffer>; 2],
    head_hidden: Arc<wgpu::Buffer>,
}

impl SamplerBuffers {
    pub fn new(ctx: &Context, m: u32) -> Result<Self> {
        if m == 0 {
            return Err(Error::Invalid(
                "the number of samples must be at least 1".into(),
            ));
        }
        let buf = |label: &str, n: u32| -> Result<Arc<wgpu::Buffer>> {
            Ok(GpuTensor::new(&ctx.gpu, label, n, 1, 1)?.buf)
        };
        let d = FEATURE_DIM as u32;
        Ok(SamplerBuffers {
            m,
            state: buf("ode state", 2 * 6 * m)?,
            feature_part: buf("emb_map.0 feature part", d)?,
            hidden: [buf("hidden a", m * d)?, buf("hidden b", m * d)?],
            head_hidden: buf("head hidden", m * 256)?,
        })
    }
}

/// The time grid linspace(0, 1, num_t): (tau, h) of each midpoint step.
pub fn time_grid(num_t: usize) -> Vec<(f64, f64)> {
    let t: Vec<f64> = (0..num_t).map(|i| i as f64 / (num_t - 1) as f64).collect();
    t.windows(2).map(|w| (w[0], w[1] - w[0])).collect()
}

/// Records `layer` on the encoder's flattened features (one row) into `out`, rows of `width`
/// floats: the first layer of either head, once per pair.
fn record_on_features(
    layer: &Linear,
    ctx: &Context,
    plan: &mut Plan,
    label: &str,
    features: &GpuTensor,
    out: &Arc<wgpu::Buffer>,
    width: u32,
) -> Result<()> {
    layer.record(
        ctx,
        plan,
        label,
        &Rows::of(features),
        &Rows::new(out, width),
        1,
    )
}

impl VectorField {
    /// Records W0_f f + b0', the part of emb_map.0 that depends only on the features (once per
    /// pair; every evaluation adds the sample's and the time's part).
    fn record_feature_part(
        &self,
        ctx: &Context,
        plan: &mut Plan,
        features: &GpuTensor,
        s: &SamplerBuffers,
    ) -> Result<()> {
        let (part, out) = (&self.feature_part, &s.feature_part);
        record_on_features(part, ctx, plan, "vf.feature_part", features, out, D)
    }

    /// emb_map1, emb_map2 and the heads' first layer for `n` samples, from the rows `x` through
    /// `h1` and `h0` to `head`; `label` names each layer.
    fn record_hidden_layers(
        &self,
        ctx: &Context,
        plan: &mut Plan,
        label: impl Fn(&str) -> String,
        [x, h1, h0, head]: [&Rows; 4],
        n: u32,
    ) -> Result<()> {
        self.emb[0].record(ctx, plan, &label("emb_map1"), x, h1, n)?;
        self.emb[1].record(ctx, plan, &label("emb_map2"), h1, h0, n)?;
        self.heads
            .first
            .record(ctx, plan, &label("heads0"), h0, head, n)
    }

    /// Records the feature part and `num_t - 1` midpoint steps (2 evaluations each) for all samples.
    pub fn record_sampler(
        &self,
        ctx: &Context,
        plan: &mut Plan,
        features: &GpuTensor,
        s: &SamplerBuffers,
        num_t: usize,
    ) -> Result<()> {
        if num_t < 2 {
            return Err(Error::Invalid(format!(
                "the time grid needs at least 2 points (num_t = {num_t})"
            )));
        }
        self.record_feature_part(ctx, plan, features, s)?;
        let (x, x_mid) = (0, 6 * s.m);
        for (k, (tau, h)) in time_grid(num_t).into_iter().enumerate() {
            for (half, x_in, t, mode) in [
                (
                    0,
                    x,
                    tau,
                    StepMode::Update {
                        base: x,
                        target: x_mid,
                        coef: (h / 2.0) as f32,
                    },
                ),
                (
                    1,
                    x_mid,
                    tau + h / 2.0,
                    StepMode::Update {
                        base: x,
                        target: x,
                        coef: h as f32,
                    },
                ),
            ] {
                let l = |n: &str| format!("vf.step{k}.{half}.{n}");
                mlp::embed(
                    ctx,
                    plan,
                    &l("emb_map0"),
                    &s.state,
                    x_in,
                    &s.feature_part,
                    &self.time_noise,
                    &s.hidden[0],
                    D,
                    s.m,
                    t as f32,
                )?;
                let (h0, h1) = (Rows::new(&s.hidden[0], D), Rows::new(&s.hidden[1], D));
                let head = Rows::new(&s.head_hidden, 256);
                self.record_hidden_layers(ctx, plan, l, [&h0, &h1, &h0, &head], s.m)?;
                mlp::head_step(
                    ctx,
                    plan,
                    &l("heads_step"),
                    &s.head_hidden,
                    &self.heads.tail,
                    &s.state,
                    s.m,
                    mode,
                )?;
            }
        }
        Ok(())
    }

    /// Records one evaluation u(f, x, tau) for the m states in x (for tests): u lands in x_mid.
    pub fn record_eval(
        &self,
        ctx: &Context,
        plan: &mut Plan,
        features: &GpuTensor,
        s: &SamplerBuffers,
        taus: &[f32],
    ) -> Result<()> {
        self.record_feature_part(ctx, plan, features, s)?;
        // One sample at a time, since tau is per dispatch.
        for (i, tau) in taus.iter().enumerate() {
            let i = i as u32;
            let one = |buf: &Arc<wgpu::Buffer>, stride: u32| Rows {
                off: i * stride,
                ..Rows::new(buf, stride)
            };
            mlp::embed(
                ctx,
                plan,
                "vf.eval.emb_map0",
                &s.state,
                6 * i,
                &s.feature_part,
                &self.time_noise,
                &s.hidden[0],
                D,
                1,
                *tau,
            )?;
            // emb_map0 wrote its one row at row 0; the later layers keep sample i at row i.
            let (x, h1, h0) = (
                Rows::new(&s.hidden[0], D),
                one(&s.hidden[1], D),
                one(&s.hidden[0], D),
            );
            let head = one(&s.head_hidden, 256);
            let l = |n: &str| format!("vf.eval.{n}");
            self.record_hidden_layers(ctx, plan, l, [&x, &h1, &h0, &head], 1)?;
        }
        mlp::head_step(
            ctx,
            plan,
            "vf.eval.heads_step",
            &s.head_hidden,
            &self.heads.tail,
            &s.state,
            s.m,
            StepMode::Output { target: 6 * s.m },
        )
    }

    /// Multiply-accumulates of the sampler per pair (feature part + 2 (num_t - 1) evaluations of m samples).
    pub fn macs(&self, m: u32, num_t: usize) -> u64 {
        let d = FEATURE_DIM as u64;
        let per_eval = d * 7 + 2 * d * d + 256 * d + 64 * 128 + 6 * 32;
        d * d + 2 * (num_t as u64 - 1) * m as u64 * per_eval
    }
}

impl Regression {
    /// Records heads(f) into state[0..6].
    pub fn record(
        &self,
        ctx: &Context,
        plan: &mut Plan,
        features: &GpuTensor,
        s: &SamplerBuffers,
    ) -> Result<()> {
        let (first, out) = (&self.heads.first, &s.head_hidden);
        record_on_features(first, ctx, plan, "regression.heads0", features, out, 256)?;
        mlp::head_step(
            ctx,
            plan,
            "regression.heads_step",
            &s.head_hidden,
            &self.heads.tail,
            &s.state,
            1,
            StepMode::Output { target: 0 },
        )
    }
}
