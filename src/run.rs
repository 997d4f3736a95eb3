//! The logic of `posefm run`: a sequence in; trajectory, per-pair motions with uncertainty,
//! samples, and (with ground truth) the paper's scale alignment and metrics out.
//!
//! [`run`] does everything the command does; [`Results`] turns motions into the output files
//! without a GPU, so the files can be recomputed from `samples.csv` alone.

use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;

use glam::{DMat3, DVec3};

use crate::error::{Error, Result};
use crate::eval::{self, Align, Metrics};
use crate::geometry::{Intrinsics, Pose, Trajectory};
use crate::gpu::Context;
use crate::io::dataset::{self, DatasetKind, Frame, FrameRange, Sequence};
use crate::io::image::Image;
use crate::io::trajectory::{fmt_f64, kitti_string, tum_string};
use crate::io::{check_writable_dir, write_atomic};
use crate::model::sampler::{Motion, SamplerConfig};
use crate::model::ModelKind;
use crate::plot::{self, PlotInput};
use crate::{Engine, Weights};

/// Where the images come from.
#[derive(Clone, Debug, PartialEq)]
pub enum Source {
    /// A folder of PNG/JPEG images in natural order; needs intrinsics.
    Images(PathBuf),
    /// A dataset in its published layout.
    Dataset(DatasetKind, PathBuf),
}

/// Which ground truth to use.
#[derive(Clone, Debug, PartialEq)]
pub enum GroundTruthChoice {
    /// The dataset's, when it has one.
    Dataset,
    /// A TUM or KITTI trajectory file (camera frame).
    File(PathBuf),
    /// None, even when the dataset has one.
    Ignore,
}

/// Everything `posefm run` needs.
#[derive(Clone, Debug)]
pub struct RunOptions {
    pub source: Source,
    /// Overrides the dataset's camera; required for [`Source::Images`].
    pub intrinsics: Option<Intrinsics>,
    pub weights: PathBuf,
    pub out: PathBuf,
    pub sampler: SamplerConfig,
    pub ground_truth: GroundTruthChoice,
    /// Frames `start..end` only.
    pub frames: FrameRange,
    /// Adapter and kernel choices.
    pub gpu: crate::gpu::Options,
    pub save_flow: bool,
    /// Leave out frames that cannot be read or decoded, or that have another size than the
    /// first readable frame, instead of stopping; each is listed in `skipped.csv`, and the
    /// stream goes on from the last good frame.
    pub skip_bad_frames: bool,
    /// When set (e.g. by a SIGINT handler), the run stops before the next frame and writes the
    /// outputs of the frames finished so far.
    pub stop: Option<Arc<AtomicBool>>,
}

/// A frame left out by [`RunOptions::skip_bad_frames`].
#[derive(Clone, Debug, PartialEq)]
pub struct Skipped {
    /// Index in the whole sequence (as in the timestamps of frames without one).
    pub frame: usize,
    pub path: PathBuf,
    pub reason: String,
}

/// `skipped.csv`: `frame,path,reason`, one row per frame left out.
pub fn skipped_csv(skipped: &[Skipped]) -> String {
    fn field(s: &str) -> String {
        if s.contains([',', '"', '\n', '\r']) {
            format!("\"{}\"", s.replace('"', "\"\""))
        } else {
            s.to_string()
        }
    }
    let mut out = String::from("frame,path,reason\n");
    for s in skipped {
        out.push_str(&format!(
            "{},{},{}\n",
            s.frame,
            field(&s.path.display().to_string()),
            field(&s.reason)
        ));
    }
    out
}

/// Why a frame is bad, without the path (which `skipped.csv` has in its own column).
fn reason(e: &Error) -> String {
    match e {
        Error::Image { msg, .. } => msg.clone(),
        Error::Io { source, .. } => source.to_string(),
        other => other.to_string(),
    }
}

