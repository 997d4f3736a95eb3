//! The published networks as data: every tensor name and PyTorch shape of a checkpoint, derived
//! from the architecture (spec sections 3 and 4) rather than typed out, so the graphs and the
//! weights validation read the same numbers, and the pose normalisation of their outputs. Pure
//! tables, below everything that reads them (weights, synth, the model, the uncertainty).

/// Width of the dense-block convolutions at every decoder level (new features first).
pub const DENSE_WIDTHS: [usize; 5] = [128, 128, 96, 64, 32];
/// Sum of `DENSE_WIDTHS`: channels a dense block adds to its input.
pub const DENSE_ADDED: usize = 448;
/// Channels of the correlation cost volume: (2 d + 1)^2 displacements for the published maximum
/// displacement d = 4 (the corr kernel's; `model::pwc` asserts that they agree).
pub const CORR_CHANNELS: usize = 81;
/// Feature-pyramid channels at levels 1..=6.
pub const PYRAMID_CHANNELS: [usize; 6] = [16, 32, 64, 96, 128, 196];
/// Context network (dc_conv1..7): output channels and dilations.
pub const CONTEXT: [(usize, usize); 7] = [
    (128, 1),
    (128, 2),
    (128, 4),
    (96, 8),
    (64, 16),
    (32, 1),
    (2, 1),
];
/// FMNet residual layers: (blocks, channels).
pub const FMNET_LAYERS: [(usize, usize); 5] = [(3, 64), (4, 128), (6, 128), (7, 256), (3, 256)];
/// Width of the flattened encoder features and of every embedding.
pub const FEATURE_DIM: usize = 1536;

/// Input channels of the decoder's dense block at `level` (6..=2).
pub fn decoder_input(level: usize) -> usize {
    if level == 6 {
        CORR_CHANNELS
    } else {
        CORR_CHANNELS + PYRAMID_CHANNELS[level - 1] + 4
    }
}

/// The three pyramid convolutions of `level` (1..=6): (name, in, out, stride).
pub fn pyramid_convs(level: usize) -> [(String, usize, usize, usize); 3] {
    let out = PYRAMID_CHANNELS[level - 1];
    let inp = if level == 1 {
        3
    } else {
        PYRAMID_CHANNELS[level - 2]
    };
    if level == 6 {
        [
            ("conv6aa".into(), inp, out, 2),
            ("conv6a".into(), out, out, 1),
            ("conv6b".into(), out, out, 1),
        ]
    } else {
        [
            (format!("conv{level}a"), inp, out, 2),
            (format!("conv{level}aa"), out, out, 1),
            (format!("conv{level}b"), out, out, 1),
        ]
    }
}

/// The networks' pose normalisation: training targets (tx, ty, tz, rx, ry, rz) were divided by
/// this, so outputs are multiplied back.
pub const POSE_STD: [f64; 6] = [0.13, 0.13, 0.13, 0.013, 0.013, 0.013];

/// Which published network a weights file holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ModelKind {
    /// PoseFM: `flowNet.*` and the flow-matching vector field `poseNet.*`.
    PoseFm,
    /// TartanVO: `flowNet.*` and the regression head `flowPoseNet.*`.
    TartanVo,
    /// Only `flowNet.*` (enough for `posefm flow`).
    FlowOnly,
}

impl ModelKind {
    pub fn name(self) -> &'static str {
        match self {
            ModelKind::PoseFm => "posefm",
            ModelKind::TartanVo => "tartanvo",
            ModelKind::FlowOnly => "flow",
        }
    }
}

/// (name, shape) of every tensor of `variant`, in the order of the published state dict.
pub fn tensors(variant: ModelKind) -> Vec<(String, Vec<usize>)> {
    let mut t = flow_tensors();
    match variant {
        ModelKind::PoseFm => t.extend(pose_tensors("poseNet", true)),
        ModelKind::TartanVo => t.extend(pose_tensors("flowPoseNet", false)),
        ModelKind::FlowOnly => {}
    }
    t
}

fn conv(t: &mut Vec<(String, Vec<usize>)>, name: &str, out: usize, inp: usize, k: usize) {
    t.push((format!("{name}.weight"), vec![out, inp, k, k]));
    t.push((format!("{name}.bias"), vec![out]));
}

fn linear(t: &mut Vec<(String, Vec<usize>)>, name: &str, out: usize, inp: usize) {
    t.push((format!("{name}.weight"), vec![out, inp]));
    t.push((format!("{name}.bias"), vec![out]));
}

