//! `posefm run` end to end on the GPU (lavapipe in CI): 4 small images, synthetic weights,
//! ground truth; every output file is checked against the library's results computed
//! in-process. The errors of bad input are checked too (those need no GPU).

mod common;
use common::{csv_without, fails_with, posefm, read, s};

use common::{write_frames, TempDir};

use std::path::Path;

use posefm::arch::POSE_STD;
use posefm::geometry::Pose;
use posefm::io::flo::FlowField;
use posefm::io::outputs;
use posefm::io::trajectory;
use posefm::run::{self, GroundTruthChoice, Results, Source};
use posefm::ModelKind;
use posefm::{synth, Engine, InitialSamples, Intrinsics, Motion, SamplerConfig};

/// Largest |difference| of normalised samples (divided by pose_std).
fn sample_diff(a: &Motion, b: &Motion) -> f64 {
    assert_eq!(a.samples.len(), b.samples.len());
    a.samples
        .iter()
        .zip(&b.samples)
        .flat_map(|(x, y)| (0..6).map(move |k| ((x[k] - y[k]) / POSE_STD[k]).abs()))
        .fold(0.0, f64::max)
}

#[test]
fn run_writes_every_output_as_the_library_computes_it() {
    let tmp = TempDir::new("cli", "e2e");
    let frames = write_frames(&tmp.0.join("images"), 4, 160, 120);
    let weights = synth::synth_weights(ModelKind::PoseFm, 7);
    let wpath = tmp.0.join("w.safetensors");
    weights.save(&wpath).unwrap();
    std::fs::write(tmp.0.join("calib.txt"), "# fx fy cx cy\n200 210 80 60\n").unwrap();
    let mut gt_traj = posefm::Trajectory::new();
    for i in 0..3 {
        gt_traj.push(&[1.0 + 0.2 * i as f64, 0.1, -0.05 * i as f64, 0.0, 0.01, 0.05]);
    }
    let gt: Vec<Pose> = gt_traj.camera();
    let gt_path = tmp.0.join("gt.kitti");
    std::fs::write(&gt_path, trajectory::kitti_string(&gt)).unwrap();
    let out = tmp.0.join("out");

    let t = std::time::Instant::now();
    let o = posefm(&[
        "run",
        "--weights",
        s(&wpath),
        "--images",
        s(&tmp.0.join("images")),
        "--calib",
        s(&tmp.0.join("calib.txt")),
        "--gt",
        s(&gt_path),
        "--out",
        s(&out),
        "--samples",
        "4",
        "--steps",
        "3",
        "--seed",
        "11",
        "--save-flow",
    ]);
    let stderr = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "posefm run failed: {stderr}");
    println!(
        "posefm run: {:.1} s\nstderr: {stderr}stdout: {}",
        t.elapsed().as_secs_f64(),
        String::from_utf8_lossy(&o.stdout)
    );
    // No progress bar when stderr is not a terminal: the camera read, then one summary line.
    let lines: Vec<&str> = stderr.lines().collect();
    assert!(!stderr.contains('\r') && lines.len() == 2, "{stderr}");
    assert_eq!(
        lines[0],
        format!(
            "note: {}: one-line calibration: fx=200 fy=210 cx=80 cy=60",
            s(&tmp.0.join("calib.txt"))
        )
    );
    let stdout = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(
        stdout.contains("ATE [m]: rmse")
            && stdout.contains("uncertainty (3 pairs): median NEES rotation ")
            && stdout.contains("2-sigma coverage rotation "),
        "{stdout}"
    );

    // The samples as the CLI wrote them (exact: shortest round-trip numbers). Each is an f32
    // in f32's shortest digits (0.1, not 0.10000000149011612); motions.csv's statistics are
    // f64 in f64's.
    let samples_text = read(&out.join("samples.csv"));
    for field in samples_text
        .lines()
        .skip(1)
        .flat_map(|l| l.split(',').skip(2))
    {
        let v: f32 = field.parse().unwrap();
        assert_eq!(trajectory::fmt_f32(v), field, "samples.csv");
    }
    for field in read(&out.join("motions.csv"))
        .lines()
        .skip(1)
        .flat_map(|l| l.split(','))
    {
        let v: f64 = field.parse().unwrap();
        assert_eq!(trajectory::fmt_f64(v), field, "motions.csv");
    }
    let motions = outputs::parse_samples_csv(&samples_text, "samples.csv").unwrap();
    assert_eq!(motions.len(), 3);
    assert!(motions.iter().all(|m| m.samples.len() == 4));

    // The engine in-process gives the same samples and flow: pair 0 from the images, pairs 1
    // and 2 from the CLI's .flo files (the x0 stream of seed 11 is consumed in the same order).
    let t = std::time::Instant::now();
    let k = Intrinsics::new(200.0, 210.0, 80.0, 60.0).unwrap();
    let config = SamplerConfig {
        samples: 4,
        num_t: 3,
        init: InitialSamples::Seed(11),
    };
    let mut engine = Engine::new(common::ctx(), &weights, config).unwrap();
    let (a, b) = (
        posefm::io::image::load_frame(&frames[0]).unwrap(),
        posefm::io::image::load_frame(&frames[1]).unwrap(),
    );
    let m0 = engine.estimate(&a, &b, &k).unwrap();
    let flow0 = engine.last_flow().unwrap();
    let flo0 = FlowField::from_flo(
        &std::fs::read(out.join("flow/000000.flo")).unwrap(),
        Path::new("000000.flo"),
    )
    .unwrap();
    let e = common::errors(&flo0.data, &flow0.data);
    println!(
        "pair 0 flow: max abs {:.2e} (max |flow| {:.2e})",
        e.max_abs, e.max_ref
    );
    assert_eq!((flo0.width, flo0.height), (160, 112));
    assert!(e.max_abs <= 1e-4 * e.max_ref.max(1.0));
    let d0 = sample_diff(&m0, &motions[0]);
    println!("pair 0 samples: max normalised diff {d0:.2e}");
    assert!(d0 <= 1e-4, "pair 0: {d0}");
    for (p, want) in motions.iter().enumerate().skip(1) {
        let flo = FlowField::from_flo(
            &std::fs::read(out.join(format!("flow/{p:06}.flo"))).unwrap(),
            Path::new("x.flo"),
        )
        .unwrap();
        let net: Vec<f32> = flo
            .data
            .iter()
            .map(|v| v / posefm::engine::FLOW_SCALE)
            .collect();
        let m = engine.estimate_from_flow(&net, (160, 120), &k).unwrap();
        let d = sample_diff(&m, want);
        println!("pair {p} samples (from its .flo): max normalised diff {d:.2e}");
        assert!(d <= 1e-3, "pair {p}: {d}");
    }
    println!("in-process engine: {:.1} s", t.elapsed().as_secs_f64());

    // Every file, recomputed by the library from the samples.
    let seq = run::load_sequence(
        &Source::Images(tmp.0.join("images")),
        Some(k),
        &GroundTruthChoice::File(gt_path.clone()),
        None,
    )
    .unwrap();
    assert_eq!(seq.timestamps(), [0.0, 1.0, 2.0, 3.0]);
    let results = Results::new(&seq, motions.clone()).unwrap();
    assert_eq!(read(&out.join("samples.csv")), results.samples_csv());
    assert_eq!(read(&out.join("motions.csv")), results.motions_csv());
    assert_eq!(read(&out.join("trajectory.tum")), results.trajectory_tum());
    assert_eq!(
        read(&out.join("trajectory.kitti")),
        results.trajectory_kitti()
    );
    // metrics.json is the results' metrics, and counts the run's recoveries from lost devices.
    let mut written: serde_json::Value =
        serde_json::from_str(&read(&out.join("metrics.json"))).unwrap();
    let recoveries = written.as_object_mut().unwrap().remove("device_recoveries");
    assert_eq!(recoveries, Some(0.into()), "no device was lost");
    let want: serde_json::Value = serde_json::from_str(&results.metrics_json().unwrap()).unwrap();
    assert_eq!(written, want);
    assert_eq!(
        read(&out.join("covariances.csv")),
        results.covariances_csv()
    );
    assert_eq!(
        read(&out.join("trajectory_cov.csv")),
        results.trajectory_cov_csv()
    );
    assert_eq!(read(&out.join("posegraph.g2o")), results.posegraph_g2o());
    assert_eq!(
        std::fs::read(out.join("trajectory.png")).unwrap(),
        results.plot_png().unwrap()
    );
    let png = image::open(out.join("trajectory.png")).unwrap();
    assert_eq!((png.width(), png.height()), (1000, 1000));

    // Their content: motions.csv holds the raw means and stds; the trajectory is composed from
    // the ground-truth-scaled motions, so every step has the ground-truth length.
    let csv = read(&out.join("motions.csv"));
    let row: Vec<f64> = csv
        .lines()
        .nth(2)
        .unwrap()
        .split(',')
        .map(|v| v.parse().unwrap())
        .collect();
    assert_eq!(row[..3], [1.0, 1.0, 2.0]);
    assert_eq!(row[3..9], motions[1].mean);
    assert_eq!(row[9..15], motions[1].std);
    let est = trajectory::read(&out.join("trajectory.kitti"), None)
        .unwrap()
        .poses;
    for i in 0..3 {
        let (g, e) = (
            gt[i].inverse().compose(&gt[i + 1]).t.length(),
            est[i].inverse().compose(&est[i + 1]).t.length(),
        );
        let mean_dir = Motion::from_samples(motions[i].scaled_to(g).samples).mean;
        let want = (mean_dir[0].powi(2) + mean_dir[1].powi(2) + mean_dir[2].powi(2)).sqrt();
        assert!((e - want).abs() < 1e-9, "step {i}: {e} vs {want}");
    }
    // metrics.json is what `posefm eval` says about the written files.
    let o = posefm(&[
        "eval",
        "--ref",
        s(&gt_path),
        "--est",
        s(&out.join("trajectory.kitti")),
        "--json",
    ]);
    assert!(o.status.success());
    let eval: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let metrics: serde_json::Value =
        serde_json::from_str(&read(&out.join("metrics.json"))).unwrap();
    for key in ["rmse", "mean", "median", "max", "std"] {
        let (a, b) = (
            eval["ate"][key].as_f64().unwrap(),
            metrics["ate"][key].as_f64().unwrap(),
        );
        assert!(
            (a - b).abs() <= 1e-9 * b.abs().max(1e-9),
            "ate.{key}: {a} vs {b}"
        );
    }
    assert_eq!(eval["poses"], 4);
    // The ground truth the run used, frame by frame beside the estimate: the README's example
    // `posefm eval --ref OUT/groundtruth.tum --run OUT` gives metrics.json's numbers.
    let written_gt = trajectory::read(&out.join("groundtruth.kitti"), None).unwrap();
    assert_eq!(written_gt.poses, gt);
    let written_tum = trajectory::read(&out.join("groundtruth.tum"), None).unwrap();
    assert_eq!(written_tum.stamps.unwrap(), [0.0, 1.0, 2.0, 3.0]);
    let from_written = common::eval_run(&out);
    // The same to rounding: groundtruth.tum's rotations are quaternions, read back.
    assert_close(&from_written["ate"], &metrics["ate"]);
    assert_close(&from_written["uncertainty"], &metrics["uncertainty"]);
    // The uncertainty block of metrics.json is what `posefm eval --run` says about the folder.
    let o = posefm(&["eval", "--ref", s(&gt_path), "--run", s(&out), "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let eval: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(eval["uncertainty"], metrics["uncertainty"]);
    assert_eq!(metrics["uncertainty"]["pairs"], 3);
    // 4 samples: the 6x6 and translation covariances are singular and need the floor.
    assert_eq!(metrics["uncertainty"]["regularised"], 3);
    let tum = trajectory::read(&out.join("trajectory.tum"), None).unwrap();
    assert_eq!(tum.stamps.unwrap(), [0.0, 1.0, 2.0, 3.0]);
    let mut files: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    files.sort();
    assert_eq!(
        files,
        [
            "covariances.csv",
            "flow",
            "frames.csv",
            "groundtruth.kitti",
            "groundtruth.tum",
            "metrics.json",
            "motions.csv",
            "posegraph.g2o",
            "run.json",
            "samples.csv",
            "trajectory.kitti",
            "trajectory.png",
            "trajectory.tum",
            "trajectory_cov.csv"
        ]
    );
}

/// Equal JSON, numbers to 1e-9 relative.
fn assert_close(a: &serde_json::Value, b: &serde_json::Value) {
    use serde_json::Value;
    match (a, b) {
        (Value::Number(x), Value::Number(y)) => {
            let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
            assert!((x - y).abs() <= 1e-9 * y.abs().max(1e-9), "{x} vs {y}");
        }
        (Value::Array(x), Value::Array(y)) => {
            assert_eq!(x.len(), y.len());
            x.iter().zip(y).for_each(|(x, y)| assert_close(x, y));
        }
        (Value::Object(x), Value::Object(y)) => {
            assert!(x.keys().eq(y.keys()), "{a} vs {b}");
            x.values()
                .zip(y.values())
                .for_each(|(x, y)| assert_close(x, y));
        }
        _ => assert_eq!(a, b),
    }
}

#[test]
fn run_input_errors_name_the_file_line_or_frame() {
    let tmp = TempDir::new("cli", "errors");
    let images = tmp.0.join("images");
    let frames = write_frames(&images, 4, 32, 24);
    let (img, out, w) = (
        s(&images),
        tmp.0.join("out"),
        "/nonexistent/weights.safetensors",
    );
    let calib = tmp.0.join("calib.txt");
    std::fs::write(&calib, "200 200 16\n").unwrap();
    fails_with(
        &posefm(&[
            "run",
            "--weights",
            w,
            "--images",
            img,
            "--calib",
            s(&calib),
            "--out",
            s(&out),
        ]),
        1,
        &["calib.txt:1", "got 3"],
    );
    fails_with(
        &posefm(&["run", "--weights", w, "--images", img, "--out", s(&out)]),
        1,
        &["--calib", "--intrinsics"],
    );
    fails_with(
        &posefm(&[
            "run",
            "--weights",
            w,
            "--images",
            img,
            "--intrinsics",
            "200,200,x,12",
            "--out",
            s(&out),
        ]),
        2,
        &[
            "'--intrinsics <FX,FY,CX,CY|NAME>'",
            "'x' is not a finite number",
        ],
    );
    fails_with(
        &posefm(&[
            "run",
            "--weights",
            w,
            "--dataset",
            "kitty",
            img,
            "--out",
            s(&out),
        ]),
        2,
        &["kitty", "kitti, tum, tartanair or euroc"],
    );
    // A frame of another size, a truncated frame, a missing weights file.
    let k = ["--intrinsics", "200,200,16,12"];
    // -q: the note saying which camera was read would be a second line.
    let run = |extra: &[&str]| {
        let base = [
            "run",
            "-q",
            "--weights",
            w,
            "--images",
            img,
            "--out",
            s(&out),
        ];
        posefm(&[&base[..], &k, extra].concat())
    };
    image::RgbImage::new(30, 24).save(&frames[2]).unwrap();
    fails_with(
        &run(&[]),
        1,
        &["frame2.png", "frame 2 is 30x24", "frame0.png", "32x24"],
    );
    std::fs::write(&frames[2], b"\x89PNG\r\n\x1a\n").unwrap();
    fails_with(&run(&[]), 1, &["frame2.png"]);
    std::fs::copy(&frames[1], &frames[2]).unwrap();
    fails_with(&run(&[]), 1, &["/nonexistent/weights.safetensors"]);
    // Ground truth that does not cover the frames.
    let gt = tmp.0.join("gt.tum");
    std::fs::write(&gt, "0 0 0 0 0 0 0 1\n1 0 0 1 0 0 0 1\n").unwrap();
    fails_with(
        &run(&["--gt", s(&gt)]),
        1,
        &["gt.tum", "does not cover frame 2", "frame2.png"],
    );
    fails_with(
        &run(&["--frames", "2:x"]),
        2,
        &["invalid value '2:x' for '--frames <START:END>'"],
    );
    let x0 = tmp.0.join("x0.txt");
    std::fs::write(&x0, "1 2 3 4 5 6\n1 2 3\n").unwrap();
    fails_with(&run(&["--x0", s(&x0)]), 1, &["x0.txt:2"]);
    assert!(
        !out.exists() || std::fs::read_dir(&out).unwrap().next().is_none(),
        "nothing written on error"
    );
}

#[test]
fn bench_json_has_the_documented_fields() {
    let o = posefm(&["bench", "--frames", "1", "--warmup", "2", "--json"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    // What it does during the warm-up (the pipeline compilation) is on stderr, step by step,
    // counting the frames as the options do.
    let steps: Vec<&str> = err.lines().collect();
    assert_eq!(
        steps,
        [
            "bench: building the engine: weights, GPU buffers, kernel compilation",
            "bench: first frame: no pair yet (a pair ends at the next frame), its feature pyramid only",
            "bench: warm-up frame 1 of 2 (the first pair compiles the pipelines)",
            "bench: warm-up frame 2 of 2",
            "bench: timed frame 1 of 1",
            "bench: the same frames as a pipelined stream",
        ]
    );
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("one JSON object");
    assert!(v["adapter"].is_string());
    assert!(v["fps"].as_f64().is_some_and(|f| f > 0.0));
    for stage in [
        "upload",
        "preprocess",
        "pyramid",
        "decoder",
        "encoder",
        "sampler",
        "readback",
    ] {
        assert!(v["ms"][stage].as_f64().is_some(), "ms.{stage} in {v}");
    }
    let total = v["ms"]["total"].as_f64().unwrap();
    assert!(
        (1000.0 / total - v["fps"].as_f64().unwrap()).abs() < 1e-3,
        "fps is 1000 / total"
    );
    assert!(v["gflops"].as_f64().is_some_and(|g| g > 0.0));
    assert!(v["gpu_mem_mb"].as_f64().is_some_and(|m| m > 100.0));
    assert_eq!(v["conv_weights"], "f32");
    assert!(
        ["winograd", "subgroup", "gemm", "portable"].contains(&v["conv_kernels"].as_str().unwrap())
    );
    assert!(["cpu", "gpu", "portable"].contains(&v["kernels"].as_str().unwrap()));
    assert!(v["pipelined_fps"].as_f64().is_some_and(|f| f > 0.0));
}

/// `bench --plan --json`: every dispatch of a frame with its workload, and the H100 bound they
/// add up to; the gpu set's bound, with its conv GEMM tiles priced at RADV's instructions per
/// FMA (4.64 ms; 2.50 ms as if loops were free), stays under 5 ms. The
/// largest dispatch of every set takes under 0.5 s at 0.1 TFLOP/s (an integrated GPU at a
/// quarter of its peak), a quarter of the 2 s after which Windows resets a hung GPU.
#[test]
fn bench_plan_prices_every_dispatch() {
    let mut bounds = Vec::new();
    for set in ["gpu", "portable", "cpu"] {
        let o = posefm(&["bench", "--plan", "--json", "--kernels", set]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("one JSON object");
        assert_eq!(v["kernels"], set);
        let dispatches = v["dispatches"].as_array().unwrap();
        assert!(dispatches.len() > 150, "{} dispatches", dispatches.len());
        let mut sum = 0.0;
        for d in dispatches {
            for key in ["label", "kernel"] {
                assert!(d[key].is_string(), "{key} in {d}");
            }
            for key in ["workgroup_size", "macs", "chain", "bytes"] {
                assert!(d[key].as_u64().is_some(), "{key} in {d}");
            }
            assert_eq!(d["workgroups"].as_array().unwrap().len(), 3);
            let b = d["bound_ms"].as_f64().unwrap();
            assert!(b >= 0.002, "every dispatch costs at least 2 us: {d}");
            let ipf = d["instructions_per_fma"].as_f64().unwrap();
            let kernel = d["kernel"].as_str().unwrap();
            assert_eq!(ipf, posefm::bench::instructions_per_fma(kernel), "{d}");
            if kernel.starts_with("conv_gemm.wgsl") || kernel.starts_with("conv_narrow.wgsl") {
                let priced = posefm::bench::NAVI31_K_STEP
                    .iter()
                    .any(|(n, _)| *n == kernel);
                assert!(priced, "a conv GEMM tile is priced at RADV's count: {d}");
            }
            sum += b;
        }
        let bound = v["bound_ms"].as_f64().unwrap();
        assert!(
            (sum - bound).abs() < 1e-3,
            "bound_ms is the sum: {sum} vs {bound}"
        );
        bounds.push(bound);
        let largest = &v["largest"];
        let macs = dispatches.iter().map(|d| d["macs"].as_u64().unwrap()).max();
        assert_eq!(largest["macs"].as_u64(), macs, "{largest}");
        let ms = largest["ms_at_0_1_tflops"].as_f64().unwrap();
        assert!(
            ms < 500.0,
            "{set}: {largest} would come near a GPU watchdog"
        );
        println!("{set}: largest dispatch {largest}");
        let memory = &v["memory"];
        let bytes = memory["bytes"].as_u64().unwrap();
        assert!(memory["buffers"].as_u64().unwrap() > 500, "{memory}");
        assert!(
            bytes > memory["largest"]["bytes"].as_u64().unwrap(),
            "{memory}"
        );
        assert!(
            memory["largest"]["bytes"].as_u64() <= memory["max_buffer_size"].as_u64(),
            "{memory}"
        );
        // 640x480 RGBA8, twice, and more: the frame's preprocessing is counted beside the plan.
        assert!(
            memory["preprocess_bytes"].as_u64().unwrap() >= 2 * 4 * 640 * 480,
            "{memory}"
        );
        println!("{set}: GPU memory {memory}");
    }
    assert!(bounds[0] <= 5.0, "gpu set bound {} ms", bounds[0]);
    assert!(
        bounds[1] > bounds[0],
        "the portable set is slower: {bounds:?}"
    );
}

/// `adapters --verbose`: what kernel selection reads of each adapter and the set `auto` takes.
#[test]
fn adapters_verbose_names_the_kernel_set() {
    let o = posefm(&["adapters", "--verbose"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8(o.stdout).unwrap();
    for field in [
        "backend ",
        "subgroups ",
        "timestamps ",
        "storage binding ",
        "kernel set auto: ",
    ] {
        assert!(text.contains(field), "{field} in {text}");
    }
    if text.contains("llvmpipe") && text.contains("subgroups 8-8 lanes") {
        assert!(text.contains("kernel set auto: cpu"), "{text}");
    }
}

/// `inspect` takes `--weights FILE` as every other command does, and the positional form.
#[test]
fn inspect_takes_weights_as_a_flag_too() {
    let tmp = TempDir::new("cli", "inspect");
    let w = tmp.0.join("w.safetensors");
    synth::synth_weights(ModelKind::TartanVo, 3)
        .save(&w)
        .unwrap();
    let (flag, positional) = (
        posefm(&["inspect", "--weights", s(&w)]),
        posefm(&["inspect", s(&w)]),
    );
    assert!(
        flag.status.success(),
        "{}",
        String::from_utf8_lossy(&flag.stderr)
    );
    assert_eq!(flag.stdout, positional.stdout);
    let none = posefm(&["inspect"]);
    assert!(!none.status.success(), "no weights file is a usage error");
    let help = String::from_utf8(posefm(&["synth-weights", "--help"]).stdout).unwrap();
    for option in ["--seed", "--variant"] {
        let line = help
            .lines()
            .find(|l| l.trim_start().starts_with(option))
            .unwrap();
        assert!(
            line.trim().len() > option.len() + 8,
            "{option} has help text: {line}"
        );
    }
}

/// `--stride 2` runs every second frame: the motions, samples and covariances of a folder
/// holding those frames alone, bit for bit, with the source's frame indices in frames.csv and
/// motions.csv (each pair spans two source frames).
#[test]
fn stride_keeps_every_nth_frame() {
    let tmp = TempDir::new("cli", "stride");
    let frames = write_frames(&tmp.0.join("all"), 5, 160, 120);
    let every_second = tmp.0.join("every-second");
    std::fs::create_dir_all(&every_second).unwrap();
    for (k, frame) in frames.iter().step_by(2).enumerate() {
        std::fs::copy(frame, every_second.join(format!("frame{k}.png"))).unwrap();
    }
    let wpath = tmp.0.join("w.safetensors");
    synth::synth_weights(ModelKind::PoseFm, 7)
        .save(&wpath)
        .unwrap();
    let run = |images: &Path, out: &Path, extra: &[&str]| {
        let base = [
            "run",
            "-q",
            "-w",
            s(&wpath),
            "-i",
            s(images),
            "--intrinsics",
            "200,210,80,60",
            "-o",
            s(out),
            "--samples",
            "3",
            "--steps",
            "2",
        ];
        let o = posefm(&[&base[..], extra].concat());
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    };
    let (strided, plain) = (tmp.0.join("strided"), tmp.0.join("plain"));
    run(&tmp.0.join("all"), &strided, &["--stride", "2"]);
    run(&every_second, &plain, &[]);
    // Without timestamps a frame's time is its index: t0, t1 differ with the indices.
    let indices = ["t0", "t1", "frame0", "frame1"];
    for file in ["motions.csv", "samples.csv", "covariances.csv"] {
        assert_eq!(
            csv_without(&read(&strided.join(file)), &indices),
            csv_without(&read(&plain.join(file)), &indices),
            "{file}"
        );
    }
    let motions = read(&strided.join("motions.csv"));
    let header: Vec<&str> = motions.lines().next().unwrap().split(',').collect();
    let others: Vec<&str> = (header.iter().copied())
        .filter(|h| !h.starts_with("frame"))
        .collect();
    let pairs: Vec<(String, String)> = csv_without(&motions, &others)
        .into_iter()
        .map(|r| (r[0].clone(), r[1].clone()))
        .collect();
    assert_eq!(pairs, [("0".into(), "2".into()), ("2".into(), "4".into())]);
    let listed: Vec<String> = (read(&strided.join("frames.csv")).lines().skip(1))
        .map(|l| l.split(',').next().unwrap().to_string())
        .collect();
    assert_eq!(listed, ["0", "2", "4"]);
    let o = posefm(&[
        "run",
        "-w",
        s(&wpath),
        "-i",
        s(&tmp.0.join("all")),
        "--intrinsics",
        "200,210,80,60",
        "-o",
        s(&tmp.0.join("one")),
        "--stride",
        "5",
    ]);
    fails_with(
        &o,
        1,
        &["--stride 5", "keeps 1 frame: at least 2 are needed"],
    );
}

/// A sequence run in three chunks that overlap by one frame (`--frames 0:3`, `2:5`, `4:6`),
/// joined by `posefm merge`: every file of the one-process run, byte for byte (the chunks draw
/// the whole run's x0: a skip-ahead of its generator). A gap, chunks of another seed, and a
/// folder that is no run are refused, naming the chunks. The same chunks as requests to one
/// `posefm batch` process share its engine and merge to the same files.
#[test]
fn chunks_merge_into_the_whole_run_bit_for_bit() {
    let tmp = TempDir::new("cli", "merge");
    write_frames(&tmp.0.join("images"), 6, 160, 120);
    let wpath = tmp.0.join("w.safetensors");
    synth::synth_weights(ModelKind::PoseFm, 7)
        .save(&wpath)
        .unwrap();
    let mut gt = posefm::Trajectory::new();
    for i in 0..5 {
        // One motion per pair: 6 poses for the 6 frames.
        gt.push(&[
            1.0 + 0.1 * i as f64,
            0.05,
            -0.02 * i as f64,
            0.0,
            0.01,
            0.03,
        ]);
    }
    let gt_path = tmp.0.join("gt.kitti");
    std::fs::write(&gt_path, trajectory::kitti_string(&gt.camera())).unwrap();
    let images = tmp.0.join("images");
    let run = |out: &Path, extra: &[&str]| {
        let base = [
            "run",
            "-q",
            "-w",
            s(&wpath),
            "-i",
            s(&images),
            "--intrinsics",
            "200,210,80,60",
            "--gt",
            s(&gt_path),
            "-o",
            s(out),
            "--samples",
            "3",
            "--steps",
            "2",
        ];
        let o = posefm(&[&base[..], extra].concat());
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    };
    let whole = tmp.0.join("whole");
    run(&whole, &["--seed", "5"]);
    let chunks: Vec<_> = ["0:3", "2:5", "4:6"]
        .iter()
        .map(|range| {
            let dir = tmp.0.join(format!("chunk-{}", range.replace(':', "-")));
            run(&dir, &["--frames", range, "--seed", "5"]);
            dir
        })
        .collect();
    let merged = tmp.0.join("merged");
    let mut args = vec!["merge", s(&merged)];
    args.extend(chunks.iter().map(|c| s(c)));
    let o = posefm(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let mut names: Vec<String> = std::fs::read_dir(&whole)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert!(names.contains(&"metrics.json".to_string()), "{names:?}");
    for name in &names {
        assert_eq!(
            std::fs::read(merged.join(name)).unwrap(),
            std::fs::read(whole.join(name)).unwrap(),
            "{name} of the merged chunks differs from the whole run's"
        );
    }
    // A gap between the chunks: 0:3 ends at frame 2, 4:6 starts at 4.
    let o = posefm(&["merge", s(&tmp.0.join("gap")), s(&chunks[0]), s(&chunks[2])]);
    fails_with(
        &o,
        1,
        &[
            s(&chunks[0]),
            s(&chunks[2]),
            "ends at frame 2",
            "starts at frame 4",
            "a gap",
        ],
    );
    let other_seed = tmp.0.join("other-seed");
    run(&other_seed, &["--frames", "2:5", "--seed", "6"]);
    let o = posefm(&[
        "merge",
        s(&tmp.0.join("seeds")),
        s(&chunks[0]),
        s(&other_seed),
    ]);
    fails_with(
        &o,
        1,
        &[
            s(&chunks[0]),
            s(&other_seed),
            "not chunks of one run",
            "sampler",
        ],
    );
    let o = posefm(&["merge", s(&tmp.0.join("none")), s(&chunks[0]), s(&images)]);
    fails_with(
        &o,
        1,
        &["run.json", "not the folder of a finished posefm run"],
    );

    // The same chunks and merge as requests to one `posefm batch` process: the second and
    // third chunk take the first one's engine, and the merged files are the whole run's.
    let run_args = |images: &Path, out: &Path, range: &str| {
        let args = [
            "run",
            "-w",
            s(&wpath),
            "-i",
            s(images),
            "--intrinsics",
            "200,210,80,60",
            "--gt",
            s(&gt_path),
            "-o",
            s(out),
            "--samples",
            "3",
            "--steps",
            "2",
            "--seed",
            "5",
            "--frames",
            range,
        ];
        serde_json::json!(args)
    };
    let batch_chunks: Vec<_> = (0..3).map(|k| tmp.0.join(format!("batch-{k}"))).collect();
    let batch_merged = tmp.0.join("batch-merged");
    let mut requests = vec![
        serde_json::json!({"id": "count", "args": run_args(&images, &whole, "0:6"), "count": true}),
    ];
    for (k, range) in ["0:3", "2:5", "4:6"].iter().enumerate() {
        requests
            .push(serde_json::json!({"id": k, "args": run_args(&images, &batch_chunks[k], range)}));
    }
    let mut merge = vec!["merge".to_string(), s(&batch_merged).to_string()];
    merge.extend(batch_chunks.iter().map(|c| s(c).to_string()));
    requests.push(serde_json::json!({"id": "merge", "args": merge}));
    requests.push(serde_json::json!({"id": "usage", "args": ["run", "--samples", "x"]}));
    let missing = run_args(&tmp.0.join("nosuch"), &tmp.0.join("m"), "0:9");
    requests.push(serde_json::json!({"id": "missing", "args": missing}));
    let input: String = requests
        .iter()
        .map(|r| format!("{r}\nnot json\n"))
        .collect();
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_posefm"))
        .args(["-q", "batch"])
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::io::Write::write_all(child.stdin.as_mut().unwrap(), input.as_bytes()).unwrap();
    let o = child.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let replies: Vec<serde_json::Value> = String::from_utf8(o.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(
        replies.len(),
        2 * requests.len(),
        "a reply per line: {replies:?}"
    );
    let reply = |id: serde_json::Value| replies.iter().find(|r| r["id"] == id).unwrap();
    assert_eq!(reply("count".into())["frames"], 6);
    let reused: Vec<_> = (0..3)
        .map(|k| reply(k.into())["engine_reused"].clone())
        .collect();
    assert_eq!(reused, [false, true, true], "{replies:?}");
    assert_eq!(reply("merge".into())["pairs"], 5, "{replies:?}");
    for name in &names {
        assert_eq!(
            std::fs::read(batch_merged.join(name)).unwrap(),
            std::fs::read(whole.join(name)).unwrap(),
            "{name} of the batch's merged chunks differs from the whole run's"
        );
    }
    let usage = reply("usage".into());
    assert_eq!(
        (usage["ok"].clone(), usage["exit"].clone()),
        (false.into(), 2.into()),
        "{usage}"
    );
    let missing = reply("missing".into());
    assert_eq!(missing["exit"], 1, "{missing}");
    assert!(
        missing["error"]
            .as_str()
            .unwrap()
            .ends_with("nosuch: no such folder"),
        "{missing}"
    );
    let junk = replies.iter().filter(|r| r["id"].is_null()).count();
    assert_eq!(
        junk,
        requests.len(),
        "each line that is no JSON is answered so"
    );
}
