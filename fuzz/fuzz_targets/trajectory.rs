//! TUM and KITTI trajectory readers (`posefm eval`, `--gt`), and samples.csv (recomputing the
//! outputs). KITTI files written from what was read read back to the same poses exactly.
#![no_main]
use libfuzzer_sys::fuzz_target;
use posefm::io::trajectory::{self, TrajFormat};

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    let detected = trajectory::detect_format(&text);
    if let Ok(t) = trajectory::parse_kitti(&text, "k.txt") {
        assert_eq!(detected, Some(TrajFormat::Kitti));
        assert!(t.poses.iter().all(|p| p.r.is_finite() && p.t.is_finite()));
        let back = trajectory::parse_kitti(&trajectory::kitti_string(&t.poses), "back").expect("written KITTI reads back");
        assert_eq!(back.poses, t.poses);
    }
    if let Ok(t) = trajectory::parse_tum(&text, "t.txt") {
        assert_eq!(detected, Some(TrajFormat::Tum));
        let stamps = t.stamps.as_deref().expect("TUM has timestamps");
        assert_eq!(stamps.len(), t.poses.len());
        assert!(t.poses.iter().all(|p| p.r.is_finite() && p.t.is_finite()));
        let back = trajectory::parse_tum(&trajectory::tum_string(stamps, &t.poses), "back").expect("written TUM reads back");
        assert_eq!(back.stamps, t.stamps);
    }
    if let Ok(motions) = posefm::io::outputs::parse_samples_csv(&text, "samples.csv") {
        assert!(motions.iter().all(|m| !m.samples.is_empty()));
    }
});
