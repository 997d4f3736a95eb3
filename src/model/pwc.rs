//! PWC-DC optical flow (`flowNet.*`, spec section 3) as a static plan: every layer is built for
//! the network size and every buffer allocated once, and the dense blocks write their new
//! channels straight into per-level concatenation buffers laid out
//! [conv4 | conv3 | conv2 | conv1 | conv0 | x0], which the block's convolutions read as a
//! [`SharedInput`].

use crate::arch::{self, CONTEXT, CORR_CHANNELS, DENSE_ADDED, DENSE_WIDTHS, PYRAMID_CHANNELS};
use crate::error::Result;
use crate::gpu::{Context, GpuTensor, Plan};
use crate::ops::{
    self, Act, Conv, ConvInput, ConvSpec, Deconv, DeconvSpec, InputKind, SharedInput, Workspace,
    WorkspaceSize,
};
use crate::weights::Weights;

// The published search range is the corr kernel's: the cost volume fills the channels the
// layer tables leave for it.
const _: () = assert!(CORR_CHANNELS == ops::corr::CHANNELS as usize);

/// Scale of the upsampled flow (flow/20 units at the coarser level) when warping at levels 5..2.
const WARP_SCALE: [(usize, f32); 4] = [(5, 0.625), (4, 1.25), (3, 2.5), (2, 5.0)];

/// A 3x3 conv of PWC-DC ("same" padding at its dilation) on an `h x w` input.
fn conv3(
    (in_c, out_c): (usize, usize),
    stride: usize,
    dil: usize,
    act: Act,
    (h, w): (u32, u32),
    input: InputKind,
) -> ConvSpec {
    ConvSpec {
        in_c: in_c as u32,
        out_c: out_c as u32,
        k: 3,
        stride: stride as u32,
        pad: dil as u32,
        dil: dil as u32,
        act,
        h,
        w,
        input,
    }
}

/// Height and width of pyramid `level` (0: the network input).
fn level_size((h, w): (u32, u32), level: usize) -> (u32, u32) {
    (h >> level, w >> level)
}

/// The three convs of pyramid `level` (1..=6) for an `h x w` network input: (checkpoint name,
/// spec); a stride-2 conv, then two stride-1 convs.
pub fn pyramid_layers(level: usize, size: (u32, u32)) -> Vec<(String, ConvSpec)> {
    arch::pyramid_convs(level)
        .into_iter()
        .map(|(name, inp, out, stride)| {
            let at = level_size(size, if stride == 2 { level - 1 } else { level });
            let spec = conv3((inp, out), stride, 1, Act::Leaky, at, InputKind::Activation);
            (format!("flowNet.{name}.0"), spec)
        })
        .collect()
}

/// The dense-block convs of decoder `level` (6..=2), then predict_flow: each reads a trailing
/// channel range of the level's concatenation buffer.
pub fn decoder_layers(level: usize, size: (u32, u32)) -> Vec<(String, ConvSpec)> {
    let at = level_size(size, level);
    let mut in_c = arch::decoder_input(level);
    let mut layers = Vec::new();
    for (j, out_c) in DENSE_WIDTHS.iter().enumerate() {
        let spec = conv3((in_c, *out_c), 1, 1, Act::Leaky, at, InputKind::Shared);
        layers.push((format!("flowNet.conv{level}_{j}.0"), spec));
        in_c += out_c;
    }
    let spec = conv3((in_c, 2), 1, 1, Act::None, at, InputKind::Shared);
    layers.push((format!("flowNet.predict_flow{level}"), spec));
    layers
}

/// deconv (flow) and upfeat (features) of decoder `level` (6..=3), towards the next finer level.
pub fn upsampling_layers(level: usize, size: (u32, u32)) -> [(String, DeconvSpec); 2] {
    let (h, w) = level_size(size, level);
    let dense = (arch::decoder_input(level) + DENSE_ADDED) as u32;
    let spec = |in_c| DeconvSpec {
        in_c,
        out_c: 2,
        h,
        w,
    };
    [
        (format!("flowNet.deconv{level}"), spec(2)),
        (format!("flowNet.upfeat{level}"), spec(dense)),
    ]
}

/// The context network dc_conv1..7 at level 2: dc_conv1 reads the level's concatenation buffer.
pub fn context_layers(size: (u32, u32)) -> Vec<(String, ConvSpec)> {
    let at = level_size(size, 2);
    let mut in_c = arch::decoder_input(2) + DENSE_ADDED;
    let mut input = InputKind::Shared;
    CONTEXT
        .iter()
        .enumerate()
        .map(|(i, (out_c, dil))| {
            let (name, act) = match i {
                6 => ("flowNet.dc_conv7".to_string(), Act::None),
                _ => (format!("flowNet.dc_conv{}.0", i + 1), Act::Leaky),
            };
            let spec = conv3((in_c, *out_c), 1, *dil, act, at, input);
            (in_c, input) = (*out_c, InputKind::Activation);
            (name, spec)
        })
        .collect()
}