/// Lists the frames, camera and ground truth of a run, checking what can be checked without
/// decoding images.
pub fn load_sequence(
    source: &Source,
    intrinsics: Option<Intrinsics>,
    gt: &GroundTruthChoice,
    frames: FrameRange,
) -> Result<Sequence> {
    let mut seq = match source {
        Source::Images(dir) => {
            let k = intrinsics.ok_or_else(|| {
                Error::Invalid(
                    "--images needs the camera: --calib FILE or --intrinsics fx,fy,cx,cy".into(),
                )
            })?;
            dataset::images(dir, k, frames)?
        }
        Source::Dataset(kind, path) => dataset::load(
            *kind,
            path,
            intrinsics,
            *gt == GroundTruthChoice::Dataset,
            frames,
        )?,
    };
    match gt {
        GroundTruthChoice::Dataset => {}
        GroundTruthChoice::Ignore => seq.gt = None,
        GroundTruthChoice::File(p) => seq.gt = Some(dataset::ground_truth_file(p, &seq)?),
    }
    if seq.frames.len() < 2 {
        return Err(Error::Invalid(format!(
            "{}: {} frame(s): at least 2 are needed",
            seq.name,
            seq.frames.len()
        )));
    }
    Ok(seq)
}

/// Reads every image header: each must exist, be a PNG or JPEG, and have the size of the
/// first. Returns that size.
pub fn check_images(frames: &[Frame]) -> Result<(u32, u32)> {
    let mut first: Option<(u32, u32, &Path)> = None;
    for (i, f) in frames.iter().enumerate() {
        let dims = image_size(&f.path, i)?;
        match first {
            None => first = Some((dims.0, dims.1, &f.path)),
            Some((w, h, p)) if (w, h) != dims => {
                return Err(Error::Image {
                    path: f.path.clone(),
                    msg: format!("frame {i} is {}x{}, but frame 0 ({}) is {w}x{h}: all images of a sequence must have one size", dims.0, dims.1, p.display()),
                });
            }
            _ => {}
        }
    }
    first
        .map(|(w, h, _)| (w, h))
        .ok_or_else(|| Error::Invalid("no frames".into()))
}

/// The size in the header of frame `i`.
fn image_size(path: &Path, i: usize) -> Result<(u32, u32)> {
    if std::fs::metadata(path).is_ok_and(|m| m.len() == 0) {
        return Err(Error::Image {
            path: path.to_path_buf(),
            msg: format!("frame {i}: empty file (0 bytes)"),
        });
    }
    image::ImageReader::open(path)
        .map_err(|e| Error::io(path, e))?
        .with_guessed_format()
        .map_err(|e| Error::io(path, e))?
        .into_dimensions()
        .map_err(|e| Error::Image {
            path: path.to_path_buf(),
            msg: format!("frame {i}: cannot read the image header: {e}"),
        })
}

/// [`check_images`] for `--skip-bad-frames`: frames whose header cannot be read, or whose size
/// differs from the first readable frame, are returned as skipped (`first` is the index of
/// `frames[0]` in the sequence). Errors when fewer than two frames are left.
pub fn check_images_skipping(frames: &[Frame], first: usize) -> Result<((u32, u32), Vec<Skipped>)> {
    let mut size: Option<(u32, u32, usize)> = None;
    let mut skipped = Vec::new();
    for (i, f) in frames.iter().enumerate() {
        let bad = match (image_size(&f.path, i), size) {
            (Err(e), _) => reason(&e),
            (Ok(d), None) => {
                size = Some((d.0, d.1, i));
                continue;
            }
            (Ok(d), Some((w, h, j))) if d != (w, h) => format!("frame {i} is {}x{}, but frame {j} is {w}x{h}: all images of a sequence must have one size", d.0, d.1),
            (Ok(_), Some(_)) => continue,
        };
        skipped.push(Skipped {
            frame: first + i,
            path: f.path.clone(),
            reason: bad,
        });
    }
    let good = frames.len() - skipped.len();
    match size {
        Some((w, h, _)) if good >= 2 => Ok(((w, h), skipped)),
        _ => Err(Error::Invalid(format!(
            "{good} of {} frames can be read: at least 2 are needed (with --skip-bad-frames)",
            frames.len()
        ))),
    }
}

