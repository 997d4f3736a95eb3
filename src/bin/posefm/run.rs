//! `posefm run`: visual odometry over a sequence, its outputs written to a folder.

use std::path::PathBuf;
use std::sync::Arc;

use clap::builder::NonEmptyStringValueParser;
use indicatif::{ProgressBar, ProgressStyle};
use posefm::eval::Align;
use posefm::io::calib;
use posefm::io::dataset::DatasetKind;
use posefm::model::sampler::parse_x0;
use posefm::run::{Event, GroundTruthChoice, Interrupt, RunOptions, ScaleChoice, Source};
use posefm::{Error, InitialSamples, Intrinsics, RecoveryPolicy, Result, SamplerConfig};

use crate::console::{inform, out, quiet};
use crate::eval::warn_if_unaligned;
use crate::gpu_args::GpuArgs;
use crate::value;

#[derive(clap::Args)]
// One source of frames, any of the four (a missing one is then named as all four).
#[command(group(
    clap::ArgGroup::new("source").required(true).args(["images", "dataset", "bag", "video"])
))]
pub struct RunArgs {
    /// Weights file (.safetensors): PoseFM (poseNet.*) or TartanVO (flowPoseNet.*).
    #[arg(long, short, value_name = "FILE")]
    weights: PathBuf,
    /// Output folder (created when missing); existing output files are replaced.
    #[arg(long, short, value_name = "DIR")]
    out: PathBuf,
    /// Folder of .png/.jpg/.jpeg images, taken in natural order regardless of case (img2
    /// before IMG10); other files, hidden ones and macOS's AppleDouble ._* files are left out
    /// with a note. Needs --calib or --intrinsics.
    #[arg(long, short, value_name = "DIR")]
    images: Option<PathBuf>,
    /// A dataset in its published layout. KIND: kitti (PATH = dataset/sequences/NN: image_2/,
    /// calib.txt P2, times.txt; ground truth dataset/poses/NN.txt), tum (rgb.txt, groundtruth.txt;
    /// camera fr1/fr2/fr3 from the folder name), tartanair (image_left/, pose_left.txt in NED;
    /// fx = fy = 320, cx = 320, cy = 240), euroc (mav0/cam0/data.csv and sensor.yaml, its
    /// radial-tangential or equidistant camera scaled when its resolution is another size of
    /// the same aspect ratio; ground truth mav0/state_groundtruth_estimate0/data.csv).
    #[arg(
        long,
        short,
        num_args = 2,
        value_names = ["KIND", "PATH"],
        value_parser = NonEmptyStringValueParser::new()
    )]
    pub dataset: Option<Vec<String>>,
    /// A ROS 2 bag (MCAP, e.g. from `ros2 bag record -s mcap`): the frames are the messages of
    /// an image topic, sensor_msgs/Image (rgb8, bgr8, rgba8, bgra8, mono8, mono16) or
    /// sensor_msgs/CompressedImage (jpeg, png), timestamped by their header stamps; the
    /// camera is the first sensor_msgs/CameraInfo on the topic beside it (/cam/camera_info for
    /// /cam/image_raw) unless --calib or --intrinsics is given. `posefm bag-info` lists a bag.
    #[arg(long, value_name = "FILE")]
    bag: Option<PathBuf>,
    /// A video file in any container and codec FFmpeg reads (mp4, mov, mkv, webm, avi, ts;
    /// H.264, HEVC, VP9, AV1, MJPEG, FFV1, ...), decoded by the ffmpeg program: its frames in
    /// presentation order, timestamped from the first (trajectory.tum, frames.csv), rotated as
    /// players show them (--coded-orientation keeps them as coded). --frames counts its frames.
    /// Needs --calib or --intrinsics, and FFmpeg (apt-get install ffmpeg). Also a live source,
    /// read as it comes: a URL (rtsp://, udp://, srt://, http://) or a camera (/dev/video0);
    /// frames that arrive while the GPU is busy are dropped and counted (metrics.json), and
    /// the run ends when the stream does, after --stream-timeout without a frame, or on Ctrl-C.
    #[arg(long, value_name = "SOURCE")]
    video: Option<PathBuf>,
    /// The ffmpeg program for --video (ffprobe is taken from beside it). Default:
    /// POSEFM_FFMPEG, else ffmpeg on PATH.
    #[arg(long, value_name = "PATH", requires = "video")]
    ffmpeg: Option<PathBuf>,
    /// Use --video's frames as coded, without the display rotation its container states.
    #[arg(long, requires = "video")]
    coded_orientation: bool,
    /// The image topic of --bag (needed when the bag has several).
    #[arg(
        long,
        value_name = "TOPIC",
        requires = "bag",
        conflicts_with_all = ["images", "dataset"],
        value_parser = NonEmptyStringValueParser::new()
    )]
    topic: Option<String>,
    /// Also write the odometry as a ROS 2 bag (MCAP, CDR with the message definitions
    /// embedded): per frame a nav_msgs/Odometry on /posefm/odometry (the pose of trajectory.tum
    /// with the covariance of trajectory_cov.csv; the twist of the pair ending at the frame,
    /// its mean motion over the time between the frames, with its covariance scaled alike;
    /// frame 0 has no pair: twist 0, covariance -1 on the diagonal) and a
    /// geometry_msgs/PoseStamped on /posefm/pose, then the whole nav_msgs/Path on
    /// /posefm/path; frame_id odom (the first camera), child_frame_id camera. Frames of a bag
    /// keep their header stamps.
    #[arg(long, value_name = "FILE.mcap", value_parser = value::mcap_file)]
    odometry_out: Option<PathBuf>,
    /// Calibration file, its format told from its content: one line `fx fy cx cy [k1 k2 p1 p2
    /// [k3]]` (the DPVO / DROID-SLAM format), KITTI calib.txt (P2), EuRoC sensor.yaml, OpenCV
    /// FileStorage YAML or XML (camera_matrix, distortion_coefficients, image_width/height),
    /// ROS camera_info YAML (camera_calibration's output; plumb_bob, rational_polynomial,
    /// equidistant) or Kalibr camchain YAML (pinhole; radtan, equidistant). Distortion is
    /// undone before the crop. When the file states an image size other than the frames',
    /// the intrinsics are scaled to the frames if the aspect ratio is the same, else it is an
    /// error. Overrides a dataset's camera.
    #[arg(long, short, value_name = "FILE", conflicts_with = "intrinsics")]
    calib: Option<PathBuf>,
    /// The camera of a Kalibr camchain with several (cam0, cam1, ...) to use.
    #[arg(long, value_name = "camN", requires = "calib", value_parser = value::camera)]
    camera: Option<String>,
    /// Camera as fx,fy,cx,cy[,k1,k2,p1,p2[,k3]] in pixels, or the fixed camera the published
    /// PoseFM code uses: published-kitti (707.0912,707.0912,601.8873,183.1104 for every KITTI
    /// sequence), published-tum (525,525,319.5,239.5 for fr1, fr2 and fr3), published-tartanair
    /// (320,320,320,240). Overrides a dataset's camera.
    #[arg(
        long,
        value_name = "FX,FY,CX,CY|NAME",
        allow_hyphen_values = true,
        value_parser = value::intrinsics
    )]
    intrinsics: Option<IntrinsicsArg>,
    /// Undo the lens model to a pinhole camera with this horizontal field of view in degrees
    /// across the image width (fx' = width / (2 tan(DEG / 2)), fy' = fx' fy / fx, same centre)
    /// instead of one with the calibration's own focal lengths and centre; the network is given
    /// that camera's intrinsics. Needs a camera with distortion coefficients.
    #[arg(
        long,
        value_name = "DEG",
        value_parser = value::field_of_view,
        allow_negative_numbers = true
    )]
    undistort_fov: Option<f64>,
    /// Samples per pair (m) [default: 10, or the number of rows of --x0].
    #[arg(long, value_name = "M", value_parser = value::samples, allow_negative_numbers = true)]
    samples: Option<usize>,
    /// Points of the ODE time grid (num_t): N - 1 midpoint steps from tau = 0 to 1.
    #[arg(
        long,
        value_name = "N",
        default_value_t = 5,
        value_parser = value::steps,
        allow_negative_numbers = true
    )]
    steps: usize,
    /// Seed of the initial samples: a fresh set of m per pair, reproducible.
    #[arg(
        long,
        value_name = "S",
        default_value_t = 0,
        conflicts_with = "x0",
        value_parser = value::seed,
        allow_negative_numbers = true
    )]
    seed: u64,
    /// Initial samples from a file (one `tx ty tz rx ry rz` row per sample, in the network's
    /// normalised units; `#` comments), the same for every pair.
    #[arg(long, value_name = "FILE")]
    x0: Option<PathBuf>,
    /// Ground truth from a trajectory file (TUM: associated by timestamp within 0.01 s, the frame
    /// index where the input has no timestamps; KITTI: one pose per frame), camera frame. Takes
    /// the place of a dataset's own.
    #[arg(long, value_name = "FILE", conflicts_with = "no_gt")]
    gt: Option<PathBuf>,
    /// Leave out the dataset's ground truth (no scale alignment, no metrics).
    #[arg(long)]
    no_gt: bool,
    /// Metric scale of the monocular motions: gt (each pair's translation rescaled to the
    /// ground truth's norm, the paper's protocol; without ground truth the network's scale),
    /// none (the network's scale, also with ground truth: metrics after Sim(3) only), or FILE:
    /// one translation norm in metres per pair of the whole sequence (frames - 1 lines), or
    /// `timestamp speed` lines (s, m/s) whose interpolated speed is integrated between each
    /// pair's frames (needs frame timestamps). metrics.json names it in "scale_source".
    #[arg(long, value_name = "gt|none|FILE", default_value = "gt", value_parser = value::scale)]
    scale: ScaleChoice,
    /// Only frames START..END (0-based, END excluded; `100:`, `:500` and `100:500` work).
    #[arg(long, value_name = "START:END", value_parser = value::frame_range)]
    frames: Option<(usize, Option<usize>)>,
    /// Keep every Nth frame of the source (of the --frames range, from its first): each pair
    /// then spans N source frames, and frames.csv and motions.csv name the source's frames.
    #[arg(long, value_name = "N", default_value_t = 1, value_parser = value::stride)]
    stride: usize,
    /// A live --video source (a URL or a device) that sends no frame for this many seconds
    /// ends the run, with the files of every pair finished (also the wait for its first frame).
    #[arg(long, value_name = "SECONDS", default_value_t = 10.0, value_parser = value::positive_seconds)]
    stream_timeout: f64,
    /// Also write the flow of every pair as flow/NNNNNN.flo (Middlebury; 112x160, in pixels of
    /// the 448x640 network crop).
    #[arg(long)]
    save_flow: bool,
    /// Leave out frames that cannot be read or decoded (or have another size than the first
    /// readable one) instead of stopping; the stream goes on from the last good frame, and
    /// skipped.csv lists every frame left out (frame index, path, reason).
    #[arg(long)]
    skip_bad_frames: bool,
    /// Stop when the GPU device is lost (a driver reset, an unplugged GPU) instead of
    /// rebuilding the engine and going on from the last finished pair (up to 3 times in a row;
    /// metrics.json counts the recoveries in "device_recoveries").
    #[arg(long)]
    no_recover: bool,
    /// After a lost device, rebuild on this adapter when the run's own can no longer be opened
    /// (a name, as --adapter takes it).
    #[arg(long, value_name = "NAME", conflicts_with = "no_recover", value_parser = NonEmptyStringValueParser::new())]
    fallback_adapter: Option<String>,
    #[command(flatten)]
    gpu: GpuArgs,
}

