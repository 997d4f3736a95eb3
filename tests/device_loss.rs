//! Lost devices, injected for real: the test hook destroys lavapipe's device
//! (`wgpu::Device::destroy`) between frames, between a pair's submission and its readback, and
//! in the pipelined path, once, twice and one time more than the policy allows. A recovering
//! stream's motions equal an uninterrupted stream's, bit for bit; without a policy the loss is
//! an `Error::DeviceLost`, as wgpu's device-lost callback told it.

mod common;

use std::sync::Arc;

use common::{ctx, repo};
use posefm::engine::FaultPoint;
use posefm::io::image::Image;
use posefm::{
    synth, Engine, Error, Intrinsics, ModelKind, Motion, Odometry, RecoveryPolicy, SamplerConfig,
};

const FRAMES: usize = 3;

fn frames() -> Vec<Image> {
    let a = Image::load(&repo("tests/data/frame0.png")).unwrap();
    let b = Image::load(&repo("tests/data/frame1.png")).unwrap();
    (0..FRAMES).map(|i| [&a, &b][i % 2].clone()).collect()
}

fn config() -> SamplerConfig {
    SamplerConfig {
        samples: 4,
        ..SamplerConfig::default()
    }
}

fn stream(weights: &Arc<posefm::Weights>, recover: bool) -> Odometry {
    let k = Intrinsics::new(320.0, 320.0, 320.0, 240.0).unwrap();
    let mut odometry = Engine::new(ctx(), weights, config()).unwrap().odometry(k);
    if recover {
        odometry
            .recover(RecoveryPolicy::default(), weights.clone())
            .unwrap();
    }
    odometry
}

/// A fault injected before a frame is pushed.
#[derive(Clone, Copy, Debug)]
enum Fault {
    /// The device destroyed between two calls.
    BetweenFrames,
    /// The device destroyed at the next `times` calls reaching `at`.
    At(FaultPoint, u32),
}

/// The motions of a recovering stream (pipelined or not) with `fault` injected before the
/// frame it names, and the recoveries it made.
fn run(
    weights: &Arc<posefm::Weights>,
    pipelined: bool,
    fault: Option<(usize, Fault)>,
) -> Result<(Vec<Motion>, usize), Error> {
    let mut odometry = stream(weights, true);
    let mut motions = Vec::new();
    for (i, frame) in frames().iter().enumerate() {
        match fault {
            Some((at, Fault::BetweenFrames)) if at == i => odometry.engine().ctx.gpu.destroy(),
            Some((at, Fault::At(point, times))) if at == i => {
                odometry.inject_device_loss(point, times)
            }
            _ => {}
        }
        let motion = match pipelined {
            true => odometry.push_pipelined(frame)?,
            false => odometry.push(frame)?,
        };
        motions.extend(motion);
    }
    motions.extend(odometry.finish()?);
    Ok((motions, odometry.recoveries().len()))
}

#[test]
fn a_recovering_stream_gives_the_uninterrupted_motions() {
    let weights = Arc::new(synth::synth_weights(ModelKind::PoseFm, 7));
    let (want, none) = run(&weights, false, None).unwrap();
    assert_eq!((want.len(), none), (FRAMES - 1, 0));
    let (piped, _) = run(&weights, true, None).unwrap();
    assert_eq!(piped, want, "the pipelined stream is the synchronous one");
    let readback = |times| Fault::At(FaultPoint::Readback, times);
    let submit = |times| Fault::At(FaultPoint::Submit, times);
    // (pipelined, before frame, fault, recoveries)
    let table = [
        (false, 2, Fault::BetweenFrames, 1),
        (false, 2, readback(1), 1),
        (false, 0, submit(1), 1),
        (false, 1, readback(2), 2),
        (true, 2, Fault::BetweenFrames, 1),
        (true, 2, readback(1), 1),
        (true, 2, submit(1), 1),
        (true, 2, readback(3), 3),
    ];
    // Each row on a device of its own, side by side: a row's engine builds and recoveries
    // are host work on one core.
    common::side_by_side(table.to_vec(), |(pipelined, at, fault, recoveries)| {
        let what = format!("pipelined {pipelined}, {fault:?} before frame {at}");
        let (got, made) =
            run(&weights, pipelined, Some((at, fault))).unwrap_or_else(|e| panic!("{what}: {e}"));
        assert_eq!(made, recoveries, "{what}: recoveries");
        assert_eq!(
            got, want,
            "{what}: the motions differ from the uninterrupted run's"
        );
    });
}

/// A lost device at the end of a pipelined stream (the last pair in flight) is recovered too.
#[test]
fn the_pair_in_flight_at_the_end_survives() {
    let weights = Arc::new(synth::synth_weights(ModelKind::PoseFm, 7));
    let (want, _) = run(&weights, false, None).unwrap();
    let mut odometry = stream(&weights, true);
    let mut got = Vec::new();
    for frame in &frames() {
        got.extend(odometry.push_pipelined(frame).unwrap());
    }
    odometry.inject_device_loss(FaultPoint::Readback, 1);
    got.extend(odometry.finish().unwrap());
    assert_eq!(odometry.recoveries().len(), 1);
    assert_eq!(got, want);
}