/// Decodes a frame; a JPEG without its end-of-image marker is reported as truncated (the
/// decoder would fill the missing part with grey).
pub fn load_frame(path: &Path) -> Result<Image> {
    let bytes = crate::io::read_file(path, crate::io::MAX_IMAGE_BYTES, "an image file")?;
    decode_frame(&bytes).map_err(|msg| Error::Image {
        path: path.to_path_buf(),
        msg,
    })
}

/// [`load_frame`] on bytes: the error says why.
pub fn decode_frame(bytes: &[u8]) -> std::result::Result<Image, String> {
    if bytes.starts_with(&[0xFF, 0xD8]) {
        let tail = &bytes[bytes.len().saturating_sub(4096)..];
        if !tail.windows(2).any(|w| w == [0xFF, 0xD9]) {
            return Err("truncated JPEG: no end-of-image marker".into());
        }
    }
    Image::decode(bytes)
}

fn at_frame(e: Error, i: usize, path: &Path) -> Error {
    match e {
        Error::Gpu(m) => Error::Gpu(format!("frame {i} ({}): {m}", path.display())),
        Error::Image { path, msg } if !msg.starts_with("frame ") => Error::Image {
            path,
            msg: format!("frame {i}: {msg}"),
        },
        Error::Image { .. } | Error::Io { .. } => e,
        other => Error::Invalid(format!("frame {i} ({}): {other}", path.display())),
    }
}

/// A progress line on stderr (frames done, frames per second, time left), drawn only when
/// stderr is a terminal. The rate is measured from the first frame on (the first frame has no
/// pair to estimate).
pub struct ProgressBar {
    total: usize,
    first: Option<(usize, Instant)>,
    enabled: bool,
    last: Option<Instant>,
}

impl ProgressBar {
    pub fn new(total: usize) -> Self {
        ProgressBar {
            total,
            first: None,
            enabled: std::io::stderr().is_terminal(),
            last: None,
        }
    }

    /// The line for `done` of `total` frames, `rate` frames per second when known.
    pub fn line(done: usize, total: usize, rate: Option<f64>) -> String {
        let width = 30;
        let filled = (width * done)
            .checked_div(total)
            .unwrap_or(width)
            .min(width);
        let (fps, eta) = match rate.filter(|r| *r > 0.0 && r.is_finite()) {
            Some(r) => {
                let left = (total - done.min(total)) as f64 / r;
                (
                    format!("{r:.2} fps"),
                    format!("{}:{:02} left", left as u64 / 60, left as u64 % 60),
                )
            }
            None => ("-- fps".into(), "--:-- left".into()),
        };
        format!(
            "[{}{}] {done}/{total} frames  {fps}  {eta}",
            "#".repeat(filled),
            ".".repeat(width - filled)
        )
    }

    pub fn update(&mut self, done: usize) {
        let now = Instant::now();
        let (d0, t0) = *self.first.get_or_insert((done, now));
        if !self.enabled
            || (done < self.total
                && self
                    .last
                    .is_some_and(|l| now.duration_since(l).as_millis() < 100))
        {
            return;
        }
        self.last = Some(now);
        let secs = now.duration_since(t0).as_secs_f64();
        let rate = (done > d0 && secs > 0.0).then(|| (done - d0) as f64 / secs);
        let mut err = std::io::stderr().lock();
        let _ = write!(err, "\r{}\x1b[K", Self::line(done, self.total, rate));
        let _ = err.flush();
    }

    pub fn finish(&mut self) {
        if self.enabled && self.last.is_some() {
            let _ = writeln!(std::io::stderr());
        }
    }
}

/// What a run produced.
pub struct RunSummary {
    pub results: Results,
    pub files: Vec<PathBuf>,
    pub seconds: f64,
    pub device: String,
    /// Frames left out by `--skip-bad-frames`.
    pub skipped: Vec<Skipped>,
}

/// What [`run`] reports while it works.
#[derive(Clone, Debug, PartialEq)]
pub enum Event {
    /// Something the user should hear about (e.g. files left out of an image folder).
    Note(String),
    /// `done` of `total` frames went through the engine.
    Progress { done: usize, total: usize },
}

