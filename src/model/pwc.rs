//! PWC-DC optical flow (`flowNet.*`, spec section 3) as a static plan: every buffer is allocated
//! once for the network size, and the dense blocks write their new channels straight into
//! per-level concatenation buffers laid out [conv4 | conv3 | conv2 | conv1 | conv0 | x0].

use crate::error::Result;
use crate::gpu::{Context, GpuTensor, Plan};
use crate::model::arch::{
    self, CONTEXT, CORR_CHANNELS, DENSE_ADDED, DENSE_WIDTHS, PYRAMID_CHANNELS,
};
use crate::ops::{self, winograd, Act, ConvWeights, DeconvWeights};
use crate::weights::Weights;

/// Scale of the upsampled flow (flow/20 units at the coarser level) when warping at levels 5..2.
const WARP_SCALE: [(usize, f32); 4] = [(5, 0.625), (4, 1.25), (3, 2.5), (2, 5.0)];

struct Decoder {
    dense: Vec<ConvWeights>,
    predict: ConvWeights,
    /// deconv (flow) and upfeat (features) towards the next finer level; None at level 2.
    up: Option<(DeconvWeights, DeconvWeights)>,
}

/// The flow network's weights on the GPU.
pub struct FlowNet {
    pyramid: Vec<Vec<ConvWeights>>,
    /// Decoders for levels 6, 5, 4, 3, 2 in that order.
    decoders: Vec<Decoder>,
    context: Vec<ConvWeights>,
}

fn deconv(ctx: &Context, w: &Weights, name: &str) -> Result<DeconvWeights> {
    DeconvWeights::new(
        ctx,
        name,
        w.get(&format!("{name}.weight"))?,
        w.get(&format!("{name}.bias"))?,
    )
}

