//! The command line's conventions: usage errors (malformed values included) exit with 2 as
//! clap's do, a missing source or file is named by its flag, short forms of the common
//! options, `--quiet`, the note of `--intrinsics`, the KITTI folder hint, `flow` with only
//! `--png` (at the crop's size with a legend), and the `wrote` line of `run` listing flow/ (a
//! stale flow/ removed). The table of a malformed value for every flag is a unit test of the
//! binary (src/bin/posefm/tests.rs), which walks clap's definition of the command line.

mod common;
use common::{fails_with, posefm, s};

use std::process::Output;

use common::{write_frames, TempDir};
use posefm::synth;
use posefm::ModelKind;

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn usage_errors_exit_2() {
    fails_with(&posefm(&["run", "--bogus"]), 2, &["'--bogus'"]);
    fails_with(&posefm(&["eval", "--est", "x.tum"]), 2, &["--ref"]);
    // flow needs something to write: --out, --png or both.
    let flow = [
        "flow",
        "-w",
        "w.safetensors",
        "--img1",
        "a.png",
        "--img2",
        "b.png",
    ];
    fails_with(&posefm(&flow), 2, &["--out"]);
    fails_with(
        &posefm(&[&flow[..], &["-o", "x.flo", "--png-crop"]].concat()),
        2,
        &["--png"],
    );
    // A malformed value is a usage error too, whichever flag it is given to.
    fails_with(
        &posefm(&["eval", "-r", "x.tum", "-e", "y.tum", "--max-diff=-1"]),
        2,
        &[
            "'--max-diff <SECONDS>'",
            "expected a non-negative number of seconds",
        ],
    );
    let run = ["run", "-w", "w.safetensors", "-o", "out", "-i", "frames"];
    for (value, says) in [
        (
            &["--intrinsics", "525 525 319.5 239.5"][..],
            "commas, not spaces: 525,525,319.5,239.5",
        ),
        (&["--frames", "3:1"], "END must be greater than START"),
        (&["--frames", "1:1"], "1:1 holds no frame"),
        (&["--scale", ""], "expected gt, none or a FILE"),
        (
            &["--samples", "abc"],
            "expected a whole number of samples per pair",
        ),
        (
            &["--kernels", "fast"],
            "[possible values: auto, cpu, gpu, portable]",
        ),
    ] {
        fails_with(&posefm(&[&run[..], value].concat()), 2, &[value[0], says]);
    }
    // Any of the three sources would do, and the message says so.
    fails_with(
        &posefm(&["run", "-w", "w.safetensors", "-o", "out"]),
        2,
        &["not provided: <--images <DIR>|--dataset <KIND> <PATH>|--bag <FILE>|--video <SOURCE>>"],
    );
}

/// A well-formed value naming something that is not there is exit code 1, with the flag in
/// the message: a mistyped folder, or `--scale GT` (a file, as it is no keyword).
#[test]
fn missing_sources_and_files_are_named_by_their_flag() {
    let tmp = TempDir::new("surface", "missing");
    write_frames(&tmp.0.join("images"), 2, 32, 24);
    let run = |extra: &[&str]| {
        let base = ["run", "-q", "-w", "/nonexistent/w.safetensors", "-o", "out"];
        posefm(&[&base[..], extra].concat())
    };
    let typo = tmp.0.join("frmaes");
    fails_with(
        &run(&["-i", s(&typo), "--intrinsics", "200,200,16,12"]),
        1,
        &[&format!("error: --images {}: no such folder", s(&typo))],
    );
    fails_with(
        &run(&["--dataset", "kitti", s(&typo)]),
        1,
        &[&format!(
            "error: --dataset kitti {}: no such folder",
            s(&typo)
        )],
    );
    fails_with(
        &run(&["--bag", s(&typo)]),
        1,
        &[&format!(
            "error: --bag {}: no such file or folder",
            s(&typo)
        )],
    );
    let images = tmp.0.join("images");
    fails_with(
        &run(&[
            "-i",
            s(&images),
            "--intrinsics",
            "200,200,16,12",
            "--scale",
            "GT",
        ]),
        1,
        &[
            "error: --scale GT: ",
            "(--scale takes gt, none or a FILE of norms or speeds)",
        ],
    );
}

/// `--intrinsics` says what was read in the run's first note, as `--calib` does.
#[test]
fn intrinsics_note_what_was_read() {
    let tmp = TempDir::new("surface", "intrinsics");
    let images = tmp.0.join("images");
    write_frames(&images, 2, 32, 24);
    let run = |intrinsics: &str| {
        let o = posefm(&[
            "run",
            "-w",
            "/nonexistent/w.safetensors",
            "-o",
            s(&tmp.0.join("out")),
            "-i",
            s(&images),
            "--intrinsics",
            intrinsics,
        ]);
        assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
        stderr(&o).lines().next().unwrap_or_default().to_string()
    };
    assert_eq!(
        run("published-tum"),
        "note: --intrinsics published-tum: fx=525 fy=525 cx=319.5 cy=239.5"
    );
    assert_eq!(
        run("200,210,16,12,0.1,-0.05,0,0"),
        "note: --intrinsics: fx=200 fy=210 cx=16 cy=12, plumb_bob [0.1, -0.05, 0.0, 0.0, 0.0]"
    );
}

