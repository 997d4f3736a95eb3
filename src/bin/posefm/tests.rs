//! The command line's rules, checked on clap's own description of it.

use std::ffi::OsString;

use clap::CommandFactory;

use crate::parse::{parse_command_line, NotParsed, USAGE_ERROR};
use crate::Cli;

/// A malformed value of every argument that takes one: (subcommand, the argument as its
/// key says it, the arguments given, what the message must say besides the key).
#[rustfmt::skip]
const MALFORMED: &[(&str, &str, &[&str], &[&str])] = &[
    ("flow", "--weights", &["--weights", ""], &["<FILE>"]),
    ("flow", "--img1", &["--img1", ""], &["<FILE>"]),
    ("flow", "--img2", &["--img2", ""], &["<FILE>"]),
    ("flow", "--out", &["--out", ""], &["<FILE>"]),
    ("flow", "--png", &["--png", ""], &["<FILE>"]),
    ("flow", "--adapter", &["--adapter", ""], &["<NAME>"]),
    ("flow", "--kernels", &["--kernels", "fast"], &["[possible values: auto, cpu, gpu, portable]"]),
    ("flow", "--precision", &["--precision", "f8"], &["[possible values: f32, f16-matrix]"]),
    ("run", "--weights", &["--weights", ""], &["<FILE>"]),
    ("run", "--out", &["--out", ""], &["<DIR>"]),
    ("run", "--images", &["--images", ""], &["<DIR>"]),
    ("run", "--dataset", &["--dataset", "kity", "seq/00"], &["expected KIND kitti, tum, tartanair or euroc"]),
    ("run", "--dataset", &["--dataset", "kitti", ""], &["<KIND> <PATH>"]),
    ("run", "--bag", &["--bag", ""], &["<FILE>"]),
    ("run", "--topic", &["--bag", "drive.mcap", "--topic", ""], &["<TOPIC>"]),
    ("run", "--odometry-out", &["--odometry-out", "odometry.bag"], &["expected FILE.mcap"]),
    ("run", "--calib", &["--calib", ""], &["<FILE>"]),
    ("run", "--camera", &["--calib", "camchain.yaml", "--camera", "left"], &["expected camN", "cam0, cam1"]),
    ("run", "--intrinsics", &["--intrinsics", "525 525 319.5 239.5"], &["expected fx,fy,cx,cy[,k1,k2,p1,p2[,k3]] (separated by commas)", "commas, not spaces: 525,525,319.5,239.5"]),
    ("run", "--intrinsics", &["--intrinsics", "525,525,319.5"], &["expected fx,fy,cx,cy", "3 values given"]),
    ("run", "--intrinsics", &["--intrinsics", "0,525,319.5,239.5"], &["expected fx,fy,cx,cy", "focal lengths must be positive"]),
    ("run", "--intrinsics", &["--intrinsics", "published-euroc"], &["published-kitti, published-tum or published-tartanair"]),
    ("run", "--undistort-fov", &["--undistort-fov", "180"], &["expected degrees strictly between 0 and 180"]),
    ("run", "--samples", &["--samples", "ten"], &["expected a whole number of samples per pair"]),
    ("run", "--samples", &["--samples", "0"], &["expected a whole number of samples per pair", "between 1 and 4096"]),
    ("run", "--steps", &["--steps", "1"], &["expected a whole number of points of the time grid", "between 2 and 1000"]),
    ("run", "--seed", &["--seed", "-1"], &["expected a whole number from 0 to 18446744073709551615"]),
    ("run", "--x0", &["--x0", ""], &["<FILE>"]),
    ("run", "--gt", &["--gt", ""], &["<FILE>"]),
    ("run", "--scale", &["--scale", ""], &["expected gt, none or a FILE"]),
    ("run", "--frames", &["--frames", "3:1"], &["expected START:END, START: or :END", "END must be greater than START"]),
    ("run", "--frames", &["--frames", "1:1"], &["expected START:END, START: or :END", "1:1 holds no frame"]),
    ("run", "--frames", &["--frames", "100"], &["expected START:END, START: or :END"]),
    ("run", "--adapter", &["--adapter", ""], &["<NAME>"]),
    ("run", "--stream-timeout", &["--stream-timeout", "0"], &["expected a number of seconds above 0"]),
    ("run", "--stride", &["--stride", "0"], &["expected a whole number of source frames per kept frame, at least 1"]),
    ("run", "--fallback-adapter", &["--fallback-adapter", ""], &["<NAME>"]),
    ("run", "--video", &["--video", ""], &["<SOURCE>"]),
    ("run", "--ffmpeg", &["--video", "v.mp4", "--ffmpeg", ""], &["<PATH>"]),
    ("run", "--kernels", &["--kernels", "fast"], &["[possible values: auto, cpu, gpu, portable]"]),
    ("run", "--precision", &["--precision", "f8"], &["[possible values: f32, f16-matrix]"]),
    ("eval", "--ref", &["--ref", ""], &["<FILE>"]),
    ("eval", "--est", &["--est", ""], &["<FILE>"]),
    ("eval", "--cov", &["--cov", ""], &["<FILE>"]),
    ("eval", "--run", &["--run", ""], &["<DIR>"]),
    ("eval", "--plot", &["--cov", "covariances.csv", "--plot", ""], &["<FILE>"]),
    ("eval", "--format", &["--format", "csv"], &["[possible values: tum, kitti]"]),
    ("eval", "--align", &["--align", "sim"], &["[possible values: sim3, se3, none]"]),
    ("eval", "--max-diff", &["--max-diff", "-1"], &["expected a non-negative number of seconds"]),
    ("eval", "--max-diff", &["--max-diff", "inf"], &["expected a non-negative number of seconds"]),
    ("bench", "--weights", &["--weights", ""], &["<FILE>"]),
    ("bench", "--frames", &["--frames", "0"], &["expected a whole number of frames, at least 1"]),
    ("bench", "--warmup", &["--warmup", "two"], &["expected a whole number"]),
    ("bench", "--samples", &["--samples", "0"], &["between 1 and 4096"]),
    ("bench", "--steps", &["--steps", "1"], &["between 2 and 1000"]),
    ("bench", "--adapter", &["--adapter", ""], &["<NAME>"]),
    ("kernels", "--adapter", &["--adapter", ""], &["<NAME>"]),
    ("kernels", "--kernels", &["--kernels", "fast"], &["[possible values: auto, cpu, gpu, portable]"]),
    ("kernels", "--precision", &["--precision", "f8"], &["[possible values: f32, f16-matrix]"]),
    ("adapters", "--adapter", &["--adapter", ""], &["<NAME>"]),
    ("adapters", "--kernels", &["--kernels", "fast"], &["[possible values: auto, cpu, gpu, portable]"]),
    ("adapters", "--precision", &["--precision", "f8"], &["[possible values: f32, f16-matrix]"]),
    ("kernels", "--matrix", &["--matrix", "16x8x16@32"], &["expected 8x8x8@LANES or 16x16x16@LANES"]),
    ("bench", "--kernels", &["--kernels", "fast"], &["[possible values: auto, cpu, gpu, portable]"]),
    ("bench", "--precision", &["--precision", "f8"], &["[possible values: f32, f16-matrix]"]),
    ("inspect", "FILE", &[""], &["[FILE]"]),
    ("inspect", "--weights", &["--weights", ""], &["<FILE>"]),
    ("synth-weights", "--seed", &["--seed", "seven"], &["expected a whole number from 0 to"]),
    ("synth-weights", "--variant", &["--variant", "big"], &["[possible values: posefm, tartanvo]"]),
    ("synth-weights", "--out", &["--out", ""], &["<FILE>"]),
    ("bag-info", "FILE", &[""], &["<FILE>"]),
    ("merge", "OUT", &["", "chunk0"], &["<OUT>"]),
    ("merge", "CHUNK", &["merged", ""], &["<CHUNK>"]),
    ("node", "--weights", &["--weights", ""], &["<FILE>"]),
    ("node", "--image-topic", &["--image-topic", ""], &["<TOPIC>"]),
    ("node", "--camera-info-topic", &["--camera-info-topic", ""], &["<TOPIC>"]),
    ("node", "--calib", &["--calib", ""], &["<FILE>"]),
    ("node", "--camera", &["--calib", "camchain.yaml", "--camera", "left"], &["expected camN"]),
    ("node", "--intrinsics", &["--intrinsics", "525,525,319.5"], &["expected fx,fy,cx,cy", "3 values given"]),
    ("node", "--odom-topic", &["--odom-topic", ""], &["<TOPIC>"]),
    ("node", "--frame-id", &["--frame-id", ""], &["<FRAME>"]),
    ("node", "--child-frame-id", &["--child-frame-id", ""], &["<FRAME>"]),
    ("node", "--domain-id", &["--domain-id", "300"], &["300 is not in 0..=232"]),
    ("node", "--network", &["--network", "localhost"], &["invalid IP address syntax"]),
    ("node", "--samples", &["--samples", "0"], &["expected a whole number of samples per pair"]),
    ("node", "--steps", &["--steps", "1"], &["expected a whole number of points of the time grid"]),
    ("node", "--seed", &["--seed", "-1"], &["expected a whole number from 0 to 18446744073709551615"]),
    ("node", "--record", &["--record", ""], &["<DIR>"]),
    ("node", "--status-every", &["--status-every", "-1"], &["expected a non-negative number of seconds"]),
    ("node", "--adapter", &["--adapter", ""], &["<NAME>"]),
    ("node", "--kernels", &["--kernels", "fast"], &["[possible values: auto, cpu, gpu, portable]"]),
    ("node", "--precision", &["--precision", "f8"], &["[possible values: f32, f16-matrix]"]),
];

