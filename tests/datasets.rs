//! Dataset loaders on fixture trees in the published layouts (tests/fixtures/datasets/, made by
//! make_tree.py there), and the errors that name the file and line or frame. No GPU needed.

use std::path::{Path, PathBuf};

use glam::{DMat3, DVec3};
use posefm::geometry::Pose;
use posefm::io::dataset::{self, DatasetKind};
use posefm::io::sequence::{Frame, Sequence};
use posefm::io::trajectory::{self, pose_from_tum, TrajFormat};
use posefm::run::{self, GroundTruthChoice, Source};
use posefm::Intrinsics;

fn fixture(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/datasets")
        .join(p)
}

/// A scratch copy of a fixture tree, removed on drop.
struct Scratch(PathBuf);

impl Scratch {
    fn copy(name: &str) -> Scratch {
        static N: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
        let dir = std::env::temp_dir().join(format!(
            "posefm-ds-{}-{}",
            std::process::id(),
            N.fetch_add(1, std::sync::atomic::Ordering::SeqCst)
        ));
        copy_tree(&fixture(name), &dir.join(name));
        Scratch(dir)
    }
    fn path(&self, p: &str) -> PathBuf {
        self.0.join(p)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn copy_tree(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let target = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_tree(&e.path(), &target);
        } else {
            std::fs::copy(e.path(), target).unwrap();
        }
    }
}

fn load(kind: DatasetKind, p: &Path) -> posefm::Result<Sequence> {
    dataset::load(kind, p, None, true, None)
}

fn err(r: posefm::Result<Sequence>) -> String {
    r.expect_err("expected an error").to_string()
}

fn close(a: &Pose, b: &Pose) -> bool {
    (a.t - b.t).length() < 1e-12 && (a.r - b.r).to_cols_array().iter().all(|v| v.abs() < 1e-12)
}

fn names(seq: &Sequence) -> Vec<String> {
    seq.frames
        .iter()
        .map(|f| f.path.file_name().unwrap().to_string_lossy().into_owned())
        .collect()
}

#[test]
fn kitti_sequence() {
    let seq = load(DatasetKind::Kitti, &fixture("kitti/dataset/sequences/00")).unwrap();
    assert_eq!(seq.name, "00");
    assert_eq!(
        names(&seq),
        ["000000.png", "000001.png", "000002.png", "000003.png"]
    );
    assert_eq!(seq.timestamps(), [0.0, 0.1036602, 0.207323, 0.3109843]);
    let k = seq.intrinsics;
    assert_eq!(
        (k.fx, k.fy, k.cx, k.cy, k.is_distorted()),
        (718.856, 718.856, 607.1928, 185.2157, false)
    );
    let gt = seq.gt.as_ref().expect("poses/00.txt");
    assert!(gt.source.ends_with("dataset/poses/00.txt"));
    let file = trajectory::read(
        &fixture("kitti/dataset/poses/00.txt"),
        Some(TrajFormat::Kitti),
    )
    .unwrap();
    assert_eq!(gt.poses, file.poses);
    assert!((gt.poses[3].t - DVec3::new(-0.1406429, -0.08515762, 2.574964)).length() < 1e-12);

    // Frames 1..3 only: timestamps and ground truth follow.
    let part = dataset::load(
        DatasetKind::Kitti,
        &fixture("kitti/dataset/sequences/00"),
        None,
        true,
        Some((1, Some(3))),
    )
    .unwrap();
    assert_eq!((part.first, part.total, part.frames.len()), (1, 4, 2));
    assert_eq!(part.timestamps(), [0.1036602, 0.207323]);
    assert_eq!(part.gt.unwrap().poses, file.poses[1..3]);
    // An override camera wins; without ground truth when asked.
    let k = Intrinsics::new(500.0, 500.0, 600.0, 180.0).unwrap();
    let s = dataset::load(
        DatasetKind::Kitti,
        &fixture("kitti/dataset/sequences/00"),
        Some(k),
        false,
        None,
    )
    .unwrap();
    assert_eq!((s.intrinsics, s.gt), (k, None));
}

