//! `posefm eval` against evo on committed fixtures (tests/fixtures/eval/, made by
//! gen_fixtures.py there with evo 1.38): TUM files that need association, KITTI files with
//! 6-digit rotations, and a planar trajectory with a mirrored estimate (reflection guard).
//! Also the published tables' ARE (evo's rot_part) and the paper's GT-scaled figure (each
//! relative motion rescaled to the reference's norm with numpy, then evo's Sim(3) and APE).

use std::path::{Path, PathBuf};
use std::process::Command;

use posefm::eval::{evaluate_files, Align, Metrics, Stats};
use posefm::io::association::MAX_DIFF;
use posefm::io::trajectory;

const TOL: f64 = 1e-6;

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/eval")
        .join(name)
}

fn expected(name: &str) -> serde_json::Value {
    let text = std::fs::read_to_string(fixture(&format!("{name}.json"))).expect("fixture json");
    serde_json::from_str(&text).expect("fixture json parses")
}

fn rel(got: f64, want: f64) -> f64 {
    (got - want).abs() / want.abs().max(1e-12)
}

/// Compares every statistic; returns the largest relative difference per metric name.
fn compare(label: &str, got: &Metrics, want: &serde_json::Value, worst: &mut Vec<(String, f64)>) {
    let prefix = if label.ends_with("gt_scaled") {
        "gt_scaled."
    } else {
        ""
    };
    let mut check = |metric: &str, g: f64, w: f64| {
        let metric = &format!("{prefix}{metric}");
        let r = rel(g, w);
        assert!(
            r <= TOL,
            "{label} {metric}: posefm {g:.17e} evo {w:.17e} (rel {r:.2e})"
        );
        match worst.iter_mut().find(|(m, _)| m == metric) {
            Some((_, v)) => *v = v.max(r),
            None => worst.push((metric.to_string(), r)),
        }
    };
    let stats = |s: &Stats| {
        [
            ("rmse", s.rmse),
            ("mean", s.mean),
            ("median", s.median),
            ("max", s.max),
            ("std", s.std),
        ]
    };
    for (group, s) in [
        ("ate", &got.ate),
        ("rpe_trans", &got.rpe_trans),
        ("rpe_rot_deg", &got.rpe_rot_deg),
        ("rpe_rot_are", &got.rpe_rot_are),
    ] {
        for (k, v) in stats(s) {
            check(
                &format!("{group}.{k}"),
                v,
                want[group][k].as_f64().expect("number"),
            );
        }
    }
    check(
        "scale",
        got.alignment.c,
        want["scale"].as_f64().expect("scale"),
    );
    assert_eq!(
        got.poses as u64,
        want["poses"].as_u64().expect("poses"),
        "{label}: associated poses"
    );
}

#[test]
fn metrics_agree_with_evo() {
    let mut worst = Vec::new();
    for name in ["tum", "kitti", "planar"] {
        let want = expected(name);
        let (r, e) = (
            fixture(want["ref"].as_str().unwrap()),
            fixture(want["est"].as_str().unwrap()),
        );
        let reference = trajectory::read(&r, None).unwrap();
        let estimate = trajectory::read(&e, None).unwrap();
        for (align, key) in [
            (Align::Sim3, "sim3"),
            (Align::Se3, "se3"),
            (Align::None, "none"),
        ] {
            let got =
                evaluate_files(&reference, &estimate, align, MAX_DIFF, ("ref", "est")).unwrap();
            compare(
                &format!("{name} {key}"),
                &got,
                &want["results"][key],
                &mut worst,
            );
            if align == Align::Sim3 {
                // The paper's protocol: numpy rescaling, evo's Sim(3) and APE.
                let scaled = got.gt_scaled.as_ref().expect("a GT-scaled figure");
                compare(
                    &format!("{name} gt_scaled"),
                    scaled,
                    &want["results"][key]["gt_scaled"],
                    &mut worst,
                );
            }
        }
    }
    println!("largest relative difference to evo, per metric (all fixtures and alignments):");
    for (m, v) in &worst {
        println!("  {m:<20} {v:.2e}");
    }
}

#[test]
fn planar_fixture_needs_the_reflection_guard() {
    let want = expected("planar");
    let reference = trajectory::read(&fixture("planar_ref.txt"), None).unwrap();
    let estimate = trajectory::read(&fixture("planar_est.txt"), None).unwrap();
    let got = evaluate_files(&reference, &estimate, Align::Sim3, MAX_DIFF, ("r", "e")).unwrap();
    assert!(
        (got.alignment.r.determinant() - 1.0).abs() < 1e-12,
        "a rotation, not a reflection"
    );
    let ate = want["results"]["sim3"]["ate"]["rmse"].as_f64().unwrap();
    assert!(rel(got.ate.rmse, ate) <= TOL);
}