/// `--intrinsics` as given and as read.
#[derive(Clone)]
pub struct IntrinsicsArg {
    pub given: String,
    pub intrinsics: Intrinsics,
}

impl IntrinsicsArg {
    /// What was read, for the run's first note (as a `--calib` file's describe says it).
    fn describe(&self) -> String {
        let k = &self.intrinsics;
        let name = match self.given.contains(',') {
            true => String::new(),
            false => format!(" {}", self.given),
        };
        let mut s = format!(
            "--intrinsics{name}: fx={} fy={} cx={} cy={}",
            k.fx, k.fy, k.cx, k.cy
        );
        if k.distortion != posefm::Distortion::None {
            s.push_str(&format!(", {}", k.distortion));
        }
        s
    }
}

/// A dataset layout by its `--dataset` name (any case).
pub fn dataset_kind(name: &str) -> Option<DatasetKind> {
    match name.to_lowercase().as_str() {
        "kitti" => Some(DatasetKind::Kitti),
        "tum" => Some(DatasetKind::Tum),
        "tartanair" => Some(DatasetKind::TartanAir),
        "euroc" => Some(DatasetKind::Euroc),
        _ => None,
    }
}

/// The first SIGINT / SIGTERM stops the run after the current frame (it then writes its
/// outputs); a second one writes the outputs of the frames finished at once, dropping the frame
/// in progress, and quits.
pub fn interrupt_handler() -> Result<Arc<Interrupt>> {
    let stop = Arc::new(Interrupt::default());
    let handler = stop.clone();
    ctrlc::set_handler(move || {
        if handler.request() {
            eprintln!(
                "\nerror: interrupted again: the frame in progress was dropped; {}",
                handler.quit()
            );
            std::process::exit(130);
        }
        inform("\nnote: interrupted: finishing the current frame, then writing the outputs of the frames done (interrupt again to drop the frame in progress and write them now)");
    })
    .map_err(|e| Error::Invalid(format!("cannot install the interrupt handler: {e}")))?;
    Ok(stop)
}