/// Runs `posefm run`: loads and checks everything, streams the frames through the engine,
/// writes the outputs into `opts.out`, reporting notes and progress through `events`.
pub fn run(opts: &RunOptions, events: &mut dyn FnMut(Event)) -> Result<RunSummary> {
    let seq = load_sequence(
        &opts.source,
        opts.intrinsics,
        &opts.ground_truth,
        opts.frames,
    )?;
    for n in &seq.notes {
        events(Event::Note(n.clone()));
    }
    let (size, mut skipped) = if opts.skip_bad_frames {
        check_images_skipping(&seq.frames, seq.first)?
    } else {
        (check_images(&seq.frames)?, Vec::new())
    };
    for s in &skipped {
        events(Event::Note(format!(
            "skipped {}: {}",
            s.path.display(),
            s.reason
        )));
    }
    opts.sampler.validate()?;
    check_writable_dir(&opts.out, "output folder")?;
    let flow_dir = opts.out.join("flow");
    if opts.save_flow {
        check_writable_dir(&flow_dir, "flow folder")?;
    }
    let weights = Weights::load(&opts.weights)?;
    if weights.model == ModelKind::FlowOnly {
        return Err(Error::Weights { path: opts.weights.clone(), msg: "holds only flowNet.*: `posefm run` needs PoseFM (poseNet.*) or TartanVO (flowPoseNet.*) weights".into() });
    }
    let ctx = Context::with_options(&opts.gpu)?;
    let engine = Engine::new(ctx, &weights, opts.sampler.clone())?;
    drop(weights);
    let device = engine.ctx.gpu.describe();
    let mut odometry = engine.odometry(seq.intrinsics);
    let start = Instant::now();
    let n = seq.frames.len();
    let mut motions = Vec::with_capacity(n - 1);
    // Indices (into seq.frames) of the frames that went through the stream.
    let mut done: Vec<usize> = Vec::with_capacity(n);
    let mut stopped: Option<Error> = None;
    let interrupted = || opts.stop.as_ref().is_some_and(|s| s.load(Ordering::SeqCst));
    let mut header_bad = vec![false; n];
    skipped
        .iter()
        .for_each(|s| header_bad[s.frame - seq.first] = true);
    for (i, frame) in seq.frames.iter().enumerate() {
        if header_bad[i] {
            continue;
        }
        if interrupted() {
            stopped = Some(Error::Interrupted(String::new()));
            break;
        }
        let img = match load_frame(&frame.path) {
            Ok(img) if (img.width, img.height) == size => Ok(img),
            Ok(img) => Err(Error::Image {
                path: frame.path.clone(),
                msg: format!(
                    "frame {i} decodes to {}x{}, but its header says {}x{}",
                    img.width, img.height, size.0, size.1
                ),
            }),
            Err(e) => Err(e),
        };
        let img = match img {
            Ok(img) => img,
            Err(e) if opts.skip_bad_frames => {
                let s = Skipped {
                    frame: seq.first + i,
                    path: frame.path.clone(),
                    reason: reason(&at_frame(e, i, &frame.path)),
                };
                events(Event::Note(format!(
                    "skipped {}: {}",
                    s.path.display(),
                    s.reason
                )));
                skipped.push(s);
                continue;
            }
            Err(e) => {
                stopped = Some(at_frame(e, i, &frame.path));
                break;
            }
        };
        match odometry.push(&img) {
            Ok(motion) => {
                done.push(i);
                if let Some(m) = motion {
                    motions.push(m);
                    if opts.save_flow {
                        let saved = odometry.last_flow().and_then(|flow| {
                            write_atomic(
                                &flow_dir.join(format!("{:06}.flo", motions.len() - 1)),
                                &flow.to_flo(),
                            )
                        });
                        if let Err(e) = saved {
                            stopped = Some(at_frame(e, i, &frame.path));
                            break;
                        }
                    }
                }
            }
            Err(e) => {
                stopped = Some(at_frame(e, i, &frame.path));
                break;
            }
        }
        events(Event::Progress {
            done: i + 1,
            total: n,
        });
    }
    let seconds = start.elapsed().as_secs_f64();
    skipped.sort_by_key(|s| s.frame);
    if stopped.is_none() && interrupted() {
        // Interrupted during the last frame: everything was done, but the user asked to stop.
        stopped = Some(Error::Interrupted(String::new()));
    }

    // The outputs of the frames done, also when the run stopped early.
    let stop_error = |cause: Error, outputs: String| match cause {
        Error::Interrupted(_) => Error::Interrupted(outputs),
        cause => Error::Stopped {
            cause: Box::new(cause),
            outputs,
        },
    };
    if motions.is_empty() {
        let cause =
            stopped.unwrap_or_else(|| Error::Invalid("fewer than 2 frames could be read".into()));
        return Err(stop_error(
            cause,
            "no pair of frames was finished: no outputs written".into(),
        ));
    }
    let all = seq.timestamps();
    let timestamps = done.iter().map(|&i| all[i]).collect();
    let gt = seq
        .gt
        .as_ref()
        .map(|g| done.iter().map(|&i| g.poses[i]).collect());
    let results = Results::from_parts(seq.name.clone(), timestamps, motions, gt)?;
    let written = (|| {
        let mut files = results.write(&opts.out)?;
        let csv = opts.out.join("skipped.csv");
        if opts.skip_bad_frames {
            write_atomic(&csv, skipped_csv(&skipped).as_bytes())?;
            files.push(csv);
        } else {
            remove_stale(&csv)?;
        }
        if opts.save_flow {
            // Flow files of pairs this run did not reach are from an earlier run.
            for p in results.motions.len().. {
                let f = flow_dir.join(format!("{p:06}.flo"));
                if !f.exists() {
                    break;
                }
                remove_stale(&f)?;
            }
        }
        Ok::<_, Error>(files)
    })();
    let files = match (written, stopped) {
        (Ok(files), None) => files,
        (Ok(_), Some(cause)) => {
            let (first, last) = (seq.first + done[0], seq.first + done[done.len() - 1]);
            let pairs = results.motions.len();
            let outputs = format!("the outputs of the {} frames finished ({pairs} pair{}, frames {first} to {last}) were written to {}", done.len(), if pairs == 1 { "" } else { "s" }, opts.out.display());
            return Err(stop_error(cause, outputs));
        }
        (Err(e), None) => return Err(e),
        (Err(e), Some(cause)) => {
            return Err(stop_error(
                cause,
                format!("the outputs could not be written either: {e}"),
            ))
        }
    };
    if let Some(e) = &results.metrics_error {
        return Err(Error::Invalid(format!(
            "{}: outputs written, but no metrics: {e}",
            opts.out.display()
        )));
    }
    Ok(RunSummary {
        results,
        files,
        seconds,
        device,
        skipped,
    })
}