#[test]
fn cli_eval_prints_the_json_and_text() {
    let want = expected("tum");
    let out = Command::new(env!("CARGO_BIN_EXE_posefm"))
        .args(["eval", "--ref"])
        .arg(fixture("tum_ref.txt"))
        .arg("--est")
        .arg(fixture("tum_est.txt"))
        .args(["--format", "tum", "--align", "sim3", "--json"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let w = &want["results"]["sim3"];
    for k in ["rmse", "mean", "median", "max", "std"] {
        assert!(
            rel(
                json["ate"][k].as_f64().unwrap(),
                w["ate"][k].as_f64().unwrap()
            ) <= TOL,
            "ate.{k}"
        );
    }
    assert!(
        rel(
            json["rpe"]["trans_rmse"].as_f64().unwrap(),
            w["rpe_trans"]["rmse"].as_f64().unwrap()
        ) <= TOL
    );
    assert!(
        rel(
            json["rpe"]["rot_rmse_deg"].as_f64().unwrap(),
            w["rpe_rot_deg"]["rmse"].as_f64().unwrap()
        ) <= TOL
    );
    assert!(
        rel(
            json["scale"].as_f64().unwrap(),
            w["scale"].as_f64().unwrap()
        ) <= TOL
    );
    assert!(
        rel(
            json["rpe"]["rot_rmse_are"].as_f64().unwrap(),
            w["rpe_rot_are"]["rmse"].as_f64().unwrap()
        ) <= TOL
    );
    assert!(
        rel(
            json["gt_scaled"]["ate"]["rmse"].as_f64().unwrap(),
            w["gt_scaled"]["ate"]["rmse"].as_f64().unwrap()
        ) <= TOL
    );
    assert_eq!(json["poses"], w["poses"]);
    // Associated poses are "poses" at every level; "pairs" are pairs of frames (uncertainty).
    let keys: Vec<&String> = json.as_object().unwrap().keys().collect();
    assert_eq!(keys, ["ate", "gt_scaled", "poses", "rpe", "scale"]);
    let keys: Vec<&String> = json["gt_scaled"].as_object().unwrap().keys().collect();
    assert_eq!(keys, ["ate", "poses", "rpe", "scale"]);

    // Text output, format detected (KITTI: 12 values per line).
    let out = Command::new(env!("CARGO_BIN_EXE_posefm"))
        .args(["eval", "--ref"])
        .arg(fixture("kitti_ref.txt"))
        .arg("--est")
        .arg(fixture("kitti_est.txt"))
        .output()
        .unwrap();
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(
        out.status.success()
            && text.contains("associated poses: 200")
            && text.contains("ATE [m]: rmse")
            && text.contains("ARE (||R - I||_F) rmse")
            && text.contains("the paper's protocol"),
        "{text}"
    );
}

#[test]
fn cli_eval_errors_name_the_file_and_line() {
    let dir = std::env::temp_dir().join(format!("posefm-eval-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("bad.txt");
    std::fs::write(&bad, "0 0 0 0 0 0 0 1\n0.1 0 0 0 0 0 1\n").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_posefm"))
        .args(["eval", "--ref"])
        .arg(fixture("tum_ref.txt"))
        .arg("--est")
        .arg(&bad)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        err.starts_with("error: ") && err.contains("bad.txt:2") && err.lines().count() == 1,
        "{err}"
    );
    // TUM against KITTI cannot be associated.
    let out = Command::new(env!("CARGO_BIN_EXE_posefm"))
        .args(["eval", "--ref"])
        .arg(fixture("tum_ref.txt"))
        .arg("--est")
        .arg(fixture("kitti_est.txt"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("both must have timestamps"));
    // Stamps that never meet.
    let far = dir.join("far.txt");
    std::fs::write(&far, "5 0 0 0 0 0 0 1\n6 1 0 0 0 0 0 1\n").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_posefm"))
        .args(["eval", "--ref"])
        .arg(fixture("tum_ref.txt"))
        .arg("--est")
        .arg(&far)
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&out.stderr).contains("within 0.01 s"));
    std::fs::remove_dir_all(&dir).ok();
}
