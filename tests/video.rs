//! `posefm run --video`: video files through FFmpeg. The videos are made here by FFmpeg itself
//! (its test pattern, H.264 with B-frames, a variable frame rate, a display rotation); where
//! FFmpeg is missing the tests say so and pass, except under CI, which installs it.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::{fails_with, posefm, read, s};

fn have_ffmpeg() -> bool {
    let found = Command::new("ffmpeg").arg("-version").output().is_ok();
    assert!(
        found || std::env::var_os("CI").is_none(),
        "ffmpeg is missing: apt-get install ffmpeg"
    );
    if !found {
        eprintln!("ffmpeg is missing (apt-get install ffmpeg): nothing run");
    }
    found
}

fn ffmpeg(args: &[&str]) {
    let o = Command::new("ffmpeg")
        .args(["-v", "error", "-y"])
        .args(args)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "ffmpeg {args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// A folder of its own under the build folder.
fn dir(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join("video")
        .join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Five 320x240 frames of FFmpeg's test pattern as H.264 with B-frames, shown at 0, 0.1, 0.2,
/// 0.35 and 0.45 s (a variable frame rate), and synthetic weights.
fn video(d: &Path) -> (PathBuf, PathBuf) {
    let v = d.join("v.mkv");
    ffmpeg(&[
        "-f",
        "lavfi",
        "-i",
        "testsrc2=size=320x240:rate=10",
        "-frames:v",
        "5",
        "-vf",
        "settb=1/1000,setpts='N*100+gte(N\\,3)*50'",
        "-fps_mode",
        "passthrough",
        "-enc_time_base",
        "1/1000",
        "-c:v",
        "libx264",
        "-bf",
        "2",
        "-g",
        "4",
        "-pix_fmt",
        "yuv420p",
        s(&v),
    ]);
    let w = d.join("w.safetensors");
    let o = posefm(&["synth-weights", "-q", "-o", s(&w)]);
    assert!(o.status.success());
    (v, w)
}

fn run(w: &Path, source: &[&str], out: &Path, extra: &[&str]) {
    let mut args = vec!["run", "-q", "-w", s(w), "-o", s(out)];
    args.extend(source);
    args.extend(["--intrinsics", "300,300,160,120"]);
    args.extend(extra);
    let o = posefm(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

/// A CSV without the columns named `drop`.
fn without(text: &str, drop: &[&str]) -> Vec<Vec<String>> {
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let keep: Vec<usize> = (0..header.len())
        .filter(|&i| !drop.contains(&header[i]))
        .collect();
    lines
        .map(|l| {
            let cells: Vec<&str> = l.split(',').collect();
            keep.iter().map(|&i| cells[i].to_string()).collect()
        })
        .collect()
}

/// The video's frames give the motions and samples of the same frames as PNG files, bit for
/// bit; its presentation timestamps (variable frame rate, B-frames reordered) reach
/// frames.csv, trajectory.tum and motions.csv; `--frames` counts the video's frames.
#[test]
fn a_video_gives_the_motions_of_its_frames_with_their_timestamps() {
    if !have_ffmpeg() {
        return;
    }
    let d = dir("frames");
    let (v, w) = video(&d);
    let png = d.join("png");
    std::fs::create_dir_all(&png).unwrap();
    ffmpeg(&[
        "-i",
        s(&v),
        "-fps_mode",
        "passthrough",
        s(&png.join("%03d.png")),
    ]);
    let (from_video, from_images) = (d.join("out_video"), d.join("out_images"));
    run(&w, &["--video", s(&v)], &from_video, &[]);
    run(&w, &["--images", s(&png)], &from_images, &[]);
    for file in ["motions.csv", "samples.csv"] {
        assert_eq!(
            without(&read(&from_video.join(file)), &["t0", "t1"]),
            without(&read(&from_images.join(file)), &["t0", "t1"]),
            "{file}"
        );
    }
    let frames = read(&from_video.join("frames.csv"));
    let stamps: Vec<String> = frames
        .lines()
        .skip(1)
        .map(|l| l.split(',').take(3).collect::<Vec<_>>().join(","))
        .collect();
    let file = s(&v);
    assert_eq!(
        stamps,
        ["0,0", "1,0.1", "2,0.2", "3,0.35", "4,0.45"].map(|f| format!("{f},{file}")),
        "{frames}"
    );
    let tum: Vec<String> = read(&from_video.join("trajectory.tum"))
        .lines()
        .map(|l| l.split(' ').next().unwrap().to_string())
        .collect();
    assert_eq!(tum, ["0", "0.1", "0.2", "0.35", "0.45"]);
    let part = d.join("out_part");
    run(&w, &["--video", s(&v)], &part, &["--frames", "2:5"]);
    let motions = without(&read(&part.join("motions.csv")), &[]);
    assert_eq!(motions.len(), 2);
    assert_eq!((&motions[0][1][..], &motions[0][2][..]), ("0.2", "0.35"));
    let frames = without(
        &read(&part.join("frames.csv")),
        &["file", "topic", "message"],
    );
    assert_eq!(
        frames,
        [["2", "0.2"], ["3", "0.35"], ["4", "0.45"]].map(|r| r.map(String::from))
    );
}

/// A phone video's display rotation is applied as players apply it (a quarter turn: 240x320
/// frames from 320x240 coded ones), and --coded-orientation keeps the frames as coded; the run
/// says which it did.
#[test]
fn the_display_rotation_is_applied_unless_the_coded_orientation_is_asked_for() {
    if !have_ffmpeg() {
        return;
    }
    let d = dir("rotation");
    let (v, w) = video(&d);
    let r = d.join("r.mp4");
    ffmpeg(&[
        "-i",
        s(&v),
        "-c",
        "copy",
        "-metadata:s:v:0",
        "rotate=90",
        s(&r),
    ]);
    let ffmpeg = posefm::io::video::Ffmpeg::locate(None).unwrap();
    let shown = posefm::io::video::Video::probe(&ffmpeg, &r, false).unwrap();
    let coded = posefm::io::video::Video::probe(&ffmpeg, &r, true).unwrap();
    assert_eq!((shown.width, shown.height, shown.rotation), (240, 320, 90));
    assert_eq!((coded.width, coded.height), (320, 240));
    let first = |video| {
        let mut frames = posefm::io::video::VideoFrames::open(std::sync::Arc::new(video)).unwrap();
        frames.frame(0).unwrap()
    };
    let (a, b) = (first(shown), first(coded));
    // Rotated a quarter turn counter-clockwise, as the display matrix of rotation 90 says:
    // the coded frame's top-right pixel is the shown frame's top-left.
    let px = |img: &posefm::io::image::Image, x: u32, y: u32| {
        let i = 4 * (y * img.width + x) as usize;
        img.rgba[i..i + 4].to_vec()
    };
    for (x, y) in [(0, 0), (10, 30), (239, 319), (100, 7)] {
        assert_eq!(px(&a, x, y), px(&b, b.width - 1 - y, x), "shown ({x}, {y})");
    }
    let out = d.join("out");
    let o = posefm(&[
        "run",
        "-w",
        s(&w),
        "-o",
        s(&out),
        "--video",
        s(&r),
        "--intrinsics",
        "300,300,120,160",
        "--frames",
        "0:2",
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("rotated by 90 degrees"), "{err}");
}

/// A video without a camera, without FFmpeg or that is not a video: one error line that says
/// what to give, and no output folder.
#[test]
fn video_errors_name_the_flag_and_the_fix() {
    if !have_ffmpeg() {
        return;
    }
    let d = dir("errors");
    let (v, w) = video(&d);
    let out = d.join("out");
    let o = posefm(&["run", "-w", s(&w), "-o", s(&out), "--video", s(&v)]);
    fails_with(
        &o,
        1,
        &["--video needs the camera", "--calib", "--intrinsics"],
    );
    // `run --video VIDEO` with a camera, and `extra`.
    let with_camera = |video: &Path, extra: &[&str]| {
        let camera = ["--intrinsics", "300,300,160,120"];
        let args = ["run", "-w", s(&w), "-o", s(&out), "--video", s(video)];
        posefm(&[&args[..], &camera, extra].concat())
    };
    let o = with_camera(&v, &["--ffmpeg", "/nowhere/ffmpeg"]);
    fails_with(
        &o,
        1,
        &["/nowhere/ffmpeg", "apt-get install ffmpeg", "--ffmpeg"],
    );
    let text = d.join("notes.txt");
    std::fs::write(&text, "not a video\n").unwrap();
    fails_with(
        &with_camera(&text, &[]),
        1,
        &[s(&text), "cannot read it as a video"],
    );
    let missing = d.join("no.mp4");
    fails_with(&with_camera(&missing, &[]), 1, &["--video", "no such file"]);
    assert!(!out.exists(), "no output folder after an error");
}
