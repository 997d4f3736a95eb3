//! FMNet's residual encoder of flow plus intrinsics (spec section 4): 1536 features per pair.

use crate::arch::{FEATURE_DIM, FMNET_LAYERS};
use crate::error::{Error, Result};
use crate::gpu::{Context, GpuTensor, Plan};
use crate::ops::{Act, Conv, ConvInput, ConvSpec, InputKind, Workspace, WorkspaceSize};
use crate::weights::Weights;

/// A conv of FMNet (dilation 1) on an `h x w` activation.
fn conv_spec(
    (in_c, out_c): (usize, usize),
    (k, stride, pad): (u32, u32, u32),
    act: Act,
    (h, w): (u32, u32),
) -> ConvSpec {
    ConvSpec {
        in_c: in_c as u32,
        out_c: out_c as u32,
        k,
        stride,
        pad,
        dil: 1,
        act,
        h,
        w,
        input: InputKind::Activation,
    }
}

/// A residual block's layers: (checkpoint name, spec) of conv1, conv2 (ReLU after the residual
/// add, fused) and, in a layer's first block, the strided 1x1 downsample of the shortcut.
pub struct BlockLayers {
    pub conv1: (String, ConvSpec),
    pub conv2: (String, ConvSpec),
    pub downsample: Option<(String, ConvSpec)>,
}

/// firstconv's three convs and the 23 residual blocks of the encoder `prefix` for a
/// `c x h x w` input.
pub fn encoder_layers(
    prefix: &str,
    (c, h, w): (usize, u32, u32),
) -> (Vec<(String, ConvSpec)>, Vec<BlockLayers>) {
    let mut size = (h, w);
    let mut inp = c;
    let mut first = Vec::new();
    for i in 0..3 {
        let stride = if i == 0 { 2 } else { 1 };
        let spec = conv_spec((inp, 32), (3, stride, 1), Act::Relu, size);
        first.push((format!("{prefix}.firstconv.{i}.0"), spec));
        size = spec.out_size().unwrap_or((0, 0));
        inp = 32;
    }
    let mut blocks = Vec::new();
    for (l, (n, ch)) in FMNET_LAYERS.iter().enumerate() {
        for b in 0..*n {
            let name = format!("{prefix}.layer{}.{b}", l + 1);
            let stride = if b == 0 { 2 } else { 1 };
            let conv1 = conv_spec((inp, *ch), (3, stride, 1), Act::Relu, size);
            let downsample = (b == 0).then(|| {
                let spec = conv_spec((inp, *ch), (1, 2, 0), Act::None, size);
                (format!("{name}.downsample"), spec)
            });
            size = conv1.out_size().unwrap_or((0, 0));
            let conv2 = conv_spec((*ch, *ch), (3, 1, 1), Act::Relu, size);
            blocks.push(BlockLayers {
                conv1: (format!("{name}.conv1.0"), conv1),
                conv2: (format!("{name}.conv2"), conv2),
                downsample,
            });
            inp = *ch;
        }
    }
    (first, blocks)
}

/// Every conv of the encoder `prefix` for a `c x h x w` input, in the order they run (the
/// selection table test).
pub fn conv_layers(prefix: &str, input: (usize, u32, u32)) -> Vec<(String, ConvSpec)> {
    let (first, blocks) = encoder_layers(prefix, input);
    let blocks = blocks
        .into_iter()
        .flat_map(|b| [Some(b.conv1), b.downsample, Some(b.conv2)]);
    first.into_iter().chain(blocks.flatten()).collect()
}

struct Block {
    conv1: Conv,
    conv2: Conv,
    downsample: Option<Conv>,
}

/// firstconv and the 23 residual blocks.
pub struct Encoder {
    first: Vec<Conv>,
    blocks: Vec<Block>,
}

