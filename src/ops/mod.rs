//! One module per kernel family: shape checks, weight layout, parameters and dispatch. Families
//! with more than one kernel (conv, deconv, mlp's linear layers) have an algorithm enum and one
//! `select` that decides, from the layer's shape, the adapter's profile and the kernel set,
//! which one a layer runs; the layer keeps that choice. Each op appends dispatches to a
//! [`Plan`](crate::gpu::Plan); nothing runs until the plan does. Nothing here knows the model.

pub mod conv;
pub mod corr;
pub mod deconv;
pub mod mlp;
pub mod preprocess;
pub mod warp;

pub use conv::{Act, Conv, ConvInput, ConvSpec, InputKind, SharedInput, Workspace, WorkspaceSize};
pub use corr::{copy, corr};
pub use deconv::{Deconv, DeconvSpec};
pub use preprocess::{preprocess, Crop, ImageUpload, LensMap, LinearTap, Undistort};
pub use warp::warp;

use crate::error::{Error, Result};
use crate::gpu::GpuTensor;

/// Fails with a message naming `label` unless `t` is `c x h x w`.
pub(crate) fn expect_shape(
    label: &str,
    what: &str,
    t: &GpuTensor,
    c: u32,
    h: u32,
    w: u32,
) -> Result<()> {
    if (t.c, t.h, t.w) != (c, h, w) {
        return Err(Error::Invalid(format!(
            "{label}: {what} is {}x{}x{}, expected {c}x{h}x{w}",
            t.c, t.h, t.w
        )));
    }
    Ok(())
}
