//! The posefm command line. Every failure prints one line `error: ...` and exits with 1 (130
//! after an interrupt, 2 when the command line does not parse: an unknown option, a missing
//! argument, or a value not of the form its flag takes).

use std::ffi::OsString;
use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use clap::builder::NonEmptyStringValueParser;
use clap::{CommandFactory, Parser, Subcommand, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use posefm::eval::consistency::{self, PairEstimates};
use posefm::eval::{self, Align};
use posefm::gpu::{self, list_adapters, Context};
use posefm::io::calib;
use posefm::io::dataset::DatasetKind;
use posefm::io::image::Image;
use posefm::io::trajectory::{self, TrajFormat};
use posefm::model::sampler::parse_x0;
use posefm::run::{Event, GroundTruthChoice, Interrupt, RunOptions, ScaleChoice, Source};
use posefm::ModelKind;
use posefm::{synth, Engine, Error, InitialSamples, Intrinsics, Result, SamplerConfig, Weights};

#[derive(Parser)]
#[command(
    name = "posefm",
    version,
    about = "PoseFM / TartanVO visual odometry on the GPU (wgpu + WGSL)"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
    /// Only warnings and errors on stderr (no notes, progress or `wrote` lines).
    #[arg(long, short, global = true)]
    quiet: bool,
}

