//! Output safety of `posefm run` on the GPU: a run that stops on a bad frame, or on an
//! interrupt, writes complete output files for every frame finished so far and exits with an
//! error (1, or 130 after SIGINT); `--skip-bad-frames` goes on past unreadable images and lists
//! each in skipped.csv. The files are checked against the library's `Results` recomputed from
//! samples.csv, and no temporary file is left behind.

mod common;
use common::{read, s};

use common::{write_frames, TempDir};

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use posefm::io::outputs::{self, FrameRecord};
use posefm::io::trajectory;
use posefm::run::Results;
use posefm::synth;
use posefm::ModelKind;

/// Cuts a PNG in half: the header (and size) still reads, the pixels do not decode.
fn truncate(p: &Path) {
    let b = std::fs::read(p).unwrap();
    std::fs::write(p, &b[..b.len() / 2]).unwrap();
}

fn weights(dir: &Path) -> PathBuf {
    let w = dir.join("w.safetensors");
    synth::synth_weights(ModelKind::PoseFm, 7).save(&w).unwrap();
    w
}

/// The common options: cheap sampling (m = 2, num_t = 2), flow saved per pair.
fn args<'a>(w: &'a Path, images: &'a Path, out: &'a Path) -> Vec<&'a str> {
    vec![
        "run",
        "--weights",
        s(w),
        "--images",
        s(images),
        "--intrinsics",
        "200,210,80,60",
        "--out",
        s(out),
        "--samples",
        "2",
        "--steps",
        "2",
        "--seed",
        "5",
        "--save-flow",
    ]
}

/// The outputs in `out` are complete for `frames` (indices, the timestamps of an image folder)
/// and agree with the library's results recomputed from samples.csv; no temporary file is left.
fn check_outputs(out: &Path, frames: &[usize]) {
    let motions =
        outputs::parse_samples_csv(&read(&out.join("samples.csv")), "samples.csv").unwrap();
    assert_eq!(
        motions.len(),
        frames.len() - 1,
        "one motion per pair of frames done"
    );
    assert!(motions
        .iter()
        .all(|m| m.samples.len() == 2 && m.mean.iter().all(|v| v.is_finite())));
    let stamps: Vec<f64> = frames.iter().map(|&i| i as f64).collect();
    // motions.csv and samples.csv name the frames by index (frames.csv has their files).
    let records = frames
        .iter()
        .map(|&index| FrameRecord {
            index,
            path: PathBuf::new(),
            message: None,
        })
        .collect();
    let results = Results::from_parts("images".into(), stamps.clone(), motions, None)
        .unwrap()
        .with_frames(records)
        .unwrap();
    let listed: Vec<usize> = read(&out.join("frames.csv"))
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect();
    assert_eq!(listed, frames, "frames.csv lists the frames done");
    assert_eq!(read(&out.join("samples.csv")), results.samples_csv());
    assert_eq!(read(&out.join("motions.csv")), results.motions_csv());
    assert_eq!(read(&out.join("trajectory.tum")), results.trajectory_tum());
    assert_eq!(
        read(&out.join("trajectory.kitti")),
        results.trajectory_kitti()
    );
    assert_eq!(
        std::fs::read(out.join("trajectory.png")).unwrap(),
        results.plot_png().unwrap()
    );
    assert_eq!(
        read(&out.join("covariances.csv")),
        results.covariances_csv()
    );
    let trajectory_cov = read(&out.join("trajectory_cov.csv"));
    assert_eq!(trajectory_cov, results.trajectory_cov_csv());
    // Rows name their frames as frames.csv does (frames left out leave gaps).
    let cov_frames: Vec<usize> = (trajectory_cov.lines().skip(1))
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect();
    assert_eq!(cov_frames, frames);
    assert_eq!(read(&out.join("posegraph.g2o")), results.posegraph_g2o());
    assert_eq!(
        trajectory::read(&out.join("trajectory.tum"), None)
            .unwrap()
            .stamps
            .unwrap(),
        stamps
    );
    for p in 0..frames.len() - 1 {
        let flo = std::fs::read(out.join(format!("flow/{p:06}.flo"))).unwrap();
        assert_eq!(flo.len(), 12 + 8 * 112 * 160, "flow of pair {p}");
    }
    assert!(!out
        .join(format!("flow/{:06}.flo", frames.len() - 1))
        .exists());
    for no_gt in ["metrics.json", "groundtruth.tum", "groundtruth.kitti"] {
        assert!(!out.join(no_gt).exists(), "{no_gt} without ground truth");
    }
    for dir in [out.to_path_buf(), out.join("flow")] {
        for e in std::fs::read_dir(&dir).unwrap() {
            let name = e.unwrap().file_name().to_string_lossy().into_owned();
            assert!(
                !name.starts_with('.'),
                "temporary file left in {}: {name}",
                dir.display()
            );
        }
    }
}

