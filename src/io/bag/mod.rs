//! ROS 2 bags in MCAP, read and written without a ROS install, by layer: the container
//! (`container`: schemas, channels, messages in file order), the messages in CDR ([`cdr`],
//! `messages`: images and CameraInfo), and on top the image topic as a sequence
//! (`posefm run --bag`, [`sequence()`], [`BagImages`]), `posefm bag-info` ([`info_text`]) and
//! the odometry written as a bag ([`odometry`], `--odometry-out`).
//!
//! A run reads the bag twice: once when the sequence is listed (every image message's header
//! and size, the camera info), once as the frames stream, decoding one message at a time.

pub mod cdr;
mod container;
mod info;
mod messages;
pub mod odometry;
mod sequence;

pub use container::bag_file;
pub use info::{info_text, summary, TopicSummary};
pub use messages::{image_message, parse_camera_info, ImageType};
pub use sequence::{camera_info_topic, sequence, BagImages};
