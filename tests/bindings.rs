//! WebGPU's binding rules, which Dawn (Chrome) enforces and wgpu's native back ends do not:
//! in one dispatch a buffer bound writable may not be bound read-only too, nor writable again
//! at an overlapping byte range. `Plan::push_ranges` refuses such a dispatch when it is built
//! (each kernel's writable bindings read from its WGSL by naga), so an engine that builds binds
//! as a browser needs. Every kernel choice, both models, with and without a lens to undo, on a
//! device opened with WebGPU's default limits (256-byte storage offset alignment); and the
//! refusals themselves.

mod common;

use posefm::geometry::{Distortion, Intrinsics};
use posefm::gpu::{Context, DeviceLimits, GpuTensor, KernelSet, Kernels, Options, Plan};
use posefm::ops::conv::ConvAlgorithm;
use posefm::ops::deconv::DeconvAlgorithm;
use posefm::ops::{Act, Conv, ConvInput, ConvSpec, Deconv, DeconvSpec, InputKind, Workspace};
use posefm::weights::Tensor;
use posefm::{synth, Engine, Error, ModelKind, SamplerConfig};

fn webgpu_context() -> Context {
    let options = Options {
        limits: DeviceLimits::WebGpuDefault,
        ..Options::from_vars(|name| std::env::var(name).ok()).unwrap()
    };
    Context::with_options(&options).unwrap()
}

/// The kernel choices that bind differently: each set, the cpu set without Winograd (the
/// dense blocks' direct convs), and f16 weights.
fn choices(ctx: &Context) -> Vec<Kernels> {
    let kernels = |set, winograd, half_weights| Kernels {
        set,
        winograd,
        half_weights,
        precision: posefm::gpu::Precision::F32,
    };
    let all = [
        kernels(KernelSet::Cpu, true, false),
        kernels(KernelSet::Cpu, false, false),
        kernels(KernelSet::Gpu, false, false),
        kernels(KernelSet::Gpu, false, true),
        kernels(KernelSet::Portable, false, false),
    ];
    all.into_iter()
        .filter(|k| k.set.runs_on(ctx.profile()))
        .collect()
}

#[test]
fn every_dispatch_of_every_kernel_choice_binds_as_webgpu_allows() {
    let fisheye = Intrinsics::new(320.0, 320.0, 320.0, 240.0)
        .unwrap()
        .with_distortion(Distortion::Equidistant([0.05, -0.01, 0.002, -0.0005]))
        .unwrap();
    let probe = webgpu_context();
    assert_eq!(probe.gpu.limits.min_storage_buffer_offset_alignment, 256);
    for model in [ModelKind::PoseFm, ModelKind::TartanVo] {
        let weights = synth::synth_weights(model, 7);
        for kernels in choices(&probe) {
            let row = format!("{model:?} with {kernels:?}");
            let mut ctx = webgpu_context();
            ctx.kernels = kernels;
            let mut engine = Engine::new(ctx, &weights, SamplerConfig::default())
                .unwrap_or_else(|e| panic!("{row}: {e}"));
            for (camera, fov) in [(None, None), (Some(&fisheye), Some(90.0))] {
                engine.set_undistort_fov(fov);
                let dispatches = engine
                    .stream_dispatches(640, 480, camera)
                    .unwrap_or_else(|e| panic!("{row}, lens {fov:?}: {e}"));
                assert!(
                    dispatches.len() > 100,
                    "{row}: {} dispatches",
                    dispatches.len()
                );
            }
        }
    }
}

/// A tensor of `shape` holding `value` everywhere (the refusals need no real weights).
fn filled(shape: &[usize], value: f32) -> Tensor {
    Tensor {
        shape: shape.to_vec(),
        data: vec![value; shape.iter().product()],
    }
}

/// A 3x3 conv on a 8x8 tensor of 4 channels, with the direct kernel.
fn conv(ctx: &Context) -> Conv {
    let spec = ConvSpec {
        in_c: 4,
        out_c: 4,
        k: 3,
        stride: 1,
        pad: 1,
        dil: 1,
        act: Act::None,
        h: 8,
        w: 8,
        input: InputKind::Activation,
    };
    let (weight, bias) = (filled(&[4, 4, 3, 3], 0.1), filled(&[4], 0.0));
    Conv::with_algorithm(ctx, "probe", &weight, &bias, spec, ConvAlgorithm::Direct).unwrap()
}

fn record(
    ctx: &Context,
    input: &GpuTensor,
    out: &GpuTensor,
    res: Option<&GpuTensor>,
) -> posefm::Result<()> {
    let conv = conv(ctx);
    let ws = Workspace::new(&ctx.gpu, conv.workspace()).unwrap();
    let mut plan = Plan::default();
    conv.record(
        ctx,
        &mut plan,
        "probe",
        ConvInput::Activation(input, &ws),
        out,
        res,
    )
}

fn refused(result: posefm::Result<()>, needles: &[&str]) {
    match result {
        Err(Error::Gpu(msg)) => {
            for needle in needles {
                assert!(msg.contains(needle), "{needle:?} in {msg}");
            }
        }
        Err(other) => panic!("expected the aliasing refusal, got {other}"),
        Ok(()) => panic!("a dispatch WebGPU refuses was built"),
    }
}

#[test]
fn a_dispatch_binding_one_buffer_writable_at_overlapping_ranges_is_refused() {
    let ctx = webgpu_context();
    // One buffer of 4 channels of 8x8 (256 bytes each): the dense blocks' layout.
    let whole = GpuTensor::new(&ctx.gpu, "concat", 12, 8, 8).unwrap();
    let (a, b, c) = (
        whole.channels(0, 4),
        whole.channels(4, 4),
        whole.channels(8, 4),
    );
    // Disjoint views of one buffer, as a dense block binds its input and output: allowed.
    record(&ctx, &a, &b, Some(&c)).unwrap();
    // The output as its own residual (what the absent-input buffer replaced).
    refused(
        record(&ctx, &a, &b, Some(&b)),
        &[
            "probe: bindings 4",
            "and 5",
            "overlapping",
            "WebGPU refuses",
        ],
    );
    // The input overlapping the output.
    refused(
        record(&ctx, &whole.channels(0, 8).channels(2, 4), &b, None),
        &["probe: bindings 1", "and 5", "overlapping"],
    );
}

#[test]
fn a_dispatch_binding_one_buffer_writable_and_read_only_is_refused() {
    let ctx = webgpu_context();
    let spec = DeconvSpec {
        in_c: 2,
        out_c: 2,
        h: 8,
        w: 8,
    };
    let (weight, bias) = (filled(&[2, 2, 4, 4], 0.1), filled(&[2], 0.0));
    let deconv =
        Deconv::with_algorithm(&ctx, "up", &weight, &bias, spec, DeconvAlgorithm::Direct).unwrap();
    // The deconv reads its input read-only: from the buffer it writes, even at disjoint bytes,
    // WebGPU refuses it.
    let whole = GpuTensor::new(&ctx.gpu, "concat", 4, 16, 16).unwrap();
    let x = GpuTensor {
        c: 2,
        h: 8,
        w: 8,
        ..whole.channels(2, 2)
    };
    let mut plan = Plan::default();
    refused(
        deconv.record(&ctx, &mut plan, "up", &x, &whole.channels(0, 2)),
        &["up: bindings 1", "read-only", "writable", "WebGPU refuses"],
    );
    let own = GpuTensor::new(&ctx.gpu, "x", 2, 8, 8).unwrap();
    deconv
        .record(&ctx, &mut plan, "up", &own, &whole.channels(0, 2))
        .unwrap();
}
