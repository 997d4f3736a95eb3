//! The odometry of a run as a ROS 2 bag in MCAP (`posefm run --odometry-out FILE.mcap`):
//! nav_msgs/Odometry and geometry_msgs/PoseStamped per frame on [`ODOMETRY_TOPIC`] and
//! [`POSE_TOPIC`], and the whole path as one nav_msgs/Path on [`PATH_TOPIC`], CDR-encoded, with
//! the message definitions embedded as `ros2msg` schemas as rosbag2 writes them.

use std::collections::BTreeMap;
use std::io::Cursor;

use mcap::records::MessageHeader;

use super::cdr::CdrWriter;
use crate::error::{Error, Result};
use crate::geometry::matrix::Mat6;
use crate::geometry::{Frame, Motion, Pose};

pub const ODOMETRY_TOPIC: &str = "/posefm/odometry";
pub const POSE_TOPIC: &str = "/posefm/pose";
pub const PATH_TOPIC: &str = "/posefm/path";
/// The frame the poses are in: the first camera's.
pub const ODOM_FRAME: &str = "odom";
/// The moving frame: the camera (optical frame: x right, y down, z forward).
pub const CAMERA_FRAME: &str = "camera";

/// One frame of the odometry.
#[derive(Clone, Debug, PartialEq)]
pub struct OdometryFrame {
    /// Header stamp (seconds, nanoseconds).
    pub stamp: (i32, u32),
    /// The camera's pose in the first camera's frame.
    pub pose: Pose,
    /// Its covariance over (x, y, z, rotation about x, y, z), in the first camera's frame.
    pub pose_covariance: Mat6,
    /// The velocity (vx, vy, vz, wx, wy, wz) in the camera frame, from the pair that ends at
    /// this frame, and its covariance; None for the first frame.
    pub twist: Option<([f64; 6], Mat6)>,
}

impl OdometryFrame {
    /// The frame at `stamp` of `pose`, its propagated covariance `sigma` (its upper triangle
    /// mirrored, so exactly symmetric, as trajectory_cov.csv holds it) and the velocity of the
    /// pair `motion` that ends there, over `dt` seconds.
    pub fn new(stamp: (i32, u32), pose: Pose, sigma: &Mat6, pair: Option<(&Motion, f64)>) -> Self {
        OdometryFrame {
            stamp,
            pose,
            pose_covariance: std::array::from_fn(|r| {
                std::array::from_fn(|c| sigma[r.min(c)][r.max(c)])
            }),
            twist: pair.map(|(m, dt)| {
                // Frames without a positive time between them: the motion per frame.
                let dt = if dt > 0.0 { dt } else { 1.0 };
                let v = m.mean_in(Frame::Camera).map(|x| x / dt);
                let c = m
                    .covariance(Frame::Camera)
                    .map(|row| row.map(|x| x / (dt * dt)));
                (v, c)
            }),
        }
    }
}

/// Seconds as a ROS time (seconds, nanoseconds), rounded to the nanosecond.
pub fn stamp_of(t: f64) -> (i32, u32) {
    let mut sec = t.floor();
    let mut nanosec = ((t - sec) * 1e9).round();
    if nanosec >= 1e9 {
        sec += 1.0;
        nanosec -= 1e9;
    }
    (sec as i32, nanosec as u32)
}

const SEPARATOR: &str =
    "================================================================================\n";