/// Removes an output file an earlier run left that this run does not write.
fn remove_stale(path: &Path) -> Result<()> {
    match std::fs::remove_file(path) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(Error::io(path, e)),
        _ => Ok(()),
    }
}

/// The outputs of a run, computed from the motions.
#[derive(Clone, Debug)]
pub struct Results {
    pub name: String,
    /// One per frame: the dataset's timestamps, else the frame index.
    pub timestamps: Vec<f64>,
    /// One per pair, as the engine returned them (NED, pose_std applied).
    pub motions: Vec<Motion>,
    /// With ground truth: the motions rescaled to the ground-truth translation norm.
    pub scaled: Option<Vec<Motion>>,
    /// Camera-frame poses composed from `scaled` (else `motions`), one per frame.
    pub poses: Vec<Pose>,
    pub ground_truth: Option<Vec<Pose>>,
    pub metrics: Option<Metrics>,
    pub metrics_error: Option<String>,
}

impl Results {
    /// From a sequence (timestamps, ground truth) and its motions (one per pair).
    pub fn new(seq: &Sequence, motions: Vec<Motion>) -> Result<Self> {
        Self::from_parts(
            seq.name.clone(),
            seq.timestamps(),
            motions,
            seq.gt.as_ref().map(|g| g.poses.clone()),
        )
    }