/// What a subcommand needs besides the argument under test, as groups of alternatives:
/// a group is left out when the row gives one of its keys (another source of frames,
/// `--run` for `--est`, `--weights` for inspect's FILE).
fn required(subcommand: &str) -> Vec<(&'static [&'static str], &'static [&'static str])> {
    match subcommand {
        "flow" => vec![
            (&["--weights"], &["--weights", "w.safetensors"]),
            (&["--img1"], &["--img1", "a.png"]),
            (&["--img2"], &["--img2", "b.png"]),
            (&["--out"], &["--out", "ab.flo"]),
        ],
        "run" => vec![
            (&["--weights"], &["--weights", "w.safetensors"]),
            (&["--out"], &["--out", "out"]),
            (
                &["--images", "--dataset", "--bag", "--video"],
                &["--images", "frames"],
            ),
        ],
        "eval" => vec![
            (&["--ref"], &["--ref", "gt.tum"]),
            (&["--est", "--run"], &["--est", "trajectory.tum"]),
        ],
        "inspect" => vec![(&["FILE", "--weights"], &["w.safetensors"])],
        "synth-weights" => vec![(&["--out"], &["--out", "w.safetensors"])],
        "bag-info" => vec![(&["FILE"], &["drive.mcap"])],
        "node" => vec![(&["--weights"], &["--weights", "w.safetensors"])],
        _ => Vec::new(),
    }
}

