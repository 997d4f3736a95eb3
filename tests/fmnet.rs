//! FMNet, the vector field, the midpoint ODE and the TartanVO regression against the PyTorch
//! reference (tests/golden/fmnet.safetensors, float64), on synthetic weights of seed 7.

mod common;

use common::{ctx, errors, golden, repo};
use posefm::arch::POSE_STD;
use posefm::gpu::{GpuTensor, KernelSet, Kernels, Plan};
use posefm::io::image::Image;
use posefm::model::fmnet::{SamplerBuffers, VectorField};
use posefm::ops::preprocess::intrinsics_layer;
use posefm::ops::Crop;
use posefm::ModelKind;
use posefm::{synth, Engine, InitialSamples, Intrinsics, Motion, SamplerConfig};

type Golden = std::collections::HashMap<String, (Vec<usize>, Vec<f32>)>;

fn k() -> Intrinsics {
    Intrinsics::new(320.0, 320.0, 320.0, 240.0).unwrap()
}

fn rows(data: &[f32]) -> Vec<[f32; 6]> {
    data.chunks_exact(6)
        .map(|c| [c[0], c[1], c[2], c[3], c[4], c[5]])
        .collect()
}

fn given_x0(g: &Golden) -> SamplerConfig {
    SamplerConfig {
        samples: 10,
        num_t: 5,
        init: InitialSamples::Given(rows(&g["x0"].1)),
    }
}

/// Samples divided back by pose_std, flattened.
fn normalised(m: &Motion) -> Vec<f32> {
    m.samples
        .iter()
        .flat_map(|s| (0..6).map(move |k| (s[k] / POSE_STD[k]) as f32))
        .collect()
}

fn report(name: &str, got: &[f32], want: &[f32]) -> f32 {
    let e = errors(got, want);
    println!(
        "{name}: max abs {:.3e}  max|ref| {:.3e}  max rel {:.3e}",
        e.max_abs, e.max_ref, e.max_rel
    );
    e.max_abs
}

#[test]
fn intrinsics_layer_matches_reference() {
    let g = golden("tests/golden/fmnet.safetensors");
    let crop = Crop::new(640, 480, 640, 448).unwrap();
    let got = intrinsics_layer(&crop, &k(), 112, 160);
    assert!(report("intrinsics", &got, &g["intrinsics"].1) <= 1e-6);
}

#[test]
fn encoder_and_ode_from_flow_match_reference() {
    common::side_by_side(common::kernel_choices(&ctx()), check_encoder_and_ode);
}

/// The encoder and the ODE from the golden flow with `kernels`.
fn check_encoder_and_ode(kernels: Kernels) {
    println!(
        "{} kernels ({} convolutions)",
        kernels.set.name(),
        kernels.conv_name()
    );
    let g = golden("tests/golden/fmnet.safetensors");
    let weights = synth::synth_weights(ModelKind::PoseFm, 7);
    let mut ctx = ctx();
    ctx.kernels = kernels;
    let mut engine = Engine::new(ctx, &weights, given_x0(&g)).unwrap();
    let motion = engine
        .estimate_from_flow(&g["flow"].1, (640, 480), &k())
        .unwrap();
    let features = engine.features().unwrap().read(&engine.ctx.gpu).unwrap();
    let e = errors(&features, &g["features"].1);
    println!(
        "features: max abs {:.3e}  max|ref| {:.3e}",
        e.max_abs, e.max_ref
    );
    assert!(e.max_abs <= 1e-4 * e.max_ref, "encoder features");
    assert!(
        report(
            "samples (normalised)",
            &normalised(&motion),
            &g["samples"].1
        ) <= 1e-4
    );
    assert!(
        report(
            "samples vs published loop",
            &normalised(&motion),
            &g["samples_loop"].1
        ) <= 1e-4
    );
    // The same x0 again gives the same numbers: the plan has no hidden state.
    let again = engine
        .estimate_from_flow(&g["flow"].1, (640, 480), &k())
        .unwrap();
    assert_eq!(again, motion);
}

