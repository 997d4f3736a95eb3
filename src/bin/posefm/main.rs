//! The posefm command line. Every failure prints one line `error: ...` and exits with 1 (130
//! after an interrupt, 2 when the command line does not parse: an unknown option, a missing
//! argument, or a value not of the form its flag takes).
//!
//! This file holds the commands and their help; each command's flags (where they are more than
//! a few) and its work are in a module of its own: [`flow`], [`run`], [`eval`], [`bench`] and
//! [`tools`] (inspect, synth-weights, adapters, kernels). [`parse`] turns a command line into a
//! [`Cli`] or one line of usage error, [`value`] checks the values of flags, [`gpu_args`] is
//! the device flags every GPU command shares, [`console`] what is printed.

mod batch;
mod bench;
mod console;
mod eval;
mod flow;
mod gpu_args;
mod node;
mod parse;
mod run;
mod tools;
mod value;

#[cfg(test)]
mod tests;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use posefm::Result;

use parse::{parse_command_line, NotParsed, USAGE_ERROR};
use tools::SynthVariant;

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
    Flow(flow::FlowArgs),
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
    ///   trajectory.png    1000x1000: top view of the first camera's frame (x right across,
    ///                     z forward up; equal scale) of the estimate (Sim(3)-aligned when
    ///                     there is ground truth) and the ground truth, the start, and up to 40 1-sigma position ellipses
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
    Run(Box<run::RunArgs>),
    /// Join the folders of a sequence's chunks into the files of one run
    ///
    /// Each CHUNK is the --out folder of `posefm run --frames START:END` on one sequence, with
    /// one weights file, sampler, scale and stride; each chunk starts at the last frame of the
    /// one before (--frames 0:101, 100:201, ...). A run of part of a sequence draws the x0 the
    /// whole run draws there, so OUT gets the one-process run's files, byte for byte:
    /// motions.csv, samples.csv, covariances.csv, frames.csv, and the trajectory, its
    /// covariances, pose graph, metrics and plot computed from them. A gap, an overlap of more
    /// than one frame, a shared frame that differs, or chunks of other weights, samplers or
    /// scales are refused, naming the chunks.
    Merge {
        /// The folder of the joined run (created when missing).
        #[arg(value_name = "OUT")]
        out: PathBuf,
        /// The chunks' folders, in the order of their frames.
        #[arg(value_name = "CHUNK", required = true, num_args = 1..)]
        chunks: Vec<PathBuf>,
    },
    /// Run and merge command lines read as JSON lines from stdin, in one process
    ///
    /// Each line of stdin is one request, {"id": ANY, "args": ["run", ...]} or {"id": ANY,
    /// "args": ["merge", OUT, CHUNK...]}, with "count": true to learn only how many frames a
    /// run would read; each is answered by one line of JSON on stdout: the id, "ok", and the
    /// run's "frames", "pairs", "seconds", "device" and "engine_reused", or "error" and
    /// "exit" (the message and exit code `posefm` itself would give). A run with the weights,
    /// sampler and GPU options of the run before takes its engine: the weights load and the
    /// engine builds once. The Ray workers of the Python package's posefm.ray drive one each.
    Batch,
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
    Eval(eval::EvalArgs),
    /// A live ROS 2 odometry node: camera topics in, nav_msgs/Odometry and /tf out
    ///
    /// Subscribes to a camera (sensor_msgs/Image or CompressedImage, with the sensor-data QoS
    /// ROS 2 drivers publish with: best effort, keep last 5) and its CameraInfo, and publishes
    /// per processed frame a nav_msgs/Odometry (reliable): the pose with its propagated
    /// covariance (trajectory_cov.csv's) and the velocity of the pair ending there with its
    /// covariance over dt, stamped with the image's stamp; and odom -> camera on /tf. DDS is
    /// RustDDS (pure Rust), so no ROS install is needed. Frames that arrive while the GPU is
    /// busy are dropped, keeping the newest, and counted; a status line every 10 s says
    /// processed and dropped frames and the latency from stamp to publication. Bad messages
    /// are warned about and skipped. Ctrl-C stops.
    Node(Box<node::NodeArgs>),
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
    Bench(bench::BenchArgs),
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
    ///
    /// With -v, what the engine reads of each adapter when the GPU flags given here open it:
    /// the limits of the device (the adapter's, or WebGPU's with --webgpu-limits), subgroups,
    /// cooperative matrices and the kernel set chosen.
    Adapters {
        /// Per adapter: backend, driver, device type, subgroup sizes, features, the limits the
        /// device is opened with and the kernel set taken there (and for lavapipe, its Mesa
        /// version).
        #[arg(long, short)]
        verbose: bool,
        #[command(flatten)]
        gpu: gpu_args::GpuArgs,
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
        #[command(flatten)]
        gpu: gpu_args::GpuArgs,
        /// Also list the cooperative-matrix kernels as a device with these f16 matrices and
        /// subgroup size would build them (`16x16x16@64`: AMD RDNA3 in wave64; `16x16x16@32`:
        /// NVIDIA), compiled by no adapter here: what tests/compiler_verdict.rs compiles on
        /// RADV's null device.
        #[arg(long, value_name = "SHAPE@LANES", value_parser = value::matrix_device)]
        matrix: Option<(u32, u32)>,
    },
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
    console::set_quiet(cli.quiet);
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Flow(args) => flow::run(args),
        Command::Run(args) => run::run(*args),
        Command::Eval(args) => eval::run(args),
        Command::Bench(args) => bench::run(args),
        Command::Node(args) => node::run(*args),
        Command::Inspect {
            weights,
            weights_flag,
        } => tools::inspect(weights.or(weights_flag).unwrap_or_default()),
        Command::SynthWeights { seed, variant, out } => tools::synth_weights(seed, variant, out),
        Command::Merge { out, chunks } => tools::merge(&out, &chunks),
        Command::Batch => batch::batch(),
        Command::BagInfo { bag } => console::out(&posefm::io::bag::info_text(&bag)?),
        Command::Adapters { verbose, gpu } => tools::adapters(verbose, &gpu),
        Command::Kernels { json, gpu, matrix } => tools::kernels(json, &gpu, matrix),
    }
}
