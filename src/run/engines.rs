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
    kept: Option<(Key, Loaded, Engine)>,
}

/// A weights file as it was read: its tensors, and its size and FNV-1a hash for run.json (the
/// bytes the engine was built from, hashed once however many runs it serves).
#[derive(Clone)]
pub(super) struct Loaded {
    pub weights: Arc<Weights>,
    pub bytes: usize,
    pub fnv1a64: u64,
}

impl Loaded {
    fn read(path: &std::path::Path) -> Result<Self> {
        let bytes = crate::io::read_file(path, crate::io::MAX_WEIGHTS_BYTES, "a weights file")?;
        Ok(Loaded {
            weights: Arc::new(Weights::parse(&bytes, path)?),
            bytes: bytes.len(),
            fnv1a64: crate::synth::fnv1a64(&bytes),
        })
    }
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
            Some((kept, loaded, engine)) if key.as_ref() == Some(&kept) => Ok(Taken {
                key,
                loaded,
                engine,
                reused: true,
            }),
            _ => {
                let loaded = Loaded::read(&opts.weights)?;
                loaded.weights.check_odometry(&opts.weights)?;
                let ctx = Context::with_options(&opts.gpu)?;
                let engine = Engine::new(ctx, &loaded.weights, opts.sampler.clone())?;
                Ok(Taken {
                    key,
                    loaded,
                    engine,
                    reused: false,
                })
            }
        }
    }

    /// Keeps a run's engine for the next run with the same options, unless its device was
    /// lost or replaced on the way (a fresh engine would open the adapter asked for).
    pub(super) fn keep(&mut self, key: Option<Key>, loaded: Loaded, odometry: Odometry) {
        let healthy = odometry.recoveries().is_empty();
        let engine = odometry.into_engine();
        self.kept = match (key, healthy && engine.ctx.gpu.lost().is_none()) {
            (Some(key), true) => Some((key, loaded, engine)),
            _ => None,
        };
    }
}

/// What [`Engines::take`] gives a run.
pub(super) struct Taken {
    pub key: Option<Key>,
    pub loaded: Loaded,
    pub engine: Engine,
    pub reused: bool,
}