fn flow_tensors() -> Vec<(String, Vec<usize>)> {
    let mut t = Vec::new();
    for level in 1..=6 {
        for (name, inp, out, _) in pyramid_convs(level) {
            conv(&mut t, &format!("flowNet.{name}.0"), out, inp, 3);
        }
    }
    for level in (2..=6).rev() {
        let mut width = decoder_input(level);
        for (j, out) in DENSE_WIDTHS.iter().enumerate() {
            conv(
                &mut t,
                &format!("flowNet.conv{level}_{j}.0"),
                *out,
                width,
                3,
            );
            width += out;
        }
        conv(&mut t, &format!("flowNet.predict_flow{level}"), 2, width, 3);
        // ConvTranspose2d weights are (in, out, kh, kw).
        t.push((format!("flowNet.deconv{level}.weight"), vec![2, 2, 4, 4]));
        t.push((format!("flowNet.deconv{level}.bias"), vec![2]));
        if level > 2 {
            t.push((
                format!("flowNet.upfeat{level}.weight"),
                vec![width, 2, 4, 4],
            ));
            t.push((format!("flowNet.upfeat{level}.bias"), vec![2]));
        }
    }
    let mut inp = decoder_input(2) + DENSE_ADDED;
    for (i, (out, _)) in CONTEXT.iter().enumerate() {
        let name = if i < 6 {
            format!("flowNet.dc_conv{}.0", i + 1)
        } else {
            "flowNet.dc_conv7".into()
        };
        conv(&mut t, &name, *out, inp, 3);
        inp = *out;
    }
    t
}

fn pose_tensors(prefix: &str, embedding: bool) -> Vec<(String, Vec<usize>)> {
    let mut t = Vec::new();
    conv(&mut t, &format!("{prefix}.firstconv.0.0"), 32, 4, 3);
    conv(&mut t, &format!("{prefix}.firstconv.1.0"), 32, 32, 3);
    conv(&mut t, &format!("{prefix}.firstconv.2.0"), 32, 32, 3);
    let mut inplanes = 32;
    for (l, (blocks, ch)) in FMNET_LAYERS.iter().enumerate() {
        for b in 0..*blocks {
            let name = format!("{prefix}.layer{}.{b}", l + 1);
            let inp = if b == 0 { inplanes } else { *ch };
            conv(&mut t, &format!("{name}.conv1.0"), *ch, inp, 3);
            conv(&mut t, &format!("{name}.conv2"), *ch, *ch, 3);
            if b == 0 {
                conv(&mut t, &format!("{name}.downsample"), *ch, inp, 1);
            }
        }
        inplanes = *ch;
    }
    if embedding {
        linear(&mut t, &format!("{prefix}.noise_emb"), FEATURE_DIM, 6);
        linear(&mut t, &format!("{prefix}.time_emb"), FEATURE_DIM, 1);
        linear(
            &mut t,
            &format!("{prefix}.emb_map.0.0"),
            FEATURE_DIM,
            3 * FEATURE_DIM,
        );
        linear(
            &mut t,
            &format!("{prefix}.emb_map.1.0"),
            FEATURE_DIM,
            FEATURE_DIM,
        );
        linear(
            &mut t,
            &format!("{prefix}.emb_map.2.0"),
            FEATURE_DIM,
            FEATURE_DIM,
        );
    }
    for head in ["voflow_trans", "voflow_rot"] {
        linear(&mut t, &format!("{prefix}.{head}.0.0"), 128, FEATURE_DIM);
        linear(&mut t, &format!("{prefix}.{head}.1.0"), 32, 128);
        linear(&mut t, &format!("{prefix}.{head}.2"), 3, 32);
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The derived table equals the published one, name for name and shape for shape.
    #[test]
    fn posefm_table_matches_published_state_dict() {
        let tsv = include_str!("../weights-format/state_dict.tsv");
        let published: Vec<(String, Vec<usize>)> = tsv
            .lines()
            .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
            .map(|l| {
                let (name, shape) = l.split_once('\t').unwrap();
                let dims = shape
                    .trim_matches(|c| c == '(' || c == ')')
                    .split(',')
                    .filter(|s| !s.trim().is_empty())
                    .map(|s| s.trim().parse().unwrap())
                    .collect();
                (name.to_string(), dims)
            })
            .collect();
        let ours = tensors(ModelKind::PoseFm);
        assert_eq!(ours.len(), published.len());
        for (a, b) in ours.iter().zip(&published) {
            assert_eq!(a, b);
        }
        let params: usize = ours.iter().map(|(_, s)| s.iter().product::<usize>()).sum();
        assert_eq!(params, 36_324_394);
    }
}