pub fn run(args: RunArgs) -> Result<()> {
    let opts = options(args, interrupt_handler()?)?;
    report(&opts, &mut posefm::run::Engines::default())
}

/// The library's options for `posefm run ARGS`, interrupted through `stop`.
pub fn options(args: RunArgs, stop: Arc<Interrupt>) -> Result<RunOptions> {
    // clap requires exactly one source and has checked --dataset's KIND.
    let source = match (&args.images, args.dataset.as_deref(), &args.bag) {
        (Some(dir), _, _) => Source::Images(dir.clone()),
        (None, Some([kind, path]), _) => match dataset_kind(kind) {
            Some(kind) => Source::Dataset(kind, PathBuf::from(path)),
            None => return Err(Error::Invalid(format!("--dataset {kind}: unknown KIND"))),
        },
        (None, _, Some(bag)) => Source::Bag {
            path: bag.clone(),
            topic: args.topic.clone(),
        },
        _ => match &args.video {
            Some(path) => Source::Video {
                path: path.clone(),
                ffmpeg: args.ffmpeg.clone().or_else(|| {
                    std::env::var_os("POSEFM_FFMPEG")
                        .filter(|v| !v.is_empty())
                        .map(PathBuf::from)
                }),
                coded_orientation: args.coded_orientation,
            },
            None => {
                return Err(Error::Invalid(
                    "give --images DIR, --dataset KIND PATH, --bag FILE or --video FILE".into(),
                ))
            }
        },
    };
    let (intrinsics, calibrated_size, camera_source) = match (&args.calib, &args.intrinsics) {
        (Some(f), _) => {
            let file = calib::load_camera_file(f, args.camera.as_deref())?;
            let camera = args
                .camera
                .as_deref()
                .map_or(String::new(), |c| format!(" {c}"));
            let read = format!("{}{camera}: {}", f.display(), file.describe());
            (Some(file.intrinsics), file.size, Some(read))
        }
        (None, Some(arg)) => (Some(arg.intrinsics), None, Some(arg.describe())),
        (None, None) => (None, None, None),
    };
    let init = match &args.x0 {
        Some(f) => {
            let text = posefm::io::read_text(f)?;
            InitialSamples::Given(parse_x0(&text, &f.display().to_string())?)
        }
        None => InitialSamples::Seed(args.seed),
    };
    let samples = match (&init, args.samples) {
        (InitialSamples::Given(x0), Some(m)) if x0.len() != m => {
            return Err(Error::Invalid(format!(
                "--samples {m} but {} holds {} initial samples",
                args.x0.as_deref().unwrap_or_else(|| "".as_ref()).display(),
                x0.len()
            )));
        }
        (InitialSamples::Given(x0), _) => x0.len(),
        (_, Some(m)) => m,
        (_, None) => 10,
    };
    let ground_truth = match (&args.gt, args.no_gt) {
        (Some(f), _) => GroundTruthChoice::File(f.clone()),
        (None, true) => GroundTruthChoice::Ignore,
        (None, false) => GroundTruthChoice::Dataset,
    };
    Ok(RunOptions {
        source,
        intrinsics,
        calibrated_size,
        camera_source,
        undistort_fov: args.undistort_fov,
        weights: args.weights,
        out: args.out,
        sampler: SamplerConfig {
            samples,
            num_t: args.steps,
            init,
        },
        ground_truth,
        scale: args.scale,
        frames: args.frames,
        stride: args.stride,
        stream_timeout: std::time::Duration::from_secs_f64(args.stream_timeout),
        gpu: args.gpu.options()?,
        save_flow: args.save_flow,
        skip_bad_frames: args.skip_bad_frames,
        stop: Some(stop),
        odometry_out: args.odometry_out,
        recovery: (!args.no_recover).then(|| RecoveryPolicy {
            fallback_adapter: args.fallback_adapter,
            ..RecoveryPolicy::default()
        }),
        inject_device_loss: None,
    })
}