    pub fn from_parts(
        name: String,
        timestamps: Vec<f64>,
        motions: Vec<Motion>,
        ground_truth: Option<Vec<Pose>>,
    ) -> Result<Self> {
        if timestamps.len() != motions.len() + 1 {
            return Err(Error::Invalid(format!(
                "{} timestamps for {} motions: expected one more timestamp than motions",
                timestamps.len(),
                motions.len()
            )));
        }
        if let Some(gt) = &ground_truth {
            if gt.len() != timestamps.len() {
                return Err(Error::Invalid(format!(
                    "{} ground-truth poses for {} frames",
                    gt.len(),
                    timestamps.len()
                )));
            }
        }
        let scaled: Option<Vec<Motion>> = ground_truth.as_ref().map(|gt| {
            gt.windows(2)
                .zip(&motions)
                .map(|(g, m)| m.scaled_to(g[0].inverse().compose(&g[1]).t.length()))
                .collect()
        });
        let mut trajectory = Trajectory::new();
        for m in scaled.as_ref().unwrap_or(&motions) {
            trajectory.push(&m.mean);
        }
        let poses = trajectory.camera();
        let (metrics, metrics_error) = match &ground_truth {
            Some(gt) => match eval::evaluate(gt, &poses, Align::Sim3) {
                Ok(m) => (Some(m), None),
                Err(e) => (None, Some(e.to_string())),
            },
            None => (None, None),
        };
        Ok(Results {
            name,
            timestamps,
            motions,
            scaled,
            poses,
            ground_truth,
            metrics,
            metrics_error,
        })
    }

    /// The motions the trajectory was composed from.
    pub fn used_motions(&self) -> &[Motion] {
        self.scaled.as_deref().unwrap_or(&self.motions)
    }

    /// `motions.csv`: per pair, the mean and std of the samples (NED, before scale alignment).
    pub fn motions_csv(&self) -> String {
        let mut s = String::from(
            "pair,t0,t1,tx,ty,tz,rx,ry,rz,std_tx,std_ty,std_tz,std_rx,std_ry,std_rz\n",
        );
        for (i, m) in self.motions.iter().enumerate() {
            let vals: Vec<String> = [self.timestamps[i], self.timestamps[i + 1]]
                .iter()
                .chain(&m.mean)
                .chain(&m.std)
                .map(|v| fmt_f64(*v))
                .collect();
            s.push_str(&format!("{i},{}\n", vals.join(",")));
        }
        s
    }

    /// `samples.csv`: every sample of every pair (NED, pose_std applied, before scale alignment).
    pub fn samples_csv(&self) -> String {
        let mut s = String::from("pair,sample,tx,ty,tz,rx,ry,rz\n");
        for (i, m) in self.motions.iter().enumerate() {
            for (j, x) in m.samples.iter().enumerate() {
                let vals: Vec<String> = x.iter().map(|v| fmt_f64(*v)).collect();
                s.push_str(&format!("{i},{j},{}\n", vals.join(",")));
            }
        }
        s
    }

    pub fn trajectory_tum(&self) -> String {
        tum_string(&self.timestamps, &self.poses)
    }

    pub fn trajectory_kitti(&self) -> String {
        kitti_string(&self.poses)
    }

    /// `metrics.json` (the output of `posefm eval --json` for this trajectory).
    pub fn metrics_json(&self) -> Option<String> {
        self.metrics.as_ref().map(|m| m.json(true))
    }

