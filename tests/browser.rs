//! The page (web/) in headless Chromium on its WebGPU, against `posefm run` on the same
//! frames, weights and seed: the samples within the golden tests' cross-driver tolerance, and
//! bad input told with the CLI's words.
//!
//! Ignored by a plain `cargo test`: it needs the built page (`bash web/build.sh`), Chromium
//! (Debian's `chromium`) and web/test's npm packages (`npm ci` there). CI runs it with
//! `cargo test --release --test browser -- --ignored`. POSEFM_BROWSER_FLAGS (JSON, a list of
//! Chromium flags) picks the browser's adapter; default SwiftShader,
//! `["--use-webgpu-adapter=swiftshader"]`.

mod common;
use common::{posefm, repo, s, write_frames, TempDir};

use std::path::Path;
use std::process::Command;

use posefm::arch::POSE_STD;
use posefm::io::outputs::parse_samples_csv;
use posefm::{synth, ModelKind};
use serde_json::Value;

const INTRINSICS: &str = "320,320,80,60";

/// Opens the page with `query`, `data` served at /data/; what it ended with.
fn page(data: &Path, query: &str) -> Value {
    let flags = std::env::var("POSEFM_BROWSER_FLAGS")
        .unwrap_or_else(|_| r#"["--use-webgpu-adapter=swiftshader"]"#.into());
    let config = serde_json::json!({
        "dist": repo("web/dist"), "data": data, "query": query,
        "flags": serde_json::from_str::<Value>(&flags).expect("POSEFM_BROWSER_FLAGS is JSON"),
        "timeout_s": 600,
    });
    let config_path = data.join("browser.json");
    std::fs::write(&config_path, config.to_string()).unwrap();
    assert!(
        repo("web/dist/posefm_web_bg.wasm").is_file(),
        "the page is not built: bash web/build.sh"
    );
    let out = Command::new("node")
        .arg(repo("web/test/browser.mjs"))
        .arg(&config_path)
        .output()
        .expect("node runs (web/test: npm ci)");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "browser.mjs failed: {}{stdout}",
        String::from_utf8_lossy(&out.stderr)
    );
    let outcome: Value = serde_json::from_str(stdout.trim()).expect("browser.mjs prints JSON");
    println!(
        "page: state {}, device {}",
        outcome["state"], outcome["device"]
    );
    outcome
}

/// The CLI's `error: ...` line (after its notes), with `dir/` taken out of the paths it names (the page
/// names its inputs by their URLs' last segment), and without the hint of a flag the page does not
/// have (--skip-bad-frames).
fn cli_error(args: &[&str], dir: &Path) -> String {
    let o = posefm(args);
    assert_eq!(o.status.code(), Some(1), "{o:?}");
    let err = String::from_utf8_lossy(&o.stderr);
    let line = (err.lines().find_map(|l| l.strip_prefix("error: ")))
        .unwrap_or_else(|| panic!("no error line: {err}"));
    let line = line.trim_end_matches(" (--skip-bad-frames leaves such frames out)");
    line.replace(&format!("{}/", dir.display()), "")
}