#[test]
fn kitti_errors() {
    let s = Scratch::copy("kitti");
    let seq = s.path("kitti/dataset/sequences/00");
    std::fs::write(
        s.path("kitti/dataset/poses/00.txt"),
        "1 0 0 0 0 1 0 0 0 0 1 0\n",
    )
    .unwrap();
    let e = err(load(DatasetKind::Kitti, &seq));
    assert!(
        e.contains("00.txt") && e.contains("1 poses for 4 images"),
        "{e}"
    );
    std::fs::remove_file(s.path("kitti/dataset/poses/00.txt")).unwrap();
    assert!(load(DatasetKind::Kitti, &seq).unwrap().gt.is_none());

    std::fs::write(seq.join("times.txt"), "0.0\n0.1\n0.2\n").unwrap();
    let e = err(load(DatasetKind::Kitti, &seq));
    assert!(
        e.contains("times.txt") && e.contains("3 timestamps for 4 images"),
        "{e}"
    );
    std::fs::write(seq.join("times.txt"), "0.0\n0.1\nabc\n0.3\n").unwrap();
    let e = err(load(DatasetKind::Kitti, &seq));
    assert!(e.contains("times.txt:3") && e.contains("'abc'"), "{e}");
    std::fs::remove_file(seq.join("times.txt")).unwrap();
    assert_eq!(
        load(DatasetKind::Kitti, &seq).unwrap().timestamps(),
        [0.0, 1.0, 2.0, 3.0]
    );

    std::fs::write(
        seq.join("calib.txt"),
        "P0: 1 0 0 0 0 1 0 0 0 0 1 0\nP2: 7.18e+02 0 6.07e+02 0 0 7.18e+02 1.85e+02\n",
    )
    .unwrap();
    let e = err(load(DatasetKind::Kitti, &seq));
    assert!(
        e.contains("calib.txt:2") && e.contains("P2 needs 12 values"),
        "{e}"
    );
    std::fs::remove_file(seq.join("calib.txt")).unwrap();
    let e = err(load(DatasetKind::Kitti, &seq));
    assert!(e.contains("calib.txt") && e.contains("missing"), "{e}");
}

#[test]
fn tum_sequence() {
    let root = fixture("tum/rgbd_dataset_freiburg1_xyz");
    let seq = load(DatasetKind::Tum, &root).unwrap();
    assert_eq!(names(&seq)[0], "1305031102.175304.png");
    assert_eq!(
        seq.timestamps(),
        [
            1305031102.175304,
            1305031102.211214,
            1305031102.243211,
            1305031102.275326
        ]
    );
    let k = seq.intrinsics;
    assert_eq!((k.fx, k.fy, k.cx, k.cy), (517.3, 516.5, 318.6, 255.3));
    assert_eq!(
        k.distortion,
        posefm::Distortion::RadialTangential([0.2624, -0.9531, -0.0054, 0.0026, 1.1633])
    );
    // Frame 1 (t = .211214) takes the nearest ground-truth line, t = .2160 (4.8 ms away, not .2060).
    let gt = trajectory::read(&root.join("groundtruth.txt"), None).unwrap();
    let stamps = gt.stamps.as_ref().unwrap();
    let j = stamps
        .iter()
        .position(|s| (s - 1305031102.2160).abs() < 1e-6)
        .unwrap();
    assert!(close(&seq.gt.as_ref().unwrap().poses[1], &gt.poses[j]));
    // TUM quaternions are normalised (4 decimals are not quite unit).
    let r = seq.gt.unwrap().poses[0].r;
    assert!((r.determinant() - 1.0).abs() < 1e-12);
}