#[test]
fn vector_field_evaluations_match_reference() {
    let g = golden("tests/golden/fmnet.safetensors");
    let mut ctx = ctx();
    let weights = synth::synth_weights(ModelKind::PoseFm, 7);
    // Every kernel set the adapter runs (the linear layers differ by set only).
    let sets: Vec<KernelSet> = KernelSet::ALL
        .into_iter()
        .filter(|s| s.runs_on(ctx.profile()))
        .collect();
    for set in sets {
        ctx.kernels.set = set;
        let vf = VectorField::new(&ctx, &weights).unwrap();
        let features = GpuTensor::new(&ctx.gpu, "features", 1536, 1, 1).unwrap();
        features.write(&ctx.gpu, &g["features"].1).unwrap();
        let taus = &g["tau"].1;
        let s = SamplerBuffers::new(&ctx, taus.len() as u32).unwrap();
        ctx.gpu
            .queue
            .write_buffer(&s.state, 0, bytemuck::cast_slice(&g["x"].1));
        let mut plan = Plan::default();
        vf.record_eval(&ctx, &mut plan, &features, &s, taus)
            .unwrap();
        plan.run(&ctx.gpu).unwrap();
        let state = GpuTensor {
            buf: s.state.clone(),
            off: 0,
            c: 2 * 6 * s.m,
            h: 1,
            w: 1,
        }
        .read(&ctx.gpu)
        .unwrap();
        let name = format!("u(x, tau) /{}", set.name());
        assert!(report(&name, &state[6 * s.m as usize..], &g["u"].1) <= 1e-4);
    }
}

#[test]
fn tartanvo_regression_matches_reference() {
    common::side_by_side(common::kernel_choices(&ctx()), check_tartanvo);
}

/// TartanVO's encoder and regression heads from the golden flow with `kernels`.
fn check_tartanvo(kernels: Kernels) {
    println!(
        "{} kernels ({} convolutions)",
        kernels.set.name(),
        kernels.conv_name()
    );
    let g = golden("tests/golden/fmnet.safetensors");
    let weights = synth::synth_weights(ModelKind::TartanVo, 7);
    let mut ctx = ctx();
    ctx.kernels = kernels;
    let mut engine = Engine::new(ctx, &weights, SamplerConfig::default()).unwrap();
    assert_eq!(engine.model(), ModelKind::TartanVo);
    let motion = engine
        .estimate_from_flow(&g["flow"].1, (640, 480), &k())
        .unwrap();
    let features = engine.features().unwrap().read(&engine.ctx.gpu).unwrap();
    let e = errors(&features, &g["tartanvo_features"].1);
    assert!(
        e.max_abs <= 1e-4 * e.max_ref,
        "tartanvo features {:.3e}",
        e.max_abs
    );
    assert_eq!(motion.samples.len(), 1);
    assert_eq!(motion.std, [0.0; 6]);
    let err = report(
        "tartanvo motion (normalised)",
        &normalised(&motion),
        &g["tartanvo_motion"].1,
    );
    assert!(err <= 1e-4 * e.max_ref.max(1.0), "regression output");
}

#[test]
fn same_seed_gives_bit_identical_samples() {
    let g = golden("tests/golden/fmnet.safetensors");
    let weights = synth::synth_weights(ModelKind::PoseFm, 7);
    let config = SamplerConfig {
        samples: 10,
        num_t: 5,
        init: InitialSamples::Seed(42),
    };
    let run = || {
        Engine::new(ctx(), &weights, config.clone())
            .unwrap()
            .estimate_from_flow(&g["flow"].1, (640, 480), &k())
            .unwrap()
    };
    let (a, b) = (run(), run());
    assert!(a
        .samples
        .iter()
        .flatten()
        .zip(b.samples.iter().flatten())
        .all(|(x, y)| x.to_bits() == y.to_bits()));
    assert!(
        a.std.iter().all(|s| *s > 0.0),
        "random x0 spread the samples"
    );
}

