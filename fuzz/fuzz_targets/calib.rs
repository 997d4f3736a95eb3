//! Calibration parsers: the one-line `fx fy cx cy [k1 k2 p1 p2 [k3]]` file, `--intrinsics`,
//! KITTI's P2 line, EuRoC's sensor.yaml, and `--calib` in every format (OpenCV YAML/XML, ROS
//! camera_info, Kalibr camchain through the YAML and XML readers). Whatever parses is a usable
//! camera.
#![no_main]
use libfuzzer_sys::fuzz_target;
use posefm::io::calib;
use posefm::Intrinsics;

fn usable(k: &Intrinsics) {
    assert!(k.fx > 0.0 && k.fy > 0.0, "{k:?}");
    assert!([k.fx, k.fy, k.cx, k.cy].iter().chain(k.distortion.coefficients()).all(|v| v.is_finite()), "{k:?}");
}

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    let parsed = [calib::parse_calib(&text, "c.txt"), calib::parse_intrinsics_arg(&text), calib::parse_kitti_p2(&text, "calib.txt")];
    for k in parsed.into_iter().flatten() {
        usable(&k);
    }
    for camera in [None, Some("cam1")] {
        if let Ok(c) = calib::parse_camera_file(&text, "c.yaml", camera) {
            usable(&c.intrinsics);
            assert!(c.size.is_none_or(|s| s.width > 0 && s.height > 0));
        }
    }
    if let Ok(c) = calib::parse_euroc_sensor(&text, "sensor.yaml") {
        usable(&c.intrinsics);
        assert!(c.t_bs.r.is_finite() && c.t_bs.t.is_finite());
    }
});