#[test]
fn tum_errors() {
    let s = Scratch::copy("tum");
    let root = s.path("tum/rgbd_dataset_freiburg1_xyz");
    // Missing image: names rgb.txt and its line.
    std::fs::remove_file(root.join("rgb/1305031102.243211.png")).unwrap();
    let e = err(load(DatasetKind::Tum, &root));
    assert!(
        e.contains("rgb.txt:6") && e.contains("1305031102.243211.png does not exist"),
        "{e}"
    );
    copy_tree(
        &fixture("tum/rgbd_dataset_freiburg1_xyz/rgb"),
        &root.join("rgb"),
    );
    // Ground truth that stops early: names the frame.
    let gt = std::fs::read_to_string(root.join("groundtruth.txt")).unwrap();
    let short: String = gt.lines().take(3 + 9).map(|l| format!("{l}\n")).collect();
    std::fs::write(root.join("groundtruth.txt"), short).unwrap();
    let e = err(load(DatasetKind::Tum, &root));
    assert!(
        e.contains("groundtruth.txt")
            && e.contains("does not cover frame 3")
            && e.contains("1305031102.275326.png"),
        "{e}"
    );
    // ... fine when only the covered frames are chosen, or without ground truth.
    assert_eq!(
        dataset::load(DatasetKind::Tum, &root, None, true, Some((0, Some(3))))
            .unwrap()
            .gt
            .unwrap()
            .poses
            .len(),
        3
    );
    assert!(dataset::load(DatasetKind::Tum, &root, None, false, None)
        .unwrap()
        .gt
        .is_none());
    std::fs::write(
        root.join("groundtruth.txt"),
        gt.replace("1305031102.1860 ", "1305031102.1860 0.5 "),
    )
    .unwrap();
    let e = err(load(DatasetKind::Tum, &root));
    assert!(
        e.contains("groundtruth.txt:6") && e.contains("8 values"),
        "{e}"
    );
    // A folder name that does not say which camera.
    let other = s.path("tum/office");
    std::fs::rename(&root, &other).unwrap();
    let e = err(load(DatasetKind::Tum, &other));
    assert!(
        e.contains("freiburg1, 2 or 3") && e.contains("--calib"),
        "{e}"
    );
    assert!(dataset::load(
        DatasetKind::Tum,
        &other,
        Some(Intrinsics::new(525.0, 525.0, 319.5, 239.5).unwrap()),
        false,
        None
    )
    .is_ok());
}

#[test]
fn tartanair_sequence() {
    let root = fixture("tartanair/abandonedfactory/Easy/P000");
    let seq = load(DatasetKind::TartanAir, &root).unwrap();
    assert_eq!(seq.name, "P000");
    assert_eq!(
        names(&seq),
        [
            "000000_left.png",
            "000001_left.png",
            "000002_left.png",
            "000003_left.png"
        ]
    );
    assert_eq!(seq.timestamps(), [0.0, 1.0, 2.0, 3.0]);
    let k = seq.intrinsics;
    assert_eq!((k.fx, k.fy, k.cx, k.cy), (320.0, 320.0, 320.0, 240.0));
    // NED poses become camera poses: NED forward (x) is camera z, NED right (y) is camera x.
    let gt = seq.gt.unwrap();
    let p2 = gt.poses[2];
    assert!(
        (p2.t - DVec3::new(0.2, -0.04, 0.8)).length() < 1e-12,
        "{}",
        p2.t
    );
    let ned = pose_from_tum(
        &[0.8, 0.2, -0.04],
        &[0.0, 0.0, (0.05f64).sin(), (0.05f64).cos()],
    )
    .unwrap();
    assert!(close(&p2, &ned.ned_to_camera()));
    // A yaw in NED (about down) is a rotation about camera y (down).
    let want = posefm::geometry::rodrigues(DVec3::new(0.0, 0.1, 0.0));
    assert!((p2.r - want)
        .to_cols_array()
        .iter()
        .all(|v| v.abs() < 1e-12));

    let s = Scratch::copy("tartanair");
    let root = s.path("tartanair/abandonedfactory/Easy/P000");
    std::fs::write(
        root.join("pose_left.txt"),
        "0 0 0 0 0 0 1\n0 0 0 0 0 0 1\n0 0 0 0 0 0 1\n",
    )
    .unwrap();
    let e = err(load(DatasetKind::TartanAir, &root));
    assert!(
        e.contains("pose_left.txt") && e.contains("3 poses for 4 images"),
        "{e}"
    );
}