/// 2 frames, synthetic weights, 2 samples, seed 3 (SwiftShader in Chromium takes about 2 min
/// a pair on 2 cores, so one pair keeps CI within its hour): the page's samples are the CLI's with the
/// kernel set the page ran, within the goldens' tolerance (1e-4 of pose_std).
#[test]
#[ignore = "needs web/dist, Chromium and web/test/node_modules (CI runs it)"]
fn page_gives_the_cli_samples() {
    let tmp = TempDir::new("browser", "samples");
    let frames = write_frames(&tmp.0.join("frames"), 2, 160, 120);
    synth::synth_weights(ModelKind::PoseFm, 7)
        .save(&tmp.0.join("w.safetensors"))
        .unwrap();
    let urls: Vec<String> = (0..frames.len())
        .map(|i| format!("/data/frames/frame{i}.png"))
        .collect();
    let query = format!(
        "weights=/data/w.safetensors&frames={}&intrinsics={INTRINSICS}&samples=2&seed=3",
        urls.join(",")
    );
    let outcome = page(&tmp.0, &query);
    assert_eq!(outcome["state"], "done", "{outcome:#}");
    // The query's inputs are shown in the form; the rate below one frame a second is seconds
    // per pair; the GPU stages are timed or said to be unavailable; no request of the page
    // fails.
    let form = &outcome["form"];
    assert_eq!(
        (
            &form["weights-url"],
            &form["fx"],
            &form["cy"],
            &form["samples"],
            &form["seed"]
        ),
        (
            &"/data/w.safetensors".into(),
            &"320".into(),
            &"60".into(),
            &"2".into(),
            &"3".into()
        ),
        "{outcome:#}"
    );
    let progress = outcome["progress"].as_str().unwrap();
    assert!(
        progress.contains("FPS") || progress.contains("s per pair"),
        "{progress}"
    );
    assert!(!progress.contains("0.00 FPS"), "{progress}");
    let stages = outcome["stages"].as_str().unwrap();
    assert!(
        stages.contains("GPU stages (median per pair, timestamp queries)")
            || stages
                .contains("unavailable, this browser's WebGPU adapter has no timestamp queries"),
        "{outcome:#}"
    );
    let failed: Vec<&Value> = (outcome["console"].as_array().unwrap().iter())
        .filter(|l| l.as_str().is_some_and(|l| l.contains("404")))
        .collect();
    assert!(failed.is_empty(), "{failed:?}");
    let result: Value = serde_json::from_str(outcome["result"].as_str().unwrap()).unwrap();
    // Timed: every stage of the engine's submission, each a time, and the table shows them.
    if let Some(gpu) = result["gpu_ms"].as_object() {
        let names: Vec<&str> = gpu.keys().map(|k| k.as_str()).collect();
        assert_eq!(names.len(), posefm::engine::STAGES.len(), "{gpu:?}");
        for stage in posefm::engine::STAGES {
            let ms = gpu[stage].as_f64().unwrap_or(-1.0);
            assert!(ms >= 0.0 && ms.is_finite(), "{stage}: {ms} ms");
        }
        assert!(stages.contains("GPU: flow decoder"), "{stages}");
    } else {
        assert!(result["gpu_ms"].is_null(), "{result:#}");
        assert!(stages.contains("unavailable"), "{stages}");
    }
    let set = match result["kernels"].as_str().unwrap() {
        "gemm" => "gpu",
        "winograd" | "subgroup" => "cpu",
        other => other,
    }
    .to_string();
    let out = tmp.0.join("out");
    let o = posefm(&[
        "run",
        "--weights",
        s(&tmp.0.join("w.safetensors")),
        "--images",
        s(&tmp.0.join("frames")),
        "--intrinsics",
        INTRINSICS,
        "--samples",
        "2",
        "--seed",
        "3",
        "--kernels",
        &set,
        "--out",
        s(&out),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let cli = parse_samples_csv(&common::read(&out.join("samples.csv")), "samples.csv").unwrap();
    let motions = result["motions"].as_array().unwrap();
    assert_eq!(motions.len(), cli.len());
    let mut max_diff = 0f64;
    for (m, want) in motions.iter().zip(&cli) {
        let got = m["samples"].as_array().unwrap();
        assert_eq!(got.len(), want.samples.len());
        for (g, w) in got.iter().zip(&want.samples) {
            for k in 0..6 {
                let d = (g[k].as_f64().unwrap() - w[k]) / POSE_STD[k];
                assert!(d.is_finite(), "page {g:?}, CLI {w:?}");
                max_diff = max_diff.max(d.abs());
            }
        }
    }
    println!(
        "page on {} ({} kernels): {} pairs, {:.2} s per pair, {:.1} s in all; max |page - CLI --kernels {set}| / pose_std = {max_diff:.3e}; ms per stage {}; GPU ms per stage {}",
        result["adapter"], result["kernels"], motions.len(), result["seconds_per_pair"].as_f64().unwrap(),
        result["seconds_total"].as_f64().unwrap(), result["ms"], result["gpu_ms"]
    );
    assert!(max_diff <= 1e-4, "{max_diff}");
}

/// A weights file that is not safetensors, a frame that is not an image, a frame of another
/// size and a camchain without the camera asked for: the page shows the CLI's message for
/// each, and ends (no stuck page).
#[test]
#[ignore = "needs web/dist, Chromium and web/test/node_modules (CI runs it)"]
fn page_tells_bad_input_as_the_cli() {
    let tmp = TempDir::new("browser", "bad");
    write_frames(&tmp.0.join("frames"), 3, 160, 120);
    synth::synth_weights(ModelKind::PoseFm, 7)
        .save(&tmp.0.join("w.safetensors"))
        .unwrap();
    std::fs::write(tmp.0.join("notes.safetensors"), "these are not weights\n").unwrap();
    let frames = "/data/frames/frame0.png,/data/frames/frame1.png,/data/frames/frame2.png";
    let (images, out) = (tmp.0.join("frames"), tmp.0.join("out"));
    let good = tmp.0.join("w.safetensors");
    let cli = |weights: &Path, camera: &[&str]| -> Vec<String> {
        let mut args = vec!["run", "--weights", s(weights), "--images", s(&images)];
        args.extend(camera);
        args.extend(["--out", s(&out)]);
        args.into_iter().map(str::to_string).collect()
    };
    let intrinsics = ["--intrinsics", INTRINSICS];
    // The page, given `query`, ends in the error the CLI gives for `args` (paths under `dir`
    // named as the page names them); that message.
    let says_as_cli = |args: Vec<String>, dir: &Path, query: String| -> String {
        let want = cli_error(&args.iter().map(String::as_str).collect::<Vec<_>>(), dir);
        let outcome = page(&tmp.0, &query);
        assert_eq!(outcome["state"], "error", "{outcome:#}");
        assert_eq!(outcome["error"].as_str().unwrap(), want);
        want
    };
    let with =
        |weights: &str, camera: &str| format!("weights=/data/{weights}&frames={frames}&{camera}");
    let page_intrinsics = format!("intrinsics={INTRINSICS}");

    let bad_weights = tmp.0.join("notes.safetensors");
    says_as_cli(
        cli(&bad_weights, &intrinsics),
        &tmp.0,
        with("notes.safetensors", &page_intrinsics),
    );

    std::fs::write(images.join("frame1.png"), "not a PNG").unwrap();
    says_as_cli(
        cli(&good, &intrinsics),
        &images,
        with("w.safetensors", &page_intrinsics),
    );

    // A frame of another size: refused with the first frame named, as the CLI does.
    let small = write_frames(&tmp.0.join("small"), 1, 80, 60);
    std::fs::copy(&small[0], images.join("frame1.png")).unwrap();
    let said = says_as_cli(
        cli(&good, &intrinsics),
        &images,
        with("w.safetensors", &page_intrinsics),
    );
    assert!(said.contains("frame 1 is 80x60"), "{said}");

    // A Kalibr camchain without the camera asked for (the page's camera= is --camera).
    let chain = tmp.0.join("chain.yaml");
    std::fs::copy(repo("tests/fixtures/calib/kalibr_camchain.yaml"), &chain).unwrap();
    let said = says_as_cli(
        cli(&good, &["--calib", s(&chain), "--camera", "cam7"]),
        &tmp.0,
        with("w.safetensors", "calib=/data/chain.yaml&camera=cam7"),
    );
    assert!(said.contains("cam7"), "{said}");

    // No camera at all: the page names its own fields, says the run stopped, and shows the
    // error where the Run button is, above the figure.
    let outcome = page(&tmp.0, &with("w.safetensors", "samples=2"));
    assert_eq!(outcome["state"], "error", "{outcome:#}");
    let error = outcome["error"].as_str().unwrap();
    assert!(
        error.contains("intrinsics=fx,fy,cx,cy") && error.contains("fx, fy, cx and cy fields"),
        "{error}"
    );
    assert_eq!(
        outcome["progress"],
        "stopped by an error (below the Run button)"
    );
    assert!(
        outcome["error_top"].as_f64().unwrap() < 800.0,
        "{outcome:#}"
    );
    println!("bad weights, a frame that is no image, a frame of another size, a camera the calibration lacks: the page said what the CLI says");
}
