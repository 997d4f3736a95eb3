//! posefm as a live ROS 2 node without a ROS install (`posefm node`): camera topics in,
//! nav_msgs/Odometry with covariance and /tf out, over RustDDS. The DDS plumbing stays here,
//! outside the engine: [`node::run`] feeds an [`crate::Odometry`] stream, so a Rust program
//! can embed the same node.

pub mod dds;
pub mod node;
mod track;

pub use track::OdometryTrack;

pub use node::{run, NodeConfig, NodeStats};
