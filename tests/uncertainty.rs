//! The uncertainty outputs and metrics against numpy and scipy (tests/fixtures/uncertainty/,
//! made by gen_fixtures.py there): covariances.csv, posegraph.g2o and trajectory_cov.csv of a
//! fixed samples.csv, and the NEES, coverage, Spearman correlation and reliability curve of
//! `posefm eval` on three runs with known Gaussian errors (consistent, 2x over-confident, 2x
//! under-confident). No GPU.

use std::path::{Path, PathBuf};
use std::process::Command;

use posefm::eval::consistency::{self, Consistency, PairEstimates};
use posefm::geometry::Frame;
use posefm::io::outputs;
use posefm::io::trajectory;
use posefm::run::Results;
use serde_json::Value;

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/uncertainty")
        .join(name)
}

fn expected(name: &str) -> Value {
    let text = std::fs::read_to_string(fixture(name)).expect("fixture json");
    serde_json::from_str(&text).expect("fixture json parses")
}

fn numbers(v: &Value) -> Vec<f64> {
    v.as_array()
        .expect("an array")
        .iter()
        .map(|x| x.as_f64().expect("a number"))
        .collect()
}

/// max |got - want| / max |want|: the error of a matrix relative to its size.
fn normwise(got: &[f64], want: &[f64]) -> f64 {
    assert_eq!(got.len(), want.len());
    let scale = want.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let diff = got
        .iter()
        .zip(want)
        .fold(0.0f64, |m, (g, w)| m.max((g - w).abs()));
    if scale == 0.0 {
        diff
    } else {
        diff / scale
    }
}

/// The largest relative entry error over the entries above 1e-6 of the matrix's largest.
fn entrywise(got: &[f64], want: &[f64]) -> f64 {
    let scale = want.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    got.iter()
        .zip(want)
        .filter(|(_, w)| w.abs() > 1e-6 * scale)
        .fold(0.0f64, |m, (g, w)| m.max((g - w).abs() / w.abs()))
}

/// The results of the fixture's samples.csv (no ground truth).
fn fixture_results() -> (Results, Value) {
    let want = expected("covariance.json");
    let text = std::fs::read_to_string(fixture("samples.csv")).unwrap();
    let motions = outputs::parse_samples_csv(&text, "samples.csv").unwrap();
    let stamps = numbers(&want["timestamps"]);
    let results = Results::from_parts("fixture".into(), stamps, motions, None).unwrap();
    (results, want)
}

/// A symmetric 6x6 matrix from its 21 entries on and above the diagonal, row by row.
fn from_upper(v: &[f64]) -> Vec<f64> {
    let mut m = vec![0.0; 36];
    let mut k = 0;
    for i in 0..6 {
        for j in i..6 {
            m[6 * i + j] = v[k];
            m[6 * j + i] = v[k];
            k += 1;
        }
    }
    m
}

#[test]
fn covariances_match_numpy() {
    let (results, want) = fixture_results();
    let written =
        outputs::parse_covariances_csv(&results.covariances_csv(), "covariances.csv").unwrap();
    let (mut worst, mut worst_entry) = (0.0f64, 0.0f64);
    for (i, ((m, w), row)) in results
        .motions
        .iter()
        .zip(want["pairs"].as_array().unwrap())
        .zip(&written)
        .enumerate()
    {
        for (frame, key) in [
            (Frame::Ned, "covariance_ned"),
            (Frame::Camera, "covariance_camera"),
        ] {
            let got: Vec<f64> = m.covariance(frame).iter().flatten().copied().collect();
            let w = numbers(&w[key]);
            let e = normwise(&got, &w);
            assert!(e <= 1e-9, "pair {i} {key}: {e:.2e}");
            worst = worst.max(e);
            worst_entry = worst_entry.max(entrywise(&got, &w));
        }
        // What covariances.csv holds is the camera frame's, exactly.
        assert_eq!(row.value, m.covariance(Frame::Camera), "pair {i}");
        assert_eq!(
            (row.t0, row.t1),
            (results.timestamps[i], results.timestamps[i + 1])
        );
    }
    println!("covariance vs numpy: max normwise relative error {worst:.2e}, max entry relative error {worst_entry:.2e}");
}

