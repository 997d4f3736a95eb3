//! The whole PWC-Net at 448x640 against the PyTorch reference (float64), on synthetic weights
//! regenerated here from seed 7 (weights-format/synth.py computed the golden from the same
//! algorithm, so a drift of the Rust generator fails this test too).

mod common;

use common::{ctx, errors, golden, kernel_choices, repo};
use posefm::io::image::Image;
use posefm::ModelKind;
use posefm::{Engine, SamplerConfig};

/// Every kernel set the adapter runs (the CPU set with and without Winograd, the GPU set, the
/// portable set).
#[test]
fn flow_network_matches_pytorch_reference() {
    let weights = posefm::synth::synth_weights(ModelKind::PoseFm, 7);
    for kernels in kernel_choices(&ctx()) {
        let mut ctx = ctx();
        ctx.kernels = kernels;
        check_flow(Engine::new(ctx, &weights, SamplerConfig::default()).unwrap());
    }
}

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

    let g = golden("tests/golden/flow_448x640.safetensors");
    let bufs = engine.flow_buffers();
    let mut worst = 0f32;
    for (i, level) in (2..=6).rev().enumerate() {
        let got = bufs.flows[i].read(&engine.ctx.gpu).unwrap();
        let e = errors(&got, &g[&format!("flow{level}")].1);
        println!(
            "flow{level}: max abs {:.3e}  max|ref| {:.3e}",
            e.max_abs, e.max_ref
        );
        worst = worst.max(e.max_abs);
    }
    let got = bufs.flow.read(&engine.ctx.gpu).unwrap();
    let want = &g["flow"].1;
    let e = errors(&got, want);
    assert!(
        flow.data.iter().zip(&got).all(|(a, b)| *a == b * 20.0),
        "the .flo flow is the network output x 20"
    );
    println!(
        "flow (final, flow/20 units): max abs {:.3e}  max|ref| {:.3e}  max rel {:.3e}",
        e.max_abs, e.max_ref, e.max_rel
    );
    let above = got
        .iter()
        .zip(want)
        .filter(|(x, y)| (*x - *y).abs() > 1e-3)
        .count();
    assert!(
        e.max_abs <= 1e-3 && worst <= 1e-3,
        "{above} elements above 1e-3 (max {:.3e}, intermediate max {worst:.3e})",
        e.max_abs
    );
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
