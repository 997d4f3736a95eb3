//! Interrupting a run from another thread (the CLI's SIGINT handler): a first request stops it
//! after the frame in progress; [`Interrupt::quit`] writes the outputs of the frames finished
//! at once, dropping the frame in progress. The frames finished live here, behind a lock the
//! run loop takes only between frames, so that `quit` never waits for the GPU.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Mutex, MutexGuard};

use super::files::write_outputs;
use super::{PairScale, Results, RunOptions, ScaleChoice, Skipped};
use crate::error::{Error, Result};
use crate::geometry::Motion;
use crate::geometry::Pose;
use crate::io::outputs::FrameRecord;
use crate::io::sequence::Sequence;
use crate::io::write_atomic;

/// Stops a [`super::run`] that holds it in [`super::RunOptions::stop`].
#[derive(Debug, Default)]
pub struct Interrupt {
    requested: AtomicBool,
    finished: Mutex<Option<Finished>>,
}

impl Interrupt {
    /// Stop after the frame in progress; the run then writes the outputs of every frame
    /// finished and returns [`Error::Interrupted`]. Returns whether a stop had been requested
    /// before.
    pub fn request(&self) -> bool {
        self.requested.swap(true, Ordering::SeqCst)
    }

    pub fn is_requested(&self) -> bool {
        self.requested.load(Ordering::SeqCst)
    }

    /// Writes the outputs of the frames finished so far, now (the frame in progress is
    /// dropped), unless the run has written them already; says what was written. The caller
    /// then ends the process: the run must not write after this.
    pub fn quit(&self) -> String {
        let mut finished = self.lock();
        let Some(f) = finished.as_mut() else {
            return "no frame was finished: no outputs written".into();
        };
        // Written now, or by the run before this took the lock: either way, how it went.
        let _ = f.write_once();
        f.written.clone().unwrap_or_else(|| NO_PAIR.into())
    }

    /// Runs `f` on the frames finished, which the run sets before its stream starts.
    pub(super) fn update<R>(&self, f: impl FnOnce(&mut Finished) -> R) -> R {
        f(self
            .lock()
            .as_mut()
            .expect("a run sets its frames before it streams"))
    }

    /// The frames finished; the run loop holds it only between frames.
    pub(super) fn lock(&self) -> MutexGuard<'_, Option<Finished>> {
        // A panic while it was held leaves complete values: each update is a push.
        self.finished.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// The results written and the files written.
pub(super) type Written = (Results, Vec<PathBuf>);

pub(super) const NO_PAIR: &str = "no pair of frames was finished: no outputs written";

/// What a run has finished, and all it needs to write its outputs.
#[derive(Debug)]
pub(super) struct Finished {
    name: String,
    /// Of every frame of the sequence (the run takes those of `pushed`).
    timestamps: Vec<f64>,
    ground_truth: Option<Vec<Pose>>,
    out: PathBuf,
    /// --skip-bad-frames: skipped.csv is written.
    skip_bad_frames: bool,
    flow_dir: Option<PathBuf>,
    odometry_out: Option<PathBuf>,
    /// Of every frame of the sequence: its index and source (frames.csv).
    frames: Vec<FrameRecord>,
    scale: ScaleChoice,
    /// With a `--scale` file: the distance travelled at each frame of the sequence.
    travelled: Option<Vec<f64>>,
    /// Indices (into the sequence's frames) of the frames that went through the stream.
    pub pushed: Vec<usize>,
    /// One per pair read back.
    pub motions: Vec<Motion>,
    pub skipped: Vec<Skipped>,
    /// Rebuilds after a lost GPU device (metrics.json's "device_recoveries").
    pub device_recoveries: usize,
    /// run.json: what made the outputs (weights, sampler, scale), for `posefm merge`.
    pub record: String,
    /// Once the outputs are written (or failed to be), how it went, for the run and the
    /// interrupt alike: nothing may write them again, nor flow files beside them.
    pub written: Option<String>,
}

impl Finished {
    pub fn new(
        seq: &Sequence,
        opts: &RunOptions,
        flow_dir: Option<PathBuf>,
        travelled: Option<Vec<f64>>,
        skipped: Vec<Skipped>,
    ) -> Self {
        Finished {
            name: seq.name.clone(),
            timestamps: seq.timestamps(),
            ground_truth: seq.gt.as_ref().map(|g| g.poses.clone()),
            out: opts.out.clone(),
            skip_bad_frames: opts.skip_bad_frames,
            flow_dir,
            odometry_out: opts.odometry_out.clone(),
            frames: FrameRecord::of_sequence(seq),
            scale: opts.scale.clone(),
            travelled,
            record: String::new(),
            pushed: Vec::with_capacity(seq.frames.len()),
            motions: Vec::with_capacity(seq.frames.len()),
            skipped,
            device_recoveries: 0,
            written: None,
        }
    }

