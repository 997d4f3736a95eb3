//! Streaming odometry over an [`Engine`]: each frame's upload and pyramid are computed once
//! and reused by the next pair; a pipelined stream submits frame n + 1 before it reads frame
//! n's samples. A stream told to recover survives a lost device (`recovery.rs`).

use std::sync::Arc;

use super::recovery::{DeviceRecovery, FaultPoint, KeptFrame, Recovery, RecoveryPolicy};
use super::Engine;
use crate::error::{Error, Result};
use crate::geometry::{Intrinsics, Motion, Trajectory};
#[cfg(not(target_arch = "wasm32"))]
use crate::io::flo::FlowField;
use crate::io::image::Image;
use crate::ops::Crop;
use crate::weights::Weights;

/// Streaming odometry: one frame at a time; the previous frame's upload and feature pyramid
/// stay on the GPU, so each new frame costs one pyramid, one decoder and one FMNet pass.
pub struct Odometry {
    engine: Engine,
    k: Intrinsics,
    frames: usize,
    /// Whether a frame is on the GPU for the next pair to start from.
    primed: bool,
    size: Option<(u32, u32)>,
    trajectory: Trajectory,
    /// In a pipelined stream, the pair submitted last and not yet read: its readback buffer
    /// and submission.
    pending: Option<(usize, wgpu::SubmissionIndex)>,
    /// Set by [`Odometry::recover`].
    recovery: Option<Recovery>,
}

/// How a call feeds the stream: what a replay after a recovery repeats.
#[derive(Clone, Copy, PartialEq)]
enum Mode {
    Sync,
    Pipelined,
}

impl Odometry {
    pub(super) fn new(engine: Engine, k: Intrinsics) -> Odometry {
        Odometry {
            engine,
            k,
            frames: 0,
            primed: false,
            size: None,
            trajectory: Trajectory::new(),
            pending: None,
            recovery: None,
        }
    }

    /// Survives a lost device: on a loss the stream builds a new `Context` and `Engine` from
    /// `weights` (the adapter's again, else `policy.fallback_adapter`), replays the frames since
    /// the last finished pair and goes on, at most `policy.max_rebuilds` times in a row. The
    /// motions equal an uninterrupted stream's, bit for bit. Each frame is kept on the CPU
    /// until its pair is read. Before the first frame only.
    pub fn recover(&mut self, policy: RecoveryPolicy, weights: Arc<Weights>) -> Result<()> {
        if self.frames > 0 {
            return Err(Error::Invalid(
                "Odometry::recover must be called before the first frame".into(),
            ));
        }
        self.recovery = Some(Recovery {
            policy,
            weights,
            kept: Default::default(),
            in_a_row: 0,
            made: Vec::new(),
        });
        Ok(())
    }

    /// The recoveries made so far, in order.
    pub fn recoveries(&self) -> &[DeviceRecovery] {
        self.recovery.as_ref().map_or(&[], |r| &r.made)
    }

    /// Tests and benches: destroys the real device (`wgpu::Device::destroy`) at the next
    /// `times` calls that reach `at`, also across recoveries.
    #[doc(hidden)]
    pub fn inject_device_loss(&mut self, at: FaultPoint, times: u32) {
        self.engine.fault = Some((at, times));
    }

    /// Feeds the next frame; returns the motion from the previous frame (None for the first).
    #[cfg(not(target_arch = "wasm32"))]
    pub fn push(&mut self, frame: &Image) -> Result<Option<Motion>> {
        pollster::block_on(self.push_async(frame))
    }

    /// [`Odometry::push`] without blocking: awaits the GPU (on the web, the browser's event
    /// loop runs meanwhile).
    pub async fn push_async(&mut self, frame: &Image) -> Result<Option<Motion>> {
        if self.pending.is_some() {
            return Err(Error::Invalid(
                "a pipelined stream has a pair in flight: call finish() before push()".into(),
            ));
        }
        self.recovering(Some(frame), Mode::Sync).await
    }

