//! The whole PWC-Net at 448x640 against the PyTorch reference (float64), on synthetic weights
//! regenerated here from seed 7 (weights-format/synth.py computed the golden from the same
//! algorithm, so a drift of the Rust generator fails this test too).

mod common;

use common::{ctx, errors, golden, repo};
use posefm::io::image::Image;
use posefm::ModelKind;
use posefm::{Engine, SamplerConfig};

/// The adapter's default kernels through `Engine::flow`. The flow of every other kernel set the
/// adapter runs (the CPU set with and without Winograd, the GPU set, the portable set) is
/// checked against the same golden where tests/fmnet.rs samples a pair with each
/// (`every_kernel_set_gives_the_reference_samples`), from the same forward.
#[test]
fn flow_network_matches_pytorch_reference() {
    let weights = posefm::synth::synth_weights(ModelKind::PoseFm, 7);
    check_flow(Engine::new(ctx(), &weights, SamplerConfig::default()).unwrap());
}

/// The flow with every convolution on cooperative matrices (`Precision::F16Matrix`, where the
/// adapter has them: Mesa 26's lavapipe in CI) against the reference with every Conv2d's
/// operands rounded to f16 (tests/golden/matrix.safetensors), and its distance from the f64
/// flow beside TF32's (PyTorch CUDA's default for convolutions), in pixels.
#[test]
fn flow_on_cooperative_matrices_matches_the_f16_operand_reference() {
    let Some(ctx) = common::matrix_ctx() else {
        return;
    };
    let weights = posefm::synth::synth_weights(ModelKind::PoseFm, 7);
    let mut engine = Engine::new(ctx, &weights, SamplerConfig::default()).unwrap();
    let a = Image::load(&repo("tests/data/frame0.png")).unwrap();
    let b = Image::load(&repo("tests/data/frame1.png")).unwrap();
    engine.flow(&a, &b).unwrap();
    let got = engine.flow_buffers().flow.read(&engine.ctx.gpu).unwrap();
    let exact = golden("tests/golden/flow_448x640.safetensors");
    let rounded = golden("tests/golden/matrix.safetensors");
    let px = |want: &[f32]| {
        let d: Vec<f32> = got
            .iter()
            .zip(want)
            .map(|(g, w)| 20.0 * (g - w).abs())
            .collect();
        let max = d.iter().cloned().fold(0.0, f32::max);
        (max, d.iter().sum::<f32>() / d.len() as f32)
    };
    let between = |x: &[f32], y: &[f32]| {
        x.iter()
            .zip(y)
            .map(|(a, b)| 20.0 * (a - b).abs())
            .fold(0.0, f32::max)
    };
    let (f16_ref, tf32_ref) = (
        &rounded["flow_f16_operands"].1,
        &rounded["flow_tf32_operands"].1,
    );
    let (max, mean) = px(f16_ref);
    let (max_exact, mean_exact) = px(&exact["flow"].1);
    println!(
        "{} on {}: from the f16-operand reference max {max:.4} px, mean {mean:.5} px; from f64 max {max_exact:.4} px, mean {mean_exact:.5} px (the f16-operand reference {:.4} px, TF32 {:.4} px)",
        engine.ctx.kernels.precision.name(),
        engine.ctx.gpu.describe(),
        between(f16_ref, &exact["flow"].1),
        between(tf32_ref, &exact["flow"].1),
    );
    assert!(
        max < MATRIX_FLOW_PX,
        "{max} px from the f16-operand reference"
    );
    assert!(max_exact < MATRIX_FLOW_PX, "{max_exact} px from f64");
}

/// How far (pixels) the matrix path's flow may be from the f16-operand reference and from f64.
/// Each layer's kernel matches the reference to f32 rounding (tests/kernels.rs), but the f32
/// sums' order differs, which flips f16 roundings of the next layer's operands, so through 100
/// layers the two are about as far apart as rounding to f16 itself moves the flow (0.024 px and
/// 0.036 px on Mesa 26.1.6); TF32 moves it 0.031 px.
const MATRIX_FLOW_PX: f32 = 0.05;

fn check_flow(mut engine: Engine) {
    let a = Image::load(&repo("tests/data/frame0.png")).unwrap();
    let b = Image::load(&repo("tests/data/frame1.png")).unwrap();
    let t = std::time::Instant::now();
    let flow = engine.flow(&a, &b).unwrap();
    println!(
        "adapter {}, {} kernels ({} convolutions), one forward {:.2} s (not a benchmark)",
        engine.ctx.gpu.describe(),
        engine.ctx.kernels.set.name(),
        engine.ctx.kernels.conv_name(),
        t.elapsed().as_secs_f64()
    );
    assert_eq!((flow.width, flow.height), (160, 112));

    let got = engine.flow_buffers().flow.read(&engine.ctx.gpu).unwrap();
    assert!(
        flow.data.iter().zip(&got).all(|(a, b)| *a == b * 20.0),
        "the .flo flow is the network output x 20"
    );
    common::assert_flow_is_the_golden(&engine);
}

/// The whole PWC-Net on KITTI-size frames (1241x376, enlarged by the published 8-bit resize)
/// within 1e-3 px of the reference fed by the published loader (tests/golden/kitti_size, made
/// from tests/data/frame{0,1}.png: rows 52..428, columns mirrored about 639). The adapter's
/// default kernels only: the other sets are checked on the same network above.
#[test]
fn flow_of_kitti_size_frames_matches_reference() {
    let kitti_frame = |path: &str| {
        let img = Image::load(&repo(path)).unwrap();
        let rgb: Vec<u8> = (52..428)
            .flat_map(|y| (0..1241).map(move |x| (x, y)))
            .flat_map(|(x, y)| {
                let sx = if x < 640 { x } else { 1278 - x };
                let p = 4 * (y * img.width + sx) as usize;
                [img.rgba[p], img.rgba[p + 1], img.rgba[p + 2]]
            })
            .collect();
        Image::from_rgb8(1241, 376, &rgb).unwrap()
    };
    let (a, b) = (
        kitti_frame("tests/data/frame0.png"),
        kitti_frame("tests/data/frame1.png"),
    );
    let weights = posefm::synth::synth_weights(ModelKind::PoseFm, 7);
    let mut engine = Engine::new(ctx(), &weights, SamplerConfig::default()).unwrap();
    let flow = engine.flow(&a, &b).unwrap();
    let want: Vec<f32> = golden("tests/golden/kitti_size.safetensors")["flow"]
        .1
        .iter()
        .map(|v| v * 20.0)
        .collect();
    let e = errors(&flow.data, &want);
    println!(
        "1241x376 flow ({} kernels): max abs {:.3e} px  max|ref| {:.3e} px",
        engine.ctx.kernels.set.name(),
        e.max_abs,
        e.max_ref
    );
    assert!(e.max_abs <= 1e-3, "{:.3e} px", e.max_abs);
}