impl FlowNet {
    pub fn new(ctx: &Context, w: &Weights) -> Result<Self> {
        let pyramid = (1..=6)
            .map(|level| {
                arch::pyramid_convs(level)
                    .iter()
                    .map(|(name, _, _, stride)| {
                        ConvWeights::load(
                            ctx,
                            w,
                            &format!("flowNet.{name}.0"),
                            *stride as u32,
                            1,
                            1,
                            Act::Leaky,
                        )
                    })
                    .collect::<Result<Vec<_>>>()
            })
            .collect::<Result<Vec<_>>>()?;
        let decoders = (2..=6)
            .rev()
            .map(|level| {
                Ok(Decoder {
                    dense: (0..DENSE_WIDTHS.len())
                        .map(|j| {
                            ConvWeights::load(
                                ctx,
                                w,
                                &format!("flowNet.conv{level}_{j}.0"),
                                1,
                                1,
                                1,
                                Act::Leaky,
                            )
                        })
                        .collect::<Result<Vec<_>>>()?,
                    predict: ConvWeights::load(
                        ctx,
                        w,
                        &format!("flowNet.predict_flow{level}"),
                        1,
                        1,
                        1,
                        Act::None,
                    )?,
                    up: if level > 2 {
                        Some((
                            deconv(ctx, w, &format!("flowNet.deconv{level}"))?,
                            deconv(ctx, w, &format!("flowNet.upfeat{level}"))?,
                        ))
                    } else {
                        None
                    },
                })
            })
            .collect::<Result<Vec<_>>>()?;
        let context = CONTEXT
            .iter()
            .enumerate()
            .map(|(i, (_, dil))| {
                let (name, act) = if i < 6 {
                    (format!("flowNet.dc_conv{}.0", i + 1), Act::Leaky)
                } else {
                    ("flowNet.dc_conv7".into(), Act::None)
                };
                ConvWeights::load(ctx, w, &name, 1, *dil as u32, *dil as u32, act)
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(FlowNet {
            pyramid,
            decoders,
            context,
        })
    }

    /// Records the feature pyramid of `bufs.input[img]` into `bufs.pyramid[img]`: per level a
    /// stride-2 conv, then two stride-1 convs (with [`FlowBuffers::winograd`], Winograd
    /// convolutions where they pay, from level 3 on: see [`winograd::conv_activation`]).
    pub fn record_pyramid(
        &self,
        ctx: &Context,
        plan: &mut Plan,
        bufs: &FlowBuffers,
        img: usize,
    ) -> Result<()> {
        let mut x = bufs.input[img].clone();
        for (l, convs) in self.pyramid.iter().enumerate() {
            let out = &bufs.pyramid[img][l];
            let (a, aa) = (
                bufs.scratch[0].view(out.c, out.h, out.w),
                bufs.scratch[1].view(out.c, out.h, out.w),
            );
            let label = |s: &str| format!("pyramid{}.{img}{s}", l + 1);
            ops::conv(ctx, plan, &label("a"), &convs[0], &x, &a, None)?;
            for (cw, input, output, name) in
                [(&convs[1], &a, &aa, "aa"), (&convs[2], &aa, out, "b")]
            {
                let ws = bufs.winograd.as_ref();
                winograd::conv_activation(ctx, plan, &label(name), cw, input, ws, output, None)?;
            }
            x = out.clone();
        }
        Ok(())
    }

    /// Records the coarse-to-fine decoder and context network to `bufs.flow`, with
    /// `bufs.pyramid[first]` as the first image (so a stream can reuse the last frame's pyramid).
    /// With [`FlowBuffers::winograd`] the convolutions are Winograd convolutions, and each new
    /// channel of a dense buffer is transformed into tiles once, when written.
    pub fn record_decoder(
        &self,
        ctx: &Context,
        plan: &mut Plan,
        bufs: &FlowBuffers,
        first: usize,
    ) -> Result<()> {
        let ws = bufs.winograd.as_ref();
        let mut tiles = None;
        for (i, dec) in self.decoders.iter().enumerate() {
            let level = 6 - i;
            let (c1, c2) = (
                &bufs.pyramid[first][level - 1],
                &bufs.pyramid[1 - first][level - 1],
            );
            let dense = &bufs.dense[i];
            // The dense buffer's tiles, with the workspace they live in.
            tiles = match ws {
                Some(ws) => Some((ws.tiles(dense.c, dense.h, dense.w, 1)?, ws)),
                None => None,
            };
            let label = |s: &str| format!("decoder{level}.{s}");
            // Channels start.. of the dense buffer written: transform them for the next convs.
            let written = |plan: &mut Plan, start: u32, count: u32| match &tiles {
                Some((t, _)) => winograd::transform_input(
                    ctx,
                    plan,
                    &label("tiles"),
                    &dense.channels(start, count),
                    &t.channels(start, count),
                ),
                None => Ok(()),
            };
            // conv of channels start.. of the dense buffer.
            let conv =
                |plan: &mut Plan, name: &str, cw: &ConvWeights, start: u32, out: &GpuTensor| {
                    let count = dense.c - start;
                    match &tiles {
                        Some((t, ws)) => {
                            let input = t.channels(start, count);
                            winograd::conv(ctx, plan, &label(name), cw, &input, ws, out, None)
                        }
                        None => {
                            let input = dense.channels(start, count);
                            ops::conv(ctx, plan, &label(name), cw, &input, out, None)
                        }
                    }
                };
            let x0 = DENSE_ADDED as u32;
            let corr = dense.channels(x0, CORR_CHANNELS as u32);
            if level == 6 {
                ops::corr(ctx, plan, &label("corr"), c1, c2, &corr)?;
            } else {
                let k = WARP_SCALE
                    .iter()
                    .find(|(l, _)| *l == level)
                    .map(|(_, k)| *k)
                    .unwrap_or(1.0);
                let up_flow = dense.channels(x0 + CORR_CHANNELS as u32 + c1.c, 2);
                let warped = bufs.scratch[0].view(c2.c, c2.h, c2.w);
                ops::warp(ctx, plan, &label("warp"), c2, &up_flow, k, &warped)?;
                ops::corr(ctx, plan, &label("corr"), c1, &warped, &corr)?;
                ops::copy(
                    ctx,
                    plan,
                    &label("c1"),
                    c1,
                    &dense.channels(x0 + CORR_CHANNELS as u32, c1.c),
                )?;
            }
            written(plan, x0, dense.c - x0)?;
            let mut start = x0;
            for (j, cw) in dec.dense.iter().enumerate() {
                let width = DENSE_WIDTHS[j] as u32;
                conv(
                    plan,
                    &format!("conv{j}"),
                    cw,
                    start,
                    &dense.channels(start - width, width),
                )?;
                start -= width;
                written(plan, start, width)?;
            }
            conv(plan, "predict", &dec.predict, 0, &bufs.flows[i])?;
            if let Some((de, up)) = &dec.up {
                let next = &bufs.dense[i + 1];
                let c_next = PYRAMID_CHANNELS[level - 2] as u32;
                let base = x0 + CORR_CHANNELS as u32 + c_next;
                ops::deconv(
                    ctx,
                    plan,
                    &label("deconv"),
                    de,
                    &bufs.flows[i],
                    &next.channels(base, 2),
                )?;
                ops::deconv(
                    ctx,
                    plan,
                    &label("upfeat"),
                    up,
                    dense,
                    &next.channels(base + 2, 2),
                )?;
            }
        }
        // The context network, from level 2's dense buffer (and its tiles, at dilation 1).
        let mut x = bufs.dense[4].clone();
        for (i, cw) in self.context.iter().enumerate() {
            let label = format!("context.dc_conv{}", i + 1);
            let last = i + 1 == self.context.len();
            let (out, res) = match last {
                true => (bufs.flow.clone(), Some(&bufs.flows[4])),
                false => (bufs.scratch[i % 2].view(cw.out_c, x.h, x.w), None),
            };
            match &tiles {
                Some((dense_tiles, w)) if i == 0 => {
                    winograd::conv(ctx, plan, &label, cw, dense_tiles, w, &out, res)?
                }
                _ => winograd::conv_activation(ctx, plan, &label, cw, &x, ws, &out, res)?,
            }
            x = out;
        }
        Ok(())
    }

    /// Multiply-accumulates of one image's feature pyramid at `h x w`.
    pub fn pyramid_macs(&self, h: u32, w: u32) -> u64 {
        let mut total = 0;
        let (mut lh, mut lw) = (h, w);
        for convs in &self.pyramid {
            for (i, c) in convs.iter().enumerate() {
                total += c.macs(lh, lw);
                if i == 0 {
                    (lh, lw) = (lh.div_ceil(2), lw.div_ceil(2));
                }
            }
        }
        total
    }

    /// Multiply-accumulates of one forward (both pyramids and the decoder) at `h x w`.
    pub fn macs(&self, h: u32, w: u32) -> u64 {
        let mut total = 2 * self.pyramid_macs(h, w);
        for (i, dec) in self.decoders.iter().enumerate() {
            let (dh, dw) = (h >> (6 - i), w >> (6 - i));
            total += dec
                .dense
                .iter()
                .chain([&dec.predict])
                .map(|c| c.macs(dh, dw))
                .sum::<u64>();
        }
        total
            + self
                .context
                .iter()
                .map(|c| c.macs(h / 4, w / 4))
                .sum::<u64>()
    }
}

/// A scratch buffer large enough for any intermediate, viewed at the shape needed.
pub struct Scratch(GpuTensor);

impl Scratch {
    fn view(&self, c: u32, h: u32, w: u32) -> GpuTensor {
        GpuTensor {
            c,
            h,
            w,
            ..self.0.clone()
        }
    }
}

/// Every activation buffer of one flow forward at a fixed network size.
pub struct FlowBuffers {
    /// Preprocessed images, 3 x h x w.
    pub input: [GpuTensor; 2],
    /// Feature pyramids of both images, levels 1..6.
    pub pyramid: [Vec<GpuTensor>; 2],
    /// Concatenation buffers of the decoder levels 6..2.
    pub dense: Vec<GpuTensor>,
    /// Flow predictions of levels 6..2 (before the context network), flow/20 units.
    pub flows: Vec<GpuTensor>,
    /// Final flow at 1/4 resolution, flow/20 units: channels 0-1 of `pose_input`.
    pub flow: GpuTensor,
    /// FMNet input, concat(flow, intrinsics layer) at 1/4 resolution: the flow is written in place.
    pub pose_input: GpuTensor,
    scratch: [Scratch; 2],
    /// Tiles and products of the decoder's Winograd convolutions, with [`Context::winograd`].
    pub winograd: Option<winograd::Workspace>,
}

impl FlowBuffers {
    /// `h` and `w` must be multiples of 64 (six halvings).
    pub fn new(ctx: &Context, h: u32, w: u32) -> Result<Self> {
        if !h.is_multiple_of(64) || !w.is_multiple_of(64) || h == 0 || w == 0 {
            return Err(crate::Error::Invalid(format!(
                "flow network size {w}x{h} must be a positive multiple of 64"
            )));
        }
        let gpu = &ctx.gpu;
        let input = [
            GpuTensor::new(gpu, "input0", 3, h, w)?,
            GpuTensor::new(gpu, "input1", 3, h, w)?,
        ];
        let level = |l: usize| (h >> l, w >> l);
        let pyr = |img: usize| {
            (1..=6)
                .map(|l| {
                    GpuTensor::new(
                        gpu,
                        &format!("pyramid{l}.{img}"),
                        PYRAMID_CHANNELS[l - 1] as u32,
                        level(l).0,
                        level(l).1,
                    )
                })
                .collect::<Result<Vec<_>>>()
        };
        let pyramid = [pyr(0)?, pyr(1)?];
        let dense = (2..=6)
            .rev()
            .map(|l| {
                GpuTensor::new(
                    gpu,
                    &format!("dense{l}"),
                    (arch::decoder_input(l) + DENSE_ADDED) as u32,
                    level(l).0,
                    level(l).1,
                )
            })
            .collect::<Result<Vec<_>>>()?;
        let flows = (2..=6)
            .rev()
            .map(|l| GpuTensor::new(gpu, &format!("flow{l}"), 2, level(l).0, level(l).1))
            .collect::<Result<Vec<_>>>()?;
        let pose_input = GpuTensor::new(gpu, "flow+intrinsics", 4, h / 4, w / 4)?;
        let flow = pose_input.channels(0, 2);
        // Largest intermediate: level-1 features (16 x h/2 x w/2) or context activations (128 x h/4 x w/4).
        let scratch_len = (16 * level(1).0 * level(1).1).max(128 * level(2).0 * level(2).1);
        let scratch = [
            Scratch(GpuTensor::new(gpu, "scratch0", scratch_len, 1, 1)?),
            Scratch(GpuTensor::new(gpu, "scratch1", scratch_len, 1, 1)?),
        ];
        let winograd = ctx
            .winograd
            .then(|| winograd_workspace(ctx, &pyramid[0], &dense))
            .transpose()?;
        Ok(FlowBuffers {
            input,
            pyramid,
            dense,
            flows,
            flow,
            pose_input,
            scratch,
            winograd,
        })
    }
}

/// A Winograd workspace for the pyramid's stride-1 convs that use it, the decoder levels (each
/// conv reads at most the whole dense buffer at dilation 1) and the context network (level 2).
fn winograd_workspace(
    ctx: &Context,
    pyramid: &[GpuTensor],
    dense: &[GpuTensor],
) -> Result<winograd::Workspace> {
    let widest = DENSE_WIDTHS.iter().max().copied().unwrap_or(0) as u32;
    let pyramid = pyramid.iter().filter(|p| winograd::pays(p.c));
    let pyramid = pyramid.map(|p| (p.c, p.c, p.h, p.w, 1));
    let decoder = dense.iter().map(|d| (d.c, widest, d.h, d.w, 1));
    let level2 = &dense[dense.len() - 1];
    let in_c = std::iter::once(level2.c).chain(CONTEXT.iter().map(|(c, _)| *c as u32));
    let context = in_c
        .zip(CONTEXT)
        .map(|(i, (o, dil))| (i, o as u32, level2.h, level2.w, dil as u32));
    winograd::Workspace::new(&ctx.gpu, pyramid.chain(decoder).chain(context))
}