/// `--long` for a flag, the value name for a positional argument.
fn key(arg: &clap::Arg) -> String {
    match arg.get_long() {
        Some(long) => format!("--{long}"),
        None => arg.get_value_names().unwrap_or_default()[0].to_string(),
    }
}

/// The README's rule, for every argument that takes a value (found through clap, so a new
/// flag is covered as soon as it exists): a malformed value does not parse, which `main`
/// turns into one line and exit code 2, and the line names the argument and its form.
#[test]
fn every_malformed_value_is_a_usage_error_naming_its_flag_and_form() {
    let command = Cli::command();
    let mut untested = Vec::new();
    for sub in command.get_subcommands() {
        for arg in sub.get_arguments() {
            let takes_value = arg.get_action().takes_values();
            let (name, key) = (sub.get_name(), key(arg));
            if takes_value && !MALFORMED.iter().any(|r| (r.0, r.1) == (name, &key)) {
                untested.push(format!("{name} {key}"));
            }
        }
    }
    assert!(untested.is_empty(), "no malformed value for: {untested:?}");

    let mut table =
        String::from("| command | arguments | exit code | message |\n|---|---|---|---|\n");
    for &(subcommand, key, given, says) in MALFORMED {
        let mut args = vec!["posefm", subcommand];
        for (keys, tokens) in required(subcommand) {
            if !keys.iter().any(|k| *k == key || given.contains(k)) {
                args.extend(tokens);
            }
        }
        args.extend(given);
        let line = match parse_command_line(args.iter().map(OsString::from)) {
            Ok(_) => panic!("{args:?} parsed"),
            Err(NotParsed::Help(e)) => panic!("{args:?}: help, not an error: {e}"),
            Err(NotParsed::Usage(line)) => line,
        };
        assert!(!line.contains('\n'), "{line}");
        let flag = match key.starts_with("--") {
            true => key.to_string(),
            false => String::new(), // a positional argument is named by its form
        };
        for part in std::iter::once(flag.as_str()).chain(says.iter().copied()) {
            assert!(line.contains(part), "{args:?}: '{part}' not in: {line}");
        }
        let shown: Vec<String> = given.iter().map(|t| format!("{t:?}")).collect();
        table.push_str(&format!(
            "| {subcommand} | {} | {USAGE_ERROR} | error: {line} |\n",
            shown.join(" ")
        ));
    }
    // The table of malformed values and their messages (`-- --nocapture` shows it).
    println!("{table}");
}