#[test]
fn short_forms_and_quiet() {
    let tmp = TempDir::new("surface", "short");
    let w = tmp.0.join("w.safetensors");
    let o = posefm(&["synth-weights", "-q", "--variant", "tartanvo", "-o", s(&w)]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(stderr(&o), "", "--quiet prints nothing on success");
    let o = posefm(&["synth-weights", "--variant", "tartanvo", "-o", s(&w)]);
    assert!(stderr(&o).starts_with(&format!("wrote {}", s(&w))));
    let o = posefm(&["inspect", "-w", s(&w)]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(String::from_utf8_lossy(&o.stdout).contains("tartanvo checkpoint"));
    let help = |command: &str| String::from_utf8(posefm(&[command, "--help"]).stdout).unwrap();
    let (run, eval, flow) = (help("run"), help("eval"), help("flow"));
    for (text, option) in [
        (&run, "-w, --weights"),
        (&run, "-o, --out"),
        (&run, "-i, --images"),
        (&run, "-d, --dataset"),
        (&run, "-c, --calib"),
        (&run, "-q, --quiet"),
        (&eval, "-r, --ref"),
        (&eval, "-e, --est"),
        (&flow, "-w, --weights"),
        (&flow, "-o, --out"),
    ] {
        assert!(
            text.lines().any(|l| l.trim_start().starts_with(option)),
            "{option} in:\n{text}"
        );
    }
}

/// KITTI given the folder above a sequence (dataset/, dataset/sequences/) says which folder to
/// pass; checked before any weights or GPU.
#[test]
fn kitti_at_the_wrong_folder_level_names_the_sequence() {
    let tmp = TempDir::new("surface", "kitti");
    let sequence = tmp.0.join("dataset/sequences/00");
    write_frames(&sequence.join("image_2"), 2, 32, 24);
    let out = tmp.0.join("out");
    for wrong in [
        tmp.0.clone(),
        tmp.0.join("dataset"),
        tmp.0.join("dataset/sequences"),
    ] {
        let o = posefm(&[
            "run",
            "-w",
            "/nonexistent/w.safetensors",
            "-d",
            "kitti",
            s(&wrong),
            "-o",
            s(&out),
        ]);
        fails_with(
            &o,
            1,
            &[
                &format!("{}: no image_2/ folder", s(&wrong)),
                "dataset/sequences/NN",
                &format!("pass the sequence folder, e.g. {}", s(&sequence)),
            ],
        );
    }
}

/// `flow` with only `--png` writes the picture and no .flo; with `--png-crop` it has the
/// crop's size; the `wrote` line names it.
#[test]
fn flow_with_only_a_png_at_the_crop_size() {
    let tmp = TempDir::new("surface", "flow");
    let frames = write_frames(&tmp.0.join("images"), 2, 160, 120);
    let w = tmp.0.join("w.safetensors");
    synth::synth_weights(ModelKind::PoseFm, 7).save(&w).unwrap();
    let png = tmp.0.join("ab.png");
    let o = posefm(&[
        "flow",
        "-w",
        s(&w),
        "--img1",
        s(&frames[0]),
        "--img2",
        s(&frames[1]),
        "--png",
        s(&png),
        "--png-crop",
    ]);
    let err = stderr(&o);
    assert!(o.status.success(), "{err}");
    assert!(
        err.starts_with(&format!("wrote {} (160x112 flow) on ", s(&png))),
        "{err}"
    );
    let picture = image::open(&png).unwrap();
    assert_eq!((picture.width(), picture.height()), (640, 448));
    let written: Vec<String> = std::fs::read_dir(&tmp.0)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".flo"))
        .collect();
    assert!(written.is_empty(), "{written:?}");
}

/// The `wrote` line of `run` lists flow/ with the files; a later run without --save-flow
/// removes that flow/ as it removes the other outputs it does not write.
#[test]
fn run_lists_flow_and_removes_a_stale_one() {
    let tmp = TempDir::new("surface", "run");
    write_frames(&tmp.0.join("images"), 2, 160, 120);
    let w = tmp.0.join("w.safetensors");
    synth::synth_weights(ModelKind::PoseFm, 7).save(&w).unwrap();
    let out = tmp.0.join("out");
    let images = tmp.0.join("images");
    let run = |extra: &[&str]| {
        let base = [
            "run",
            "-w",
            s(&w),
            "-i",
            s(&images),
            "--intrinsics",
            "200,210,80,60",
            "-o",
            s(&out),
            "--samples",
            "2",
            "--steps",
            "2",
        ];
        posefm(&[&base[..], extra].concat())
    };
    let o = run(&["--save-flow"]);
    let err = stderr(&o);
    assert!(o.status.success(), "{err}");
    let wrote = err.trim_end().split("; wrote into ").nth(1).unwrap();
    assert_eq!(
        wrote,
        format!("{}: trajectory.tum, trajectory.kitti, frames.csv, motions.csv, samples.csv, covariances.csv, trajectory_cov.csv, posegraph.g2o, trajectory.png, flow/, run.json", s(&out))
    );
    assert!(out.join("flow/000000.flo").is_file());
    std::fs::write(out.join("flow/000007.flo"), "from an even earlier run").unwrap();
    let o = run(&["-q"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(stderr(&o), "", "--quiet");
    assert!(!out.join("flow").exists(), "stale flow/ removed");
    assert!(out.join("samples.csv").is_file());
}
