//! Network graphs that mirror the published modules.

pub mod arch;
pub mod pwc;

pub use arch::ModelKind;
pub use pwc::{FlowBuffers, FlowNet};
pub mod fmnet;
pub mod sampler;
