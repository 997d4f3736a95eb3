//! Ground truth that no alignment can use (static or collinear positions, two frames) still
//! gives metrics: `posefm eval` and a finished `posefm run` report ATE and RPE of the
//! unaligned estimate, say why in "alignment_skipped" and a warning, and exit 0. The numbers
//! are checked against tests/fixtures/degenerate/gen_fixtures.py (numpy, evo's unaligned
//! formulas).

mod common;
use common::{posefm, s};

use std::path::{Path, PathBuf};

use common::{write_frames, TempDir};
use posefm::eval::{self, Align};
use posefm::io::trajectory;
use posefm::run::Results;
use posefm::ModelKind;
use posefm::{synth, Motion, Trajectory};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/degenerate")
        .join(name)
}

/// `got` (posefm's JSON) has `want`'s (the fixture's) ATE and RPE to 1e-12 relative.
fn same_errors(got: &serde_json::Value, want: &serde_json::Value) {
    let close = |label: &str, a: f64, b: f64| {
        assert!(
            (a - b).abs() <= 1e-12 * b.abs().max(1e-12),
            "{label}: {a} vs {b}"
        )
    };
    for key in ["rmse", "mean", "median", "max", "std"] {
        close(
            &format!("ate.{key}"),
            got["ate"][key].as_f64().unwrap(),
            want["ate"][key].as_f64().unwrap(),
        );
    }
    close(
        "rpe.trans_rmse",
        got["rpe"]["trans_rmse"].as_f64().unwrap(),
        want["rpe_trans"]["rmse"].as_f64().unwrap(),
    );
    close(
        "rpe.rot_rmse_deg",
        got["rpe"]["rot_rmse_deg"].as_f64().unwrap(),
        want["rpe_rot_deg"]["rmse"].as_f64().unwrap(),
    );
    assert_eq!(got["scale"], 1.0);
    assert_eq!(got["poses"], want["poses"]);
}

#[test]
fn eval_of_collinear_or_two_frame_ground_truth_is_unaligned() {
    for name in ["collinear", "two"] {
        let want: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(fixture(&format!("{name}.json"))).unwrap(),
        )
        .unwrap();
        let (reference, estimate) = (
            fixture(&format!("{name}_ref.txt")),
            fixture(&format!("{name}_est.txt")),
        );
        for align in ["sim3", "se3"] {
            let o = posefm(&[
                "eval",
                "--ref",
                s(&reference),
                "--est",
                s(&estimate),
                "--align",
                align,
                "--json",
            ]);
            let err = String::from_utf8_lossy(&o.stderr);
            assert_eq!(o.status.code(), Some(0), "{name} {align}: {err}");
            assert!(
                err.starts_with("warning: alignment skipped: degenerate point configuration")
                    && err.contains("static or collinear")
                    && err.contains("unaligned"),
                "{err}"
            );
            let got: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
            same_errors(&got, &want);
            assert!(
                got["alignment_skipped"]
                    .as_str()
                    .is_some_and(|why| why.contains("collinear")),
                "{got}"
            );
            // The paper's figure of the same line cannot be aligned either, and says so.
            assert!(got["gt_scaled"]["alignment_skipped"].is_string(), "{got}");
        }
        let text = posefm(&["eval", "--ref", s(&reference), "--est", s(&estimate)]);
        assert!(text.status.success());
        let text = String::from_utf8(text.stdout).unwrap();
        assert!(
            text.contains("alignment: none (alignment skipped: degenerate")
                && text.contains("then Sim(3)): ATE rmse")
                && text.contains("m (not aligned: alignment skipped: degenerate"),
            "{text}"
        );
    }
    // A ground truth that can be aligned has no "alignment_skipped".
    let mut line = Trajectory::new();
    for i in 0..6 {
        line.push(&[1.0, 0.1 * i as f64, 0.0, 0.0, 0.0, 0.1]);
    }
    let curve = line.camera();
    let m = eval::evaluate(&curve, &curve, Align::Sim3).unwrap();
    assert_eq!(m.alignment_skipped, None);
    assert!(!m.json(false).contains("alignment_skipped"));
}

/// The results of a run whose ground truth is two frames: every metric defined (the Spearman
/// correlation of a single pair is not: null), the uncertainty block there.
#[test]
fn results_with_two_frames_of_ground_truth_have_metrics() {
    let reference = trajectory::read(&fixture("two_ref.txt"), None).unwrap();
    let motion = Motion::from_samples(vec![
        [0.1, 0.0, 0.02, 0.0, 0.001, 0.0],
        [0.12, 0.01, 0.0, 0.0, 0.0, 0.002],
    ]);
    let r = Results::from_parts(
        "two".into(),
        reference.stamps.clone().unwrap(),
        vec![motion],
        Some(reference.poses.clone()),
    )
    .unwrap();
    assert_eq!(r.metrics_error, None);
    let m = r.metrics.as_ref().unwrap();
    assert!(m.alignment_skipped.is_some());
    let json: serde_json::Value = serde_json::from_str(&r.metrics_json().unwrap()).unwrap();
    for key in ["rmse", "mean", "median", "max", "std"] {
        assert!(json["ate"][key].as_f64().is_some(), "ate.{key}: {json}");
    }
    assert!(json["rpe"]["trans_rmse"].as_f64().is_some());
    assert_eq!(json["uncertainty"]["pairs"], 1);
    assert!(r.plot_png().unwrap().starts_with(b"\x89PNG"));
}

/// A finished run with two frames of ground truth exits 0 with metrics.json, and warns.
#[test]
fn run_with_two_frames_of_ground_truth_exits_0() {
    let tmp = TempDir::new("degenerate", "run");
    write_frames(&tmp.0.join("images"), 2, 160, 120);
    let w = tmp.0.join("w.safetensors");
    synth::synth_weights(ModelKind::PoseFm, 7).save(&w).unwrap();
    let gt = tmp.0.join("gt.tum");
    // The image folder's timestamps are the frame indices.
    std::fs::write(&gt, "0 0 0 0 0 0 0 1\n1 0 0 0.8 0 0 0 1\n").unwrap();
    let out = tmp.0.join("out");
    let o = posefm(&[
        "run",
        "--weights",
        s(&w),
        "--images",
        s(&tmp.0.join("images")),
        "--intrinsics",
        "200,210,80,60",
        "--gt",
        s(&gt),
        "--out",
        s(&out),
        "--samples",
        "2",
        "--steps",
        "2",
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(0), "{err}");
    assert!(
        err.lines()
            .any(|l| l.starts_with("warning: alignment skipped: degenerate point configuration")),
        "{err}"
    );
    let metrics: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    assert!(metrics["alignment_skipped"].is_string(), "{metrics}");
    assert!(metrics["ate"]["rmse"].as_f64().is_some(), "{metrics}");
    assert_eq!(metrics["poses"], 2);
    // posefm eval on the written files says the same, and exits 0 too.
    let eval = common::eval_run(&out);
    assert_eq!(eval["ate"], metrics["ate"]);
    assert_eq!(eval["alignment_skipped"], metrics["alignment_skipped"]);
}