#[test]
fn euroc_sequence() {
    let root = fixture("euroc/MH_01_easy");
    let seq = load(DatasetKind::Euroc, &root).unwrap();
    assert_eq!(seq.name, "MH_01_easy");
    assert_eq!(names(&seq)[3], "1403636580988555648.png");
    let t = seq.timestamps();
    assert!((t[0] - 1403636580.8385556).abs() < 1e-6 && (t[1] - t[0] - 0.05).abs() < 1e-6);
    let k = seq.intrinsics;
    assert_eq!(
        (k.fx, k.fy, k.cx, k.cy),
        (458.654, 457.296, 367.215, 248.375)
    );
    assert_eq!(
        k.distortion,
        posefm::Distortion::RadialTangential([
            -0.28340811,
            0.07395907,
            0.00019359,
            1.76187114e-05,
            0.0
        ])
    );
    // The resolution sensor.yaml states, for the run to scale the camera to the frames.
    let stated = seq.calibrated_size.as_ref().unwrap();
    assert_eq!((stated.width, stated.height), (752, 480));
    assert!(
        stated.source.ends_with("sensor.yaml (resolution)"),
        "{}",
        stated.source
    );
    // Ground truth: body pose at the nearest stamp (frame 0 = row 3, t0) times T_BS.
    let gt = seq.gt.unwrap();
    let body = pose_from_tum(
        &[4.688319 + 0.008, -1.786938, 0.783338 + 0.002],
        &[-0.153029, -0.827383, -0.082152, 0.534108],
    )
    .unwrap();
    let r = DMat3::from_cols(
        DVec3::new(0.0148655429818, 0.999557249008, -0.0257744366974),
        DVec3::new(-0.999880929698, 0.0149672133247, 0.00375618835797),
        DVec3::new(0.00414029679422, 0.025715529948, 0.999660727178),
    );
    let t_bs = Pose {
        r,
        t: DVec3::new(-0.0216401454975, -0.064676986768, 0.00981073058949),
    };
    assert!(close(&gt.poses[0], &body.compose(&t_bs)));
    // Also found from the mav0 folder itself.
    assert_eq!(
        load(DatasetKind::Euroc, &root.join("mav0"))
            .unwrap()
            .frames
            .len(),
        4
    );

    let s = Scratch::copy("euroc");
    let cam0 = s.path("euroc/MH_01_easy/mav0/cam0");
    let yaml = std::fs::read_to_string(cam0.join("sensor.yaml")).unwrap();
    std::fs::write(
        cam0.join("sensor.yaml"),
        yaml.replace(
            "intrinsics: [458.654, 457.296, 367.215, 248.375]",
            "intrinsics: [458.654, 457.296, 367.215]",
        ),
    )
    .unwrap();
    let e = err(load(DatasetKind::Euroc, &s.path("euroc/MH_01_easy")));
    assert!(
        e.contains("sensor.yaml:18") && e.contains("4 values"),
        "{e}"
    );
    // As a Windows editor saves it: a byte order mark and CRLF line ends.
    std::fs::write(
        cam0.join("sensor.yaml"),
        format!("\u{feff}{}", yaml.replace('\n', "\r\n")),
    )
    .unwrap();
    let seq = load(DatasetKind::Euroc, &s.path("euroc/MH_01_easy")).unwrap();
    assert_eq!(seq.intrinsics.fx, 458.654);
    std::fs::write(cam0.join("sensor.yaml"), &yaml).unwrap();
    let csv = std::fs::read_to_string(cam0.join("data.csv")).unwrap();
    std::fs::write(
        cam0.join("data.csv"),
        csv.replace(
            "1403636580938555648,1403636580938555648.png",
            "1403636580938555648,missing.png",
        ),
    )
    .unwrap();
    let e = err(load(DatasetKind::Euroc, &s.path("euroc/MH_01_easy")));
    assert!(
        e.contains("data.csv:4") && e.contains("missing.png does not exist"),
        "{e}"
    );
}