/// The definitions messages refer to, by name.
const DEFINITIONS: [(&str, &str); 10] = [
    (
        "std_msgs/Header",
        "builtin_interfaces/Time stamp\nstring frame_id\n",
    ),
    ("builtin_interfaces/Time", "int32 sec\nuint32 nanosec\n"),
    (
        "geometry_msgs/PoseWithCovariance",
        "geometry_msgs/Pose pose\nfloat64[36] covariance\n",
    ),
    (
        "geometry_msgs/TwistWithCovariance",
        "geometry_msgs/Twist twist\nfloat64[36] covariance\n",
    ),
    (
        "geometry_msgs/Pose",
        "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n",
    ),
    (
        "geometry_msgs/Twist",
        "geometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular\n",
    ),
    ("geometry_msgs/Point", "float64 x\nfloat64 y\nfloat64 z\n"),
    (
        "geometry_msgs/Quaternion",
        "float64 x\nfloat64 y\nfloat64 z\nfloat64 w\n",
    ),
    ("geometry_msgs/Vector3", "float64 x\nfloat64 y\nfloat64 z\n"),
    (
        "geometry_msgs/PoseStamped",
        "std_msgs/Header header\ngeometry_msgs/Pose pose\n",
    ),
];

/// A `ros2msg` schema: the message's own fields, then every definition it uses, each after a
/// separator line and `MSG: name`.
fn schema(fields: &str, uses: &[&str]) -> String {
    let mut s = fields.to_string();
    for name in uses {
        s.push_str(&format!("{SEPARATOR}MSG: {name}\n{}", definition(name)));
    }
    s
}

/// The fields of the message `name` of [`DEFINITIONS`].
fn definition(name: &str) -> &'static str {
    let (_, text) = DEFINITIONS
        .iter()
        .find(|(n, _)| *n == name)
        .expect("defined");
    text
}

fn odometry_schema() -> String {
    schema(
        "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist\n",
        &[
            "std_msgs/Header",
            "builtin_interfaces/Time",
            "geometry_msgs/PoseWithCovariance",
            "geometry_msgs/Pose",
            "geometry_msgs/Point",
            "geometry_msgs/Quaternion",
            "geometry_msgs/TwistWithCovariance",
            "geometry_msgs/Twist",
            "geometry_msgs/Vector3",
        ],
    )
}

const POSE_USES: [&str; 5] = [
    "std_msgs/Header",
    "builtin_interfaces/Time",
    "geometry_msgs/Pose",
    "geometry_msgs/Point",
    "geometry_msgs/Quaternion",
];

fn header(c: &mut CdrWriter, stamp: (i32, u32), frame_id: &str) {
    c.i32(stamp.0);
    c.u32(stamp.1);
    c.string(frame_id);
}

fn pose(c: &mut CdrWriter, p: &Pose) {
    let q = p.quaternion();
    c.f64s(&[p.t.x, p.t.y, p.t.z, q.x, q.y, q.z, q.w]);
}

fn covariance(c: &mut CdrWriter, m: &Mat6) {
    m.iter().for_each(|row| c.f64s(row));
}

/// A nav_msgs/Odometry in CDR (with its encapsulation header, as a bag or DDS carries it):
/// the pose in `frame_id`, the velocity in `child_frame_id`.
pub fn odometry_message(f: &OdometryFrame, frame_id: &str, child_frame_id: &str) -> Vec<u8> {
    let mut c = CdrWriter::new();
    header(&mut c, f.stamp, frame_id);
    c.string(child_frame_id);
    pose(&mut c, &f.pose);
    covariance(&mut c, &f.pose_covariance);
    match &f.twist {
        Some((v, cov)) => {
            c.f64s(v);
            covariance(&mut c, cov);
        }
        None => {
            // No pair ends at the first frame: zero velocity of unknown covariance, marked as
            // ROS marks unknown covariances, -1 on the diagonal.
            c.f64s(&[0.0; 6]);
            let mut unknown = [[0.0; 6]; 6];
            (0..6).for_each(|k| unknown[k][k] = -1.0);
            covariance(&mut c, &unknown);
        }
    }
    c.finish()
}

/// A tf2_msgs/TFMessage in CDR with one transform, `frame_id` to `child_frame_id`: the pose.
pub fn tf_message(f: &OdometryFrame, frame_id: &str, child_frame_id: &str) -> Vec<u8> {
    let mut c = CdrWriter::new();
    c.u32(1);
    header(&mut c, f.stamp, frame_id);
    c.string(child_frame_id);
    pose(&mut c, &f.pose);
    c.finish()
}

