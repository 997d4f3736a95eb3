//! The uncertainty outputs against numpy (tests/fixtures/uncertainty/, made by gen_fixtures.py
//! there): covariances.csv, posegraph.g2o and trajectory_cov.csv of a fixed samples.csv. No
//! GPU.

use std::path::{Path, PathBuf};

use posefm::geometry::Frame;
use posefm::run::{self, Results};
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
    let motions = run::parse_samples_csv(&text, "samples.csv").unwrap();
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
    // covariances.csv as written: pair,t0,t1 and the 36 entries.
    let csv = results.covariances_csv();
    let written: Vec<Vec<f64>> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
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
        let camera: Vec<f64> = m
            .covariance(Frame::Camera)
            .iter()
            .flatten()
            .copied()
            .collect();
        assert_eq!(
            row[..],
            [
                &[i as f64, results.timestamps[i], results.timestamps[i + 1]][..],
                &camera
            ]
            .concat()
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
