//! FMNet (`poseNet.*` / `flowPoseNet.*`, spec section 4): the residual encoder of flow plus
//! intrinsics, and either the flow-matching vector field (PoseFM) or the regression heads
//! (TartanVO), recorded for m samples at once.

use std::sync::Arc;

use crate::error::{Error, Result};
use crate::gpu::{constant_buffer, Context, GpuTensor, Plan};
use crate::model::arch::{FEATURE_DIM, FMNET_LAYERS};
use crate::ops::mlp::{self, LinearWeights, Rows, StepMode};
use crate::ops::{self, winograd, Act, ConvWeights};
use crate::weights::Weights;

struct Block {
    conv1: ConvWeights,
    conv2: ConvWeights,
    downsample: Option<ConvWeights>,
}

/// firstconv and the 23 residual blocks.
pub struct Encoder {
    first: Vec<ConvWeights>,
    blocks: Vec<Block>,
}

/// FMNet's convolutions all have dilation 1.
fn conv(
    ctx: &Context,
    w: &Weights,
    name: &str,
    stride: u32,
    pad: u32,
    act: Act,
) -> Result<ConvWeights> {
    ConvWeights::load(ctx, w, name, stride, pad, 1, act)
}

impl Encoder {
    pub fn new(ctx: &Context, w: &Weights, prefix: &str) -> Result<Self> {
        let first = (0..3)
            .map(|i| {
                conv(
                    ctx,
                    w,
                    &format!("{prefix}.firstconv.{i}.0"),
                    if i == 0 { 2 } else { 1 },
                    1,
                    Act::Relu,
                )
            })
            .collect::<Result<Vec<_>>>()?;
        let mut blocks = Vec::new();
        for (l, (n, _)) in FMNET_LAYERS.iter().enumerate() {
            for b in 0..*n {
                let name = format!("{prefix}.layer{}.{b}", l + 1);
                let stride = if b == 0 { 2 } else { 1 };
                blocks.push(Block {
                    conv1: conv(ctx, w, &format!("{name}.conv1.0"), stride, 1, Act::Relu)?,
                    // ReLU after the residual add, fused into conv2.
                    conv2: conv(ctx, w, &format!("{name}.conv2"), 1, 1, Act::Relu)?,
                    downsample: if b == 0 {
                        Some(conv(
                            ctx,
                            w,
                            &format!("{name}.downsample"),
                            2,
                            0,
                            Act::None,
                        )?)
                    } else {
                        None
                    },
                });
            }
        }
        Ok(Encoder { first, blocks })
    }

    /// Records the encoder from `bufs.input` to `bufs.features`.
    /// Stride-1 convs run as Winograd convolutions where they pay, with
    /// [`EncoderBuffers::winograd`] (see [`winograd::conv_activation`]).
    pub fn record(&self, ctx: &Context, plan: &mut Plan, bufs: &EncoderBuffers) -> Result<()> {
        let ws = bufs.winograd.as_ref();
        let mut x = bufs.input.clone();
        for (i, cw) in self.first.iter().enumerate() {
            let label = format!("encoder.firstconv{i}");
            winograd::conv_activation(ctx, plan, &label, cw, &x, ws, &bufs.first[i], None)?;
            x = bufs.first[i].clone();
        }
        for (i, (block, t)) in self.blocks.iter().zip(&bufs.blocks).enumerate() {
            let label = format!("encoder.block{i}.conv1");
            winograd::conv_activation(ctx, plan, &label, &block.conv1, &x, ws, &t.hidden, None)?;
            let shortcut = match (&block.downsample, &t.shortcut) {
                (Some(d), Some(s)) => {
                    ops::conv(
                        ctx,
                        plan,
                        &format!("encoder.block{i}.downsample"),
                        d,
                        &x,
                        s,
                        None,
                    )?;
                    s.clone()
                }
                _ => x.clone(),
            };
            let label = format!("encoder.block{i}.conv2");
            let (cw, res) = (&block.conv2, Some(&shortcut));
            winograd::conv_activation(ctx, plan, &label, cw, &t.hidden, ws, &t.out, res)?;
            x = t.out.clone();
        }
        Ok(())
    }

    /// Multiply-accumulates of one encoder pass at the input size.
    pub fn macs(&self, bufs: &EncoderBuffers) -> u64 {
        let mut total = 0;
        let mut x = &bufs.input;
        for (cw, out) in self.first.iter().zip(&bufs.first) {
            total += cw.macs(x.h, x.w);
            x = out;
        }
        for (block, t) in self.blocks.iter().zip(&bufs.blocks) {
            total += block.conv1.macs(x.h, x.w) + block.conv2.macs(t.hidden.h, t.hidden.w);
            total += block.downsample.as_ref().map_or(0, |d| d.macs(x.h, x.w));
            x = &t.out;
        }
        total
    }
}

struct BlockBuffers {
    hidden: GpuTensor,
    shortcut: Option<GpuTensor>,
    out: GpuTensor,
}

/// Activations of one encoder pass.
pub struct EncoderBuffers {
    /// concat(flow, intrinsics layer): 4 x 112 x 160.
    pub input: GpuTensor,
    first: Vec<GpuTensor>,
    blocks: Vec<BlockBuffers>,
    /// Tiles and products of the Winograd convolutions, with [`Context::winograd`].
    pub winograd: Option<winograd::Workspace>,
}

