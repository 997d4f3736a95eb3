//! Surviving a lost GPU device. An [`Odometry`](super::Odometry) told to recover keeps the
//! frames since its last finished pair, each with the x0 generator as it was when the frame
//! came; when the device is lost it builds a new `Context` and `Engine` from the weights it
//! holds, replays those frames, and goes on: the motions equal an uninterrupted stream's, bit
//! for bit, because x0 is one splitmix64 stream per run and its state is restored.

use std::collections::VecDeque;
use std::sync::Arc;

use super::Engine;
use crate::error::Result;
use crate::gpu::Context;
use crate::io::image::Image;
use crate::model::sampler::X0Generator;
use crate::weights::Weights;

/// What a stream does when its GPU device is lost (a driver reset after a hung queue, an
/// unplugged eGPU, a GPU switch).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RecoveryPolicy {
    /// Rebuilds in a row (no call succeeding between them) before the stream gives up.
    pub max_rebuilds: u32,
    /// The adapter (a name, as `--adapter` takes it) to rebuild on when the stream's own
    /// adapter can no longer be opened; None: only the stream's own.
    pub fallback_adapter: Option<String>,
}

impl Default for RecoveryPolicy {
    fn default() -> Self {
        RecoveryPolicy {
            max_rebuilds: 3,
            fallback_adapter: None,
        }
    }
}

/// One recovery a stream made.
#[derive(Clone, Debug, PartialEq)]
pub struct DeviceRecovery {
    /// The stream's frame (0-based, as pushed) whose call lost the device.
    pub frame: usize,
    /// Why the device was lost, as wgpu's device-lost callback said it.
    pub reason: String,
    /// The adapter the stream goes on with.
    pub adapter: String,
}

/// Tests and benches: where [`Odometry::inject_device_loss`](super::Odometry::inject_device_loss)
/// destroys the device.
#[doc(hidden)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FaultPoint {
    /// Just before a submission is recorded.
    Submit,
    /// After the pair's submission, before its samples are read back.
    Readback,
}

/// A frame a recovery may replay.
pub(super) struct KeptFrame {
    pub index: usize,
    pub image: Image,
    /// The x0 generator when the frame was pushed: before its pair's samples were drawn.
    pub x0: X0Generator,
}

/// A recovering stream's policy, weights, the frames it would replay, and what it did.
pub(super) struct Recovery {
    pub policy: RecoveryPolicy,
    pub weights: Arc<Weights>,
    /// From the last finished frame (the second of the last pair read, or the first frame) on.
    pub kept: VecDeque<KeptFrame>,
    /// Losses since a call last succeeded.
    pub in_a_row: u32,
    pub made: Vec<DeviceRecovery>,
}

impl Recovery {
    /// Forgets the frames before `finished`, which no replay needs again.
    pub fn finished(&mut self, finished: usize) {
        while self.kept.len() > 1 && self.kept[0].index < finished {
            self.kept.pop_front();
        }
    }
}

impl Engine {
    /// A new engine like this one (options, kernels, sampler, lens, timing, pending faults)
    /// on a new device: the adapter's again, or `fallback` when that one cannot be opened.
    pub(super) async fn rebuild(
        &mut self,
        weights: &Weights,
        fallback: Option<&str>,
    ) -> Result<Engine> {
        let options = self.ctx.options.clone();
        let ctx = match (Context::open(&options).await, fallback) {
            (Ok(ctx), _) => ctx,
            (Err(_), Some(other)) => {
                let other = crate::gpu::Options {
                    adapter: Some(other.to_string()),
                    ..options
                };
                Context::open(&other).await?
            }
            (Err(e), None) => return Err(e),
        };
        let mut ctx = ctx;
        if ctx.gpu.describe() == self.ctx.gpu.describe() {
            // The same adapter: the same kernels (a caller may have chosen them after opening).
            ctx.kernels = self.ctx.kernels;
        }
        let mut engine = Engine::new(ctx, weights, self.config.clone())?;
        engine.undistort_fov = self.undistort_fov;
        engine.fault = self.fault.take();
        if self.timer.is_some() {
            engine.enable_timing();
        }
        Ok(engine)
    }
}
