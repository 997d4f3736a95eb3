//! The dataset loaders' text parsers: KITTI times.txt, TUM-RGBD rgb.txt, TartanAir
//! pose_left.txt, EuRoC's image list and ground-truth CSV, and the association of frames to
//! ground-truth poses by timestamp. The input is split at the first NUL byte: image list before,
//! ground truth after.
#![no_main]
use std::path::{Path, PathBuf};

use libfuzzer_sys::fuzz_target;
use posefm::geometry::Pose;
use posefm::io::association::associate_frames;
use posefm::io::dataset;
use posefm::io::sequence::Frame;
use posefm::io::trajectory;

fuzz_target!(|data: &[u8]| {
    let split = data.iter().position(|b| *b == 0).unwrap_or(data.len());
    let (list, gt) = (String::from_utf8_lossy(&data[..split]), String::from_utf8_lossy(data.get(split + 1..).unwrap_or(&[])));
    let _ = dataset::parse_kitti_times(&list, "times.txt");
    let tum = dataset::parse_tum_list(&list, "rgb.txt");
    let euroc = dataset::parse_euroc_list(&list, "data.csv");
    for entries in [tum, euroc].into_iter().flatten() {
        assert!(entries.iter().all(|(_, t, _)| t.is_finite()));
        let frames: Vec<Frame> = entries.iter().enumerate().map(|(index, (_, t, f))| Frame { index, path: PathBuf::from(f), timestamp: Some(*t), message: None, video: None }).collect();
        let mut tracks: Vec<(Vec<f64>, Vec<Pose>)> = Vec::new();
        if let Ok(t) = trajectory::parse_tum(&gt, "groundtruth.txt") {
            tracks.push((t.stamps.unwrap_or_default(), t.poses));
        }
        if let Ok(t) = dataset::parse_euroc_groundtruth(&gt, "data.csv", &Pose::IDENTITY) {
            tracks.push(t);
        }
        for (stamps, poses) in tracks {
            assert_eq!(stamps.len(), poses.len());
            if let Ok(assoc) = associate_frames(&frames, &stamps, &poses, Path::new("gt")) {
                assert_eq!(assoc.len(), frames.len());
            }
            // Frames without timestamps use their index (here as if the list began at frame 3).
            let plain: Vec<Frame> = frames.iter().map(|f| Frame { timestamp: None, index: f.index + 3, ..f.clone() }).collect();
            let _ = associate_frames(&plain, &stamps, &poses, Path::new("gt"));
        }
    }
    if let Ok(poses) = dataset::parse_tartanair_poses(&gt, "pose_left.txt") {
        assert!(poses.iter().all(|p| p.r.is_finite() && p.t.is_finite()));
    }
});
