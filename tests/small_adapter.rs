//! Adapters too small for posefm, played by requesting limits below lavapipe's, one row per
//! limit the engine relies on. Every kernel's needs are checked before its pipeline is built
//! and every buffer before it is allocated: below a set's floor the error names the limit, the
//! need and the value; above it the sets adapt (GEMM tiles, workgroup sizes) and the engine
//! builds. Out of memory is played by a memory budget below the engine's buffers (memory is
//! never exhausted for real).

mod common;

use posefm::gpu::{Context, KernelSet, Options};
use posefm::{synth, Engine, Error, ModelKind, SamplerConfig, Weights};

fn options() -> Options {
    Options::from_vars(|name| std::env::var(name).ok()).unwrap()
}

fn build(options: &Options, weights: &Weights) -> posefm::Result<Engine> {
    Engine::new(
        Context::with_options(options)?,
        weights,
        SamplerConfig::default(),
    )
}

type Lower = fn(&mut wgpu::Limits, u32);

/// (limit, how to lower it, a value the engine builds with, a value below every set's floor).
const ROWS: [(&str, Lower, u32, u32); 6] = [
    (
        "max_storage_buffers_per_shader_stage",
        |l, v| l.max_storage_buffers_per_shader_stage = v,
        6,
        4,
    ),
    (
        "max_storage_buffer_binding_size",
        |l, v| l.max_storage_buffer_binding_size = v as u64,
        41 << 20,
        16 << 20,
    ),
    (
        "max_compute_workgroup_storage_size",
        |l, v| l.max_compute_workgroup_storage_size = v,
        1024,
        0,
    ),
    (
        "max_compute_invocations_per_workgroup",
        |l, v| l.max_compute_invocations_per_workgroup = v,
        64,
        32,
    ),
    (
        "max_compute_workgroup_size_x",
        |l, v| l.max_compute_workgroup_size_x = v,
        64,
        32,
    ),
    (
        "max_compute_workgroups_per_dimension",
        |l, v| l.max_compute_workgroups_per_dimension = v,
        8960,
        1024,
    ),
];

#[test]
fn every_limit_is_checked_and_named() {
    let weights = synth::synth_weights(ModelKind::PoseFm, 7);
    let adapter = common::ctx().gpu.limits.clone();
    let sets = [
        None,
        Some(KernelSet::Cpu),
        Some(KernelSet::Gpu),
        Some(KernelSet::Portable),
    ];
    for (limit, lower, fits, too_small) in ROWS {
        for set in sets {
            let with = |value| {
                let mut limits = adapter.clone();
                lower(&mut limits, value);
                let options = Options {
                    custom_limits: Some(limits),
                    kernels: set,
                    ..options()
                };
                build(&options, &weights)
            };
            let row = format!("{limit} with kernels {set:?}");
            if let Err(e) = with(fits) {
                panic!("{row} = {fits}: the engine should adapt and build, got: {e}");
            }
            match with(too_small) {
                Err(Error::Limit {
                    limit: named,
                    needed,
                    value,
                    ..
                }) => {
                    assert_eq!(named, limit, "{row}");
                    assert_eq!(value, too_small as u64, "{row}: the value named");
                    assert!(
                        needed > value,
                        "{row}: the need named ({needed}) is above {value}"
                    );
                }
                Err(other) => panic!("{row} = {too_small}: expected a limit error, got {other}"),
                Ok(_) => panic!("{row} = {too_small}: built below the floor"),
            }
        }
    }
}

#[test]
fn out_of_memory_names_the_buffer_and_half_weights_fit() {
    let weights = synth::synth_weights(ModelKind::PoseFm, 7);
    let half = Options {
        half_weights: true,
        ..options()
    };
    let full_bytes = build(&options(), &weights)
        .unwrap()
        .ctx
        .gpu
        .allocated_bytes();
    let half_bytes = build(&half, &weights).unwrap().ctx.gpu.allocated_bytes();
    assert!(half_bytes < full_bytes);
    let budget = (full_bytes + half_bytes) / 2;
    let over = |options: &Options| {
        let err = build(options, &weights)
            .err()
            .expect("over the memory budget");
        assert!(matches!(err, Error::OutOfMemory(_)), "{err}");
        err.to_string()
    };
    let msg = over(&Options {
        memory_budget: Some(budget),
        ..options()
    });
    assert!(msg.contains(&format!("budget of {budget} bytes")), "{msg}");
    // The same budget holds the engine with f16 convolution weights.
    build(
        &Options {
            memory_budget: Some(budget),
            ..half
        },
        &weights,
    )
    .unwrap();

    // What the plan leaves out fails where it is allocated: the first frame's preprocessing
    // (its image uploads), with the budget a byte above the engine's.
    let engine = build(
        &Options {
            memory_budget: Some(full_bytes + 1),
            ..options()
        },
        &weights,
    )
    .unwrap();
    let mut odometry = engine.odometry(posefm::Intrinsics::new(50.0, 50.0, 32.0, 24.0).unwrap());
    let frame = posefm::io::image::Image::from_rgb8(64, 48, &[100; 64 * 48 * 3]).unwrap();
    let err = odometry
        .push(&frame)
        .expect_err("the upload is over the budget");
    let msg = err.to_string();
    assert!(matches!(err, Error::OutOfMemory(_)), "{msg}");
    for needle in [
        "out of GPU memory: buffer '",
        " bytes could not be allocated",
        &format!("with {full_bytes} bytes allocated so far"),
        "--half-weights",
    ] {
        assert!(msg.contains(needle), "{needle:?} in {msg}");
    }
}