/// Every conv of the flow network for an `h x w` input (the selection table test reads this).
pub fn conv_layers(size: (u32, u32)) -> Vec<(String, ConvSpec)> {
    let pyramid = (1..=6).flat_map(|l| pyramid_layers(l, size));
    let decoders = (2..=6).rev().flat_map(|l| decoder_layers(l, size));
    pyramid
        .chain(decoders)
        .chain(context_layers(size))
        .collect()
}

struct Decoder {
    /// The dense-block convs, then predict_flow.
    convs: Vec<Conv>,
    /// deconv and upfeat towards the next finer level; None at level 2.
    up: Option<[Deconv; 2]>,
}

/// The flow network's layers on the GPU, built for one network size.
pub struct FlowNet {
    size: (u32, u32),
    pyramid: Vec<Vec<Conv>>,
    /// Decoders for levels 6, 5, 4, 3, 2 in that order.
    decoders: Vec<Decoder>,
    context: Vec<Conv>,
}

impl FlowNet {
    /// The layers for an `h x w` network input (multiples of 64: six halvings).
    pub fn new(ctx: &Context, w: &Weights, h: u32, width: u32) -> Result<Self> {
        if !h.is_multiple_of(64) || !width.is_multiple_of(64) || h == 0 || width == 0 {
            return Err(crate::Error::Invalid(format!(
                "flow network size {width}x{h} must be a positive multiple of 64"
            )));
        }
        let size = (h, width);
        let convs = |layers: Vec<(String, ConvSpec)>| {
            layers
                .into_iter()
                .map(|(name, spec)| Conv::load(ctx, w, &name, spec))
                .collect::<Result<Vec<_>>>()
        };
        let pyramid = (1..=6)
            .map(|level| convs(pyramid_layers(level, size)))
            .collect::<Result<Vec<_>>>()?;
        let decoders = (2..=6)
            .rev()
            .map(|level| {
                let up = match level {
                    2 => None,
                    _ => {
                        let [(dn, ds), (un, us)] = upsampling_layers(level, size);
                        Some([
                            Deconv::load(ctx, w, &dn, ds)?,
                            Deconv::load(ctx, w, &un, us)?,
                        ])
                    }
                };
                Ok(Decoder {
                    convs: convs(decoder_layers(level, size))?,
                    up,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(FlowNet {
            size,
            pyramid,
            decoders,
            context: convs(context_layers(size))?,
        })
    }

    /// The convs that read decoder `i`'s concatenation buffer (level 6 - i): its block, and at
    /// level 2 dc_conv1.
    fn dense_readers(&self, i: usize) -> Vec<&Conv> {
        let context = (i + 1 == self.decoders.len()).then(|| &self.context[0]);
        self.decoders[i].convs.iter().chain(context).collect()
    }

    /// What the plan's convs need of its workspace.
    fn workspace(&self, dense: &[GpuTensor]) -> Result<WorkspaceSize> {
        let convs = self.pyramid.iter().flatten();
        let convs = convs.chain(self.decoders.iter().flat_map(|d| &d.convs));
        let mut size = convs
            .chain(&self.context)
            .map(Conv::workspace)
            .fold(WorkspaceSize::default(), WorkspaceSize::max);
        for (i, tensor) in dense.iter().enumerate() {
            size = size.max(SharedInput::workspace_for(tensor, &self.dense_readers(i))?);
        }
        Ok(size)
    }

    /// Records the feature pyramid of `bufs.input[img]` into `bufs.pyramid[img]`.
    pub fn record_pyramid(
        &self,
        ctx: &Context,
        plan: &mut Plan,
        bufs: &FlowBuffers,
        img: usize,
    ) -> Result<()> {
        let ws = &bufs.workspace;
        let mut x = bufs.input[img].clone();
        for (l, convs) in self.pyramid.iter().enumerate() {
            let out = &bufs.pyramid[img][l];
            let (first, second) = (
                bufs.scratch[0].view(out.c, out.h, out.w),
                bufs.scratch[1].view(out.c, out.h, out.w),
            );
            let label = |s: &str| format!("pyramid{}.{img}{s}", l + 1);
            for (conv, input, output, name) in [
                (&convs[0], &x, &first, "a"),
                (&convs[1], &first, &second, "aa"),
                (&convs[2], &second, out, "b"),
            ] {
                let input = ConvInput::Activation(input, ws);
                conv.record(ctx, plan, &label(name), input, output, None)?;
            }
            x = out.clone();
        }
        Ok(())
    }

    /// Records the coarse-to-fine decoder and context network to `bufs.flow`, with
    /// `bufs.pyramid[first]` as the first image (so a stream can reuse the last frame's pyramid).
    pub fn record_decoder(
        &self,
        ctx: &Context,
        plan: &mut Plan,
        bufs: &FlowBuffers,
        first: usize,
    ) -> Result<()> {
        let mut shared = None;
        for (i, dec) in self.decoders.iter().enumerate() {
            let level = 6 - i;
            let (c1, c2) = (
                &bufs.pyramid[first][level - 1],
                &bufs.pyramid[1 - first][level - 1],
            );
            let dense = &bufs.dense[i];
            let block = SharedInput::new(dense.clone(), &self.dense_readers(i), &bufs.workspace)?;
            let label = |s: &str| format!("decoder{level}.{s}");
            let x0 = DENSE_ADDED as u32;
            let corr = block.channels(x0, CORR_CHANNELS as u32);
            if level == 6 {
                ops::corr(ctx, plan, &label("corr"), c1, c2, &corr)?;
            } else {
                let k = WARP_SCALE
                    .iter()
                    .find(|(l, _)| *l == level)
                    .map(|(_, k)| *k)
                    .unwrap_or(1.0);
                let up_flow = block.channels(x0 + CORR_CHANNELS as u32 + c1.c, 2);
                let warped = bufs.scratch[0].view(c2.c, c2.h, c2.w);
                ops::warp(ctx, plan, &label("warp"), c2, &up_flow, k, &warped)?;
                ops::corr(ctx, plan, &label("corr"), c1, &warped, &corr)?;
                let c1_view = block.channels(x0 + CORR_CHANNELS as u32, c1.c);
                ops::copy(ctx, plan, &label("c1"), c1, &c1_view)?;
            }
            block.written(ctx, plan, &label("tiles"), x0, dense.c - x0)?;
            let mut start = x0;
            let (dense_convs, predict) = dec.convs.split_at(dec.convs.len() - 1);
            for (j, conv) in dense_convs.iter().enumerate() {
                let width = conv.spec.out_c;
                let out = block.channels(start - width, width);
                let input = ConvInput::Shared(&block, start);
                conv.record(ctx, plan, &label(&format!("conv{j}")), input, &out, None)?;
                start -= width;
                block.written(ctx, plan, &label("tiles"), start, width)?;
            }
            let input = ConvInput::Shared(&block, 0);
            predict[0].record(ctx, plan, &label("predict"), input, &bufs.flows[i], None)?;
            if let Some([deconv, upfeat]) = &dec.up {
                let next = &bufs.dense[i + 1];
                let c_next = PYRAMID_CHANNELS[level - 2] as u32;
                let base = x0 + CORR_CHANNELS as u32 + c_next;
                let flow_up = next.channels(base, 2);
                deconv.record(ctx, plan, &label("deconv"), &bufs.flows[i], &flow_up)?;
                let feat_up = next.channels(base + 2, 2);
                upfeat.record(ctx, plan, &label("upfeat"), dense, &feat_up)?;
            }
            shared = Some(block);
        }
        // The context network, from level 2's concatenation buffer.
        let level2 = shared.expect("PWC-DC has decoder levels");
        let mut x = bufs.dense[4].clone();
        for (i, conv) in self.context.iter().enumerate() {
            let label = format!("context.dc_conv{}", i + 1);
            let last = i + 1 == self.context.len();
            let (out, res) = match last {
                true => (bufs.flow.clone(), Some(&bufs.flows[4])),
                false => (bufs.scratch[i % 2].view(conv.spec.out_c, x.h, x.w), None),
            };
            let input = match i {
                0 => ConvInput::Shared(&level2, 0),
                _ => ConvInput::Activation(&x, &bufs.workspace),
            };
            conv.record(ctx, plan, &label, input, &out, res)?;
            x = out;
        }
        Ok(())
    }

    /// Multiply-accumulates of one image's feature pyramid.
    pub fn pyramid_macs(&self) -> u64 {
        self.pyramid.iter().flatten().map(|c| c.spec.macs()).sum()
    }

    /// Multiply-accumulates of one forward (both pyramids and the decoder).
    pub fn macs(&self) -> u64 {
        let decoders = self.decoders.iter().flat_map(|d| &d.convs);
        let rest: u64 = decoders.chain(&self.context).map(|c| c.spec.macs()).sum();
        2 * self.pyramid_macs() + rest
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
    /// What the pyramid's, decoder's and context network's convs need besides their tensors.
    pub workspace: Workspace,
}

impl FlowBuffers {
    /// The buffers of `net`, at its network size.
    pub fn new(ctx: &Context, net: &FlowNet) -> Result<Self> {
        let (h, w) = net.size;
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
        let workspace = Workspace::new(gpu, net.workspace(&dense)?)?;
        Ok(FlowBuffers {
            input,
            pyramid,
            dense,
            flows,
            flow,
            pose_input,
            scratch,
            workspace,
        })
    }
}