#[derive(Subcommand)]
enum Command {
    /// Optical flow of an image pair, as a Middlebury .flo, a PNG or both.
    ///
    /// The flow is the checkpoint's PWC-Net's; --out writes it as a .flo, --png as a
    /// colour-coded picture.
    ///
    /// Both images are preprocessed as the published models expect (centre crop to 448x640,
    /// enlarged first when smaller). The flow is at 1/4 resolution, 112x160, in pixels of the
    /// 448x640 crop (the network output x 20).
    Flow {
        /// Weights file (.safetensors; see weights-format/SPEC.md).
        #[arg(long, short, value_name = "FILE")]
        weights: PathBuf,
        /// First image (PNG or JPEG).
        #[arg(long, value_name = "FILE")]
        img1: PathBuf,
        /// Second image, same size as the first.
        #[arg(long, value_name = "FILE")]
        img2: PathBuf,
        /// Output .flo file (Middlebury); needed unless --png is given.
        #[arg(long, short, value_name = "FILE", required_unless_present = "png")]
        out: Option<PathBuf>,
        /// Write a colour-coded PNG of the flow (Middlebury colour wheel: hue the direction,
        /// saturation the length, relative to the largest flow), at the flow's 160x112.
        #[arg(long, value_name = "FILE")]
        png: Option<PathBuf>,
        /// Draw the --png at the size of the 640x448 network crop instead (the flow sampled
        /// bilinearly), with the colour wheel as a legend in the lower right corner: its rim
        /// is the largest flow.
        #[arg(long, requires = "png")]
        png_crop: bool,
        #[command(flatten)]
        gpu: GpuArgs,
    },
    /// Visual odometry over an image sequence: trajectory, uncertainty, metrics
    ///
    /// Input: a folder of images (--images DIR with --calib or --intrinsics), a dataset in its
    /// published layout (--dataset KIND PATH) or a ROS 2 bag (--bag FILE). Frames stream
    /// through the GPU one at a time; each pair of consecutive frames gives m samples of the relative motion: their mean is the
    /// estimate, their standard deviation its uncertainty.
    ///
    /// Files written to --out DIR (poses in the camera frame, x right, y down, z forward, unless
    /// named otherwise):
    ///
    ///   trajectory.tum    `timestamp tx ty tz qx qy qz qw` per frame (dataset timestamps or a
    ///                     bag's header stamps in seconds, else the frame index); evo:
    ///                     `evo_ape tum GT trajectory.tum -as`
    ///
    ///   trajectory.kitti  12 values of [R | t] per frame, row-major
    ///
    ///   frames.csv        frame,timestamp,file,topic,message per frame of the trajectory (row
    ///                     i is pose i): its index in the sequence (as --frames counts), the
    ///                     timestamp of trajectory.tum, and its image: the file, or the bag with
    ///                     the topic and the message's index on it
    ///
    ///   motions.csv       per pair: pair,t0,t1,tx,ty,tz,rx,ry,rz,std_tx,...,std_rz,frame0,frame1:
    ///                     mean and standard deviation of the samples, NED body frame (x forward,
    ///                     y right, z down), pose_std applied, before any ground-truth scale
    ///                     alignment; the pair's frames by their index in frames.csv
    ///
    ///   samples.csv       pair,sample,tx,ty,tz,rx,ry,rz,frame0,frame1: every sample, same frame
    ///                     and units
    ///
    ///   covariances.csv   pair,t0,t1,c_tx_tx,c_tx_ty,...,c_rz_rz: per pair the 6x6 covariance
    ///                     of the samples (ddof 0: the diagonal is motions.csv's std squared),
    ///                     camera frame, 36 values row-major over (tx,ty,tz,rx,ry,rz): the
    ///                     order of a ROS nav_msgs/Odometry twist covariance. Raw motions, as
    ///                     motions.csv. TartanVO has one sample per pair: its covariance is 0
    ///
    ///   posegraph.g2o     g2o pose graph: VERTEX_SE3:QUAT per pose of trajectory.tum,
    ///                     EDGE_SE3:QUAT per pair (the pair's mean motion; information the
    ///                     inverse covariance in g2o's error convention: translation, then x y z
    ///                     of the unit quaternion). Singular covariances (fewer than 7 samples,
    ///                     TartanVO) are regularised by an eigenvalue floor the header states
    ///
    ///   trajectory_cov.csv
    ///                     frame,t,c_tx_tx,c_tx_ty,...,c_rz_rz: per pose the 21 entries on and
    ///                     above the diagonal of its 6x6 covariance, propagated to first order
    ///                     from the pairs' (independent) covariances: position and rotation
    ///                     errors in the first camera's frame (p = p^ + dp, R = exp(dth) R^);
    ///                     the plot's ellipses are its position block
    ///
    ///   metrics.json      with ground truth: ATE (Sim(3)-aligned), RPE (delta 1 frame; also
    ///                     ARE, ||R - I||_F) and the uncertainty (NEES, coverage, Spearman of
    ///                     the raw motions and covariances.csv), as `posefm eval --run DIR
    ///                     --json` prints them; "scale_source" (--scale), "gt_scaled" (the
    ///                     paper's protocol) and, when rescaled, "unscaled" (raw motions)
    ///
    ///   groundtruth.tum, groundtruth.kitti
    ///                     with ground truth: its pose at every frame of the trajectory, in
    ///                     the trajectory's formats (what metrics.json was computed against;
    ///                     `posefm eval --ref DIR/groundtruth.tum --run DIR`)
    ///
    ///   trajectory.png    1000x1000: top view (equal scale, the flattest axis dropped) of
    ///                     the estimate (Sim(3)-aligned when there is ground truth) and the
    ///                     ground truth, the start, and up to 40 1-sigma position ellipses
    ///                     of trajectory_cov.csv; below it the per-pair translation std;
    ///                     a title with the sequence, frames, samples per pair, ATE and RPE
    ///
    ///   flow/NNNNNN.flo   with --save-flow: the flow of pair N (Middlebury .flo)
    ///
    /// With ground truth (and --scale gt, the default), every pair's samples are first
    /// rescaled to the ground-truth translation norm of that pair (the paper's protocol;
    /// --scale FILE takes the norms from a file); trajectory files, pose graph,
    /// trajectory_cov.csv, ATE, RPE and plot use the rescaled motions; motions.csv,
    /// samples.csv, covariances.csv and the uncertainty metrics keep the raw ones. The
    /// summary then prints the median NEES and the 2-sigma coverage.
    ///
    ///   skipped.csv       with --skip-bad-frames: frame,path,reason of every frame left out
    ///
    /// With --odometry-out FILE.mcap the odometry is also written as a ROS 2 bag (see the
    /// option).
    ///
    /// A progress bar (frames done, frames per second, time left; indicatif) is drawn on
    /// stderr when it is a terminal.
    ///
    /// Every output file is written atomically (temporary file, then rename). A run that stops
    /// early, on a frame that cannot be read or on an interrupt (Ctrl-C, SIGTERM; the current
    /// frame is finished first; a second interrupt drops it and writes at once), still writes
    /// the outputs of the frames finished so far and exits with 1 (130 after an interrupt).
    #[command(verbatim_doc_comment)]
    Run(Box<RunArgs>),
    /// ATE and RPE (as evo), and how well covariances predict the errors
    ///
    /// ATE: position errors after Umeyama alignment (`evo_ape -a -s` for sim3); RPE: relative
    /// pose errors for consecutive poses (`evo_rpe --delta 1 -a -s`), on the aligned estimate.
    /// TUM files are associated by nearest timestamp (within --max-diff); KITTI files must have
    /// one pose per frame each.
    ///
    /// Uncertainty (--cov FILE or --run DIR): each pair's estimated relative motion is paired
    /// with the ground truth's between the same frames (associated as above). The translation
    /// is scaled to the ground-truth norm of the pair (the paper's protocol), its covariance by
    /// the same factor squared; errors are (translation, rotation vector) differences in the
    /// camera frame of the pair's first frame. Reported: NEES of the rotation (3 dof), the
    /// translation (3 dof) and both (6 dof), mean and median beside the chi-square's (the
    /// scale alignment takes out the error along the translation, so a consistent
    /// translation NEES comes out below 3); coverage per axis and jointly (the chi-square
    /// region of equal probability) at 1, 2 and 3 sigma against 68.3, 95.4 and 99.7%;
    /// Spearman correlation of predicted std norm and error norm; with --plot a reliability
    /// diagram. Covariances that cannot be inverted get the eigenvalue floor of
    /// posegraph.g2o (see `posefm run --help`); the count is reported.
    #[command(verbatim_doc_comment)]
    Eval(EvalArgs),
    /// Frames per second of the whole pipeline on generated 640x480 frames.
    ///
    /// Synthetic PoseFM weights (seed 7) unless --weights is given. Streams a first frame (no
    /// pair yet: a pair ends at the next frame), --warmup untimed frames (the first compiles
    /// the pipelines), then reports the median of --frames frames per stage: upload
    /// (CPU), preprocess, pyramid (one image: the stream reuses the previous frame's), decoder,
    /// encoder, sampler (GPU timestamps where the adapter has them) and readback (CPU), with
    /// end-to-end ms, frames per second, GFLOP/s and the GPU memory allocated.
    /// `cargo bench --bench fps -- OPTIONS` runs this command. What it does meanwhile
    /// (building the engine, each warm-up and timed frame) is shown on stderr: a spinner on a
    /// terminal, else a `bench: ...` line per step.
    ///
    /// GFLOP/s count the multiply-adds of direct convolutions. On CPU adapters (lavapipe) the
    /// cpu kernel set broadcasts weights between subgroup lanes and runs most 3x3 convolutions
    /// as Winograd convolutions (fewer multiplies); to compare, --no-winograd runs them directly
    /// and --kernels portable runs the portable kernels GPUs use. --profile names the kernel
    /// of every dispatch.
    Bench {
        /// Weights file (.safetensors); default: synthetic weights.
        #[arg(long, short, value_name = "FILE")]
        weights: Option<PathBuf>,
        /// Timed frames.
        #[arg(
            long,
            value_name = "N",
            default_value_t = 5,
            value_parser = value::frame_count,
            allow_negative_numbers = true
        )]
        frames: usize,
        /// Untimed frames first.
        #[arg(
            long,
            value_name = "N",
            default_value_t = 2,
            value_parser = value::whole_number,
            allow_negative_numbers = true
        )]
        warmup: usize,
        /// m, samples per pair.
        #[arg(
            long,
            value_name = "M",
            default_value_t = 10,
            value_parser = value::samples,
            allow_negative_numbers = true
        )]
        samples: usize,
        /// num_t, points of the ODE time grid (num_t - 1 midpoint steps).
        #[arg(
            long,
            value_name = "N",
            default_value_t = 5,
            value_parser = value::steps,
            allow_negative_numbers = true
        )]
        steps: usize,
        /// Print one JSON object: {"adapter","fps","pipelined_fps","ms":{..,"total"},"gflops",
        /// "gpu_mem_mb","kernels","conv_kernels",..}.
        #[arg(long)]
        json: bool,
        /// Instead, time every dispatch of one pair on its own and list the slowest layers.
        #[arg(long, conflicts_with_all = ["json", "plan"])]
        profile: bool,
        /// Instead, list every dispatch of one streamed frame with the chosen kernels (kernel,
        /// workgroup size and count, multiply-adds, the longest chain of them in one
        /// invocation, bytes read and written) and a lower bound on an H100-class GPU: the sum
        /// of max(MACs / 30e12, chain / 1.7e9, bytes / 3e12) + 2 us per dispatch. Runs nothing
        /// on the adapter; with --json one object {"kernels","adapter","bound_ms","dispatches"}.
        #[arg(long, conflicts_with = "tiles")]
        plan: bool,
        /// Instead, time every distinct conv shape of the model with every GEMM tile of the gpu
        /// kernel set (each dispatch alone, GPU timestamps, best of 3) beside the tile the set
        /// chooses: how a GPU's tiles are tuned. Slow on CPU adapters.
        #[arg(long, conflicts_with = "profile")]
        tiles: bool,
        #[command(flatten)]
        gpu: GpuArgs,
    },
    /// List and validate the tensors of a weights file.
    Inspect {
        /// Weights file (.safetensors).
        #[arg(value_name = "FILE", required_unless_present = "weights_flag")]
        weights: Option<PathBuf>,
        /// The same, as `--weights` elsewhere.
        #[arg(
            long = "weights",
            short,
            value_name = "FILE",
            conflicts_with = "weights"
        )]
        weights_flag: Option<PathBuf>,
    },
    /// Write deterministic synthetic weights, for tests and benchmarks.
    SynthWeights {
        /// Seed of the generator of the fan-in scaled weights (weights-format/synth.py makes
        /// the same tensors from it).
        #[arg(
            long,
            value_name = "S",
            default_value_t = 7,
            value_parser = value::seed,
            allow_negative_numbers = true
        )]
        seed: u64,
        /// Which network: posefm (flowNet + poseNet) or tartanvo (flowNet + flowPoseNet).
        #[arg(long, value_enum, default_value_t = SynthVariant::Posefm)]
        variant: SynthVariant,
        /// Output .safetensors file.
        #[arg(long, short, value_name = "FILE")]
        out: PathBuf,
    },
    /// List a ROS 2 bag's topics (MCAP): type, count and rate, image topics marked.
    ///
    /// The rates are from the messages' log times. An image topic is what `posefm run --bag
    /// FILE --topic TOPIC` reads.
    BagInfo {
        /// The bag (.mcap).
        #[arg(value_name = "FILE")]
        bag: PathBuf,
    },
    /// List the GPU adapters wgpu can see (names usable with --adapter).
    Adapters {
        /// Per adapter: backend, driver, device type, subgroup sizes, features, key limits and
        /// the kernel set `--kernels auto` takes there (and for lavapipe, its Mesa version).
        #[arg(long, short)]
        verbose: bool,
    },
    /// List every kernel the engine builds on the adapter
    ///
    /// Both models streaming a 640x480 frame (with and without a lens) with every kernel set the
    /// adapter runs, f32 and f16 weights, Winograd on and off, plus every kernel family and GEMM
    /// tile. Per kernel: file, constants, entry point, invocations per workgroup, subgroups and
    /// workgroup memory. Compiles every pipeline; runs nothing on the GPU.
    Kernels {
        /// One JSON object {"adapter","kernels":[{"name","file","entry","constants",
        /// "subgroups","wgsl","workgroup_size","workgroup_bytes"}]}: what tests/dawn/check.mjs
        /// compiles with Dawn.
        #[arg(long)]
        json: bool,
        /// Use the adapter whose name contains NAME (case-insensitive); default: the
        /// environment variable POSEFM_ADAPTER, else the high-performance adapter.
        #[arg(long, value_name = "NAME", value_parser = NonEmptyStringValueParser::new())]
        adapter: Option<String>,
    },
}

