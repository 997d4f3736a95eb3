//! Long use: many pairs through one engine leave GPU memory, the device's object counts
//! (buffers, bind groups, compute pipelines, memory allocations, counted by wgpu's `counters`
//! feature, which only the tests enable) and the process memory (VmRSS) flat; two engines on
//! two threads give bit-identical results to one.
//!
//! In CI: 20 pairs through the flow-conditioned path (`Engine::estimate_from_flow`) and the
//! two-thread check. Run once, by hand (see the report in each test's output):
//!
//! ```text
//! cargo test --test long_runs -- --ignored --nocapture --test-threads 1
//! ```
//! runs 1000 pairs through the flow-conditioned path and a 50-pair stream through the whole
//! pipeline (about half an hour on lavapipe with 2 cores).

mod common;

use std::sync::Mutex;

use posefm::io::image::Image;
use posefm::ModelKind;
use posefm::{synth, Engine, InitialSamples, Intrinsics, Motion, SamplerConfig, Weights};

/// Process memory is shared by the tests of this file: they run one at a time.
static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

/// Memory and object counts at one moment.
#[derive(Clone, Debug, PartialEq)]
struct Sample {
    /// posefm's own count of its long-lived buffers.
    allocated: u64,
    /// wgpu-hal: live buffers (staging buffers included), bind groups, compute pipelines and
    /// bytes of buffer memory on the device.
    buffers: isize,
    bind_groups: isize,
    pipelines: isize,
    buffer_memory: isize,
}

impl Sample {
    fn of(engine: &Engine) -> Sample {
        let hal = engine.ctx.gpu.device.get_internal_counters().hal;
        Sample {
            allocated: engine.ctx.gpu.allocated_bytes(),
            buffers: hal.buffers.read(),
            bind_groups: hal.bind_groups.read(),
            pipelines: hal.compute_pipelines.read(),
            buffer_memory: hal.buffer_memory.read(),
        }
    }
}

/// Prints the table header; returns the row printer.
fn header() -> impl Fn(usize, &Sample, u64) {
    println!(
        "{:>6} {:>12} {:>8} {:>11} {:>9} {:>14} {:>10}",
        "pairs", "allocated", "buffers", "bind groups", "pipelines", "buffer memory", "VmRSS kB"
    );
    |n, s, rss| {
        println!(
            "{n:>6} {:>12} {:>8} {:>11} {:>9} {:>14} {rss:>10}",
            s.allocated, s.buffers, s.bind_groups, s.pipelines, s.buffer_memory
        )
    }
}

/// VmRSS of this process in kB (0 where /proc is missing).
fn rss_kb() -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmRSS:"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse().ok())
        })
        .unwrap_or(0)
}

fn mb(bytes: f64) -> f64 {
    bytes / (1024.0 * 1024.0)
}

/// A deterministic flow field (flow / 20 units) for pair `i`.
fn flow(i: usize) -> Vec<f32> {
    let mut state = 0x9E37_79B9_7F4A_7C15u64.wrapping_mul(i as u64 + 1);
    (0..2 * 112 * 160)
        .map(|_| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            ((state >> 40) as f32 / (1u64 << 24) as f32 - 0.5) * 0.4
        })
        .collect()
}

fn weights() -> Weights {
    synth::synth_weights(ModelKind::PoseFm, 7)
}

/// Cameras and image sizes change between pairs (the intrinsics layer is rewritten, nothing
/// is allocated).
fn camera(i: usize) -> ((u32, u32), Intrinsics) {
    match i % 3 {
        0 => (
            (640, 480),
            Intrinsics::new(320.0, 320.0, 320.0, 240.0).unwrap(),
        ),
        1 => (
            (1241, 376),
            Intrinsics::new(718.856, 718.856, 607.19, 185.22).unwrap(),
        ),
        _ => (
            (320, 240),
            Intrinsics::new(260.0, 262.0, 161.0, 119.5).unwrap(),
        ),
    }
}