impl EncoderBuffers {
    pub fn new(ctx: &Context, input: GpuTensor) -> Result<Self> {
        let gpu = &ctx.gpu;
        let (mut h, mut w) = (input.h.div_ceil(2), input.w.div_ceil(2));
        let first = (0..3)
            .map(|i| GpuTensor::new(gpu, &format!("firstconv{i}"), 32, h, w))
            .collect::<Result<Vec<_>>>()?;
        let mut blocks = Vec::new();
        for (l, (n, c)) in FMNET_LAYERS.iter().enumerate() {
            (h, w) = (h.div_ceil(2), w.div_ceil(2));
            for b in 0..*n {
                let t = |s: &str| {
                    GpuTensor::new(gpu, &format!("layer{}.{b}.{s}", l + 1), *c as u32, h, w)
                };
                blocks.push(BlockBuffers {
                    hidden: t("hidden")?,
                    shortcut: if b == 0 { Some(t("shortcut")?) } else { None },
                    out: t("out")?,
                });
            }
        }
        let features = &blocks.last().expect("FMNet has blocks").out;
        if features.len() as usize != FEATURE_DIM {
            return Err(Error::Invalid(format!(
                "encoder input {}x{} gives {} features, the heads need {FEATURE_DIM}",
                input.h,
                input.w,
                features.len()
            )));
        }
        // Tiles and products of the largest stride-1 conv that runs as a Winograd convolution,
        // among firstconv 1 and 2 and the blocks' convs (their inputs' channels equal their
        // outputs', except at a block's first, strided conv).
        let winograd = ctx
            .winograd
            .then(|| {
                let sizes = first.iter().chain(blocks.iter().map(|b| &b.hidden));
                let convs = sizes.filter(|t| winograd::pays(t.c));
                winograd::Workspace::new(gpu, convs.map(|t| (t.c, t.c, t.h, t.w, 1)))
            })
            .transpose()?;
        Ok(EncoderBuffers {
            input,
            first,
            blocks,
            winograd,
        })
    }

    /// The flattened (C, H, W) features, 1536 values.
    pub fn features(&self) -> &GpuTensor {
        &self.blocks.last().expect("FMNet has blocks").out
    }
}

/// The heads' first layer (trans and rot stacked: 256 x 1536, ReLU) and the packed tail.
struct Heads {
    first: LinearWeights,
    tail: Arc<wgpu::Buffer>,
}

impl Heads {
    fn new(ctx: &Context, w: &Weights, prefix: &str) -> Result<Self> {
        let g = |n: &str| w.get(&format!("{prefix}.{n}"));
        let mut wt = g("voflow_trans.0.0.weight")?.data.clone();
        wt.extend_from_slice(&g("voflow_rot.0.0.weight")?.data);
        let mut bt = g("voflow_trans.0.0.bias")?.data.clone();
        bt.extend_from_slice(&g("voflow_rot.0.0.bias")?.data);
        let first = LinearWeights::new(
            ctx,
            &format!("{prefix}.heads.0"),
            &wt,
            &bt,
            FEATURE_DIM,
            true,
        )?;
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
    feature_part: LinearWeights,
    time_noise: Arc<wgpu::Buffer>,
    emb: [LinearWeights; 2],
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
            let n = format!("poseNet.emb_map.{i}.0");
            LinearWeights::from_tensors(
                ctx,
                &n,
                w.get(&format!("{n}.weight"))?,
                w.get(&format!("{n}.bias"))?,
                true,
            )
        };
        Ok(VectorField {
            feature_part: LinearWeights::new(
                ctx,
                "poseNet.emb_map.0.features",
                &wf,
                &bias,
                d,
                false,
            )?,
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
        let d = FEATURE_DIM as u32;
        let f = Rows {
            buf: features.buf.clone(),
            off: features.off,
            stride: d,
        };
        let out = Rows {
            buf: s.feature_part.clone(),
            off: 0,
            stride: d,
        };
        mlp::linear(
            ctx,
            plan,
            "vf.feature_part",
            &self.feature_part,
            &f,
            &out,
            1,
        )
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
        mlp::linear(ctx, plan, &label("emb_map1"), &self.emb[0], x, h1, n)?;
        mlp::linear(ctx, plan, &label("emb_map2"), &self.emb[1], h1, h0, n)?;
        mlp::linear(ctx, plan, &label("heads0"), &self.heads.first, h0, head, n)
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
        let d = FEATURE_DIM as u32;
        let rows = |buf: &Arc<wgpu::Buffer>, stride: u32| Rows {
            buf: buf.clone(),
            off: 0,
            stride,
        };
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
                    d,
                    s.m,
                    t as f32,
                )?;
                let (h0, h1) = (rows(&s.hidden[0], d), rows(&s.hidden[1], d));
                let head = rows(&s.head_hidden, 256);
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
        let d = FEATURE_DIM as u32;
        let rows = |buf: &Arc<wgpu::Buffer>, stride: u32| Rows {
            buf: buf.clone(),
            off: 0,
            stride,
        };
        self.record_feature_part(ctx, plan, features, s)?;
        // One sample at a time, since tau is per dispatch.
        for (i, tau) in taus.iter().enumerate() {
            let i = i as u32;
            let one = |buf: &Arc<wgpu::Buffer>, stride: u32| Rows {
                buf: buf.clone(),
                off: i * stride,
                stride,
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
                d,
                1,
                *tau,
            )?;
            // emb_map0 wrote its one row at row 0; the later layers keep sample i at row i.
            let (x, h1, h0) = (
                rows(&s.hidden[0], d),
                one(&s.hidden[1], d),
                one(&s.hidden[0], d),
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
        let f = Rows {
            buf: features.buf.clone(),
            off: features.off,
            stride: FEATURE_DIM as u32,
        };
        let h = Rows {
            buf: s.head_hidden.clone(),
            off: 0,
            stride: 256,
        };
        mlp::linear(ctx, plan, "regression.heads0", &self.heads.first, &f, &h, 1)?;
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
