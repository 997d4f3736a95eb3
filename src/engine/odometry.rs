//! Streaming odometry over an [`Engine`]: each frame's upload and pyramid are computed once
//! and reused by the next pair; a pipelined stream submits frame n + 1 before it reads frame
//! n's samples.

use super::Engine;
use crate::error::{Error, Result};
use crate::geometry::{Intrinsics, Motion, Trajectory};
use crate::io::flo::FlowField;
use crate::io::image::Image;
use crate::ops::Crop;

/// Streaming odometry: one frame at a time; the previous frame's upload and feature pyramid
/// stay on the GPU, so each new frame costs one pyramid, one decoder and one FMNet pass.
pub struct Odometry {
    engine: Engine,
    k: Intrinsics,
    frames: usize,
    size: Option<(u32, u32)>,
    trajectory: Trajectory,
    /// In a pipelined stream, the pair submitted last and not yet read: its readback buffer
    /// and submission.
    pending: Option<(usize, wgpu::SubmissionIndex)>,
}

impl Odometry {
    pub(super) fn new(engine: Engine, k: Intrinsics) -> Odometry {
        Odometry {
            engine,
            k,
            frames: 0,
            size: None,
            trajectory: Trajectory::new(),
            pending: None,
        }
    }

    /// Feeds the next frame; returns the motion from the previous frame (None for the first).
    pub fn push(&mut self, frame: &Image) -> Result<Option<Motion>> {
        if self.pending.is_some() {
            return Err(Error::Invalid(
                "a pipelined stream has a pair in flight: call finish() before push()".into(),
            ));
        }
        let (slot, crop) = self.upload(frame)?;
        let result = if self.frames == 0 {
            self.engine.submit(&[slot], None, false)?;
            None
        } else {
            self.engine.prepare_pose(&crop, &self.k)?;
            self.engine.submit(&[slot], Some(1 - slot), true)?;
            let motion = self.engine.read_motion()?;
            self.trajectory.push(&motion.mean);
            Some(motion)
        };
        self.frames += 1;
        Ok(result)
    }

    /// Feeds the next frame without waiting for its pair: submits the frame's work, then reads
    /// the pair submitted before, so the GPU computes frame n + 1 while the CPU maps frame n's
    /// samples (and, in `posefm run`, decodes the next image). Returns the motion one pair late
    /// (None for the first two frames); [`Odometry::finish`] returns the last one. The motions,
    /// in order, are those [`Odometry::push`] returns, bit for bit.
    pub fn push_pipelined(&mut self, frame: &Image) -> Result<Option<Motion>> {
        let (slot, crop) = self.upload(frame)?;
        if self.frames == 0 {
            self.engine.submit(&[slot], None, false)?;
            self.frames += 1;
            return Ok(None);
        }
        self.engine.prepare_pose(&crop, &self.k)?;
        let submitted = self
            .engine
            .submit_pipelined(&[slot], Some(1 - slot), slot)?;
        self.frames += 1;
        let previous = self.pending.replace((slot, submitted));
        self.read(previous)
    }

    /// The motion of the pair a pipelined stream has in flight, if any.
    pub fn finish(&mut self) -> Result<Option<Motion>> {
        let pending = self.pending.take();
        self.read(pending)
    }

    fn read(&mut self, pair: Option<(usize, wgpu::SubmissionIndex)>) -> Result<Option<Motion>> {
        let Some((readback, submission)) = pair else {
            return Ok(None);
        };
        let motion = self.engine.read_motion_from(readback, Some(submission))?;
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
    pub fn last_flow(&self) -> Result<FlowField> {
        self.engine.last_flow()
    }

    /// GPU milliseconds per stage of the last frame (after [`Engine::enable_timing`]).
    pub fn stage_times(&mut self) -> Result<Vec<(String, f64)>> {
        self.engine.stage_times()
    }

    /// CPU milliseconds of the last frame's upload and readback.
    pub fn last_cpu_ms(&self) -> (f64, f64) {
        self.engine.cpu_ms
    }
}
