//! A second WGSL compiler: Dawn (Chrome's WebGPU implementation, with its Tint compiler),
//! through the npm package `webgpu` in tests/dawn (`bash .ci/install-dawn`).
//! - Every kernel the engine builds (`posefm kernels --json`) compiles without an error or a
//!   warning and makes a pipeline, on Dawn's null backend (WebGPU's default limits) and on its
//!   Vulkan backend over lavapipe (tests/dawn/check.mjs).
//! - Captured plans of conv_gemm (whole and split-K, f16 weights), of conv_gemm, conv and
//!   conv_vec4 reading and writing one buffer as a dense block does (disjoint byte ranges),
//!   and of the vector field's evaluation (its head_step) run through Dawn on lavapipe match
//!   the committed PyTorch goldens within the tolerances of tests/kernels.rs and
//!   tests/fmnet.rs (tests/dawn/replay.mjs).
//!
//! Without tests/dawn/node_modules these tests say so and pass, unless `CI` is set.

mod common;

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Command;

use common::{ctx, golden, repo};
use posefm::gpu::{Capture, Context, Expected, GpuTensor, KernelSet, Plan, Tolerance};
use posefm::kernel_catalog::Catalog;
use posefm::model::fmnet::{SamplerBuffers, VectorField};
use posefm::ops::conv::{gemm, ConvAlgorithm};
use posefm::ops::{Act, Conv, ConvInput, ConvSpec, InputKind, Workspace};
use posefm::synth;
use posefm::weights::Tensor;
use posefm::ModelKind;
use serde_json::Value;

/// tests/kernels.rs's tolerances: of max |reference|, with f32 and with f16-stored weights.
const TOL: f64 = 1e-5;
const TOL_HALF_WEIGHTS: f64 = 1e-3;
/// tests/fmnet.rs's, absolute, for the vector field.
const TOL_VECTOR_FIELD: f64 = 1e-4;

/// Whether Dawn's Node package is installed; without it, CI fails and a developer is told.
fn dawn_installed(test: &str) -> bool {
    if repo("tests/dawn/node_modules/webgpu").is_dir() {
        return true;
    }
    let missing = "tests/dawn/node_modules/webgpu is missing (bash .ci/install-dawn installs Node and `npm ci`s it)";
    assert!(std::env::var_os("CI").is_none(), "{missing}");
    // Straight to stderr, past the test harness's capture, so that the skip is seen.
    let _ = writeln!(std::io::stderr(), "{test}: skipped: {missing}");
    false
}

/// A fresh folder for this test's files under cargo's target/tmp, kept after the test so that
/// the Node scripts can be rerun on them by hand.
fn work_dir(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join("dawn")
        .join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Runs `node tests/dawn/SCRIPT ARGS`, prints what it said, and fails the test if it failed.
fn node(script: &str, args: &[&Path]) {
    let script = repo("tests/dawn").join(script);
    let output = Command::new("node")
        .arg(&script)
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("node {}: {e} (bash .ci/install-dawn)", script.display()));
    let (stdout, stderr) = (
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr),
    );
    println!("{stdout}{stderr}");
    let command = std::iter::once(script.as_path())
        .chain(args.iter().copied())
        .map(|p| p.display().to_string())
        .collect::<Vec<_>>()
        .join(" ");
    assert!(
        output.status.success(),
        "node {command} failed ({}): its output is above",
        output.status
    );
}

#[test]
fn dawn_compiles_every_kernel() {
    if !dawn_installed("dawn_compiles_every_kernel") {
        return;
    }
    let options = posefm::gpu::Options {
        adapter: std::env::var("POSEFM_ADAPTER").ok(),
        ..Default::default()
    };
    let catalog = Catalog::build(&options).unwrap();
    println!("{} kernels on {}", catalog.kernels.len(), catalog.adapter);
    let path = work_dir("catalog").join("kernels.json");
    std::fs::write(&path, catalog.to_json().unwrap().to_string()).unwrap();
    node("check.mjs", &[&path]);
}

#[test]
fn dawn_runs_captured_kernels_like_the_goldens() {
    if !dawn_installed("dawn_runs_captured_kernels_like_the_goldens") {
        return;
    }
    let dir = work_dir("captures");
    let mut cases = Vec::new();
    let mut ctx = ctx();
    let gemm_of = |splits| ConvAlgorithm::Gemm {
        tile: gemm::WIDE,
        splits,
    };
    for (splits, half_weights) in [(1, false), (3, false), (1, true)] {
        ctx.kernels.half_weights = half_weights;
        cases.push(capture_conv(
            &ctx,
            &dir,
            "conv_g",
            gemm_of(splits),
            Layout::Own,
        ));
    }
    ctx.kernels.half_weights = false;
    // A dense block's layout, which WebGPU accepts only as disjoint byte ranges: the kernels
    // of the gpu and portable sets' dense convs.
    for algorithm in [gemm_of(1), ConvAlgorithm::Direct, ConvAlgorithm::Vec4] {
        cases.push(capture_conv(&ctx, &dir, "conv_i", algorithm, Layout::Dense));
    }
    cases.push(capture_vector_field(ctx, &dir));
    let cases: Vec<&Path> = cases.iter().map(PathBuf::as_path).collect();
    node("replay.mjs", &cases);
}

