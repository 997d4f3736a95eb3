//! FMNet (`poseNet.*` / `flowPoseNet.*`, spec section 4): the residual encoder of flow plus
//! intrinsics, and either the flow-matching vector field (PoseFM) or the regression heads
//! (TartanVO), recorded for m samples at once.
//!
//! encoder.rs is the encoder, heads.rs what reads its 1536 features.

mod encoder;
mod heads;

pub use encoder::{conv_layers, encoder_layers, BlockLayers, Encoder, EncoderBuffers};
pub use heads::{linear_layers, time_grid, Regression, SamplerBuffers, VectorField};