#[derive(clap::Args)]
// One source of frames, any of the three (a missing one is then named as all three).
#[command(group(
    clap::ArgGroup::new("source").required(true).args(["images", "dataset", "bag"])
))]
struct RunArgs {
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
    dataset: Option<Vec<String>>,
    /// A ROS 2 bag (MCAP, e.g. from `ros2 bag record -s mcap`): the frames are the messages of
    /// an image topic, sensor_msgs/Image (rgb8, bgr8, rgba8, bgra8, mono8, mono16) or
    /// sensor_msgs/CompressedImage (jpeg, png), timestamped by their header stamps; the
    /// camera is the first sensor_msgs/CameraInfo on the topic beside it (/cam/camera_info for
    /// /cam/image_raw) unless --calib or --intrinsics is given. `posefm bag-info` lists a bag.
    #[arg(long, value_name = "FILE")]
    bag: Option<PathBuf>,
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
    /// Also write the flow of every pair as flow/NNNNNN.flo (Middlebury; 112x160, in pixels of
    /// the 448x640 network crop).
    #[arg(long)]
    save_flow: bool,
    /// Leave out frames that cannot be read or decoded (or have another size than the first
    /// readable one) instead of stopping; the stream goes on from the last good frame, and
    /// skipped.csv lists every frame left out (frame index, path, reason).
    #[arg(long)]
    skip_bad_frames: bool,
    #[command(flatten)]
    gpu: GpuArgs,
}