#[test]
fn image_folders_ground_truth_files_and_image_checks() {
    let s = Scratch::copy("kitti");
    let dir = s.path("kitti/dataset/sequences/00/image_2");
    for (from, to) in [
        ("000000.png", "f10.png"),
        ("000001.png", "f9.png"),
        ("000002.png", "F100.png"),
        ("000003.png", "f0.PNG"),
    ] {
        std::fs::rename(dir.join(from), dir.join(to)).unwrap();
    }
    std::fs::write(dir.join("notes.txt"), "not an image").unwrap();
    // What macOS leaves on foreign file systems: AppleDouble metadata beside each image.
    std::fs::write(dir.join("._f9.png"), b"\x00\x05\x16\x07").unwrap();
    std::fs::write(dir.join(".DS_Store"), b"").unwrap();
    let k = Intrinsics::new(100.0, 100.0, 4.0, 4.0).unwrap();
    let seq = run::load_sequence(
        &Source::Images(dir.clone()),
        Some(k),
        &GroundTruthChoice::Dataset,
        None,
    )
    .unwrap();
    // Natural order, and regardless of case.
    assert_eq!(names(&seq), ["f0.PNG", "f9.png", "f10.png", "F100.png"]);
    assert_eq!(run::check_images(&seq.frames).unwrap(), (8, 8));
    let d = dir.display();
    assert_eq!(
        seq.notes,
        [
            format!("{d}: 1 file(s) that are not .png/.jpg left out: notes.txt"),
            format!("{d}: 2 hidden file(s) left out (names starting with '.', such as macOS's AppleDouble '._' files): ._f9.png, .DS_Store"),
        ]
    );
    let e = run::load_sequence(
        &Source::Images(dir.clone()),
        None,
        &GroundTruthChoice::Dataset,
        None,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("--calib") && e.contains("--intrinsics"), "{e}");

    // --gt FILE: TUM stamps against frame indices; KITTI needs one pose per frame.
    let tum = s.path("gt.tum");
    std::fs::write(
        &tum,
        "0 0 0 0 0 0 0 1\n1 1 0 0 0 0 0 1\n2 2 0 0 0 0 0 1\n3.005 3 0 0 0 0 0 1\n",
    )
    .unwrap();
    let seq = run::load_sequence(
        &Source::Images(dir.clone()),
        Some(k),
        &GroundTruthChoice::File(tum.clone()),
        None,
    )
    .unwrap();
    assert_eq!(seq.gt.unwrap().poses[3].t.x, 3.0);
    std::fs::write(
        &tum,
        "0 0 0 0 0 0 0 1\n1 1 0 0 0 0 0 1\n2 2 0 0 0 0 0 1\n3.5 3 0 0 0 0 0 1\n",
    )
    .unwrap();
    let e = run::load_sequence(
        &Source::Images(dir.clone()),
        Some(k),
        &GroundTruthChoice::File(tum.clone()),
        None,
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("gt.tum") && e.contains("does not cover frame 3") && e.contains("F100.png"),
        "{e}"
    );
    let kitti = s.path("gt.kitti");
    std::fs::write(&kitti, "1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 1 0 1 0 0 0 0 1 0\n").unwrap();
    let e = run::load_sequence(
        &Source::Images(dir.clone()),
        Some(k),
        &GroundTruthChoice::File(kitti),
        None,
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("gt.kitti") && e.contains("2 poses for 4 images"),
        "{e}"
    );
    let e = run::load_sequence(
        &Source::Images(dir.clone()),
        Some(k),
        &GroundTruthChoice::Dataset,
        Some((3, Some(9))),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("--frames 3:9") && e.contains("0..4"), "{e}");

    // A frame of another size, a file that is not an image, a truncated PNG and JPEG.
    image::RgbImage::new(8, 6).save(dir.join("f9.png")).unwrap();
    let e = run::check_images(&seq_frames(&dir, k))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("f9.png")
            && e.contains("frame 1 is 8x6")
            && e.contains("f0.PNG")
            && e.contains("8x8"),
        "{e}"
    );
    std::fs::write(dir.join("f9.png"), b"definitely not a png").unwrap();
    let e = run::check_images(&seq_frames(&dir, k))
        .unwrap_err()
        .to_string();
    assert!(e.contains("f9.png") && e.contains("frame 1"), "{e}");
    let png = std::fs::read(dir.join("f10.png")).unwrap();
    std::fs::write(dir.join("cut.png"), &png[..png.len() / 2]).unwrap();
    let e = posefm::io::image::load_frame(&dir.join("cut.png"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("cut.png"), "{e}");
    let mut jpg = Vec::new();
    image::DynamicImage::ImageRgb8(image::RgbImage::from_fn(64, 48, |x, y| {
        image::Rgb([x as u8 * 4, y as u8 * 5, 90])
    }))
    .write_to(
        &mut std::io::Cursor::new(&mut jpg),
        image::ImageFormat::Jpeg,
    )
    .unwrap();
    std::fs::write(dir.join("ok.jpg"), &jpg).unwrap();
    assert_eq!(
        posefm::io::image::load_frame(&dir.join("ok.jpg"))
            .unwrap()
            .width,
        64
    );
    std::fs::write(dir.join("cut.jpg"), &jpg[..jpg.len() * 2 / 3]).unwrap();
    let e = posefm::io::image::load_frame(&dir.join("cut.jpg"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("cut.jpg") && e.contains("truncated"), "{e}");
}

fn seq_frames(dir: &Path, k: Intrinsics) -> Vec<Frame> {
    dataset::images(dir, k, None)
        .unwrap()
        .frames
        .into_iter()
        .filter(|f| {
            f.path
                .file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with('f')
        })
        .collect()
}

/// `posefm run --dataset euroc` scales sensor.yaml's camera to frames of half its resolution
/// and refuses frames of another aspect ratio (the fixture's 8x8), naming the file and sizes.
/// The weights do not exist: both are settled before they are read.
#[test]
fn euroc_resolution_reaches_the_run() {
    let s = Scratch::copy("euroc");
    let root = s.path("euroc/MH_01_easy");
    let run = || {
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_posefm"))
            .args([
                "run",
                "--weights",
                "/nonexistent/w.safetensors",
                "--dataset",
                "euroc",
            ])
            .arg(&root)
            .arg("--out")
            .arg(s.path("out"))
            .output()
            .unwrap();
        assert!(!o.status.success());
        String::from_utf8_lossy(&o.stderr).into_owned()
    };
    let stderr = run();
    assert!(
        stderr.contains(
            "sensor.yaml (resolution) states 752x480 but the frames are 8x8: another aspect ratio"
        ) && stderr.contains("give the camera of these frames with --calib or --intrinsics"),
        "{stderr}"
    );
    let data = root.join("mav0/cam0/data");
    for e in std::fs::read_dir(&data).unwrap() {
        image::RgbImage::new(376, 240)
            .save(e.unwrap().path())
            .unwrap();
    }
    let stderr = run();
    // (c + 1/2) / 2 - 1/2 for the centre.
    assert!(
        stderr.contains("sensor.yaml (resolution) states 752x480, the frames are 376x240: intrinsics scaled to fx=229.327 fy=228.648 cx=183.3575 cy=123.9375"),
        "{stderr}"
    );
    assert!(stderr.contains("/nonexistent/w.safetensors"), "{stderr}");
}