impl Encoder {
    /// The encoder `prefix` (poseNet, flowPoseNet) for an `input`-shaped tensor.
    pub fn new(ctx: &Context, w: &Weights, prefix: &str, input: &GpuTensor) -> Result<Self> {
        let shape = (input.c as usize, input.h, input.w);
        let (first, blocks) = encoder_layers(prefix, shape);
        let load = |(name, spec): (String, ConvSpec)| Conv::load(ctx, w, &name, spec);
        Ok(Encoder {
            first: first.into_iter().map(load).collect::<Result<_>>()?,
            blocks: blocks
                .into_iter()
                .map(|b| {
                    Ok(Block {
                        conv1: load(b.conv1)?,
                        conv2: load(b.conv2)?,
                        downsample: b.downsample.map(load).transpose()?,
                    })
                })
                .collect::<Result<_>>()?,
        })
    }

    fn convs(&self) -> impl Iterator<Item = &Conv> {
        let blocks = self.blocks.iter().flat_map(|b| {
            [Some(&b.conv1), b.downsample.as_ref(), Some(&b.conv2)]
                .into_iter()
                .flatten()
        });
        self.first.iter().chain(blocks)
    }

    /// Records the encoder from `bufs.input` to `bufs.features`.
    pub fn record(&self, ctx: &Context, plan: &mut Plan, bufs: &EncoderBuffers) -> Result<()> {
        let ws = &bufs.workspace;
        let mut x = bufs.input.clone();
        for (i, conv) in self.first.iter().enumerate() {
            let label = format!("encoder.firstconv{i}");
            let input = ConvInput::Activation(&x, ws);
            conv.record(ctx, plan, &label, input, &bufs.first[i], None)?;
            x = bufs.first[i].clone();
        }
        for (i, (block, t)) in self.blocks.iter().zip(&bufs.blocks).enumerate() {
            let label = |s: &str| format!("encoder.block{i}.{s}");
            let input = ConvInput::Activation(&x, ws);
            block
                .conv1
                .record(ctx, plan, &label("conv1"), input, &t.hidden, None)?;
            let shortcut = match (&block.downsample, &t.shortcut) {
                (Some(d), Some(s)) => {
                    d.record(ctx, plan, &label("downsample"), input, s, None)?;
                    s.clone()
                }
                _ => x.clone(),
            };
            let input = ConvInput::Activation(&t.hidden, ws);
            let res = Some(&shortcut);
            block
                .conv2
                .record(ctx, plan, &label("conv2"), input, &t.out, res)?;
            x = t.out.clone();
        }
        Ok(())
    }

    /// Multiply-accumulates of one encoder pass.
    pub fn macs(&self) -> u64 {
        self.convs().map(|c| c.spec.macs()).sum()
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
    /// What the encoder's convs need besides their tensors.
    pub workspace: Workspace,
}

impl EncoderBuffers {
    /// The activations of `encoder` on `input`.
    pub fn new(ctx: &Context, input: GpuTensor, encoder: &Encoder) -> Result<Self> {
        let gpu = &ctx.gpu;
        let output = |label: String, conv: &Conv| {
            let (h, w) = conv.out_size();
            GpuTensor::new(gpu, &label, conv.spec.out_c, h, w)
        };
        let first = (encoder.first.iter().enumerate())
            .map(|(i, c)| output(format!("firstconv{i}"), c))
            .collect::<Result<Vec<_>>>()?;
        let blocks = (encoder.blocks.iter().enumerate())
            .map(|(i, b)| {
                Ok(BlockBuffers {
                    hidden: output(format!("block{i}.hidden"), &b.conv1)?,
                    shortcut: (b.downsample.as_ref())
                        .map(|d| output(format!("block{i}.shortcut"), d))
                        .transpose()?,
                    out: output(format!("block{i}.out"), &b.conv2)?,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        let features = &blocks.last().expect("FMNet has blocks").out;
        if features.len() as usize != FEATURE_DIM {
            return Err(Error::Invalid(format!(
                "encoder input {}x{} gives {} features, the heads need {FEATURE_DIM}",
                input.h,
                input.w,
                features.len()
            )));
        }
        let size = encoder
            .convs()
            .map(Conv::workspace)
            .fold(WorkspaceSize::default(), WorkspaceSize::max);
        Ok(EncoderBuffers {
            input,
            first,
            blocks,
            workspace: Workspace::new(gpu, size)?,
        })
    }

    /// The flattened (C, H, W) features, 1536 values.
    pub fn features(&self) -> &GpuTensor {
        &self.blocks.last().expect("FMNet has blocks").out
    }
}
