//! posefm: PoseFM and TartanVO visual odometry entirely on the GPU, through wgpu and
//! handwritten WGSL compute shaders.
//!
//! Data flow (see ARCHITECTURE.md): image bytes -> [`io::image`] -> preprocessing kernel
//! ([`ops::preprocess`]) -> PWC-Net ([`model::pwc`]) -> flow.
//!
//! ```no_run
//! use posefm::{FlowEngine, Weights, gpu::Ctx, io::image::Image};
//! # fn main() -> posefm::Result<()> {
//! let weights = Weights::load("posefm.safetensors".as_ref())?;
//! let mut engine = FlowEngine::new(Ctx::new(None)?, &weights)?;
//! let flow = engine.flow(&Image::load("a.png".as_ref())?, &Image::load("b.png".as_ref())?)?;
//! println!("flow at the centre: {:?}", flow.at(80, 56));
//! # Ok(()) }
//! ```

pub mod engine;
pub mod error;
pub mod gpu;
pub mod io;
pub mod model;
pub mod ops;
pub mod synth;
pub mod weights;

pub use engine::FlowEngine;
pub use error::{Error, Result};
pub use weights::Weights;