#[derive(clap::Args)]
// An estimate, --est or --run; --plot needs covariances, --cov or --run.
#[command(group(clap::ArgGroup::new("estimate").required(true).args(["est", "run"])))]
#[command(group(clap::ArgGroup::new("covariances").multiple(true).args(["cov", "run"])))]
struct EvalArgs {
    /// Reference (ground-truth) trajectory.
    #[arg(long = "ref", short, value_name = "FILE")]
    reference: PathBuf,
    /// Estimated trajectory.
    #[arg(long, short, value_name = "FILE")]
    est: Option<PathBuf>,
    /// Covariances of the estimate's relative motions (a run's covariances.csv): evaluate the
    /// uncertainty too. The motions are the relative poses of --est between the pairs'
    /// frames, so --est must be at the scale the covariances describe (the trajectory of a
    /// run without ground truth); for a run's folder take --run.
    #[arg(long, value_name = "FILE", conflicts_with = "run")]
    cov: Option<PathBuf>,
    /// A run's output folder: its trajectory.tum (trajectory.kitti when --ref is KITTI) as
    /// --est, and the uncertainty of the raw motions of motions.csv with covariances.csv.
    #[arg(long, value_name = "DIR")]
    run: Option<PathBuf>,
    /// Write the reliability diagram of the covariances as a 1000x1000 PNG: observed against
    /// nominal probability of the NEES regions at 10 levels, rotation, translation and pose,
    /// with the diagonal a calibrated estimator follows (needs --cov or --run).
    #[arg(long, value_name = "FILE", requires = "covariances")]
    plot: Option<PathBuf>,
    /// Format of both files [default: from the first data line: 8 values TUM, 12 KITTI].
    #[arg(long, value_enum)]
    format: Option<FormatArg>,
    /// Alignment of the estimate to the reference before errors are taken: sim3 (Umeyama with
    /// scale, `evo_ape -a -s`), se3 (without scale, `-a`) or none.
    #[arg(long, value_enum, default_value_t = AlignArg::Sim3)]
    align: AlignArg,
    /// Largest timestamp difference, in seconds, for associating TUM poses (evo's default).
    #[arg(
        long,
        value_name = "SECONDS",
        default_value_t = posefm::io::association::MAX_DIFF,
        value_parser = value::seconds,
        allow_negative_numbers = true
    )]
    max_diff: f64,
    /// Print {"ate":{"rmse","mean","median","max","std"},"rpe":{"trans_rmse","rot_rmse_deg",
    /// "rot_rmse_are"},"scale","poses","gt_scaled":{"ate","rpe","scale","poses"}} as JSON
    /// instead of text (rot_rmse_are: evo's rot_part ||R - I||_F, the published tables' ARE;
    /// gt_scaled: the paper's protocol, each relative motion of the estimate rescaled to the
    /// reference's translation norm, composed, Sim(3)-aligned); with --cov or --run also "uncertainty":
    /// {"pairs","regularised","nees":{G:{"mean","median","chi2_mean","chi2_median"}},
    /// "coverage":{"sigma","nominal","tx".."rz",G},"spearman":{"translation","rotation"},
    /// "reliability":{"nominal",G}}, G = rotation, translation, pose. When the reference
    /// positions are static or collinear (two poses, a straight line) no alignment is
    /// possible: the errors are then of the unaligned estimate, "scale" is 1 and
    /// "alignment_skipped" says why (a warning too; the exit code stays 0).
    #[arg(long)]
    json: bool,
}

#[derive(Clone, Copy, ValueEnum)]
enum FormatArg {
    Tum,
    Kitti,
}

#[derive(Clone, Copy, ValueEnum)]
enum AlignArg {
    Sim3,
    Se3,
    None,
}

#[derive(clap::Args)]
struct GpuArgs {
    /// Use the adapter whose name contains NAME (case-insensitive); default: the environment
    /// variable POSEFM_ADAPTER, else the high-performance adapter. See `posefm adapters`.
    #[arg(long, value_name = "NAME", value_parser = NonEmptyStringValueParser::new())]
    adapter: Option<String>,
    /// Kernel set: auto (cpu on CPU adapters with 8-lane subgroups such as lavapipe, portable
    /// on other CPU adapters such as SwiftShader, gpu on GPUs), cpu (weights
    /// broadcast between subgroup lanes and Winograd convolutions; needs subgroups of at least 8
    /// lanes), gpu (implicit-GEMM convolutions tiled through workgroup memory, split-K for small
    /// layers; any adapter) or portable (the simple kernels, any adapter). Default: the
    /// environment variable POSEFM_KERNELS, else auto. All sets compute the same function (the
    /// goldens run each).
    #[arg(long, value_name = "SET", value_parser = ["auto", "cpu", "gpu", "portable"])]
    kernels: Option<String>,
    /// Run the cpu set's 3x3 convolutions directly instead of as Winograd convolutions (to
    /// compare them; POSEFM_WINOGRAD=0 does the same).
    #[arg(long)]
    no_winograd: bool,
    /// Store the convolution weights as f16 (arithmetic stays f32): half their memory. On
    /// the synthetic test weights the flow moves by at most 1e-3 (in flow/20 units) and the
    /// samples by 5e-4 of their range; no faster on lavapipe (see README).
    #[arg(long)]
    half_weights: bool,
    /// Open the device with exactly WebGPU's default limits (16 KiB of workgroup memory, 8
    /// storage buffers per stage, 128 MiB per binding) instead of the adapter's: what a browser
    /// gives, to check that a run fits there (POSEFM_LIMITS=webgpu does the same).
    #[arg(long)]
    webgpu_limits: bool,
}

impl GpuArgs {
    /// The flags over the POSEFM_* environment variables.
    fn options(&self) -> Result<gpu::Options> {
        let mut options = gpu::Options::from_vars(|name| std::env::var(name).ok())?;
        if let Some(name) = &self.adapter {
            options.adapter = Some(name.clone());
        }
        if let Some(set) = &self.kernels {
            options.kernels = gpu::parse_kernels(set)?;
        }
        options.winograd &= !self.no_winograd;
        options.half_weights = self.half_weights;
        if self.webgpu_limits {
            options.limits = gpu::DeviceLimits::WebGpuDefault;
        }
        Ok(options)
    }