#[test]
fn one_loss_more_than_the_policy_allows_stops_the_stream() {
    let weights = Arc::new(synth::synth_weights(ModelKind::PoseFm, 7));
    let max = RecoveryPolicy::default().max_rebuilds;
    let err = run(
        &weights,
        false,
        Some((2, Fault::At(FaultPoint::Readback, max + 1))),
    )
    .unwrap_err();
    let msg = err.to_string();
    assert!(matches!(err, Error::DeviceLost(_)), "{msg}");
    assert!(
        msg.contains(&format!("lost {} times in a row at frame 2", max + 1)),
        "{msg}"
    );
    assert!(msg.contains("--adapter"), "says what to try: {msg}");
}

#[test]
fn without_a_policy_a_lost_device_is_an_error_that_stays() {
    let weights = Arc::new(synth::synth_weights(ModelKind::PoseFm, 7));
    let mut odometry = stream(&weights, false);
    let frames = frames();
    odometry.push(&frames[0]).unwrap();
    odometry.engine().ctx.gpu.destroy();
    for frame in &frames[1..3] {
        match odometry.push(frame) {
            Err(Error::DeviceLost(msg)) => assert!(msg.contains("Destroyed"), "{msg}"),
            other => panic!("expected a lost device, got {other:?}"),
        }
    }
    assert!(odometry.recoveries().is_empty());
}

/// `posefm run` (as the library call the binary makes) on the TUM fixture with ground truth.
fn run_options(out: &std::path::Path, weights: &std::path::Path) -> posefm::run::RunOptions {
    use posefm::io::dataset::DatasetKind;
    use posefm::run::{GroundTruthChoice, RunOptions, ScaleChoice, Source};
    RunOptions {
        source: Source::Dataset(
            DatasetKind::Tum,
            repo("tests/fixtures/datasets/tum/rgbd_dataset_freiburg1_xyz"),
        ),
        intrinsics: None,
        calibrated_size: None,
        camera_source: None,
        undistort_fov: None,
        weights: weights.to_path_buf(),
        out: out.to_path_buf(),
        sampler: config(),
        ground_truth: GroundTruthChoice::Dataset,
        scale: ScaleChoice::GroundTruth,
        frames: Some((0, Some(FRAMES))),
        stride: 1,
        stream_timeout: std::time::Duration::from_secs(10),
        gpu: posefm::gpu::Options::from_vars(|name| std::env::var(name).ok()).unwrap(),
        save_flow: false,
        skip_bad_frames: false,
        stop: None,
        odometry_out: None,
        recovery: Some(RecoveryPolicy::default()),
        inject_device_loss: None,
    }
}

/// A run that recovers writes the files of an uninterrupted run, byte for byte, except
/// metrics.json's count of recoveries; it notes the frame and the reason. One loss more than
/// the policy allows stops it with the outputs of the frames finished, and says what to try.
#[test]
fn a_run_recovers_with_the_same_files_and_counts_it() {
    use posefm::run::{run, Event};
    let dir = common::TempDir::new("posefm-device-loss", "run");
    let weights = dir.0.join("posefm.safetensors");
    synth::synth_weights(ModelKind::PoseFm, 7)
        .save(&weights)
        .unwrap();
    let plain = dir.0.join("plain");
    run(&run_options(&plain, &weights), &mut |_| {}).unwrap();
    let recovered = dir.0.join("recovered");
    let mut opts = run_options(&recovered, &weights);
    opts.inject_device_loss = Some((2, FaultPoint::Readback, 1));
    let mut notes = Vec::new();
    run(&opts, &mut |e| {
        if let Event::Note(n) = e {
            notes.push(n)
        }
    })
    .unwrap();
    let note = notes.iter().find(|n| n.contains("device was lost"));
    let note = note.unwrap_or_else(|| panic!("no recovery note in {notes:?}"));
    assert!(
        note.starts_with("frame 2: ") && note.contains("Destroyed"),
        "{note}"
    );
    for file in [
        "motions.csv",
        "samples.csv",
        "covariances.csv",
        "trajectory.tum",
        "posegraph.g2o",
        "trajectory.png",
    ] {
        assert_eq!(
            std::fs::read(plain.join(file)).unwrap(),
            std::fs::read(recovered.join(file)).unwrap(),
            "{file} differs after a recovery"
        );
    }
    let metrics = |dir: &std::path::Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(dir.join("metrics.json")).unwrap()).unwrap()
    };
    let (mut want, mut got) = (metrics(&plain), metrics(&recovered));
    assert_eq!(
        (
            want["device_recoveries"].as_u64(),
            got["device_recoveries"].as_u64()
        ),
        (Some(0), Some(1))
    );
    want["device_recoveries"] = 1.into();
    got["device_recoveries"] = 1.into();
    assert_eq!(
        got, want,
        "metrics.json differs beyond its count of recoveries"
    );

    let stopped = dir.0.join("stopped");
    let mut opts = run_options(&stopped, &weights);
    // Frame 3 of a pipelined run reads the pair (1, 2): the pair (0, 1) is finished.
    opts.frames = Some((0, Some(4)));
    opts.inject_device_loss = Some((3, FaultPoint::Readback, 4));
    let Err(err) = run(&opts, &mut |_| {}) else {
        panic!("the run went on after one loss more than the policy allows")
    };
    let msg = err.to_string();
    assert!(
        msg.contains("frame 3") && msg.contains("4 times in a row"),
        "{msg}"
    );
    assert!(
        msg.contains("--adapter") && msg.contains("were written"),
        "{msg}"
    );
    let motions = std::fs::read_to_string(stopped.join("motions.csv")).unwrap();
    assert_eq!(
        motions.lines().count(),
        2,
        "the header and the one pair finished"
    );
}
