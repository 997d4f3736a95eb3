//! Network graphs that mirror the published modules.

#[doc(hidden)]
pub mod arch;
#[doc(hidden)]
pub mod pwc;

pub use arch::ModelKind;
#[doc(hidden)]
pub use pwc::{FlowBuffers, FlowNet};
#[doc(hidden)]
pub mod fmnet;
pub mod sampler;
