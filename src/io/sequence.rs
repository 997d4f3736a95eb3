//! What a run streams: the frames of a sequence (image files, or the messages of a bag), its
//! camera, timestamps and ground truth, whichever source listed them (an image folder, a
//! dataset layout, a bag).

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::geometry::{Intrinsics, Pose};
use crate::io::calib::CalibratedSize;

/// A frame's image in a bag: a message on an image topic.
#[derive(Clone, Debug, PartialEq)]
pub struct BagMessage {
    pub topic: String,
    /// The MCAP channel of the topic read (a bag may hold one topic on several channels).
    pub channel: u16,
    /// Index of the message among the topic's messages, in the order of the file.
    pub index: usize,
    /// The header stamp (seconds, nanoseconds), as written into the odometry output.
    pub stamp: (i32, u32),
    /// What the message says before its pixels are decoded: the image size, or why it cannot
    /// be read (the reason names the topic and message).
    pub header: std::result::Result<(u32, u32), String>,
}

/// One image of a sequence.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// Index in the whole sequence as its source lists it (what `--frames` counts and frames.csv
    /// writes; with `--stride N` every Nth).
    pub index: usize,
    /// The image file, or the bag that holds the image.
    pub path: PathBuf,
    /// Seconds, when the dataset has timestamps.
    pub timestamp: Option<f64>,
    /// In a bag: the message that holds the image.
    pub message: Option<BagMessage>,
    /// In a video: the frame's index in it (`path` is the video).
    pub video: Option<super::video::VideoFrame>,
}

/// Ground-truth camera poses (camera frame, x right, y down, z forward), one per frame.
#[derive(Clone, Debug, PartialEq)]
pub struct GroundTruth {
    /// The file the poses came from (for messages).
    pub source: PathBuf,
    pub poses: Vec<Pose>,
}

/// A sequence ready to run.
#[derive(Clone, Debug, PartialEq)]
pub struct Sequence {
    pub name: String,
    /// The selected frames (all, unless a range was given).
    pub frames: Vec<Frame>,
    /// Index of `frames[0]` in the whole sequence, and the whole sequence's length.
    pub first: usize,
    pub total: usize,
    pub intrinsics: Intrinsics,
    /// The image size the dataset's own calibration states (EuRoC's sensor.yaml), when the
    /// intrinsics come from it: they are scaled to the frames or refused as for `--calib`.
    pub calibrated_size: Option<CalibratedSize>,
    pub gt: Option<GroundTruth>,
    /// Things a user should hear about (e.g. files of an image folder that were left out).
    pub notes: Vec<String>,
}

impl Sequence {
    /// The frames `range` selects of all the `frames` of a sequence, with its camera; no ground
    /// truth, stated image size or notes yet.
    pub fn select(
        name: String,
        frames: Vec<Frame>,
        range: FrameRange,
        intrinsics: Intrinsics,
    ) -> Result<Sequence> {
        let (frames, first, total) = apply_range(frames, range)?;
        Ok(Sequence {
            name,
            frames,
            first,
            total,
            intrinsics,
            calibrated_size: None,
            gt: None,
            notes: Vec::new(),
        })
    }

    /// The ground truth of the selected frames from `poses`, one per frame of the whole
    /// sequence (as `source` lists them).
    pub fn ground_truth_per_frame(&self, poses: &[Pose], source: &Path) -> Result<GroundTruth> {
        if poses.len() != self.total {
            return Err(count_mismatch(source, poses.len(), self.total));
        }
        Ok(GroundTruth {
            source: source.to_path_buf(),
            poses: self.frames.iter().map(|f| poses[f.index]).collect(),
        })
    }

    /// Timestamps of the frames: the dataset's, else the frame index in the whole sequence.
    pub fn timestamps(&self) -> Vec<f64> {
        (self.frames.iter())
            .map(|f| f.timestamp.unwrap_or(f.index as f64))
            .collect()
    }

    /// Every `stride`th frame of the selection, from its first (`--stride`), with the ground
    /// truth of those frames: a pair then spans `stride` frames of the source.
    pub fn every(mut self, stride: usize) -> Sequence {
        if stride > 1 {
            self.frames = self.frames.into_iter().step_by(stride).collect();
            if let Some(gt) = &mut self.gt {
                gt.poses = gt.poses.iter().copied().step_by(stride).collect();
            }
        }
        self
    }
}

/// Frames `start..end` of a sequence (`end` exclusive, None = to the end); None = all.
pub type FrameRange = Option<(usize, Option<usize>)>;

/// Applies a range: (selected frames, index of the first, total).
fn apply_range(frames: Vec<Frame>, range: FrameRange) -> Result<(Vec<Frame>, usize, usize)> {
    let n = frames.len();
    let Some((start, end)) = range else {
        return Ok((frames, 0, n));
    };
    let end = end.unwrap_or(n);
    if start >= end || end > n {
        return Err(Error::Invalid(format!(
            "--frames {start}:{end}: the sequence has frames 0..{n}"
        )));
    }
    Ok((frames[start..end].to_vec(), start, n))
}

fn count_mismatch(source: &Path, poses: usize, frames: usize) -> Error {
    Error::Invalid(format!(
        "{}: {poses} poses for {frames} images: the ground truth must have one pose per image",
        source.display()
    ))
}