/// `pairs` pairs through the flow-conditioned path after `warmup` ones; prints the memory every
/// `every` pairs and checks that nothing grew (VmRSS by at most `rss_slack_mb`).
fn flow_path_run(pairs: usize, warmup: usize, every: usize, rss_slack_mb: f64) {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let mut engine = Engine::new(common::ctx(), &weights(), SamplerConfig::default()).unwrap();
    let flows: Vec<Vec<f32>> = (0..16).map(flow).collect();
    let run = |i: usize, engine: &mut Engine| {
        let (size, k) = camera(i);
        let m = engine
            .estimate_from_flow(&flows[i % flows.len()], size, &k)
            .unwrap();
        assert!(
            m.mean.iter().chain(&m.std).all(|v| v.is_finite()),
            "pair {i}"
        );
        m
    };
    for i in 0..warmup {
        run(i, &mut engine);
    }
    let (start, rss0, t0) = (Sample::of(&engine), rss_kb(), std::time::Instant::now());
    println!(
        "flow-conditioned path, {} (m = 10, num_t = 5)",
        engine.ctx.gpu.describe()
    );
    let row = header();
    row(0, &start, rss0);
    let mut peak_rss = rss0;
    for n in 0..pairs {
        run(warmup + n, &mut engine);
        peak_rss = peak_rss.max(rss_kb());
        if (n + 1) % every == 0 || n + 1 == pairs {
            row(n + 1, &Sample::of(&engine), rss_kb());
        }
    }
    let (end, rss1) = (Sample::of(&engine), rss_kb());
    let secs = t0.elapsed().as_secs_f64();
    println!(
        "{pairs} pairs in {secs:.1} s ({:.3} s/pair): GPU buffers {:.1} MB at start and {:.1} MB at end (posefm's count {:.1} MB); VmRSS {:.1} MB at start, {:.1} MB at end, peak {:.1} MB",
        secs / pairs as f64,
        mb(start.buffer_memory as f64),
        mb(end.buffer_memory as f64),
        mb(start.allocated as f64),
        rss0 as f64 / 1024.0,
        rss1 as f64 / 1024.0,
        peak_rss as f64 / 1024.0
    );
    assert_eq!(
        end, start,
        "GPU memory and object counts after {pairs} pairs"
    );
    let growth = (rss1 as f64 - rss0 as f64) / 1024.0;
    assert!(
        growth <= rss_slack_mb,
        "VmRSS grew by {growth:.1} MB over {pairs} pairs"
    );
}

#[test]
fn flow_path_memory_stays_flat_20_pairs() {
    flow_path_run(20, 3, 5, 8.0);
}

#[test]
#[ignore = "about 10 minutes on lavapipe; run by hand (see the file's doc)"]
fn flow_path_memory_stays_flat_1000_pairs() {
    flow_path_run(1000, 5, 100, 8.0);
}

/// A 640x480 frame of a textured scene shifted by `i` steps, as PNG bytes.
fn frame_png(i: usize) -> Vec<u8> {
    let img = image::RgbImage::from_fn(640, 480, |x, y| {
        let (x, y) = (x as f32 + 1.5 * i as f32, y as f32 + 0.4 * i as f32);
        let v = |a: f32, b: f32, c: f32| {
            (128.0 + 60.0 * (a * x + b * y).sin() + 40.0 * (c * y - 0.05 * x).cos()) as u8
        };
        image::Rgb([
            v(0.11, 0.05, 0.09),
            v(0.07, -0.08, 0.04),
            v(0.02, 0.13, 0.15),
        ])
    });
    let mut b = Vec::new();
    image::DynamicImage::ImageRgb8(img)
        .write_to(&mut std::io::Cursor::new(&mut b), image::ImageFormat::Png)
        .unwrap();
    b
}