/// Runs `opts` with the engine `engines` keeps, printing its notes, progress and summary.
fn report(opts: &RunOptions, engines: &mut posefm::run::Engines) -> Result<()> {
    let out_dir = opts.out.clone();
    let mut bar: Option<ProgressBar> = None;
    let result = posefm::run::run_with(opts, engines, &mut |event| match event {
        // Printed above the bar, which is then drawn again.
        Event::Note(n) => match &bar {
            Some(b) => b.suspend(|| inform(&format!("note: {n}"))),
            None => inform(&format!("note: {n}")),
        },
        // Warnings are printed even with --quiet.
        Event::Warning(w) => match &bar {
            Some(b) => b.suspend(|| eprintln!("warning: {w}")),
            None => eprintln!("warning: {w}"),
        },
        Event::Progress { .. } if quiet() => {}
        Event::Progress { done, total } => bar
            .get_or_insert_with(|| frame_bar(total))
            .set_position(done as u64),
    });
    // The summary line below says what the bar said.
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let summary = result?;
    let r = &summary.results;
    let frames = r.timestamps.len();
    // Every output by its name in --out; folders (flow/) with a slash.
    let written: Vec<String> = summary
        .files
        .iter()
        .map(|p| {
            let name = p.file_name().unwrap_or_default().to_string_lossy();
            match p.is_dir() {
                true => format!("{name}/"),
                false => name.into_owned(),
            }
        })
        .collect();
    inform(&format!(
        "{}: {frames} frames, {} pair{} in {:.1} s ({:.2} frames/s) on {}; wrote into {}: {}",
        r.name,
        r.motions.len(),
        if r.motions.len() == 1 { "" } else { "s" },
        summary.seconds,
        frames as f64 / summary.seconds.max(1e-9),
        summary.device,
        out_dir.display(),
        written.join(", ")
    ));
    if !summary.skipped.is_empty() {
        inform(&format!(
            "note: {} frame(s) skipped, listed in skipped.csv",
            summary.skipped.len()
        ));
    }
    if let Some(m) = &r.metrics {
        warn_if_unaligned(m);
        out(&m.summary(Align::Sim3))?;
        if let Some(u) = &m.uncertainty {
            out(&u.brief())?;
        }
    }
    Ok(())
}