    /// A live source's frames finished, filled in as they come ([`Finished::push_live`]): no
    /// ground truth, scale or run.json (a live run is not a chunk of anything).
    pub fn live(opts: &RunOptions, name: String) -> Self {
        Finished {
            name,
            timestamps: Vec::new(),
            ground_truth: None,
            out: opts.out.clone(),
            skip_bad_frames: false,
            flow_dir: None,
            odometry_out: opts.odometry_out.clone(),
            frames: Vec::new(),
            scale: ScaleChoice::None,
            travelled: None,
            record: String::new(),
            pushed: Vec::new(),
            motions: Vec::new(),
            skipped: Vec::new(),
            device_recoveries: 0,
            written: None,
        }
    }

    /// A live frame that went through the stream, with the motion it finished, if any.
    pub fn push_live(&mut self, stamp: f64, frame: FrameRecord, motion: Option<Motion>) {
        self.pushed.push(self.frames.len());
        self.timestamps.push(stamp);
        self.frames.push(frame);
        self.motions.extend(motion);
    }

    /// The frames whose pairs were read (a pipelined stream has one more frame in flight).
    pub fn done(&self) -> &[usize] {
        &self.pushed[..self.pushed.len().min(self.motions.len() + 1)]
    }

    /// Writes the outputs of the frames done, unless they were written already (None; `written`
    /// says how that went); Ok(None) when no pair was finished. Whatever happens, nothing is
    /// written after this.
    pub fn write_once(&mut self) -> Option<Result<Option<Written>>> {
        if self.written.is_some() {
            return None;
        }
        let written = self.write();
        self.written = Some(match &written {
            Ok(Some(_)) => self.description(),
            Ok(None) => NO_PAIR.into(),
            Err(e) => format!("the outputs could not be written: {e}"),
        });
        Some(written)
    }

    fn write(&mut self) -> Result<Option<Written>> {
        if self.motions.is_empty() {
            return Ok(None);
        }
        self.skipped.sort_by_key(|s| s.frame);
        let done = self.done();
        let timestamps = done.iter().map(|&i| self.timestamps[i]).collect();
        let gt = self
            .ground_truth
            .as_ref()
            .map(|g| done.iter().map(|&i| g[i]).collect());
        let scale = match (&self.scale, &self.travelled) {
            (ScaleChoice::File(path), Some(travelled)) => PairScale::Norms {
                source: path.display().to_string(),
                norms: (done.windows(2))
                    .map(|w| travelled[w[1]] - travelled[w[0]])
                    .collect(),
            },
            (ScaleChoice::None, _) => PairScale::None,
            _ => PairScale::GroundTruth,
        };
        let frames = done.iter().map(|&i| self.frames[i].clone()).collect();
        let mut results = Results::with_scale(
            self.name.clone(),
            timestamps,
            self.motions.clone(),
            gt,
            scale,
        )?
        .with_frames(frames)?;
        if let Some(m) = results.metrics.as_mut() {
            m.device_recoveries = Some(self.device_recoveries);
        }
        let files = write_outputs(
            &results,
            &self.out,
            self.skip_bad_frames.then_some(&self.skipped[..]),
            self.flow_dir.as_deref(),
            self.odometry_out.as_deref(),
        )?;
        let mut files = files;
        if !self.record.is_empty() {
            let record = self.out.join(super::merge::RECORD);
            write_atomic(&record, self.record.as_bytes())?;
            files.push(record);
        }
        Ok(Some((results, files)))
    }

    /// "the outputs of the N frames finished (P pairs, frames A to B) were written to OUT".
    pub fn description(&self) -> String {
        let done = self.done();
        let index = |k: usize| self.frames[k].index;
        let (first, last) = (index(done[0]), index(done[done.len() - 1]));
        let pairs = self.motions.len();
        format!(
            "the outputs of the {} frames finished ({pairs} pair{}, frames {first} to {last}) were written to {}",
            done.len(),
            if pairs == 1 { "" } else { "s" },
            self.out.display()
        )
    }
}

/// The error of a run that stopped on `cause` after writing (or failing to write) `outputs`.
pub(super) fn stop_error(cause: Error, outputs: String) -> Error {
    match cause {
        Error::Interrupted(_) => Error::Interrupted(outputs),
        cause => Error::Stopped {
            cause: Box::new(cause),
            outputs,
        },
    }
}