/// 50 pairs through the whole pipeline (decode, preprocessing, PWC-Net, FMNet, sampler) as
/// `posefm run --save-flow` does them: a stream, each frame decoded from PNG bytes, the flow
/// read back after every pair (a transient staging buffer each time).
#[test]
#[ignore = "about 10-20 minutes on lavapipe; run by hand (see the file's doc)"]
fn full_pipeline_memory_stays_flat_50_pairs() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let pairs = std::env::var("POSEFM_LONG_PAIRS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(50usize);
    let engine = Engine::new(common::ctx(), &weights(), SamplerConfig::default()).unwrap();
    let frames: Vec<Vec<u8>> = (0..8).map(frame_png).collect();
    let mut odo = engine.odometry(Intrinsics::new(320.0, 320.0, 320.0, 240.0).unwrap());
    let push = |i: usize, odo: &mut posefm::Odometry| {
        let img: Image = posefm::io::image::decode_frame(&frames[i % frames.len()]).unwrap();
        let m = odo.push(&img).unwrap();
        if m.is_some() {
            let f = odo.last_flow().unwrap();
            assert!(f.data.iter().all(|v| v.is_finite()));
        }
    };
    // Warm-up: the first frame and two pairs (pipelines, preprocessing plans, staging).
    for i in 0..3 {
        push(i, &mut odo);
    }
    let (start, rss0, t0) = (
        Sample::of(odo.engine()),
        rss_kb(),
        std::time::Instant::now(),
    );
    println!(
        "full pipeline, {} (640x480 frames, m = 10, num_t = 5)",
        odo.engine().ctx.gpu.describe()
    );
    let row = header();
    row(0, &start, rss0);
    let mut peak_rss = rss0;
    for n in 0..pairs {
        push(3 + n, &mut odo);
        peak_rss = peak_rss.max(rss_kb());
        if (n + 1) % 5 == 0 || n + 1 == pairs {
            row(n + 1, &Sample::of(odo.engine()), rss_kb());
        }
    }
    let (end, rss1) = (Sample::of(odo.engine()), rss_kb());
    let secs = t0.elapsed().as_secs_f64();
    println!(
        "{pairs} pairs in {secs:.1} s ({:.2} s/pair): GPU buffers {:.1} MB at start and {:.1} MB at end (posefm's count {:.1} MB); VmRSS {:.1} MB at start, {:.1} MB at end, peak {:.1} MB",
        secs / pairs as f64,
        mb(start.buffer_memory as f64),
        mb(end.buffer_memory as f64),
        mb(start.allocated as f64),
        rss0 as f64 / 1024.0,
        rss1 as f64 / 1024.0,
        peak_rss as f64 / 1024.0
    );
    assert_eq!(
        odo.trajectory().ned().len(),
        pairs + 3,
        "one pose per frame pushed"
    );
    assert_eq!(
        end, start,
        "GPU memory and object counts after {pairs} pairs"
    );
    let growth = (rss1 as f64 - rss0 as f64) / 1024.0;
    assert!(
        growth <= 16.0,
        "VmRSS grew by {growth:.1} MB over {pairs} pairs"
    );
}

/// Motions of `flows` through one engine of its own.
fn motions_of(weights: &Weights, config: &SamplerConfig, pairs: usize) -> Vec<Motion> {
    let mut engine = Engine::new(common::ctx(), weights, config.clone()).unwrap();
    (0..pairs)
        .map(|i| {
            let (size, k) = camera(i);
            engine.estimate_from_flow(&flow(i), size, &k).unwrap()
        })
        .collect()
}

/// Two engines (each with its own device) on two threads at the same time give bit-identical
/// motions to one engine alone, for the same seed.
#[test]
fn two_engines_on_two_threads_match_one() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let w = weights();
    let config = SamplerConfig {
        samples: 6,
        num_t: 4,
        init: InitialSamples::Seed(9),
    };
    let pairs = 6;
    let alone = motions_of(&w, &config, pairs);
    let (a, b) = std::thread::scope(|s| {
        let a = s.spawn(|| motions_of(&w, &config, pairs));
        let b = s.spawn(|| motions_of(&w, &config, pairs));
        (a.join().unwrap(), b.join().unwrap())
    });
    let bits = |ms: &[Motion]| {
        ms.iter()
            .flat_map(|m| m.samples.iter().flatten().map(|v| v.to_bits()))
            .collect::<Vec<u64>>()
    };
    assert_eq!(bits(&a), bits(&alone), "thread A");
    assert_eq!(bits(&b), bits(&alone), "thread B");
    assert!(alone.windows(2).all(|w| w[0] != w[1]), "pairs differ");
    println!(
        "{pairs} pairs on two threads at once: bit-identical to one engine ({} samples each)",
        pairs * 6
    );
}
