//! `posefm run --video`: video files through FFmpeg. The videos are made here by FFmpeg itself
//! (its test pattern, H.264 with B-frames, a variable frame rate, a display rotation); where
//! FFmpeg is missing the tests say so and pass, except under CI, which installs it.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::{csv_without as without, fails_with, posefm, read, s};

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

/// Synthetic PoseFM weights in `d`, written by `posefm synth-weights`.
fn synth_weights(d: &Path) -> PathBuf {
    let w = d.join("w.safetensors");
    assert!(posefm(&["synth-weights", "-q", "-o", s(&w)])
        .status
        .success());
    w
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
    (v, synth_weights(d))
}

fn run(w: &Path, source: &[&str], out: &Path, extra: &[&str]) {
    let mut args = vec!["run", "-q", "-w", s(w), "-o", s(out)];
    args.extend(source);
    args.extend(["--intrinsics", "300,300,160,120"]);
    args.extend(extra);
    let o = posefm(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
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
/// Every bad video is one line of error that names it, exit 1, and never a hang: a row per
/// case. Errors found before the GPU starts leave no output folder; a decoder that stops
/// mid-file names the frame and its time and keeps the finished pair's files.
#[test]
fn every_bad_video_is_one_error_that_names_it() {
    if !have_ffmpeg() {
        return;
    }
    let d = dir("errors");
    let (v, w) = video(&d);
    let text = d.join("notes.txt");
    std::fs::write(&text, "not a video\n").unwrap();
    let missing = d.join("no.mp4");
    // A codec this FFmpeg has no decoder for: an MJPEG AVI whose FourCC names none.
    let mjpeg = d.join("mjpeg.avi");
    ffmpeg(&[
        "-f",
        "lavfi",
        "-i",
        "testsrc2=size=320x240:rate=10",
        "-frames:v",
        "3",
        "-c:v",
        "mjpeg",
        s(&mjpeg),
    ]);
    let unknown = d.join("unknown.avi");
    let mut bytes = std::fs::read(&mjpeg).unwrap();
    for i in 0..bytes.len() - 3 {
        if &bytes[i..i + 4] == b"MJPG" {
            bytes[i..i + 4].copy_from_slice(b"ZQ9X");
        }
    }
    std::fs::write(&unknown, bytes).unwrap();
    // Two streams of different sizes, one after the other in one MPEG-TS file.
    let segment = |size: &str, name: &str| {
        let path = d.join(name);
        ffmpeg(&[
            "-f",
            "lavfi",
            "-i",
            &format!("testsrc2=size={size}:rate=10"),
            "-frames:v",
            "3",
            "-c:v",
            "libx264",
            "-pix_fmt",
            "yuv420p",
            s(&path),
        ]);
        std::fs::read(&path).unwrap()
    };
    let spliced = d.join("spliced.ts");
    let parts = [segment("320x240", "a.ts"), segment("160x120", "b.ts")];
    std::fs::write(&spliced, parts.concat()).unwrap();
    // An ffmpeg whose output ends after two 320x240 RGBA frames, as a decoder that dies
    // mid-file would (ffprobe, on PATH, still counts five).
    let stops = d.join("stops");
    std::fs::create_dir_all(&stops).unwrap();
    let fake = stops.join("ffmpeg");
    std::fs::write(&fake, "#!/bin/sh\nffmpeg \"$@\" | head -c 614400\n").unwrap();
    let mut permissions = std::fs::metadata(&fake).unwrap().permissions();
    std::os::unix::fs::PermissionsExt::set_mode(&mut permissions, 0o755);
    std::fs::set_permissions(&fake, permissions).unwrap();
    // A port on 127.0.0.1 that nothing sends to.
    let silent = {
        let socket = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        format!("udp://127.0.0.1:{}", socket.local_addr().unwrap().port())
    };
    let camera = ["--intrinsics", "300,300,160,120"];
    let small = ["--samples", "2", "--steps", "2"];
    // (what, --video, flags, the error's words, pairs whose files are kept)
    type Row<'a> = (&'a str, &'a str, Vec<&'a str>, Vec<&'a str>, Option<usize>);
    let rows: [Row; 8] = [
        (
            "no camera",
            s(&v),
            vec![],
            vec!["--video needs the camera", "--calib", "--intrinsics"],
            None,
        ),
        (
            "FFmpeg missing",
            s(&v),
            [&camera[..], &["--ffmpeg", "/nowhere/ffmpeg"]].concat(),
            vec!["/nowhere/ffmpeg", "apt-get install ffmpeg", "--ffmpeg"],
            None,
        ),
        (
            "not a video",
            s(&text),
            camera.to_vec(),
            vec![s(&text), "cannot read it as a video"],
            None,
        ),
        (
            "no such file",
            s(&missing),
            camera.to_vec(),
            vec!["--video", s(&missing), "no such file"],
            None,
        ),
        (
            "a codec FFmpeg lacks",
            s(&unknown),
            camera.to_vec(),
            vec![s(&unknown), "tag ZQ9X", "is not one this FFmpeg decodes"],
            None,
        ),
        (
            "a frame size change mid-stream",
            s(&spliced),
            camera.to_vec(),
            vec![
                s(&spliced),
                "is 160x120, but the stream is 320x240",
                "changes mid-stream",
                "scale=320:240",
            ],
            None,
        ),
        (
            "a decoder that stops mid-file",
            s(&v),
            [&camera[..], &small, &["--ffmpeg", s(&fake)]].concat(),
            vec![
                s(&v),
                "frame 2: ffmpeg gave no more frames at t = 0.2 s",
                "ffprobe counted 5",
                "1 pair",
                "were written to",
            ],
            Some(1),
        ),
        (
            "a stream that sends nothing",
            &silent,
            [&camera[..], &["--stream-timeout", "1"]].concat(),
            vec![&silent, "no video arrived within 1 s", "--stream-timeout"],
            None,
        ),
    ];
    for (i, (what, video, flags, words, kept)) in rows.into_iter().enumerate() {
        let out = d.join(format!("out{i}"));
        let args = ["run", "-q", "-w", s(&w), "-o", s(&out), "--video", video];
        let o = posefm(&[&args[..], &flags].concat());
        println!("{what}: {}", String::from_utf8_lossy(&o.stderr).trim());
        fails_with(&o, 1, &words);
        match kept {
            None => assert!(!out.exists(), "{what}: no output folder after the error"),
            Some(pairs) => assert_eq!(
                read(&out.join("motions.csv")).lines().count() - 1,
                pairs,
                "{what}: the finished pairs' motions"
            ),
        }
    }
}

/// Five textured 320x240 PNG frames that move a little from one to the next.
fn png_frames(d: &Path) -> PathBuf {
    let png = d.join("png");
    common::write_frames(&png, 5, 320, 240);
    png
}

/// The frames of a flow/ folder of `run --save-flow`.
fn flows(out: &Path) -> Vec<posefm::io::flo::FlowField> {
    (0..4)
        .map(|i| {
            let path = out.join(format!("flow/{i:06}.flo"));
            posefm::io::flo::FlowField::from_flo(&std::fs::read(&path).unwrap(), &path).unwrap()
        })
        .collect()
}

/// A lossless video (FFV1 in Matroska, RGB) of PNG frames gives their motions, samples and
/// covariances bit for bit; an H.264 mp4 of them (yuv420p, CRF 18, as a phone or a screen
/// recorder would make it) runs too, and its flow stays within H264_FLOW_PX of the lossless one.
#[test]
fn a_lossless_video_is_its_frames_and_h264_moves_the_flow_little() {
    if !have_ffmpeg() {
        return;
    }
    let d = dir("lossless");
    let png = png_frames(&d);
    let w = synth_weights(&d);
    let pattern = png.join("frame%d.png");
    let (lossless, h264) = (d.join("frames.mkv"), d.join("frames.mp4"));
    ffmpeg(&[
        "-framerate",
        "10",
        "-i",
        s(&pattern),
        "-c:v",
        "ffv1",
        "-pix_fmt",
        "bgr0",
        s(&lossless),
    ]);
    ffmpeg(&[
        "-framerate",
        "10",
        "-i",
        s(&pattern),
        "-c:v",
        "libx264",
        "-crf",
        "18",
        "-pix_fmt",
        "yuv420p",
        s(&h264),
    ]);
    let out = |name: &str| d.join(name);
    run(&w, &["--images", s(&png)], &out("images"), &["--save-flow"]);
    run(
        &w,
        &["--video", s(&lossless)],
        &out("lossless"),
        &["--save-flow"],
    );
    run(&w, &["--video", s(&h264)], &out("h264"), &["--save-flow"]);
    for file in ["motions.csv", "samples.csv", "covariances.csv"] {
        assert_eq!(
            without(&read(&out("lossless").join(file)), &["t0", "t1"]),
            without(&read(&out("images").join(file)), &["t0", "t1"]),
            "{file}"
        );
    }
    let (exact, lossy) = (flows(&out("lossless")), flows(&out("h264")));
    let (mut max, mut sum, mut n) = (0f32, 0f64, 0usize);
    for (a, b) in exact.iter().zip(&lossy) {
        for (x, y) in a.data.iter().zip(&b.data) {
            max = max.max((x - y).abs());
            sum += (x - y).abs() as f64;
            n += 1;
        }
    }
    let mean = sum / n as f64;
    println!(
        "H.264 (CRF 18) against lossless: flow max {max:.4} px, mean {mean:.5} px over 4 pairs"
    );
    assert!(
        max < H264_FLOW_PX && mean < H264_FLOW_MEAN_PX,
        "{max} px, mean {mean} px"
    );
}

/// How far H.264 at CRF 18 may move the flow (pixels of the 448x640 crop): about twice what it
/// measured on these synthetic frames and weights (max 0.83 px, mean 0.142 px; Debian 12's
/// FFmpeg 5.1 and x264).
const H264_FLOW_PX: f32 = 2.0;
const H264_FLOW_MEAN_PX: f64 = 0.3;

/// A video cut off in the middle runs the frames before the cut and says so.
#[test]
fn a_video_cut_short_runs_the_frames_it_holds() {
    if !have_ffmpeg() {
        return;
    }
    let d = dir("damaged");
    let png = png_frames(&d);
    let w = synth_weights(&d);
    let whole = d.join("whole.avi");
    // MJPEG in AVI: every frame stands alone, so a file cut short still decodes to its cut.
    ffmpeg(&[
        "-framerate",
        "10",
        "-i",
        s(&png.join("frame%d.png")),
        "-c:v",
        "mjpeg",
        "-q:v",
        "3",
        s(&whole),
    ]);
    let bytes = std::fs::read(&whole).unwrap();
    let cut = d.join("cut.avi");
    std::fs::write(&cut, &bytes[..bytes.len() * 55 / 100]).unwrap();
    let out = d.join("out");
    let camera = [
        "--intrinsics",
        "300,300,160,120",
        "--samples",
        "2",
        "--steps",
        "2",
    ];
    let args = ["run", "-w", s(&w), "-o", s(&out), "--video", s(&cut)];
    let o = posefm(&[&args[..], &camera].concat());
    let err = String::from_utf8_lossy(&o.stderr);
    println!("{err}");
    assert!(o.status.success(), "{err}");
    let pairs = read(&out.join("motions.csv")).lines().count() - 1;
    assert!(
        (1..4).contains(&pairs),
        "{pairs} pairs of the 4 before the cut"
    );
    assert!(err.contains("ffprobe read past damage"), "{err}");
}

/// A live MPEG-TS stream that ffmpeg sends to 127.0.0.1 in real time (`-re`, 10 frames a second
/// for 8 s, starting 1.5 s after posefm), faster than lavapipe takes it: frames are dropped and counted in metrics.json, the
/// processed frames come in order, and the run ends cleanly when the stream stops sending
/// (`--stream-timeout`), with the files of every pair. Loopback only; both processes are this
/// test's, waited for with a deadline and killed by it if they overrun.
#[test]
fn a_live_stream_drops_what_the_gpu_cannot_take() {
    if !have_ffmpeg() {
        return;
    }
    use std::time::{Duration, Instant};
    let d = dir("live");
    let w = synth_weights(&d);
    let port = std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let url = format!("udp://127.0.0.1:{port}");
    let out = d.join("out");
    let bin = env!("CARGO_BIN_EXE_posefm");
    let mut run = Command::new(bin)
        .args(["run", "-w", s(&w), "-o", s(&out), "--video", &url])
        .args([
            "--intrinsics",
            "300,300,160,120",
            "--samples",
            "2",
            "--steps",
            "2",
        ])
        .args(["--stream-timeout", "6"])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // The receiver joins a stream in progress, as a camera's viewer does: every keyframe (one a
    // second) carries the codec's headers.
    std::thread::sleep(Duration::from_millis(1500));
    let mut send = Command::new("ffmpeg")
        .args([
            "-v",
            "error",
            "-re",
            "-f",
            "lavfi",
            "-i",
            "testsrc2=size=320x240:rate=10",
            "-t",
            "8",
        ])
        .args([
            "-c:v",
            "libx264",
            "-g",
            "10",
            "-x264-params",
            "repeat-headers=1",
        ])
        .args(["-pix_fmt", "yuv420p", "-f", "mpegts"])
        .arg(format!("{url}?pkt_size=1316"))
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(120);
    let wait = |child: &mut std::process::Child, what: &str| loop {
        if let Some(status) = child.try_wait().unwrap() {
            return status;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            panic!("{what} did not end within 120 s");
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    assert!(wait(&mut send, "the sender").success());
    let status = wait(&mut run, "posefm run");
    let mut err = String::new();
    std::io::Read::read_to_string(run.stderr.as_mut().unwrap(), &mut err).unwrap();
    println!("{err}");
    assert!(status.success(), "{err}");
    let metrics: serde_json::Value =
        serde_json::from_str(&read(&out.join("metrics.json"))).unwrap();
    let live = &metrics["live"];
    let (received, processed, dropped) = (
        live["frames_received"].as_u64().unwrap(),
        live["frames_processed"].as_u64().unwrap(),
        live["frames_dropped"].as_u64().unwrap(),
    );
    assert!(processed >= 2 && dropped > 0, "{live}");
    assert!(received >= processed + dropped, "{live}");
    assert!(
        live["ended"].as_str().unwrap().contains("--stream-timeout"),
        "{live}"
    );
    assert!(
        err.contains(&format!("dropped {dropped} of {received} frames")),
        "{err}"
    );
    // The processed frames in the source's order, and each pair between two of them.
    let frames = without(
        &read(&out.join("frames.csv")),
        &["file", "topic", "message"],
    );
    assert_eq!(frames.len() as u64, processed);
    let index: Vec<u64> = frames.iter().map(|r| r[0].parse().unwrap()).collect();
    let time: Vec<f64> = frames.iter().map(|r| r[1].parse().unwrap()).collect();
    assert!(index.windows(2).all(|p| p[0] < p[1]), "{index:?}");
    assert!(time.windows(2).all(|p| p[0] < p[1]), "{time:?}");
    let pairs = read(&out.join("motions.csv")).lines().count() - 1;
    assert_eq!(pairs as u64, processed - 1);
    println!("live: {received} frames received, {processed} processed, {dropped} dropped");
}