    fn ctx(&self) -> Result<Context> {
        Context::with_options(&self.options()?)
    }
}

#[derive(Clone, Copy, ValueEnum)]
enum SynthVariant {
    Posefm,
    Tartanvo,
}

fn main() -> ExitCode {
    let cli = match parse_command_line(std::env::args_os()) {
        Ok(cli) => cli,
        Err(NotParsed::Help(e)) => e.exit(),
        Err(NotParsed::Usage(line)) => {
            eprintln!("error: {line}");
            return ExitCode::from(USAGE_ERROR);
        }
    };
    QUIET.store(cli.quiet, Ordering::Relaxed);
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}

/// The exit code of a command line that does not parse, as clap's own.
const USAGE_ERROR: u8 = 2;

/// Why a command line gives no [`Cli`].
enum NotParsed {
    /// `--help`, `--version` or a bare `posefm`: clap prints it and exits.
    Help(clap::Error),
    /// A usage error as one line, for exit code [`USAGE_ERROR`].
    Usage(String),
}

/// Parses the command line. Every value is checked here, by its flag's value parser (or, for
/// `--dataset`'s KIND, right after), so that a malformed value is a usage error like a
/// missing one; what is left for the commands is whether files exist and fit the data.
fn parse_command_line(
    args: impl IntoIterator<Item = OsString>,
) -> std::result::Result<Cli, NotParsed> {
    let parsed = Cli::try_parse_from(args).and_then(|cli| check_dataset_kind(&cli).map(|()| cli));
    parsed.map_err(|e| {
        let help = !e.use_stderr()
            || e.kind() == clap::error::ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand;
        match help {
            true => NotParsed::Help(e),
            false => NotParsed::Usage(one_line_usage_error(&e.render().to_string())),
        }
    })
}

/// `--dataset KIND PATH`'s KIND, which clap cannot check on its own (both values share one
/// value parser).
fn check_dataset_kind(cli: &Cli) -> std::result::Result<(), clap::Error> {
    let Command::Run(args) = &cli.command else {
        return Ok(());
    };
    match args.dataset.as_deref() {
        Some([kind, _]) if dataset_kind(kind).is_none() => {
            let mut command = Cli::command();
            command.build(); // names the subcommand `posefm run` in the usage
            let run = command
                .find_subcommand_mut("run")
                .expect("run is a subcommand");
            Err(run.error(
                clap::error::ErrorKind::InvalidValue,
                format!("invalid value '{kind}' for '--dataset <KIND> <PATH>': expected KIND kitti, tum, tartanair or euroc"),
            ))
        }
        _ => Ok(()),
    }
}

/// A dataset layout by its `--dataset` name (any case).
fn dataset_kind(name: &str) -> Option<DatasetKind> {
    match name.to_lowercase().as_str() {
        "kitti" => Some(DatasetKind::Kitti),
        "tum" => Some(DatasetKind::Tum),
        "tartanair" => Some(DatasetKind::TartanAir),
        "euroc" => Some(DatasetKind::Euroc),
        _ => None,
    }
}

/// `--intrinsics` as given and as read.
#[derive(Clone)]
struct IntrinsicsArg {
    given: String,
    intrinsics: Intrinsics,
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

/// The value parsers of the flags whose type alone does not say what is well formed. Each
/// error says the form expected; clap puts the flag before it ("invalid value 'x' for
/// '--flag <FORM>': ...").
mod value {
    use std::path::PathBuf;

    use posefm::io::calib;
    use posefm::run::ScaleChoice;
    use posefm::SamplerConfig;

    use super::IntrinsicsArg;

    pub fn whole_number(s: &str) -> Result<usize, String> {
        s.parse()
            .map_err(|_| "expected a whole number (0, 1, 2, ...)".to_string())
    }

    /// Timed frames of `bench`: at least one, or there is nothing to report.
    pub fn frame_count(s: &str) -> Result<usize, String> {
        match whole_number(s)? {
            0 => Err("expected a whole number of frames, at least 1".into()),
            n => Ok(n),
        }
    }

    /// m, in the range the sampler takes ([`SamplerConfig::validate`] says it).
    pub fn samples(s: &str) -> Result<usize, String> {
        sampler_field(s, "samples per pair", |c, m| c.samples = m)
    }

    /// num_t, in the range the sampler takes.
    pub fn steps(s: &str) -> Result<usize, String> {
        sampler_field(s, "points of the time grid", |c, n| c.num_t = n)
    }

    /// A whole number of `what`, set into the default sampler by `set` and checked by its
    /// `validate`, which says the range.
    fn sampler_field(
        s: &str,
        what: &str,
        set: fn(&mut SamplerConfig, usize),
    ) -> Result<usize, String> {
        let expected = format!("expected a whole number of {what}");
        let n = s.parse().map_err(|_| expected.clone())?;
        let mut sampler = SamplerConfig::default();
        set(&mut sampler, n);
        sampler.validate().map_err(|e| format!("{expected}; {e}"))?;
        Ok(n)
    }

    pub fn seed(s: &str) -> Result<u64, String> {
        s.parse()
            .map_err(|_| format!("expected a whole number from 0 to {}", u64::MAX))
    }

    pub fn seconds(s: &str) -> Result<f64, String> {
        s.parse::<f64>()
            .ok()
            .filter(|v| *v >= 0.0 && v.is_finite())
            .ok_or_else(|| "expected a non-negative number of seconds".to_string())
    }

    pub fn field_of_view(s: &str) -> Result<f64, String> {
        s.parse::<f64>()
            .ok()
            .filter(|v| *v > 0.0 && *v < 180.0)
            .ok_or_else(|| "expected degrees strictly between 0 and 180".to_string())
    }