/// The progress bar of `run` on stderr (indicatif draws it only when stderr is a terminal):
/// frames done, frames per second, time left. The rate is measured from the frame the bar
/// started at (the first frame has no pair to estimate).
fn frame_bar(total: usize) -> ProgressBar {
    use indicatif::ProgressState;
    let rate = |state: &ProgressState| {
        let (done, secs) = (state.pos().saturating_sub(1), state.elapsed().as_secs_f64());
        (done > 0 && secs > 0.0).then(|| done as f64 / secs)
    };
    let style = ProgressStyle::with_template("[{bar:30}] {pos}/{len} frames  {fps}  {left}")
        .expect("a valid template")
        .progress_chars("#>.")
        .with_key(
            "fps",
            move |state: &ProgressState, w: &mut dyn std::fmt::Write| {
                let _ = match rate(state) {
                    Some(r) => write!(w, "{r:.2} fps"),
                    None => write!(w, "-- fps"),
                };
            },
        )
        .with_key(
            "left",
            move |state: &ProgressState, w: &mut dyn std::fmt::Write| {
                let _ = match rate(state) {
                    Some(r) => {
                        let left =
                            (state.len().unwrap_or(0).saturating_sub(state.pos())) as f64 / r;
                        write!(w, "{}:{:02} left", left as u64 / 60, left as u64 % 60)
                    }
                    None => write!(w, "--:-- left"),
                };
            },
        );
    ProgressBar::new(total as u64).with_style(style)
}
