//! posefm: PoseFM and TartanVO visual odometry entirely on the GPU, through wgpu and
//! handwritten WGSL compute shaders.
//!
//! Data flow (see ARCHITECTURE.md): image bytes -> [`io::image`] -> preprocessing kernel
//! ([`ops::preprocess()`]) -> PWC-Net ([`model::pwc`]) -> FMNet encoder and m-sample midpoint ODE
//! ([`model::fmnet`]) -> [`Motion`] (samples, mean, std) -> [`geometry::Trajectory`].
//!
//! ```no_run
//! use posefm::{Engine, Intrinsics, SamplerConfig, Weights, gpu::Context, io::image::Image};
//! # fn main() -> posefm::Result<()> {
//! let weights = Weights::load("posefm.safetensors".as_ref())?;
//! let mut engine = Engine::new(Context::new(None)?, &weights, SamplerConfig::default())?;
//! let k = Intrinsics::new(320.0, 320.0, 320.0, 240.0)?;
//! let (a, b) = (Image::load("a.png".as_ref())?, Image::load("b.png".as_ref())?);
//! let motion = engine.estimate(&a, &b, &k)?;
//! println!("motion {:?} +- {:?}", motion.mean, motion.std);
//! # Ok(()) }
//! ```

pub mod bench;
pub mod calibration;
pub mod engine;
pub mod error;
pub mod eval;
pub mod geometry;
pub mod gpu;
pub mod io;
pub mod model;
pub mod ops;
pub mod plot;
pub mod run;
pub mod synth;
pub mod uncertainty;
pub mod weights;

pub use engine::{Engine, Odometry};
pub use error::{Error, Result};
pub use geometry::{Distortion, Intrinsics, Pose, Trajectory};
pub use model::sampler::{InitialSamples, Motion, SamplerConfig};
pub use weights::Weights;