    /// `START:END`, `START:` or `:END`: a range that holds a frame (END exclusive).
    pub fn frame_range(s: &str) -> Result<(usize, Option<usize>), String> {
        const FORM: &str =
            "expected START:END, START: or :END (frame indices from 0, END excluded)";
        let index = |t: &str| match t.trim() {
            "" => Ok(None),
            t => t.parse::<usize>().map(Some).map_err(|_| FORM.to_string()),
        };
        let (a, b) = s.split_once(':').ok_or_else(|| FORM.to_string())?;
        let (start, end) = (index(a)?.unwrap_or(0), index(b)?);
        match end {
            Some(end) if end <= start => Err(format!(
                "{FORM}; {start}:{end} holds no frame: END must be greater than START"
            )),
            _ => Ok((start, end)),
        }
    }

    /// `gt`, `none`, or a file of norms or speeds (whether it exists is the run's to say).
    pub fn scale(s: &str) -> Result<ScaleChoice, String> {
        match s {
            "gt" => Ok(ScaleChoice::GroundTruth),
            "none" => Ok(ScaleChoice::None),
            "" => Err("expected gt, none or a FILE of per-pair norms or timestamped speeds".into()),
            file => Ok(ScaleChoice::File(PathBuf::from(file))),
        }
    }

    /// A camera key of a Kalibr camchain.
    pub fn camera(s: &str) -> Result<String, String> {
        let digits = s.strip_prefix("cam").unwrap_or("");
        match !digits.is_empty() && digits.bytes().all(|b| b.is_ascii_digit()) {
            true => Ok(s.to_string()),
            false => Err("expected camN, a camera of a Kalibr camchain (cam0, cam1, ...)".into()),
        }
    }

    pub fn mcap_file(s: &str) -> Result<PathBuf, String> {
        match s.ends_with(".mcap") && s.len() > ".mcap".len() {
            true => Ok(PathBuf::from(s)),
            false => Err("expected FILE.mcap, a file name ending in .mcap".into()),
        }
    }

    /// fx,fy,cx,cy[,k1,k2,p1,p2[,k3]] or a published camera's name.
    pub fn intrinsics(s: &str) -> Result<IntrinsicsArg, String> {
        const FORM: &str = "expected fx,fy,cx,cy[,k1,k2,p1,p2[,k3]] (separated by commas) or published-kitti, published-tum or published-tartanair";
        let words: Vec<&str> = s.split_whitespace().collect();
        if !s.contains(',') && words.len() > 1 {
            // The one-line calibration file separates its values by spaces; this flag does not.
            return Err(format!("{FORM}; commas, not spaces: {}", words.join(",")));
        }
        let intrinsics = calib::parse_intrinsics_arg(s).map_err(|e| {
            let e = e.to_string();
            let detail = e
                .strip_prefix(&format!("--intrinsics '{s}': "))
                .unwrap_or(&e);
            match detail.starts_with("expected") {
                // The form itself was wrong: a name that is none of the published ones, or
                // another count of values.
                true if s.contains(',') => format!("{FORM}; {} values given", s.split(',').count()),
                true => FORM.to_string(),
                false => format!("{FORM}; {detail}"),
            }
        })?;
        Ok(IntrinsicsArg {
            given: s.to_string(),
            intrinsics,
        })
    }
}

/// `--quiet`: no notes, progress or `wrote` lines on stderr.
static QUIET: AtomicBool = AtomicBool::new(false);

/// A line on stderr for the user (a note, what was written), unless `--quiet`.
fn inform(line: &str) {
    if !QUIET.load(Ordering::Relaxed) {
        eprintln!("{line}");
    }
}

/// clap's usage error (message, tips, usage, each a paragraph) as one line.
fn one_line_usage_error(rendered: &str) -> String {
    let (mut msg, mut rest) = (String::new(), Vec::new());
    for block in rendered
        .split("\n\n")
        .map(str::trim)
        .filter(|b| !b.is_empty())
    {
        if let Some(m) = block.strip_prefix("error:") {
            let mut lines = m.lines().map(str::trim).filter(|l| !l.is_empty());
            msg = lines.next().unwrap_or("").to_string();
            let more: Vec<&str> = lines.collect();
            if !more.is_empty() {
                msg = format!("{} {}", msg, more.join(", "));
            }
        } else if let Some(u) = block.strip_prefix("Usage:") {
            rest.push(format!("usage: {}", u.trim()));
        } else if !block.starts_with("For more information") {
            rest.push(block.lines().map(str::trim).collect::<Vec<_>>().join(" "));
        }
    }
    rest.push("see --help".into());
    format!("{msg} ({})", rest.join("; "))
}

/// Writes to stdout; a closed pipe (`posefm inspect w | head`) is an error, not a panic.
fn out(text: &str) -> Result<()> {
    let mut stdout = std::io::stdout().lock();
    stdout
        .write_all(text.as_bytes())
        .and_then(|_| stdout.flush())
        .map_err(|e| Error::io(Path::new("stdout"), e))
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Flow {
            weights,
            img1,
            img2,
            out,
            png,
            png_crop,
            gpu,
        } => cmd_flow(weights, img1, img2, out, (png, png_crop), gpu),
        Command::Run(args) => cmd_run(*args),
        Command::Eval(args) => cmd_eval(args),
        Command::Bench {
            weights,
            frames,
            warmup,
            samples,
            steps,
            json,
            profile,
            plan,
            tiles,
            gpu,
        } => cmd_bench(
            posefm::bench::BenchOptions {
                weights,
                frames,
                warmup,
                samples,
                num_t: steps,
                gpu: gpu.options()?,
            },
            json,
            BenchMode::of(profile, plan, tiles),
        ),
        Command::Inspect {
            weights,
            weights_flag,
        } => cmd_inspect(weights.or(weights_flag).unwrap_or_default()),
        Command::SynthWeights { seed, variant, out } => cmd_synth_weights(seed, variant, out),
        Command::BagInfo { bag } => out(&posefm::io::bag::info_text(&bag)?),
        Command::Adapters { verbose } => cmd_adapters(verbose),
        Command::Kernels { json, adapter } => cmd_kernels(json, adapter),
    }
}

