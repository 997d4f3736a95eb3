//! `posefm node`: a live ROS 2 odometry node over DDS (posefm::ros2).

use std::net::IpAddr;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use clap::builder::NonEmptyStringValueParser;
use posefm::io::bag::camera_info_topic;
use posefm::io::calib;
use posefm::ros2::NodeConfig;
use posefm::{Engine, Error, InitialSamples, Result, SamplerConfig, Weights};

use crate::console::inform;
use crate::gpu_args::GpuArgs;
use crate::run::IntrinsicsArg;
use crate::value;

#[derive(clap::Args)]
pub struct NodeArgs {
    /// Weights file (.safetensors): PoseFM (poseNet.*) or TartanVO (flowPoseNet.*).
    #[arg(long, short, value_name = "FILE")]
    weights: PathBuf,
    /// The camera's topic: sensor_msgs/Image (rgb8, bgr8, rgba8, bgra8, mono8, mono16), or
    /// sensor_msgs/CompressedImage (jpeg, png) when the name ends in /compressed.
    #[arg(long, value_name = "TOPIC", default_value = "/camera/image_raw", value_parser = NonEmptyStringValueParser::new())]
    image_topic: String,
    /// The sensor_msgs/CameraInfo topic [default: camera_info beside the image topic]; not
    /// read when --calib or --intrinsics gives the camera.
    #[arg(long, value_name = "TOPIC", value_parser = NonEmptyStringValueParser::new())]
    camera_info_topic: Option<String>,
    /// The camera from a calibration file (as `posefm run --calib` reads them); distortion
    /// is undone before the crop.
    #[arg(long, short, value_name = "FILE", conflicts_with = "intrinsics")]
    calib: Option<PathBuf>,
    /// The camera of a Kalibr camchain with several (cam0, cam1, ...) to use.
    #[arg(long, value_name = "camN", requires = "calib", value_parser = value::camera)]
    camera: Option<String>,
    /// The camera as fx,fy,cx,cy[,k1,k2,p1,p2[,k3]] in pixels (as `posefm run --intrinsics`).
    #[arg(long, value_name = "FX,FY,CX,CY", allow_hyphen_values = true, value_parser = value::intrinsics)]
    intrinsics: Option<IntrinsicsArg>,
    /// The nav_msgs/Odometry topic published (reliable, keep last 10).
    #[arg(long, value_name = "TOPIC", default_value = "/posefm/odometry", value_parser = NonEmptyStringValueParser::new())]
    odom_topic: String,
    /// The odometry's frame (header.frame_id).
    #[arg(long, value_name = "FRAME", default_value = "odom", value_parser = NonEmptyStringValueParser::new())]
    frame_id: String,
    /// The camera's frame (child_frame_id) [default: each image's header.frame_id].
    #[arg(long, value_name = "FRAME", value_parser = NonEmptyStringValueParser::new())]
    child_frame_id: Option<String>,
    /// Do not publish odom -> camera on /tf.
    #[arg(long)]
    no_tf: bool,
    /// The DDS domain [default: the environment variable ROS_DOMAIN_ID, else 0].
    #[arg(long, value_name = "ID", value_parser = clap::value_parser!(u16).range(0..=232))]
    domain_id: Option<u16>,
    /// Use only the network interface with this address for DDS (repeatable), e.g.
    /// --network 127.0.0.1 to stay on this host; default: all interfaces.
    #[arg(long, value_name = "IP")]
    network: Vec<IpAddr>,
    /// Samples per pair (m).
    #[arg(long, value_name = "M", default_value_t = 10, value_parser = value::samples, allow_negative_numbers = true)]
    samples: usize,
    /// Points of the ODE time grid (num_t).
    #[arg(long, value_name = "N", default_value_t = 5, value_parser = value::steps, allow_negative_numbers = true)]
    steps: usize,
    /// Seed of the initial samples.
    #[arg(long, value_name = "S", default_value_t = 0, value_parser = value::seed, allow_negative_numbers = true)]
    seed: u64,
    /// At the end, write the files of `posefm run` (trajectory.tum, motions.csv, samples.csv,
    /// covariances.csv, ...) and odometry.mcap, as `--odometry-out` writes it, for the frames
    /// processed (since the camera last changed) into DIR.
    #[arg(long, value_name = "DIR")]
    record: Option<PathBuf>,
    /// Seconds between status lines on stderr.
    #[arg(long, value_name = "S", default_value_t = 10.0, value_parser = value::seconds, allow_negative_numbers = true)]
    status_every: f64,
    #[command(flatten)]
    gpu: GpuArgs,
}

pub fn run(args: NodeArgs) -> Result<()> {
    let camera = match (&args.calib, &args.intrinsics) {
        (Some(f), _) => {
            let file = calib::load_camera_file(f, args.camera.as_deref())?;
            Some((file.intrinsics, file.size.map(|s| (s.width, s.height))))
        }
        (None, Some(arg)) => Some((arg.intrinsics, None)),
        (None, None) => None,
    };
    let domain_id = match (args.domain_id, std::env::var("ROS_DOMAIN_ID")) {
        (Some(id), _) => id,
        (None, Ok(v)) if !v.trim().is_empty() => v
            .trim()
            .parse::<u16>()
            .ok()
            .filter(|id| *id <= 232)
            .ok_or_else(|| {
                Error::Invalid(format!("ROS_DOMAIN_ID '{v}' is not a domain id (0 to 232)"))
            })?,
        _ => 0,
    };
    if args.status_every == 0.0 {
        return Err(Error::Invalid(
            "--status-every 0: give seconds above 0".into(),
        ));
    }
    let weights = Weights::load(&args.weights)?;
    weights.check_odometry(&args.weights)?;
    let config = SamplerConfig {
        samples: args.samples,
        num_t: args.steps,
        init: InitialSamples::Seed(args.seed),
    };
    let engine = Engine::new(args.gpu.ctx()?, &weights, config)?;
    let node = NodeConfig {
        domain_id,
        networks: args.network,
        camera_info_topic: match camera {
            Some(_) => None,
            None => Some(
                args.camera_info_topic
                    .unwrap_or_else(|| camera_info_topic(&args.image_topic)),
            ),
        },
        image_topic: args.image_topic,
        camera,
        odom_topic: args.odom_topic,
        frame_id: args.frame_id,
        child_frame_id: args.child_frame_id,
        tf: !args.no_tf,
        status_every: Duration::from_secs_f64(args.status_every),
        record: args.record,
    };
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    ctrlc::set_handler(move || flag.store(true, Ordering::Relaxed))
        .map_err(|e| Error::Invalid(format!("cannot install the interrupt handler: {e}")))?;
    inform(&format!(
        "node: on DDS domain {domain_id}, {} in, {} out{}; {}",
        node.image_topic,
        node.odom_topic,
        if node.tf { " and /tf" } else { "" },
        engine.ctx.gpu.describe()
    ));
    posefm::ros2::run(engine, &node, stop, &mut |line| eprintln!("{line}")).map(|_| ())
}
