//! posefm: PoseFM and TartanVO visual odometry entirely on the GPU, through wgpu and
//! handwritten WGSL compute shaders.
//!
//! Frames stream through an [`Odometry`]: each new frame and the one before it give a
//! [`Motion`], m samples of the relative pose whose mean is the estimate and whose spread is
//! its uncertainty; the motions compose into a [`Trajectory`]. Data flow (ARCHITECTURE.md):
//! image bytes -> [`io::image`] -> preprocessing kernel -> PWC-Net optical flow -> FMNet
//! encoder and m-sample midpoint ODE -> [`Motion`] -> [`Trajectory`].
//!
//! ```no_run
//! use posefm::{gpu::Context, io::image::Image, Engine, Intrinsics, SamplerConfig, Weights};
//!
//! # fn main() -> posefm::Result<()> {
//! let weights = Weights::load("posefm.safetensors".as_ref())?;
//! // m = 10 samples per pair, num_t = 5 points of the ODE grid (the paper's defaults).
//! let engine = Engine::new(Context::new(None)?, &weights, SamplerConfig::default())?;
//! let mut odometry = engine.odometry(Intrinsics::new(718.856, 718.856, 607.19, 185.22)?);
//! for path in ["000000.png", "000001.png", "000002.png"] {
//!     // The first frame has no pair yet: None.
//!     if let Some(motion) = odometry.push(&Image::load(path.as_ref())?)? {
//!         // NED (tx ty tz rx ry rz), pose_std applied; std is the samples' spread.
//!         println!("{:?} +- {:?}", motion.mean, motion.std);
//!     }
//! }
//! let poses: Vec<posefm::Pose> = odometry.trajectory().camera(); // camera frame, f64
//! println!("{} poses, last at {}", poses.len(), poses[poses.len() - 1].t);
//! # Ok(()) }
//! ```
//!
//! Public API: the items re-exported here, [`eval`] (ATE/RPE as evo, and with
//! [`eval::consistency`] how well the covariances predict the errors), [`io`] (datasets, bags,
//! trajectories, camera calibration, images, posefm's own files), [`uncertainty`] (what
//! back-ends take from the covariances), [`geometry`] (poses, motions, their 6x6 algebra),
//! [`gpu`] (adapter and kernel options), [`run`] (`posefm run` as a call) and [`glam`], whose
//! types [`Pose`] exposes. Modules marked hidden (`ops`, `arch` and the model's layers,
//! `bench`, the GPU plumbing) are the implementation, public only for the tests and
//! benchmarks. The layers these modules form, and the rule that keeps their imports pointing
//! down, are in ARCHITECTURE.md.

#[doc(hidden)]
pub mod arch;
#[cfg(not(target_arch = "wasm32"))]
#[doc(hidden)]
pub mod bench;
pub mod engine;
pub mod error;
pub mod eval;
pub mod geometry;
pub mod gpu;
pub mod io;
#[cfg(not(target_arch = "wasm32"))]
#[doc(hidden)]
pub mod kernel_catalog;
pub mod model;
#[doc(hidden)]
pub mod ops;
#[cfg(not(target_arch = "wasm32"))]
mod plot;
#[cfg(not(target_arch = "wasm32"))]
pub mod ros2;
#[cfg(not(target_arch = "wasm32"))]
pub mod run;
pub mod synth;
pub mod uncertainty;
pub mod weights;

pub use arch::ModelKind;
pub use engine::{DeviceRecovery, Engine, Odometry, RecoveryPolicy};
pub use error::{Error, Result};
pub use geometry::{Distortion, Intrinsics, Motion, Pose, Trajectory};
/// The vector and matrix types of [`Pose`] and the geometry ([`glam::DMat3`],
/// [`glam::DVec3`]), so that a user needs no glam dependency of a matching version.
pub use glam;
pub use model::sampler::{InitialSamples, SamplerConfig};
pub use weights::Weights;
