//! Engines kept from one run to the next in one process (`posefm batch`, the Ray workers of
//! `posefm.ray`): a run with the same weights file, sampler and GPU options as the one before
//! takes that run's weights and engine instead of loading and building them again.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::SystemTime;

use crate::error::Result;
use crate::gpu::Context;
use crate::{Engine, Odometry, Weights};

use super::RunOptions;

/// The engine of the last run, for the next one.
#[derive(Default)]
pub struct Engines {
    kept: Option<(Key, Arc<Weights>, Engine)>,
}

/// What makes two runs' engines the same: the weights file as it is on disk (its path, size and
/// modification time, as make and cargo tell a changed file), the sampler and the adapter and
/// kernel choices.
#[derive(PartialEq)]
pub struct Key {
    weights: PathBuf,
    len: u64,
    modified: Option<SystemTime>,
    sampler: crate::SamplerConfig,
    gpu: crate::gpu::Options,
}

impl Key {
    fn of(opts: &RunOptions) -> Option<Key> {
        let meta = std::fs::metadata(&opts.weights).ok()?;
        Some(Key {
            weights: std::fs::canonicalize(&opts.weights).ok()?,
            len: meta.len(),
            modified: meta.modified().ok(),
            sampler: opts.sampler.clone(),
            gpu: opts.gpu.clone(),
        })
    }
}

impl Engines {
    /// The weights and an engine for `opts`: the kept ones when they fit, else loaded and built;
    /// `reused` says which. The key, taken before the weights are read, goes back with the
    /// engine to [`Engines::keep`] (a file replaced during the run is then not taken for it).
    pub(super) fn take(&mut self, opts: &RunOptions) -> Result<Taken> {
        let key = Key::of(opts);
        match self.kept.take() {
            Some((kept, weights, engine)) if key.as_ref() == Some(&kept) => Ok(Taken {
                key,
                weights,
                engine,
                reused: true,
            }),
            _ => {
                let weights = Arc::new(Weights::load(&opts.weights)?);
                weights.check_odometry(&opts.weights)?;
                let ctx = Context::with_options(&opts.gpu)?;
                let engine = Engine::new(ctx, &weights, opts.sampler.clone())?;
                Ok(Taken {
                    key,
                    weights,
                    engine,
                    reused: false,
                })
            }
        }
    }

    /// Keeps a run's engine for the next run with the same options, unless its device was
    /// lost or replaced on the way (a fresh engine would open the adapter asked for).
    pub(super) fn keep(&mut self, key: Option<Key>, weights: Arc<Weights>, odometry: Odometry) {
        let healthy = odometry.recoveries().is_empty();
        let engine = odometry.into_engine();
        self.kept = match (key, healthy && engine.ctx.gpu.lost().is_none()) {
            (Some(key), true) => Some((key, weights, engine)),
            _ => None,
        };
    }
}

/// What [`Engines::take`] gives a run.
pub(super) struct Taken {
    pub key: Option<Key>,
    pub weights: Arc<Weights>,
    pub engine: Engine,
    pub reused: bool,
}