/// Images -> flow -> encoder -> ODE in one submission, and the stream that reuses the previous
/// frame's pyramid, both equal the reference from the same x0.
/// The engine of the golden's x0 and the golden's two frames.
fn golden_pair(g: &Golden) -> (Engine, Image, Image) {
    let weights = synth::synth_weights(ModelKind::PoseFm, 7);
    let a = Image::load(&repo("tests/data/frame0.png")).unwrap();
    let b = Image::load(&repo("tests/data/frame1.png")).unwrap();
    (Engine::new(ctx(), &weights, given_x0(g)).unwrap(), a, b)
}

/// A sampled pair from the images, end to end: its flow (every pyramid level, as tests/flow.rs
/// holds it) and its samples against the references. CI runs this one on SwiftShader and at
/// WebGPU's limits as well, where it is also the flow golden of the set auto takes.
#[test]
fn sampled_pair_matches_reference() {
    let g = golden("tests/golden/fmnet.safetensors");
    let (mut engine, a, b) = golden_pair(&g);
    let pair = engine.estimate(&a, &b, &k()).unwrap();
    common::assert_flow_is_the_golden(&engine);
    assert!(report("samples from images", &normalised(&pair), &g["samples"].1) <= 1e-4);
}

/// The same pair with every convolution on cooperative matrices (`Precision::F16Matrix`, where
/// the adapter has them: Mesa 26's lavapipe in CI): its samples from the f64 reference, in
/// pose_std units (f16 operands move them as TF32 would: weights-format/gen_goldens.py's
/// matrix part).
#[test]
fn sampled_pair_on_cooperative_matrices() {
    let Some(ctx) = common::matrix_ctx() else {
        return;
    };
    let g = golden("tests/golden/fmnet.safetensors");
    let weights = synth::synth_weights(ModelKind::PoseFm, 7);
    let a = Image::load(&repo("tests/data/frame0.png")).unwrap();
    let b = Image::load(&repo("tests/data/frame1.png")).unwrap();
    let mut engine = Engine::new(ctx, &weights, given_x0(&g)).unwrap();
    let pair = engine.estimate(&a, &b, &k()).unwrap();
    let exact = &g["samples"].1;
    let rounded = golden("tests/golden/matrix.safetensors");
    let from_exact = |x: &[f32]| errors(x, exact).max_abs;
    println!(
        "the references from f64, pose_std units: f16 operands {:.3e}, TF32 operands {:.3e}",
        from_exact(&rounded["samples_f16_operands"].1),
        from_exact(&rounded["samples_tf32_operands"].1)
    );
    let name = "samples on f16 matrices, pose_std units";
    assert!(report(name, &normalised(&pair), exact) <= MATRIX_SAMPLES);
}

/// How far the matrix path's samples may be from f64, in pose_std units: 9x what it measured
/// on Mesa 26.1.6 (5.5e-3; the f16-operand reference 5.5e-3, TF32 8.3e-3), as the flow's
/// bound is, since f16 roundings flip with the sums' order.
const MATRIX_SAMPLES: f32 = 0.05;

#[test]
fn stream_gives_the_pairs_motion() {
    let g = golden("tests/golden/fmnet.safetensors");
    let (mut engine, a, b) = golden_pair(&g);
    let pair = engine.estimate(&a, &b, &k()).unwrap();
    let mut odo = engine.odometry(k());
    assert!(odo.push(&a).unwrap().is_none());
    let streamed = odo.push(&b).unwrap().unwrap();
    assert!(report("stream vs pair", &normalised(&streamed), &normalised(&pair)) <= 1e-6);
    let back = odo.push(&a).unwrap().unwrap();
    assert_eq!(odo.trajectory().ned().len(), 3);
    assert_ne!(
        back.mean, streamed.mean,
        "the reverse pair is a different motion"
    );
}