/// `posefm --help` lists the commands alike: each summary one line of at most 75
/// characters without a final period (clap drops it from one-line summaries, so the
/// verbatim ones leave it out too); no line of the list is longer than 95.
#[test]
fn command_summaries_are_one_even_line() {
    let mut command = Cli::command();
    for sub in command.get_subcommands() {
        let about = sub.get_about().map(|a| a.to_string()).unwrap_or_default();
        assert!(
            !about.ends_with('.') && !about.contains('\n') && about.len() <= 75,
            "{}: {about:?}",
            sub.get_name()
        );
    }
    let help = command.render_help().to_string();
    for line in help.lines() {
        assert!(line.len() <= 95, "{} characters: {line}", line.len());
    }
}

/// Without a source of frames the message offers each of them.
#[test]
fn a_missing_source_lists_every_source() {
    let args = ["posefm", "run", "-w", "w.safetensors", "-o", "out"];
    let Err(NotParsed::Usage(line)) = parse_command_line(args.map(OsString::from)) else {
        panic!("parsed without a source");
    };
    assert!(
        line.starts_with("the following required arguments were not provided: <--images <DIR>|--dataset <KIND> <PATH>|--bag <FILE>|--video <SOURCE>>"),
        "{line}"
    );
}

/// `posefm flow` with neither output says that one of the two is needed.
#[test]
fn flow_without_an_output_asks_for_one_of_them() {
    let args = [
        "posefm",
        "flow",
        "-w",
        "w.safetensors",
        "--img1",
        "a.png",
        "--img2",
        "b.png",
    ];
    let Err(NotParsed::Usage(line)) = parse_command_line(args.map(OsString::from)) else {
        panic!("parsed without an output");
    };
    assert!(
        line.starts_with("one of --out <FILE> (a .flo) and --png <FILE> (a picture) is needed"),
        "{line}"
    );
}

/// Every GPU command takes the GPU flags (`posefm adapters -v --webgpu-limits`).
#[test]
fn every_gpu_command_takes_the_gpu_flags() {
    let command = Cli::command();
    for name in ["flow", "run", "bench", "node", "adapters", "kernels"] {
        let sub = command.find_subcommand(name).unwrap();
        for flag in [
            "adapter",
            "kernels",
            "no-winograd",
            "half-weights",
            "webgpu-limits",
            "all-shader-checks",
            "precision",
        ] {
            assert!(
                sub.get_arguments().any(|a| a.get_long() == Some(flag)),
                "posefm {name} has no --{flag}"
            );
        }
    }
}

/// `-h` gives one line per option (its first sentence), `--help` the whole text.
#[test]
fn short_help_is_one_line_per_option() {
    let help = |flag: &str| match parse_command_line(["posefm", "run", flag].map(OsString::from)) {
        Err(NotParsed::Help(e)) => e.render().to_string(),
        _ => panic!("run {flag}: no help"),
    };
    let (short, long) = (help("-h"), help("--help"));
    let options = short.split("Options:").nth(1).unwrap();
    let flags = options
        .lines()
        .filter(|l| l.trim_start().starts_with('-'))
        .count();
    let lines = options.lines().filter(|l| !l.trim().is_empty()).count();
    assert!(flags > 30, "{short}");
    assert_eq!(
        lines, flags,
        "an option's short help runs over one line:\n{short}"
    );
    assert!(
        long.lines().count() > 3 * short.lines().count(),
        "--help is the long text"
    );
    assert!(long.contains("trajectory_cov.csv"), "{long}");
}