    /// Position covariance of every pose (camera frame, unaligned), propagated to first order
    /// from the per-pair sample standard deviations of translation and rotation (taken as
    /// independent): with error state (rotation, position) in the world frame,
    /// d_theta' = d_theta + R_n d_r and d_p' = d_p - [R_n t_n]x d_theta + R_n d_t.
    pub fn position_covariances(&self) -> Vec<DMat3> {
        let m = DMat3::from_cols(
            DVec3::new(0.0, 0.0, 1.0),
            DVec3::new(1.0, 0.0, 0.0),
            DVec3::new(0.0, 1.0, 0.0),
        );
        let (mut a, mut b, mut c) = (DMat3::ZERO, DMat3::ZERO, DMat3::ZERO); // cov(theta), cov(theta, p), cov(p)
        let mut out = vec![c];
        for (motion, pose) in self.used_motions().iter().zip(&self.poses) {
            let r = pose.r;
            let t_cam = m * DVec3::new(motion.mean[0], motion.mean[1], motion.mean[2]);
            let q_t =
                m * DMat3::from_diagonal(
                    DVec3::new(motion.std[0], motion.std[1], motion.std[2]).powf(2.0),
                ) * m.transpose();
            let q_r =
                m * DMat3::from_diagonal(
                    DVec3::new(motion.std[3], motion.std[4], motion.std[5]).powf(2.0),
                ) * m.transpose();
            let av = r * t_cam;
            let k = -DMat3::from_cols(
                DVec3::new(0.0, av.z, -av.y),
                DVec3::new(-av.z, 0.0, av.x),
                DVec3::new(av.y, -av.x, 0.0),
            );
            let b_new = a * k.transpose() + b;
            c = k * a * k.transpose()
                + k * b
                + b.transpose() * k.transpose()
                + c
                + r * q_t * r.transpose();
            b = b_new;
            a += r * q_r * r.transpose();
            out.push(c);
        }
        out
    }

    /// `trajectory.png`: top view of the estimate (Sim(3)-aligned to the ground truth when there
    /// is one) with 1-sigma position ellipses, and the per-pair translation std.
    pub fn plot_png(&self) -> Result<Vec<u8>> {
        let covs = self.position_covariances();
        let (est, covs): (Vec<DVec3>, Vec<DMat3>) = match &self.metrics {
            Some(m) => {
                let s = m.alignment;
                let rot = s.r * s.c;
                (
                    self.poses.iter().map(|p| s.apply_point(p.t)).collect(),
                    covs.iter().map(|c| rot * *c * rot.transpose()).collect(),
                )
            }
            None => (self.poses.iter().map(|p| p.t).collect(), covs),
        };
        let gt: Option<Vec<DVec3>> = self
            .ground_truth
            .as_ref()
            .map(|g| g.iter().map(|p| p.t).collect());
        let pair_std: Vec<f64> = self
            .used_motions()
            .iter()
            .map(|m| (m.std[0].powi(2) + m.std[1].powi(2) + m.std[2].powi(2)).sqrt())
            .collect();
        let note = self.metrics.as_ref().map(|m| {
            format!(
                "ATE rmse {:.4} m (Sim(3), scale {:.4})   RPE rmse {:.4} m, {:.4} deg",
                m.ate.rmse, m.alignment.c, m.rpe_trans.rmse, m.rpe_rot_deg.rmse
            )
        });
        let input = PlotInput {
            title: format!(
                "posefm: {} ({} frames), top view",
                self.name,
                self.timestamps.len()
            ),
            ground_truth: gt.as_deref(),
            estimate: &est,
            estimate_label: if self.metrics.is_some() {
                "estimate (ground-truth scale, Sim(3)-aligned)".into()
            } else {
                "estimate".into()
            },
            covariances: &covs,
            pair_std: &pair_std,
            unit: if self.ground_truth.is_some() {
                "m".into()
            } else {
                "model units".into()
            },
            note,
        };
        plot::trajectory_png(&input)
    }

    /// Writes every output file into `dir` (each atomically); returns their paths.
    pub fn write(&self, dir: &Path) -> Result<Vec<PathBuf>> {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        let mut files = vec![
            ("trajectory.tum", self.trajectory_tum().into_bytes()),
            ("trajectory.kitti", self.trajectory_kitti().into_bytes()),
            ("motions.csv", self.motions_csv().into_bytes()),
            ("samples.csv", self.samples_csv().into_bytes()),
        ];
        match self.metrics_json() {
            Some(json) => files.push(("metrics.json", json.into_bytes())),
            None => remove_stale(&dir.join("metrics.json"))?,
        }
        files.push(("trajectory.png", self.plot_png()?));
        let mut paths = Vec::new();
        for (name, bytes) in files {
            let p = dir.join(name);
            write_atomic(&p, &bytes)?;
            paths.push(p);
        }
        Ok(paths)
    }
}