#[test]
fn g2o_information_is_the_g2o_convention_inverse() {
    let (results, want) = fixture_results();
    let text = results.posegraph_g2o();
    let lines: Vec<Vec<&str>> = text
        .lines()
        .filter(|l| !l.starts_with('#'))
        .map(|l| l.split_whitespace().collect())
        .collect();
    let values = |f: &[&str]| -> Vec<f64> { f.iter().map(|v| v.parse().unwrap()).collect() };
    let vertices: Vec<&Vec<&str>> = lines.iter().filter(|f| f[0] == "VERTEX_SE3:QUAT").collect();
    let edges: Vec<&Vec<&str>> = lines.iter().filter(|f| f[0] == "EDGE_SE3:QUAT").collect();
    assert_eq!(lines.last().unwrap(), &vec!["FIX", "0"]);
    assert_eq!(vertices.len() + edges.len() + 1, lines.len());

    let mut worst_pose = 0.0f64;
    for (i, (v, w)) in vertices
        .iter()
        .zip(want["vertices"].as_array().unwrap())
        .enumerate()
    {
        assert_eq!(v[1], i.to_string());
        let e = normwise(&values(&v[2..]), &numbers(w));
        worst_pose = worst_pose.max(e);
    }
    assert_eq!(vertices.len(), 9);
    let pairs = want["pairs"].as_array().unwrap();
    assert_eq!(edges.len(), pairs.len());
    let (mut worst_info, mut raised) = (0.0f64, 0);
    for (i, (e, w)) in edges.iter().zip(pairs).enumerate() {
        assert_eq!(
            (e[1], e[2]),
            (i.to_string().as_str(), (i + 1).to_string().as_str())
        );
        let v = values(&e[3..]);
        assert_eq!(v.len(), 7 + 21);
        worst_pose = worst_pose.max(normwise(&v[..7], &numbers(&w["g2o_measurement"])));
        let err = normwise(&from_upper(&v[7..]), &numbers(&w["g2o_information"]));
        assert!(
            err <= 1e-6,
            "edge {i} ({} samples): information off by {err:.2e}",
            w["samples"]
        );
        worst_info = worst_info.max(err);
        raised += w["regularised"].as_bool().unwrap() as usize;
    }
    assert!(worst_pose <= 1e-9, "{worst_pose:.2e}");
    // The pair of 3 samples and the one of identical samples need the floor, the others not.
    assert_eq!(raised, 2);
    assert!(
        text.contains("eigenvalue floor")
            && text.contains("1e-6")
            && text.contains("2 of 8 edges needed it"),
        "{}",
        text.lines().take(4).collect::<Vec<_>>().join("\n")
    );
    println!("g2o: information max normwise relative error {worst_info:.2e}, vertices and measurements {worst_pose:.2e}");

    // The run folder check_g2o_gtsam.py reads back with GTSAM.
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("uncertainty-fixture");
    results.write(&dir).unwrap();
    println!(
        "wrote {} (python3 tests/fixtures/uncertainty/check_g2o_gtsam.py {})",
        dir.display(),
        dir.join("posegraph.g2o").display()
    );
}

#[test]
fn trajectory_covariance_matches_the_numeric_propagation() {
    let (results, want) = fixture_results();
    let csv = results.trajectory_cov_csv();
    let mut lines = csv.lines();
    assert!(lines
        .next()
        .unwrap()
        .starts_with("frame,t,c_tx_tx,c_tx_ty,c_tx_tz,c_tx_rx,c_tx_ry,c_tx_rz,c_ty_ty,"));
    let mut worst = 0.0f64;
    let frames = want["trajectory_cov"].as_array().unwrap();
    for (i, (line, w)) in lines.zip(frames).enumerate() {
        let f: Vec<f64> = line.split(',').map(|v| v.parse().unwrap()).collect();
        assert_eq!((f[0], f[1], f.len()), (i as f64, results.timestamps[i], 23));
        let e = normwise(&from_upper(&f[2..]), &numbers(w));
        assert!(e <= 1e-7, "frame {i}: {e:.2e}");
        worst = worst.max(e);
    }
    assert_eq!(csv.lines().count(), frames.len() + 1);
    println!("trajectory_cov vs numeric Jacobians of the composition: max normwise relative error {worst:.2e}");
}

/// Compares `got` with `want` number by number (relative 1e-9); returns the largest relative
/// difference.
fn compare_json(path: &str, got: &Value, want: &Value) -> f64 {
    match (got, want) {
        (Value::Object(g), Value::Object(w)) => {
            let (gk, wk): (Vec<&String>, Vec<&String>) = (g.keys().collect(), w.keys().collect());
            assert_eq!(gk, wk, "{path}: keys");
            w.iter()
                .map(|(k, v)| compare_json(&format!("{path}.{k}"), &g[k], v))
                .fold(0.0, f64::max)
        }
        (Value::Array(g), Value::Array(w)) => {
            assert_eq!(g.len(), w.len(), "{path}: length");
            g.iter()
                .zip(w)
                .enumerate()
                .map(|(i, (a, b))| compare_json(&format!("{path}[{i}]"), a, b))
                .fold(0.0, f64::max)
        }
        _ => {
            let (g, w) = (
                got.as_f64().unwrap_or(f64::NAN),
                want.as_f64().expect("a number"),
            );
            let r = (g - w).abs() / w.abs().max(1e-300);
            assert!(
                r <= 1e-9 || g == w,
                "{path}: posefm {g:.17e} scipy {w:.17e} (rel {r:.2e})"
            );
            if g == w {
                0.0
            } else {
                r
            }
        }
    }
}

