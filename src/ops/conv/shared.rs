//! The shared input kind: a concatenation buffer (a dense block of PWC-DC) that several
//! convolutions read, each a trailing channel range, and that is written a channel range at a
//! time. The algorithms of its readers decide what is prepared when a range is written:
//! Winograd readers need the range transformed into tiles, once, for all of them.

use super::winograd::{self, TileTensor};
use super::workspace::{Workspace, WorkspaceSize};
use super::{Conv, ConvAlgorithm};
use crate::error::{Error, Result};
use crate::gpu::{Context, GpuTensor, Plan};

/// A tensor read by several convolutions ([`super::ConvInput::Shared`]).
pub struct SharedInput {
    tensor: GpuTensor,
    /// The tiles of every channel, where a reader runs Winograd.
    tiles: Option<TileTensor>,
    workspace: Workspace,
}

/// The dilation of the Winograd readers among `readers`, if any (they must agree: one set of
/// tiles serves them all).
fn winograd_dilation(tensor: &GpuTensor, readers: &[&Conv]) -> Result<Option<u32>> {
    let mut dils = readers
        .iter()
        .filter(|c| c.algorithm == ConvAlgorithm::Winograd)
        .map(|c| c.spec.dil);
    let first = dils.next();
    if let Some(d) = first.filter(|d| dils.any(|e| e != *d)) {
        return Err(Error::Invalid(format!(
            "a shared {}x{}x{} input has Winograd readers of dilation {d} and others",
            tensor.c, tensor.h, tensor.w
        )));
    }
    Ok(first)
}

impl SharedInput {
    /// What a shared input of `tensor`'s shape read by `readers` needs of the workspace
    /// (the readers' own needs come from [`Conv::workspace`]).
    pub fn workspace_for(tensor: &GpuTensor, readers: &[&Conv]) -> Result<WorkspaceSize> {
        Ok(match winograd_dilation(tensor, readers)? {
            Some(dil) => WorkspaceSize {
                tiles: winograd::tile_values(tensor.c, tensor.h, tensor.w, dil),
                ..WorkspaceSize::default()
            },
            None => WorkspaceSize::default(),
        })
    }

    pub fn new(tensor: GpuTensor, readers: &[&Conv], workspace: &Workspace) -> Result<Self> {
        let tiles = winograd_dilation(&tensor, readers)?
            .map(|dil| workspace.tiles(tensor.c, tensor.h, tensor.w, dil))
            .transpose()?;
        Ok(SharedInput {
            tensor,
            tiles,
            workspace: workspace.clone(),
        })
    }

    /// Channels `start..start + count`, for the op that writes them.
    pub fn channels(&self, start: u32, count: u32) -> GpuTensor {
        self.tensor.channels(start, count)
    }

    /// Records what the readers need once channels `start..start + count` are written.
    pub fn written(
        &self,
        ctx: &Context,
        plan: &mut Plan,
        label: &str,
        start: u32,
        count: u32,
    ) -> Result<()> {
        match &self.tiles {
            Some(tiles) => winograd::transform_input(
                ctx,
                plan,
                label,
                &self.tensor.channels(start, count),
                &tiles.channels(start, count),
            ),
            None => Ok(()),
        }
    }

    /// Channels `start..` as a tensor.
    pub(super) fn trailing(&self, label: &str, start: u32) -> Result<GpuTensor> {
        self.check(label, start)?;
        Ok(self.tensor.channels(start, self.tensor.c - start))
    }

    /// The tiles of channels `start..`.
    pub(super) fn trailing_tiles(&self, label: &str, start: u32) -> Result<TileTensor> {
        self.check(label, start)?;
        let tiles = self.tiles.as_ref().ok_or_else(|| {
            Error::Invalid(format!(
                "{label}: the shared input was built without a Winograd reader"
            ))
        })?;
        Ok(tiles.channels(start, self.tensor.c - start))
    }

    pub(super) fn workspace(&self) -> &Workspace {
        &self.workspace
    }

    fn check(&self, label: &str, start: u32) -> Result<()> {
        if start >= self.tensor.c {
            return Err(Error::Invalid(format!(
                "{label}: channel {start} of a {}-channel shared input",
                self.tensor.c
            )));
        }
        Ok(())
    }
}