/// Parses `samples.csv` back into motions (one per pair), e.g. to recompute the outputs.
pub fn parse_samples_csv(text: &str, origin: &str) -> Result<Vec<Motion>> {
    let mut pairs: Vec<Vec<[f64; 6]>> = Vec::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        if line.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = line.split(',').collect();
        let bad = || {
            Error::Invalid(format!(
                "{origin}:{}: expected pair,sample,tx,ty,tz,rx,ry,rz",
                i + 1
            ))
        };
        if f.len() != 8 {
            return Err(bad());
        }
        let pair: usize = f[0].parse().map_err(|_| bad())?;
        let v: Vec<f64> = f[2..]
            .iter()
            .map(|s| s.parse::<f64>())
            .collect::<std::result::Result<_, _>>()
            .map_err(|_| bad())?;
        if pair == pairs.len() {
            pairs.push(Vec::new());
        } else if pair + 1 != pairs.len() {
            return Err(Error::Invalid(format!(
                "{origin}:{}: pair {pair} out of order",
                i + 1
            )));
        }
        pairs[pair].push([v[0], v[1], v[2], v[3], v[4], v[5]]);
    }
    Ok(pairs.into_iter().map(Motion::from_samples).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn motion(t: [f64; 3], r: [f64; 3]) -> Motion {
        Motion::from_samples(vec![
            [t[0] * 0.9, t[1], t[2], r[0], r[1], r[2]],
            [t[0] * 1.1, t[1] + 0.01, t[2], r[0], r[1], r[2] + 0.001],
        ])
    }

    #[test]
    fn results_scale_alignment_and_files() {
        let motions: Vec<Motion> = (0..5)
            .map(|i| motion([1.0, 0.05 * i as f64, 0.0], [0.0, 0.0, 0.1]))
            .collect();
        // Ground truth: the same path at twice the scale in the camera frame.
        let mut t = Trajectory::new();
        for m in &motions {
            let mut x = m.mean;
            x[..3].iter_mut().for_each(|v| *v *= 2.0);
            t.push(&x);
        }
        let gt = t.camera();
        let r = Results::from_parts(
            "s".into(),
            (0..6).map(|i| i as f64 * 0.1).collect(),
            motions.clone(),
            Some(gt.clone()),
        )
        .unwrap();
        let m = r.metrics.as_ref().unwrap();
        assert!(m.ate.rmse < 0.05, "{}", m.ate.rmse);
        for (g, p) in gt.windows(2).zip(r.poses.windows(2)) {
            let (a, b) = (
                g[0].inverse().compose(&g[1]).t.length(),
                p[0].inverse().compose(&p[1]).t.length(),
            );
            assert!((a - b).abs() < 0.05 * a, "{a} {b}");
        }
        let csv = r.motions_csv();
        assert!(csv.starts_with("pair,t0,t1,tx,ty,tz,rx,ry,rz,std_tx,std_ty,std_tz,std_rx,std_ry,std_rz\n0,0,0.1,1,"), "{csv}");
        let back = parse_samples_csv(&r.samples_csv(), "s").unwrap();
        assert_eq!(back, motions);
        let covs = r.position_covariances();
        assert_eq!(covs.len(), 6);
        assert!(covs[5].determinant() >= 0.0 && covs[5].col(0).x > covs[1].col(0).x);
        assert!(r.plot_png().unwrap().starts_with(b"\x89PNG"));
        assert!(Results::from_parts("s".into(), vec![0.0], motions, None).is_err());
    }

    #[test]
    fn progress_line() {
        assert_eq!(
            ProgressBar::line(5, 10, Some(2.5)),
            "[###############...............] 5/10 frames  2.50 fps  0:02 left"
        );
        assert_eq!(
            ProgressBar::line(1, 10, None),
            "[###...........................] 1/10 frames  -- fps  --:-- left"
        );
    }
}
