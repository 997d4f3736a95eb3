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
    let err = build(
        &Options {
            memory_budget: Some(budget),
            ..options()
        },
        &weights,
    )
    .err()
    .expect("over the memory budget");
    let msg = err.to_string();
    assert!(matches!(err, Error::OutOfMemory(_)), "{msg}");
    for needle in [
        "out of GPU memory: buffer '",
        " bytes could not be allocated",
        "bytes allocated so far",
        "--half-weights",
    ] {
        assert!(msg.contains(needle), "{needle:?} in {msg}");
    }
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
}