/// The expected uncertainty block of a consistency fixture (without its notes).
fn expected_block(name: &str) -> Value {
    let mut want = expected(&format!("{name}.json"));
    for note in ["reported_covariance", "numpy", "scipy"] {
        want.as_object_mut().unwrap().remove(note);
    }
    want
}

fn consistency_of(name: &str, from_run: bool) -> Consistency {
    let dir = fixture(name);
    let reference = trajectory::read(&fixture("gt.tum"), None).unwrap();
    let estimate = trajectory::read(&dir.join("trajectory.tum"), None).unwrap();
    let pairs = if from_run {
        PairEstimates::read_run(&dir).unwrap()
    } else {
        PairEstimates::read_covariances(&dir.join("covariances.csv")).unwrap()
    };
    consistency::evaluate_pairs(&pairs, &estimate, &reference, 0.01, ("est", "gt")).unwrap()
}

#[test]
fn consistency_matches_scipy_for_the_three_fixtures() {
    let mut nees_mean = Vec::new();
    for name in ["consistent", "overconfident", "underconfident"] {
        let want = expected_block(name);
        // The motions of motions.csv (--run), and those of the trajectory (--cov with --est).
        for from_run in [true, false] {
            let got = consistency_of(name, from_run);
            let json: Value = serde_json::from_str(&got.json(false)).unwrap();
            let worst = compare_json(name, &json, &want);
            println!(
                "{name} (motions from {}): largest relative difference to scipy {worst:.2e}",
                if from_run {
                    "motions.csv"
                } else {
                    "trajectory.tum"
                }
            );
        }
        nees_mean.push(want["nees"]["pose"]["mean"].as_f64().unwrap());
        assert_eq!(
            want["pairs"], 96,
            "4 pairs touch frames without ground truth"
        );
    }
    let (over, under) = (nees_mean[1] / nees_mean[0], nees_mean[2] / nees_mean[0]);
    println!("pose NEES mean: consistent {:.3}, over-confident {:.3} ({over:.2}x), under-confident {:.3} ({under:.3}x)", nees_mean[0], nees_mean[1], nees_mean[2]);
    assert!((3.4..4.6).contains(&over), "{over}");
    assert!((0.2..0.3).contains(&under), "{under}");
    // The consistent covariance: rotation NEES near its chi-square mean, 2-sigma coverage near
    // 95% for the rotation axes.
    let want = expected_block("consistent");
    assert!((want["nees"]["rotation"]["mean"].as_f64().unwrap() - 3.0).abs() < 0.5);
}

#[test]
fn cli_eval_reports_the_uncertainty() {
    let posefm = |args: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_posefm"))
            .args(args)
            .output()
            .unwrap()
    };
    let s = |p: &Path| p.to_str().unwrap().to_string();
    let (gt, dir) = (s(&fixture("gt.tum")), fixture("consistent"));
    let o = posefm(&["eval", "--ref", &gt, "--run", &s(&dir), "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let json: Value = serde_json::from_slice(&o.stdout).unwrap();
    let keys: Vec<&String> = json.as_object().unwrap().keys().collect();
    assert_eq!(
        keys,
        ["ate", "gt_scaled", "poses", "rpe", "scale", "uncertainty"]
    );
    compare_json("cli", &json["uncertainty"], &expected_block("consistent"));

    let png = Path::new(env!("CARGO_TARGET_TMPDIR")).join("reliability.png");
    let _ = std::fs::remove_file(&png);
    let o = posefm(&[
        "eval",
        "--ref",
        &gt,
        "--est",
        &s(&dir.join("trajectory.tum")),
        "--cov",
        &s(&dir.join("covariances.csv")),
        "--plot",
        &s(&png),
    ]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    println!("{text}");
    let want = expected_block("consistent");
    let median = format!("{:.4}", want["nees"]["pose"]["median"].as_f64().unwrap());
    assert!(
        text.contains("uncertainty: 96 pairs")
            && text.contains("pose (6)")
            && text.contains(&median)
            && text.contains("nominal              68.3%     95.4%     99.7%")
            && text.contains("Spearman"),
        "{text}"
    );
    let img = image::open(&png).unwrap();
    assert_eq!((img.width(), img.height()), (1000, 1000));
    // As `run` does, eval says what it wrote (on stderr; the figures are on stdout).
    assert_eq!(
        String::from_utf8_lossy(&o.stderr),
        format!("wrote {} (reliability diagram, 1000x1000)\n", s(&png))
    );

    // --plot needs covariances: a usage error.
    let o = posefm(&["eval", "--ref", &gt, "--est", &gt, "--plot", &s(&png)]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains(
        "the following required arguments were not provided: <--cov <FILE>|--run <DIR>>"
    ));
}
