//! `posefm run` with a calibration file that states another image size, and with `--scale
//! FILE`, end to end on the GPU (lavapipe): the scaled intrinsics reach the engine (the same
//! trajectory as `--intrinsics` with the values scaled by hand), and the trajectory's pairs
//! have the file's norms (checked against the raw samples of samples.csv, rescaled here).
//! A fisheye lens from Kalibr, camera_calibration and OpenCV files reaches the engine the same.

mod common;
use common::{posefm, read, s};

use common::{write_frames, TempDir};
use posefm::io::trajectory;
use posefm::ModelKind;
use posefm::{synth, Pose};

/// A folder of 3 synthetic `w x h` frames and synthetic PoseFM weights, and `posefm run` on
/// them with 3 samples of 3 steps into `name/`: (the output folder, stderr).
struct Scene {
    tmp: TempDir,
}

impl Scene {
    fn new(tag: &str, w: u32, h: u32) -> Scene {
        let tmp = TempDir::new("calib", tag);
        write_frames(&tmp.0.join("images"), 3, w, h);
        synth::synth_weights(ModelKind::PoseFm, 7)
            .save(&tmp.0.join("w.safetensors"))
            .unwrap();
        Scene { tmp }
    }

    fn run(&self, name: &str, extra: &[&str]) -> (std::path::PathBuf, String) {
        let (dir, out) = (&self.tmp.0, self.tmp.0.join(name));
        let (weights, images) = (dir.join("w.safetensors"), dir.join("images"));
        let base = [
            "run",
            "--weights",
            s(&weights),
            "--images",
            s(&images),
            "--out",
            s(&out),
            "--samples",
            "3",
            "--steps",
            "3",
        ];
        let o = posefm(&[&base[..], extra].concat());
        let stderr = String::from_utf8_lossy(&o.stderr).into_owned();
        assert!(o.status.success(), "{name}: {stderr}");
        (out, stderr)
    }
}

#[test]
fn stated_size_and_scale_file_reach_the_run() {
    let scene = Scene::new("run", 160, 120);
    let tmp = &scene.tmp;
    let run = |name: &str, extra: &[&str]| scene.run(name, extra);
    // camera_calibration's layout, calibrated at 320x240: the frames are half that.
    let ros = tmp.0.join("ros.yaml");
    std::fs::write(&ros, "image_width: 320\nimage_height: 240\ncamera_name: c\ncamera_matrix:\n  rows: 3\n  cols: 3\n  data: [400., 0., 159.5,\n         0., 420., 119.5,\n         0., 0., 1.]\ndistortion_model: plumb_bob\ndistortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [0., 0., 0., 0., 0.]\n").unwrap();
    let (calib_out, stderr) = run("calib", &["--calib", s(&ros)]);
    assert!(
        stderr.contains("states 320x240, the frames are 160x120: intrinsics scaled to fx=200 fy=210 cx=79.5 cy=59.5"),
        "{stderr}"
    );
    // (c + 1/2) / 2 - 1/2: 159.5 -> 79.5, 119.5 -> 59.5.
    let (by_hand, _) = run("by_hand", &["--intrinsics", "200,210,79.5,59.5"]);
    assert_eq!(
        read(&calib_out.join("trajectory.tum")),
        read(&by_hand.join("trajectory.tum"))
    );

    // Norms from a file for the 2 pairs, with ground truth beside them for the metrics.
    let norms = [0.5, 1.5];
    let scale = tmp.0.join("norms.txt");
    std::fs::write(&scale, "# metres per pair\n0.5\n1.5\n").unwrap();
    let gt: Vec<Pose> = {
        let mut t = posefm::Trajectory::new();
        t.push(&[1.0, 0.1, 0.0, 0.0, 0.01, 0.05]);
        t.push(&[1.2, 0.1, -0.05, 0.0, 0.01, 0.05]);
        t.camera()
    };
    let gt_path = tmp.0.join("gt.kitti");
    std::fs::write(&gt_path, trajectory::kitti_string(&gt)).unwrap();
    let k = "--intrinsics=200,210,79.5,59.5";
    let (scaled, _) = run("scaled", &[k, "--scale", s(&scale), "--gt", s(&gt_path)]);
    let poses = trajectory::read(&scaled.join("trajectory.tum"), None)
        .unwrap()
        .poses;
    let samples = read(&scaled.join("samples.csv"));
    for (pair, norm) in norms.iter().enumerate() {
        // Each raw sample's translation rescaled to the norm, then the mean (the paper's order).
        let rows: Vec<Vec<f64>> = samples
            .lines()
            .skip(1)
            .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
            .filter(|v: &Vec<f64>| v[0] == pair as f64)
            .collect();
        let mut mean = [0.0; 3];
        for r in &rows {
            let n = (r[2] * r[2] + r[3] * r[3] + r[4] * r[4]).sqrt();
            (0..3).for_each(|k| mean[k] += r[2 + k] * norm / n / rows.len() as f64);
        }
        let want = (mean[0] * mean[0] + mean[1] * mean[1] + mean[2] * mean[2]).sqrt();
        let got = poses[pair].inverse().compose(&poses[pair + 1]).t.length();
        assert!(
            (got - want).abs() <= 1e-9 * want,
            "pair {pair}: {got} vs {want}"
        );
    }
    let metrics: serde_json::Value =
        serde_json::from_str(&read(&scaled.join("metrics.json"))).unwrap();
    assert_eq!(
        metrics["scale_source"],
        format!("file:{}", scale.display()).as_str()
    );
    assert!(metrics["unscaled"]["ate"]["rmse"].is_number());
}

/// A fisheye camera from Kalibr's camchain (`--camera cam1`, calibrated at 848x800), from
/// camera_calibration's YAML and from OpenCV's FileStorage XML gives the same run on frames of
/// a quarter of that size (enlarged and undistorted on the GPU); the same camera without its
/// lens gives another.
#[test]
fn fisheye_calibrations_reach_the_run() {
    let scene = Scene::new("fisheye", 212, 200);
    let fixture = |name: &str| common::repo(&format!("tests/fixtures/calib/{name}"));
    let run = |name: &str, extra: &[&str]| {
        let (out, stderr) = scene.run(name, extra);
        (read(&out.join("trajectory.tum")), stderr)
    };
    let kalibr = fixture("kalibr_camchain.yaml");
    let (by_kalibr, stderr) = run("kalibr", &["--calib", s(&kalibr), "--camera", "cam1"]);
    assert!(
        stderr.contains(&format!("note: {} cam1: Kalibr camchain YAML: fx=285.72 fy=286.12 cx=418.4 cy=401.95, equidistant [-0.00658, 0.04151, -0.03863, 0.00658], calibrated at 848x800\n", s(&kalibr)))
            && stderr.contains("states 848x800, the frames are 212x200: intrinsics scaled to fx=71.43 fy=71.53 cx=104.225 cy=100.1125")
            && stderr.contains("undoing the lens equidistant [-0.00658, 0.04151, -0.03863, 0.00658]"),
        "{stderr}"
    );
    for other in ["ros_equidistant.yaml", "opencv5_fisheye.xml"] {
        let (got, _) = run(other, &["--calib", s(&fixture(other))]);
        assert_eq!(got, by_kalibr, "{other}");
    }
    let (pinhole, _) = run("pinhole", &["--intrinsics=71.43,71.53,104.225,100.1125"]);
    assert_ne!(pinhole, by_kalibr);
}