/// A pipelined stream (frame n + 1 submitted before frame n's samples are read) gives the
/// motions of the synchronous stream, bit for bit and in order, seeded samples included.
#[test]
fn pipelined_stream_gives_the_same_motions() {
    let weights = synth::synth_weights(ModelKind::PoseFm, 7);
    let a = Image::load(&repo("tests/data/frame0.png")).unwrap();
    let b = Image::load(&repo("tests/data/frame1.png")).unwrap();
    let frames = [&a, &b, &a];
    let stream = || {
        Engine::new(ctx(), &weights, SamplerConfig::default())
            .unwrap()
            .odometry(k())
    };
    let mut sync = stream();
    let want: Vec<Motion> = frames
        .iter()
        .filter_map(|f| sync.push(f).unwrap())
        .collect();
    let mut piped = stream();
    let mut got = Vec::new();
    for (i, f) in frames.iter().enumerate() {
        let motion = piped.push_pipelined(f).unwrap();
        assert_eq!(motion.is_some(), i >= 2, "one pair of latency");
        got.extend(motion);
    }
    got.extend(piped.finish().unwrap());
    assert_eq!(piped.finish().unwrap(), None, "nothing left in flight");
    assert_eq!(got.len(), 2);
    assert_eq!(got, want);
    assert_eq!(piped.trajectory().ned(), sync.trajectory().ned());
    // The synchronous form refuses to run while a pair is in flight.
    piped.push_pipelined(&a).unwrap();
    let err = piped.push(&b).unwrap_err().to_string();
    assert!(err.contains("call finish() before push()"), "{err}");
}

/// The flow (every pyramid level) and the samples of a pair from the images with every other
/// kernel set the adapter runs (the default set's: [`sampled_pair_matches_reference`]); the
/// only whole-network flow golden of those sets (tests/flow.rs checks the default set's).
#[test]
fn every_kernel_set_gives_the_reference_samples() {
    let g = golden("tests/golden/fmnet.safetensors");
    let weights = synth::synth_weights(ModelKind::PoseFm, 7);
    let a = Image::load(&repo("tests/data/frame0.png")).unwrap();
    let b = Image::load(&repo("tests/data/frame1.png")).unwrap();
    let others = common::kernel_choices(&ctx()).split_off(1);
    common::side_by_side(others, |kernels| {
        let mut ctx = ctx();
        ctx.kernels = kernels;
        let mut engine = Engine::new(ctx, &weights, given_x0(&g)).unwrap();
        let pair = engine.estimate(&a, &b, &k()).unwrap();
        let name = format!(
            "{} kernels ({} convolutions)",
            kernels.set.name(),
            kernels.conv_name()
        );
        println!("{name}:");
        common::assert_flow_is_the_golden(&engine);
        let name = format!("samples from images, {name}");
        assert!(report(&name, &normalised(&pair), &g["samples"].1) <= 1e-4);
    });
}

/// With f16-stored conv weights the whole pipeline stays near the float64 reference; the errors
/// printed here are the accuracy cost of `--half-weights`.
#[test]
fn half_weights_stay_near_reference() {
    let g = golden("tests/golden/fmnet.safetensors");
    let flow_golden = golden("tests/golden/flow_448x640.safetensors");
    let weights = synth::synth_weights(ModelKind::PoseFm, 7);
    let a = Image::load(&repo("tests/data/frame0.png")).unwrap();
    let b = Image::load(&repo("tests/data/frame1.png")).unwrap();
    let mut ctx = ctx();
    ctx.kernels.half_weights = true;
    let mut engine = Engine::new(ctx, &weights, given_x0(&g)).unwrap();
    let pair = engine.estimate(&a, &b, &k()).unwrap();
    let flow = engine.flow_buffers().flow.read(&engine.ctx.gpu).unwrap();
    let flow_err = report("f16 weights: flow (flow/20)", &flow, &flow_golden["flow"].1);
    let err = report(
        "f16 weights: samples from images",
        &normalised(&pair),
        &g["samples"].1,
    );
    // Above f32 rounding (so the weights really are f16), within 2x of the documented figures.
    assert!(
        flow_err > 1e-5 && flow_err <= 2e-3 && err <= 1e-2,
        "flow {flow_err:.3e}, samples {err:.3e}"
    );
}