    /// Feeds the next frame without waiting for its pair: submits the frame's work, then reads
    /// the pair submitted before, so the GPU computes frame n + 1 while the CPU maps frame n's
    /// samples (and, in `posefm run`, decodes the next image). Returns the motion one pair late
    /// (None for the first two frames); [`Odometry::finish`] returns the last one. The motions,
    /// in order, are those [`Odometry::push`] returns, bit for bit.
    #[cfg(not(target_arch = "wasm32"))]
    pub fn push_pipelined(&mut self, frame: &Image) -> Result<Option<Motion>> {
        pollster::block_on(self.push_pipelined_async(frame))
    }

    /// [`Odometry::push_pipelined`] without blocking.
    pub async fn push_pipelined_async(&mut self, frame: &Image) -> Result<Option<Motion>> {
        self.recovering(Some(frame), Mode::Pipelined).await
    }

    /// The motion of the pair a pipelined stream has in flight, if any.
    #[cfg(not(target_arch = "wasm32"))]
    pub fn finish(&mut self) -> Result<Option<Motion>> {
        pollster::block_on(self.finish_async())
    }

    /// [`Odometry::finish`] without blocking.
    pub async fn finish_async(&mut self) -> Result<Option<Motion>> {
        self.recovering(None, Mode::Pipelined).await
    }

    /// One call (a frame, or the end of a pipelined stream), recovering from lost devices
    /// when told to.
    async fn recovering(&mut self, frame: Option<&Image>, mode: Mode) -> Result<Option<Motion>> {
        if let (Some(r), Some(image)) = (&mut self.recovery, frame) {
            r.kept.push_back(KeptFrame {
                index: self.frames,
                image: image.clone(),
                x0: self.engine.x0.clone(),
            });
        }
        let frame_index = self.frames;
        loop {
            let result = self.step(frame, mode).await;
            let Some(r) = &mut self.recovery else {
                return result;
            };
            let reason = match result {
                Err(Error::DeviceLost(reason)) => reason,
                Ok(motion) => {
                    r.in_a_row = 0;
                    r.finished(self.trajectory.ned().len() - 1);
                    return Ok(motion);
                }
                Err(other) => return Err(other),
            };
            if r.in_a_row >= r.policy.max_rebuilds {
                return Err(Error::DeviceLost(format!(
                    "{reason}; lost {} times in a row at frame {frame_index} ({} recoveries in all), so the stream stops: try another adapter (--adapter, or --fallback-adapter), the portable kernel set (--kernels portable) or --half-weights, and check the driver's log",
                    r.in_a_row + 1,
                    r.made.len()
                )));
            }
            r.in_a_row += 1;
            let why = reason.split("; the device never comes back").next();
            let why = why.unwrap_or(&reason).to_string();
            if let Err(e) = self.replay(frame.is_some(), mode).await {
                match e {
                    // Lost again while replaying: counted, and tried again.
                    Error::DeviceLost(_) => {}
                    other => return Err(other),
                }
            }
            let adapter = self.engine.ctx.gpu.describe();
            if let Some(r) = &mut self.recovery {
                r.made.push(DeviceRecovery {
                    frame: frame_index,
                    reason: why,
                    adapter,
                });
            }
        }
    }

    /// After a loss: a new engine, the x0 generator as it was before the first unfinished
    /// pair, and the kept frames before the call's own pushed again, in the call's mode.
    async fn replay(&mut self, with_current: bool, mode: Mode) -> Result<()> {
        let Some(r) = &self.recovery else {
            return Ok(());
        };
        let weights = r.weights.clone();
        let fallback = r.policy.fallback_adapter.clone();
        let replayed: Vec<(usize, Image, _)> = (r.kept.iter())
            .map(|k| (k.index, k.image.clone(), k.x0.clone()))
            .collect();
        let Some(first) = replayed.first() else {
            return Ok(());
        };
        let mut engine = self.engine.rebuild(&weights, fallback.as_deref()).await?;
        engine.x0 = replayed.get(1).unwrap_or(first).2.clone();
        self.engine = engine;
        self.frames = first.0;
        self.primed = false;
        self.pending = None;
        let through = replayed.len() - usize::from(with_current);
        for (_, image, _) in &replayed[..through] {
            self.step(Some(image), mode).await?;
        }
        Ok(())
    }