fn cmd_flow(
    weights: PathBuf,
    img1: PathBuf,
    img2: PathBuf,
    out: Option<PathBuf>,
    (png, png_crop): (Option<PathBuf>, bool),
    gpu: GpuArgs,
) -> Result<()> {
    // Everything that can be checked is checked before the GPU work.
    let (a, b) = (Image::load(&img1)?, Image::load(&img2)?);
    if (a.width, a.height) != (b.width, b.height) {
        return Err(Error::Invalid(format!(
            "{} is {}x{} but {} is {}x{}: the two images of a pair must have one size",
            img1.display(),
            a.width,
            a.height,
            img2.display(),
            b.width,
            b.height
        )));
    }
    for p in out.iter().chain(&png) {
        let dir = p
            .parent()
            .filter(|d| !d.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        posefm::io::check_writable_dir(dir, "output folder")?;
    }
    let weights = Weights::load(&weights)?;
    let mut engine = Engine::new(gpu.ctx()?, &weights, SamplerConfig::default())?;
    let flow = engine.flow(&a, &b)?;
    if let Some(out) = &out {
        posefm::io::write_atomic(out, &flow.to_flo())?;
    }
    if let Some(png) = &png {
        let picture = match png_crop {
            true => flow.to_color_with_legend(posefm::engine::NET_W / flow.width),
            false => flow.to_color(),
        };
        let mut bytes = Vec::new();
        picture
            .write_to(
                &mut std::io::Cursor::new(&mut bytes),
                image::ImageFormat::Png,
            )
            .map_err(|e| {
                posefm::Error::Invalid(format!("{}: cannot encode PNG: {e}", png.display()))
            })?;
        posefm::io::write_atomic(png, &bytes)?;
    }
    let written: Vec<String> = out
        .iter()
        .chain(&png)
        .map(|p| p.display().to_string())
        .collect();
    inform(&format!(
        "wrote {} ({}x{} flow) on {}",
        written.join(", "),
        flow.width,
        flow.height,
        engine.ctx.gpu.describe()
    ));
    Ok(())
}

/// The first SIGINT / SIGTERM stops the run after the current frame (it then writes its
/// outputs); a second one writes the outputs of the frames finished at once, dropping the frame
/// in progress, and quits.
fn interrupt_handler() -> Result<Arc<Interrupt>> {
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

fn cmd_run(args: RunArgs) -> Result<()> {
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
        _ => {
            return Err(Error::Invalid(
                "give --images DIR, --dataset KIND PATH or --bag FILE".into(),
            ))
        }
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
    let opts = RunOptions {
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
        gpu: args.gpu.options()?,
        save_flow: args.save_flow,
        skip_bad_frames: args.skip_bad_frames,
        stop: Some(interrupt_handler()?),
        odometry_out: args.odometry_out,
    };
    let mut bar: Option<ProgressBar> = None;
    let result = posefm::run::run(&opts, &mut |event| match event {
        // Printed above the bar, which is then drawn again.
        Event::Note(n) => match &bar {
            Some(b) => b.suspend(|| inform(&format!("note: {n}"))),
            None => inform(&format!("note: {n}")),
        },
        Event::Progress { .. } if QUIET.load(Ordering::Relaxed) => {}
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
        "{}: {frames} frames, {} pair{} in {:.1} s ({:.2} frames/s) on {}; wrote {}",
        r.name,
        r.motions.len(),
        if r.motions.len() == 1 { "" } else { "s" },
        summary.seconds,
        frames as f64 / summary.seconds.max(1e-9),
        summary.device,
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

fn cmd_eval(args: EvalArgs) -> Result<()> {
    let format = args.format.map(|f| match f {
        FormatArg::Tum => TrajFormat::Tum,
        FormatArg::Kitti => TrajFormat::Kitti,
    });
    let align = match args.align {
        AlignArg::Sim3 => Align::Sim3,
        AlignArg::Se3 => Align::Se3,
        AlignArg::None => Align::None,
    };
    if let Some(plot) = &args.plot {
        let dir = plot
            .parent()
            .filter(|d| !d.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        posefm::io::check_writable_dir(dir, "folder of --plot")?;
    }
    let reference = trajectory::read(&args.reference, format)?;
    let (est_path, est_format) = match (&args.run, &args.est) {
        (Some(dir), _) => {
            let name = match reference.stamps {
                Some(_) => "trajectory.tum",
                None => "trajectory.kitti",
            };
            (dir.join(name), None)
        }
        (None, Some(est)) => (est.clone(), format),
        (None, None) => return Err(Error::Invalid("give --est FILE or --run DIR".into())),
    };
    let estimate = trajectory::read(&est_path, est_format)?;
    let (r, e) = (
        args.reference.display().to_string(),
        est_path.display().to_string(),
    );
    let mut metrics = eval::evaluate_files(&reference, &estimate, align, args.max_diff, (&r, &e))?;
    let pairs = match (&args.run, &args.cov) {
        (Some(dir), _) => Some(PairEstimates::read_run(dir)?),
        (None, Some(cov)) => Some(PairEstimates::read_covariances(cov)?),
        (None, None) => None,
    };
    if let Some(pairs) = pairs {
        let u =
            consistency::evaluate_pairs(&pairs, &estimate, &reference, args.max_diff, (&e, &r))?;
        if let Some(plot) = &args.plot {
            let title = format!("posefm: reliability of {}", pairs.origin);
            posefm::io::write_atomic(plot, &u.reliability_png(&title)?)?;
            inform(&format!(
                "wrote {} (reliability diagram, 1000x1000)",
                plot.display()
            ));
        }
        metrics.uncertainty = Some(u);
    }
    warn_if_unaligned(&metrics);
    if args.json {
        out(&format!("{}\n", metrics.json(false)))?;
    } else {
        let mut text = metrics.summary(align);
        if let Some(u) = &metrics.uncertainty {
            text.push_str(&u.summary());
        }
        out(&text)?;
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

/// A ground truth too degenerate to align to (static, collinear, two frames) still gives
/// metrics, of the unaligned estimate; the user hears why.
fn warn_if_unaligned(metrics: &eval::Metrics) {
    if let Some(why) = &metrics.alignment_skipped {
        eprintln!("warning: {why}; ATE and RPE are of the unaligned estimate");
    }
}

/// What a long command is doing, on stderr: a spinner with the current step on a terminal,
/// else a `COMMAND: STEP` line per step; nothing with --quiet.
struct Status {
    command: &'static str,
    spinner: Option<ProgressBar>,
}

impl Status {
    fn new(command: &'static str) -> Self {
        let spinner =
            (std::io::stderr().is_terminal() && !QUIET.load(Ordering::Relaxed)).then(|| {
                let s = ProgressBar::new_spinner();
                s.enable_steady_tick(std::time::Duration::from_millis(120));
                s
            });
        Status { command, spinner }
    }

    fn say(&mut self, step: &str) {
        match &self.spinner {
            Some(s) => s.set_message(format!("{}: {step}", self.command)),
            None => inform(&format!("{}: {step}", self.command)),
        }
    }

    fn finish(self) {
        if let Some(s) = self.spinner {
            s.finish_and_clear();
        }
    }
}

/// What `posefm bench` does: time frames, or one of its other reports.
enum BenchMode {
    Frames,
    Profile,
    Plan,
    Tiles,
}

impl BenchMode {
    fn of(profile: bool, plan: bool, tiles: bool) -> Self {
        match (profile, plan, tiles) {
            (true, _, _) => BenchMode::Profile,
            (_, true, _) => BenchMode::Plan,
            (_, _, true) => BenchMode::Tiles,
            _ => BenchMode::Frames,
        }
    }
}

fn cmd_bench(opts: posefm::bench::BenchOptions, json: bool, mode: BenchMode) -> Result<()> {
    use posefm::bench;
    let text = match mode {
        BenchMode::Profile => bench::profile(&opts)?,
        BenchMode::Plan => {
            let report = bench::plan(&opts)?;
            match json {
                true => format!("{}\n", report.to_json()),
                false => report.table(),
            }
        }
        BenchMode::Tiles if json => {
            format!("{}\n", bench::tiles_json(&bench::tiles(&opts, |_| {})?))
        }
        BenchMode::Tiles => {
            out(&bench::tiles_header())?;
            let mut failed = None;
            bench::tiles(&opts, |row| {
                if let Err(e) = out(&bench::tiles_row(row)) {
                    failed.get_or_insert(e);
                }
            })?;
            failed.map_or(Ok(()), Err)?;
            String::new()
        }
        BenchMode::Frames => {
            let mut status = Status::new("bench");
            let report = bench::run_reporting(&opts, &mut |step| status.say(step));
            status.finish();
            let report = report?;
            match json {
                true => format!("{}\n", report.to_json()),
                false => report.table(),
            }
        }
    };
    out(&text)
}

fn cmd_inspect(weights: PathBuf) -> Result<()> {
    let w = Weights::load(&weights)?;
    let mut text = String::new();
    for (name, shape) in w.list() {
        text.push_str(&format!("{name}\t{shape:?}\n"));
    }
    text.push_str(&format!(
        "# {}: {} checkpoint, {} tensors, {} parameters, source: {}\n",
        weights.display(),
        w.model.name(),
        w.list().len(),
        w.parameter_count(),
        w.source
    ));
    out(&text)?;
    Ok(())
}

fn cmd_synth_weights(seed: u64, variant: SynthVariant, out: PathBuf) -> Result<()> {
    let variant = match variant {
        SynthVariant::Posefm => ModelKind::PoseFm,
        SynthVariant::Tartanvo => ModelKind::TartanVo,
    };
    synth::synth_weights(variant, seed).save(&out)?;
    inform(&format!(
        "wrote {} ({} weights, seed {seed})",
        out.display(),
        variant.name()
    ));
    Ok(())
}

fn cmd_adapters(verbose: bool) -> Result<()> {
    let adapters = match verbose {
        true => gpu::adapter_reports(),
        false => list_adapters()
            .into_iter()
            .map(|a| format!("{a}\n"))
            .collect(),
    };
    if adapters.is_empty() {
        return Err(posefm::Error::NoAdapter);
    }
    out(&adapters.concat())?;
    inform("(choose one with --adapter NAME or POSEFM_ADAPTER=NAME)");
    Ok(())
}

fn cmd_kernels(json: bool, adapter: Option<String>) -> Result<()> {
    let adapter = adapter.or_else(|| std::env::var("POSEFM_ADAPTER").ok());
    let catalog = posefm::kernel_catalog::Catalog::build(adapter.as_deref())?;
    match json {
        true => out(&format!("{}\n", catalog.to_json()?)),
        false => out(&catalog.table()?),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
        ("run", "--kernels", &["--kernels", "fast"], &["[possible values: auto, cpu, gpu, portable]"]),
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
        ("bench", "--kernels", &["--kernels", "fast"], &["[possible values: auto, cpu, gpu, portable]"]),
        ("inspect", "FILE", &[""], &["[FILE]"]),
        ("inspect", "--weights", &["--weights", ""], &["<FILE>"]),
        ("synth-weights", "--seed", &["--seed", "seven"], &["expected a whole number from 0 to"]),
        ("synth-weights", "--variant", &["--variant", "big"], &["[possible values: posefm, tartanvo]"]),
        ("synth-weights", "--out", &["--out", ""], &["<FILE>"]),
        ("bag-info", "FILE", &[""], &["<FILE>"]),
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
                (&["--images", "--dataset", "--bag"], &["--images", "frames"]),
            ],
            "eval" => vec![
                (&["--ref"], &["--ref", "gt.tum"]),
                (&["--est", "--run"], &["--est", "trajectory.tum"]),
            ],
            "inspect" => vec![(&["FILE", "--weights"], &["w.safetensors"])],
            "synth-weights" => vec![(&["--out"], &["--out", "w.safetensors"])],
            "bag-info" => vec![(&["FILE"], &["drive.mcap"])],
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
            line.starts_with("the following required arguments were not provided: <--images <DIR>|--dataset <KIND> <PATH>|--bag <FILE>>"),
            "{line}"
        );
    }
}
