//! Network graphs that mirror the published modules, built from the tables of [`crate::arch`].

#[doc(hidden)]
pub mod pwc;

#[doc(hidden)]
pub use pwc::{FlowBuffers, FlowNet};
#[doc(hidden)]
pub mod fmnet;
pub mod sampler;