/// Starts `posefm ARGS` (with --save-flow into `out`) and returns once pair 1's flow is
/// written: the run is then in the middle of its stream.
fn start_until_pair_1(args: &[&str], out: &Path, t: Instant) -> Child {
    let mut child = Command::new(env!("CARGO_BIN_EXE_posefm"))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let second_pair = out.join("flow/000001.flo");
    while !second_pair.exists() {
        assert!(
            child.try_wait().unwrap().is_none(),
            "posefm ended before pair 1: {}",
            stderr_of(&child.wait_with_output().unwrap())
        );
        assert!(
            t.elapsed() < Duration::from_secs(600),
            "no second pair after 10 minutes"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    child
}

/// The stderr of a run of [`args`] without the note saying which camera was read, which each
/// of them prints once (these tests are about the lines around it).
fn stderr_of(o: &Output) -> String {
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(
        !err.contains("panicked") && o.status.code() != Some(101),
        "a panic: {err}"
    );
    let camera = "note: --intrinsics: fx=200 fy=210 cx=80 cy=60\n";
    assert_eq!(err.matches(camera).count(), 1, "{err}");
    err.replacen(camera, "", 1)
}

/// A frame whose header reads but whose pixels do not (a PNG cut in half) stops the run at that
/// frame; the outputs of the frames before it are written, the exit code is 1.
#[test]
fn run_stopping_on_a_bad_frame_writes_the_frames_done() {
    let tmp = TempDir::new("partial", "stop");
    let images = tmp.0.join("images");
    let f = write_frames(&images, 4, 160, 120);
    truncate(&f[2]);
    let w = weights(&tmp.0);
    let out = tmp.0.join("out");
    // Files of an earlier, longer run: replaced or removed, never left to contradict this one.
    std::fs::create_dir_all(out.join("flow")).unwrap();
    for stale in [
        "metrics.json",
        "groundtruth.tum",
        "skipped.csv",
        "flow/000001.flo",
        "flow/000002.flo",
        "trajectory.tum",
    ] {
        std::fs::write(out.join(stale), "stale").unwrap();
    }
    let t = Instant::now();
    let o = Command::new(env!("CARGO_BIN_EXE_posefm"))
        .args(args(&w, &images, &out))
        .output()
        .unwrap();
    let err = stderr_of(&o);
    println!("{:.1} s: {err}", t.elapsed().as_secs_f64());
    assert_eq!(o.status.code(), Some(1), "{err}");
    let line = err.trim_end();
    assert_eq!(err.lines().count(), 1, "{err}");
    let prefix = format!("error: {}: frame 2: cannot decode image: ", s(&f[2]));
    let suffix = format!(
        "; the outputs of the 2 frames finished (1 pair, frames 0 to 1) were written to {}",
        s(&out)
    );
    assert!(
        line.starts_with(&prefix) && line.ends_with(&suffix),
        "{line}"
    );
    check_outputs(&out, &[0, 1]);
    assert!(!out.join("skipped.csv").exists() && !out.join("flow/000002.flo").exists());
}

/// `--skip-bad-frames` leaves out a frame that does not decode (found while streaming) and one
/// whose header does not read (found before the GPU starts), lists both in skipped.csv and goes
/// on from the last good frame; SIGINT then stops the run after the frame in progress, with the
/// outputs of every frame finished and exit code 130.
#[cfg(unix)]
#[test]
fn skip_bad_frames_then_interrupt() {
    let tmp = TempDir::new("partial", "skip");
    let images = tmp.0.join("images");
    let f = write_frames(&images, 8, 160, 120);
    truncate(&f[2]);
    std::fs::write(&f[4], b"not an image at all").unwrap();
    let w = weights(&tmp.0);
    let out = tmp.0.join("out");
    let t = Instant::now();
    let mut a = args(&w, &images, &out);
    a.push("--skip-bad-frames");
    // Pair 1 is frames 1 -> 3 (frame 2 skipped): once its flow is written, interrupt.
    let child = start_until_pair_1(&a, &out, t);
    let sent = t.elapsed().as_secs_f64();
    let kill = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(kill.success());
    let o = child.wait_with_output().unwrap();
    let err = stderr_of(&o);
    println!(
        "SIGINT at {sent:.1} s, exit at {:.1} s:\n{err}",
        t.elapsed().as_secs_f64()
    );
    assert_eq!(o.status.code(), Some(130), "{err}");
    let lines: Vec<&str> = err.lines().filter(|l| !l.is_empty()).collect();
    let skip4 = format!("note: skipped {}: frame 4: cannot read the image header: Format error decoding Png: Invalid PNG signature.", s(&f[4]));
    assert_eq!(lines[0], skip4);
    assert!(
        lines[1].starts_with(&format!(
            "note: skipped {}: frame 2: cannot decode image: ",
            s(&f[2])
        )),
        "{}",
        lines[1]
    );
    assert!(
        lines[2].starts_with("note: interrupted: finishing the current frame"),
        "{}",
        lines[2]
    );
    // The interrupt lands before frame 5 starts, or while it is processed: 2 or 3 pairs done.
    let done: &[usize] = if out.join("flow/000002.flo").exists() {
        &[0, 1, 3, 5]
    } else {
        &[0, 1, 3]
    };
    let last = format!(
        "error: interrupted: the outputs of the {} frames finished ({} pairs, frames 0 to {}) were written to {}",
        done.len(),
        done.len() - 1,
        done[done.len() - 1],
        s(&out)
    );
    assert_eq!(lines[3..], [last.as_str()]);
    check_outputs(&out, done);
    let skipped = read(&out.join("skipped.csv"));
    let rows: Vec<&str> = skipped.lines().collect();
    assert_eq!(rows[0], "frame,path,reason");
    assert!(
        rows[1].starts_with(&format!("2,{},\"frame 2: cannot decode image: ", s(&f[2])))
            || rows[1].starts_with(&format!("2,{},frame 2: cannot decode image: ", s(&f[2]))),
        "{}",
        rows[1]
    );
    assert_eq!(rows[2], format!("4,{},frame 4: cannot read the image header: Format error decoding Png: Invalid PNG signature.", s(&f[4])));
    assert_eq!(rows.len(), 3);
    // The gap is visible: pair 1 goes from frame 1 to frame 3.
    let motions = read(&out.join("motions.csv"));
    assert!(
        motions.lines().nth(2).unwrap().starts_with("1,1,3,"),
        "{motions}"
    );
}

/// A second SIGINT does not wait for the frame in progress: it drops that frame and writes the
/// outputs of every frame finished before it, complete, then exits with 130.
#[cfg(unix)]
#[test]
fn second_interrupt_writes_the_frames_finished_at_once() {
    let tmp = TempDir::new("partial", "twice");
    let images = tmp.0.join("images");
    write_frames(&images, 8, 160, 120);
    let w = weights(&tmp.0);
    let out = tmp.0.join("out");
    let t = Instant::now();
    let child = start_until_pair_1(&args(&w, &images, &out), &out, t);
    let interrupt = || {
        let kill = Command::new("kill")
            .args(["-INT", &child.id().to_string()])
            .status()
            .unwrap();
        assert!(kill.success());
    };
    interrupt();
    std::thread::sleep(Duration::from_millis(200));
    interrupt();
    let sent = t.elapsed().as_secs_f64();
    let o = child.wait_with_output().unwrap();
    let err = stderr_of(&o);
    println!(
        "two SIGINTs at {sent:.1} s, exit at {:.1} s:\n{err}",
        t.elapsed().as_secs_f64()
    );
    assert_eq!(o.status.code(), Some(130), "{err}");
    let lines: Vec<&str> = err.lines().filter(|l| !l.is_empty()).collect();
    assert!(
        lines[0].starts_with("note: interrupted: finishing the current frame"),
        "{err}"
    );
    // The frames finished when the second interrupt came: pairs 0 and 1, or one more.
    let prefix = "error: interrupted again: the frame in progress was dropped; the outputs of the ";
    let last = lines[1]
        .strip_prefix(prefix)
        .unwrap_or_else(|| panic!("{err}"));
    let frames: usize = last.split(' ').next().unwrap().parse().unwrap();
    assert!((3..=4).contains(&frames), "{err}");
    let want = format!(
        "{frames} frames finished ({} pairs, frames 0 to {}) were written to {}",
        frames - 1,
        frames - 1,
        s(&out)
    );
    assert_eq!(last, want);
    assert_eq!(lines.len(), 2, "{err}");
    check_outputs(&out, &(0..frames).collect::<Vec<_>>());
}