/// Where a captured conv's input and output live.
#[derive(Clone, Copy, PartialEq)]
enum Layout {
    /// A buffer each.
    Own,
    /// One buffer, the output's channels first and the input's after them, as PWC-Net's dense
    /// blocks concatenate (each conv writes its channels in front of those it reads).
    Dense,
}

/// The conv case `name` of tests/golden/kernels.json run by `algorithm` (conv_gemm: its
/// reduction in `splits` ranges, and conv_reduce when split), f16 weights when the context
/// stores them so, its input and output laid out as `layout` says; the capture's folder.
fn capture_conv(
    ctx: &Context,
    dir: &Path,
    name: &str,
    algorithm: ConvAlgorithm,
    layout: Layout,
) -> PathBuf {
    let g = golden("tests/golden/kernels.safetensors");
    let cases: Vec<Value> =
        serde_json::from_str(&common::read(&repo("tests/golden/kernels.json"))).unwrap();
    let case = cases.iter().find(|c| c["name"] == name).unwrap();
    let u = |key: &str| case[key].as_u64().unwrap() as u32;
    let tensor = |role: &str| {
        let (shape, data) = g[&format!("{name}.{role}")].clone();
        Tensor { shape, data }
    };
    let act = match case["act"].as_str().unwrap() {
        "leaky" => Act::Leaky,
        "relu" => Act::Relu,
        _ => Act::None,
    };
    let spec = ConvSpec {
        in_c: u("in_c"),
        out_c: u("out_c"),
        k: u("k"),
        stride: u("stride"),
        pad: u("pad"),
        dil: u("dil"),
        act,
        h: u("h"),
        w: u("w"),
        input: InputKind::Activation,
    };
    assert!(
        algorithm.supports(&spec, ctx.profile()),
        "{name}: {algorithm:?}"
    );
    let (weight, bias) = (tensor("weight"), tensor("bias"));
    let conv = Conv::with_algorithm(ctx, name, &weight, &bias, spec, algorithm).unwrap();
    let input = tensor("input");
    let (oh, ow) = conv.out_size();
    let (x, out) = match layout {
        Layout::Own => (
            GpuTensor::new(&ctx.gpu, "input", spec.in_c, spec.h, spec.w).unwrap(),
            GpuTensor::new(&ctx.gpu, "output", spec.out_c, oh, ow).unwrap(),
        ),
        Layout::Dense => {
            assert_eq!(
                (oh, ow),
                (spec.h, spec.w),
                "{name}: a dense block keeps the size"
            );
            let c = spec.out_c + spec.in_c;
            let both = GpuTensor::new(&ctx.gpu, "concat", c, oh, ow).unwrap();
            (
                both.channels(spec.out_c, spec.in_c),
                both.channels(0, spec.out_c),
            )
        }
    };
    x.write(&ctx.gpu, &input.data).unwrap();
    let ws = Workspace::new(&ctx.gpu, conv.workspace()).unwrap();
    let mut plan = Plan::default();
    let input = ConvInput::Activation(&x, &ws);
    // Without a residual the conv binds the context's absent-input buffer, not its output:
    // WebGPU refuses a buffer bound twice in a dispatch where one binding is writable.
    conv.record(ctx, &mut plan, name, input, &out, None)
        .unwrap();
    let half = ctx.kernels.half_weights;
    let kernel = match algorithm {
        ConvAlgorithm::Gemm { tile, splits } => format!("gemm {}/{splits}", tile.name()),
        other => other.name().to_string(),
    };
    let case = format!(
        "{name}/{kernel}{}{}",
        if half { "/f16w" } else { "" },
        if layout == Layout::Dense {
            "/dense"
        } else {
            ""
        }
    );
    let expected = Expected {
        name: case.clone(),
        buffer: &out.buf,
        offset: 4 * out.off as u64,
        values: tensor("output").data,
        tolerance: Tolerance::OfMaxReference(if half { TOL_HALF_WEIGHTS } else { TOL }),
    };
    write_capture(ctx, &[&plan], &expected, dir, &case)
}

/// tests/fmnet.rs's vector field evaluation u(f, x, tau) with the gpu set's linear layers: the
/// smallest golden whose plan has the head_step kernel (in output mode, u into x_mid).
fn capture_vector_field(mut ctx: Context, dir: &Path) -> PathBuf {
    let g = golden("tests/golden/fmnet.safetensors");
    ctx.kernels.set = KernelSet::Gpu;
    let weights = synth::synth_weights(ModelKind::PoseFm, 7);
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
    let case = "u(x, tau)/gpu";
    let expected = Expected {
        name: case.into(),
        buffer: &s.state,
        offset: 4 * 6 * s.m as u64,
        values: g["u"].1.clone(),
        tolerance: Tolerance::Absolute(TOL_VECTOR_FIELD),
    };
    write_capture(&ctx, &[&plan], &expected, dir, case)
}

/// Captures `plans` (before they run) with `expected` into a folder of `dir` named after the
/// case.
fn write_capture(
    ctx: &Context,
    plans: &[&Plan],
    expected: &Expected,
    dir: &Path,
    case: &str,
) -> PathBuf {
    let folder: String = case
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect();
    let path = dir.join(folder);
    Capture::of(&ctx.gpu, plans)
        .unwrap()
        .write(&path, expected)
        .unwrap();
    path
}