/// The memory plan is what the build allocates, buffer by buffer, for every kernel choice with
/// f32 and f16 weights, PoseFM and TartanVO: the plan is measured on a no-op twin of the
/// device, and this is the test that keeps the twin's build and the real one from parting.
#[test]
fn the_memory_plan_is_what_the_engine_allocates() {
    for model in [ModelKind::PoseFm, ModelKind::TartanVo] {
        let weights = synth::synth_weights(model, 7);
        let ctx = common::ctx();
        for kernels in common::kernel_choices(&ctx) {
            for half_weights in [false, true] {
                let mut ctx = common::ctx();
                ctx.kernels = posefm::gpu::Kernels {
                    half_weights,
                    ..kernels
                };
                let started = std::time::Instant::now();
                let config = SamplerConfig::default();
                let plan = &Engine::plan_memory(&ctx, &weights, &config).unwrap();
                let engine = Engine::new(ctx, &weights, config).unwrap();
                assert_eq!(engine.memory_plan(), plan);
                let row = format!("{model:?} {:?}", engine.ctx.kernels);
                println!(
                    "{row}: {} buffers, {} bytes, built in {:.2} s",
                    plan.buffers.len(),
                    plan.total_bytes(),
                    started.elapsed().as_secs_f64()
                );
                assert_eq!(plan.buffers, engine.ctx.gpu.allocations(), "{row}");
                assert_eq!(
                    plan.total_bytes(),
                    engine.ctx.gpu.allocated_bytes(),
                    "{row}"
                );
            }
        }
    }
}

/// A plan over the budget or over the adapter's buffer limit is refused before the device
/// holds a byte of it, naming the total or the buffer, and --half-weights.
#[test]
fn a_plan_that_does_not_fit_is_refused_before_allocating() {
    let weights = synth::synth_weights(ModelKind::PoseFm, 7);
    let config = SamplerConfig::default();
    let plan = build(&options(), &weights).unwrap().memory_plan().clone();
    let (largest, largest_bytes) = plan.largest().cloned().unwrap();
    let mut adapter = common::ctx().gpu.limits.clone();
    adapter.max_buffer_size = largest_bytes - 4;
    let rows = [
        (
            Options {
                memory_budget: Some(plan.total_bytes() - 1),
                ..options()
            },
            format!("over the memory budget of {} bytes", plan.total_bytes() - 1),
        ),
        (
            Options {
                custom_limits: Some(adapter.clone()),
                ..options()
            },
            format!(
                "buffer '{largest}' of {largest_bytes} bytes is over the adapter's max_buffer_size of {}",
                largest_bytes - 4
            ),
        ),
    ];
    for (options, needle) in rows {
        let ctx = Context::with_options(&options).unwrap();
        let buffers = || ctx.gpu.device.get_internal_counters().hal.buffers.read();
        let before = buffers();
        let err = Engine::plan_memory(&ctx, &weights, &config).expect_err("refused");
        assert_eq!(ctx.gpu.allocated_bytes(), 0);
        assert_eq!(buffers(), before, "buffers on the device");
        assert_eq!(
            build(&options, &weights).err().map(|e| e.to_string()),
            Some(err.to_string()),
            "Engine::new refuses as its plan does"
        );
        let msg = err.to_string();
        assert!(matches!(err, Error::OutOfMemory(_)), "{msg}");
        for n in [
            needle.as_str(),
            &format!(
                "the engine's {} buffers need {} bytes",
                plan.buffers.len(),
                plan.total_bytes()
            ),
            "none was allocated",
            "--half-weights",
        ] {
            assert!(msg.contains(n), "{n:?} in {msg}");
        }
    }
}