    /// One call without recovery: a frame pushed in `mode`, or (None) a pipelined stream's end.
    async fn step(&mut self, frame: Option<&Image>, mode: Mode) -> Result<Option<Motion>> {
        let Some(frame) = frame else {
            let pending = self.pending.take();
            return self.read(pending).await;
        };
        let (slot, crop) = self.upload(frame)?;
        if !self.primed {
            self.engine.submit(&[slot], None, false)?;
            self.primed = true;
            self.frames += 1;
            return Ok(None);
        }
        self.engine.prepare_pose(&crop, &self.k)?;
        if mode == Mode::Sync {
            self.engine.submit(&[slot], Some(1 - slot), true)?;
            let motion = self.engine.read_motion().await?;
            self.trajectory.push(&motion.mean);
            self.frames += 1;
            return Ok(Some(motion));
        }
        let submitted = self
            .engine
            .submit_pipelined(&[slot], Some(1 - slot), slot)?;
        self.frames += 1;
        let previous = self.pending.replace((slot, submitted));
        self.read(previous).await
    }

    async fn read(
        &mut self,
        pair: Option<(usize, wgpu::SubmissionIndex)>,
    ) -> Result<Option<Motion>> {
        let Some((readback, submission)) = pair else {
            return Ok(None);
        };
        let motion = (self.engine)
            .read_motion_from(readback, Some(submission))
            .await?;
        self.trajectory.push(&motion.mean);
        Ok(Some(motion))
    }

    /// Checks the frame's size, builds (or keeps) the preprocessing and uploads the frame into
    /// its slot: (slot, crop).
    fn upload(&mut self, frame: &Image) -> Result<(usize, Crop)> {
        let size = (frame.width, frame.height);
        if self.size.is_some_and(|s| s != size) {
            return Err(Error::Invalid(format!(
                "frame {} is {}x{}, earlier frames were {}x{}",
                self.frames,
                size.0,
                size.1,
                self.size.unwrap_or_default().0,
                self.size.unwrap_or_default().1
            )));
        }
        let slot = self.frames % 2;
        let crop = self.engine.prepare(size.0, size.1, Some(&self.k))?;
        self.engine.upload(slot, frame)?;
        self.size = Some(size);
        Ok((slot, crop))
    }

    /// Poses so far (NED; `.camera()` for the camera frame), one per frame pushed.
    pub fn trajectory(&self) -> &Trajectory {
        &self.trajectory
    }

    pub fn frames(&self) -> usize {
        self.frames
    }

    pub fn engine(&self) -> &Engine {
        &self.engine
    }

    /// Ends the stream and returns the engine, e.g. to run the next sequence without rebuilding.
    pub fn into_engine(self) -> Engine {
        self.engine
    }

    /// The flow of the last pair (pixels of the 448 x 640 crop).
    #[cfg(not(target_arch = "wasm32"))]
    pub fn last_flow(&self) -> Result<FlowField> {
        self.engine.last_flow()
    }

    /// GPU milliseconds per stage of the last frame (after [`Engine::enable_timing`]).
    pub fn stage_times(&mut self) -> Result<Vec<(String, f64)>> {
        self.engine.stage_times()
    }

    /// [`Odometry::stage_times`] without blocking.
    pub async fn stage_times_async(&mut self) -> Result<Vec<(String, f64)>> {
        self.engine.stage_times_async().await
    }

    /// CPU milliseconds of the last frame's upload and readback.
    pub fn last_cpu_ms(&self) -> (f64, f64) {
        self.engine.cpu_ms
    }
}