fn pose_stamped(c: &mut CdrWriter, f: &OdometryFrame) {
    header(c, f.stamp, ODOM_FRAME);
    pose(c, &f.pose);
}

/// Nanoseconds of a stamp, for the MCAP log time (0 before 1970).
fn log_time(stamp: (i32, u32)) -> u64 {
    u64::try_from(stamp.0).map_or(0, |s| s * 1_000_000_000 + stamp.1 as u64)
}

/// The MCAP file of the odometry, in memory (written atomically by the caller).
pub fn odometry_mcap(frames: &[OdometryFrame]) -> Result<Vec<u8>> {
    let fail = |e: mcap::McapError| Error::Invalid(format!("cannot encode the odometry bag: {e}"));
    let options = mcap::WriteOptions::new()
        .profile("ros2")
        .library(concat!("posefm ", env!("CARGO_PKG_VERSION")))
        .compression(None);
    let mut w = options.create(Cursor::new(Vec::new())).map_err(fail)?;
    let mut channel = |name: &str, text: String, topic: &str| -> Result<u16> {
        let schema = w
            .add_schema(name, "ros2msg", text.as_bytes())
            .map_err(fail)?;
        w.add_channel(schema, topic, "cdr", &BTreeMap::new())
            .map_err(fail)
    };
    let odometry = channel("nav_msgs/msg/Odometry", odometry_schema(), ODOMETRY_TOPIC)?;
    let poses = channel(
        "geometry_msgs/msg/PoseStamped",
        schema(definition("geometry_msgs/PoseStamped"), &POSE_USES),
        POSE_TOPIC,
    )?;
    let mut path_uses = vec!["geometry_msgs/PoseStamped"];
    path_uses.extend(POSE_USES);
    let path = channel(
        "nav_msgs/msg/Path",
        schema(
            "std_msgs/Header header\ngeometry_msgs/PoseStamped[] poses\n",
            &path_uses,
        ),
        PATH_TOPIC,
    )?;
    let mut sequence = 0;
    let mut write = |channel_id: u16, stamp: (i32, u32), data: &[u8]| {
        sequence += 1;
        let header = MessageHeader {
            channel_id,
            sequence,
            log_time: log_time(stamp),
            publish_time: log_time(stamp),
        };
        w.write_to_known_channel(&header, data).map_err(fail)
    };
    for f in frames {
        write(
            odometry,
            f.stamp,
            &odometry_message(f, ODOM_FRAME, CAMERA_FRAME),
        )?;
        let mut c = CdrWriter::new();
        pose_stamped(&mut c, f);
        write(poses, f.stamp, &c.finish())?;
    }
    if let Some(last) = frames.last() {
        let mut c = CdrWriter::new();
        header(&mut c, last.stamp, ODOM_FRAME);
        c.u32(frames.len() as u32);
        frames.iter().for_each(|f| pose_stamped(&mut c, f));
        write(path, last.stamp, &c.finish())?;
    }
    w.finish().map_err(fail)?;
    Ok(w.into_inner().into_inner())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stamps_round_to_the_nanosecond() {
        assert_eq!(stamp_of(3.0), (3, 0));
        assert_eq!(stamp_of(1.25), (1, 250_000_000));
        assert_eq!(stamp_of(2.9999999999), (3, 0));
        assert_eq!(stamp_of(-0.5), (-1, 500_000_000));
    }

    #[test]
    fn schemas_embed_every_definition_they_use() {
        let s = odometry_schema();
        assert!(s.starts_with("std_msgs/Header header\nstring child_frame_id\n"));
        for name in [
            "std_msgs/Header",
            "geometry_msgs/Vector3",
            "builtin_interfaces/Time",
        ] {
            assert_eq!(s.matches(&format!("MSG: {name}\n")).count(), 1, "{name}");
        }
    }
}
