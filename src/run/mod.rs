//! The logic of `posefm run`: a sequence in; trajectory, per-pair motions with uncertainty,
//! samples, and (with ground truth) the paper's scale alignment and metrics out.
//!
//! [`run`] does everything the command does; [`Results`] turns motions into the output files
//! without a GPU, so the files can be recomputed from `samples.csv` alone.
//!
//! This file holds the options, the sequence and the run loop (streaming, interrupts, skipped
//! frames); `checks` the frame and output-folder checks, `interrupt` the frames finished,
//! `results` what is computed from the motions and `files` the files written.

mod checks;
mod engines;
mod files;
mod interrupt;
mod live;
mod merge;
mod results;

// The run's frame checks: public for the tests and fuzz targets, not the API.
#[doc(hidden)]
pub use checks::{check_images, check_images_skipping};
pub use engines::Engines;
#[doc(hidden)]
pub use files::skipped_csv;
pub use interrupt::Interrupt;
pub use merge::merge;
pub use results::{PairScale, Results};

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use checks::{check_output_dirs, reason, FrameReader};
use interrupt::{stop_error, Finished};

use crate::engine::FaultPoint;
use crate::error::{Error, Result};
use crate::geometry::Intrinsics;
use crate::io::calib::CalibratedSize;
use crate::io::dataset::{self, DatasetKind};
use crate::io::sequence::{FrameRange, Sequence};
use crate::io::{bag, video, write_atomic};
use crate::model::sampler::SamplerConfig;
use crate::{Odometry, RecoveryPolicy, Weights};

/// Where the images come from.
#[derive(Clone, Debug, PartialEq)]
pub enum Source {
    /// A folder of PNG/JPEG images in natural order; needs intrinsics.
    Images(PathBuf),
    /// A dataset in its published layout.
    Dataset(DatasetKind, PathBuf),
    /// A ROS 2 bag (MCAP): the messages of an image topic (`topic`, needed when the bag has
    /// several), the camera from its CameraInfo unless intrinsics are given.
    Bag {
        path: PathBuf,
        topic: Option<String>,
    },
    /// A video file FFmpeg reads (`ffmpeg`: its program where not on PATH); needs intrinsics.
    /// `coded_orientation` keeps the frames as coded instead of applying the display rotation.
    Video {
        path: PathBuf,
        ffmpeg: Option<PathBuf>,
        coded_orientation: bool,
    },
}

impl Source {
    /// The folder or file the frames come from, as the user gave it.
    pub fn path(&self) -> &Path {
        match self {
            Source::Images(path) | Source::Dataset(_, path) => path,
            Source::Bag { path, .. } | Source::Video { path, .. } => path,
        }
    }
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

/// Where a monocular run's metric scale comes from (`--scale`).
#[derive(Clone, Debug, PartialEq)]
pub enum ScaleChoice {
    /// The ground truth's translation norm per pair, when there is ground truth.
    GroundTruth,
    /// None: the network's own scale, also with ground truth.
    None,
    /// A file of norms per pair or speeds per time ([`crate::io::scale`]).
    File(PathBuf),
}

/// Everything `posefm run` needs.
#[derive(Clone, Debug)]
pub struct RunOptions {
    pub source: Source,
    /// Overrides the dataset's camera; required for [`Source::Images`].
    pub intrinsics: Option<Intrinsics>,
    /// The image size `intrinsics` were calibrated at (a `--calib` file's): the intrinsics
    /// are scaled to the frames when their size differs with the same aspect ratio, else the
    /// run is refused before the GPU starts.
    pub calibrated_size: Option<CalibratedSize>,
    /// What `intrinsics` were read from and what was read (a `--calib` file, as
    /// [`crate::io::calib::CameraFile::describe`] says it, or `--intrinsics`), printed once the
    /// frames are checked against it.
    pub camera_source: Option<String>,
    /// Undo the lens to a pinhole camera of this horizontal field of view (degrees) instead of
    /// the lens's own focal lengths ([`crate::ops::Undistort::new`]).
    pub undistort_fov: Option<f64>,
    pub weights: PathBuf,
    pub out: PathBuf,
    pub sampler: SamplerConfig,
    pub ground_truth: GroundTruthChoice,
    pub scale: ScaleChoice,
    /// Frames `start..end` only.
    pub frames: FrameRange,
    /// Every `stride`th frame of those (1: all).
    pub stride: usize,
    /// A live source (a URL or a device as `--video`) that sends no frame for this long ends
    /// the run.
    pub stream_timeout: std::time::Duration,
    /// Adapter and kernel choices.
    pub gpu: crate::gpu::Options,
    pub save_flow: bool,
    /// Leave out frames that cannot be read or decoded, or that have another size than the
    /// first readable frame, instead of stopping; each is listed in `skipped.csv`, and the
    /// stream goes on from the last good frame.
    pub skip_bad_frames: bool,
    /// Set by a SIGINT handler: [`Interrupt::request`] stops the run before the next frame,
    /// [`Interrupt::quit`] writes the outputs of the frames finished at once.
    pub stop: Option<Arc<Interrupt>>,
    /// Also write the odometry as a ROS 2 bag (MCAP) to this file.
    pub odometry_out: Option<PathBuf>,
    /// Survive a lost GPU device ([`crate::Odometry::recover`]); None: a loss stops the run.
    pub recovery: Option<RecoveryPolicy>,
    /// Tests only: before the stream's frame `.0`, destroy the device at the next `.2` calls
    /// reaching `.1` ([`Odometry::inject_device_loss`]).
    #[doc(hidden)]
    pub inject_device_loss: Option<(usize, FaultPoint, u32)>,
}

/// A frame left out by [`RunOptions::skip_bad_frames`].
#[derive(Clone, Debug, PartialEq)]
pub struct Skipped {
    /// Index in the whole sequence (as in the timestamps of frames without one).
    pub frame: usize,
    pub path: PathBuf,
    pub reason: String,
}

impl Skipped {
    /// The note a run prints for it.
    fn note(&self) -> String {
        format!("skipped {}: {}", self.path.display(), self.reason)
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
    check_source_exists(source)?;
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
        Source::Bag { path, topic } => bag::sequence(path, topic.as_deref(), intrinsics, frames)?,
        Source::Video {
            path,
            ffmpeg,
            coded_orientation,
        } => {
            let k = intrinsics.ok_or_else(|| {
                Error::Invalid(
                    "--video needs the camera: --calib FILE or --intrinsics fx,fy,cx,cy (a video does not say which lens took it)".into(),
                )
            })?;
            let ffmpeg = video::Ffmpeg::locate(ffmpeg.as_deref())?;
            let v = video::Video::probe(&ffmpeg, path, *coded_orientation)?;
            dataset::video(v, k, frames)?
        }
    };
    match gt {
        GroundTruthChoice::Dataset => {}
        GroundTruthChoice::Ignore => seq.gt = None,
        GroundTruthChoice::File(p) => seq.gt = Some(dataset::ground_truth_file(p, &seq)?),
    }
    if seq.frames.len() < 2 {
        return Err(Error::Invalid(format!(
            "{}: {} frame(s){}: at least 2 are needed",
            source.path().display(),
            seq.frames.len(),
            match frames {
                Some(_) => " in the --frames range",
                None => "",
            }
        )));
    }
    Ok(seq)
}

/// A source that is not there is named by its flag: `-i frmaes/` is a mistyped command line
/// more often than a missing folder.
fn check_source_exists(source: &Source) -> Result<()> {
    let (flag, path, folder) = match source {
        Source::Images(dir) => ("--images".to_string(), dir, true),
        Source::Dataset(kind, dir) => (format!("--dataset {}", kind.name()), dir, true),
        Source::Bag { path, .. } => ("--bag".to_string(), path, false),
        Source::Video { path, .. } => ("--video".to_string(), path, false),
    };
    let what = match (path.exists(), folder) {
        (false, true) => "no such folder",
        (false, false) => "no such file or folder",
        (true, true) if !path.is_dir() => "not a folder",
        (true, _) => return Ok(()),
    };
    Err(Error::Invalid(format!("{flag} {}: {what}", path.display())))
}

/// `e` as an error of frame `index` (the sequence's index, as in frames.csv and skipped.csv).
fn at_frame(e: Error, index: usize, path: &Path) -> Error {
    match e {
        Error::Gpu(m) => Error::Gpu(format!("frame {index} ({}): {m}", path.display())),
        Error::DeviceLost(m) => {
            Error::DeviceLost(format!("frame {index} ({}): {m}", path.display()))
        }
        Error::OutOfMemory(m) => {
            Error::OutOfMemory(format!("frame {index} ({}): {m}", path.display()))
        }
        Error::Image { path, msg } => Error::Image {
            path,
            msg: format!("frame {index}: {msg}"),
        },
        Error::Io { .. } => e,
        other => Error::Invalid(format!("frame {index} ({}): {other}", path.display())),
    }
}

/// Notes the recoveries `odometry` made in its last call (at sequence frame `frame`) and
/// counts them for metrics.json.
fn tell_recoveries(
    odometry: &Odometry,
    frame: usize,
    stop: &Interrupt,
    events: &mut dyn FnMut(Event),
) {
    let made = odometry.recoveries();
    let told = stop.update(|f| std::mem::replace(&mut f.device_recoveries, made.len()));
    for r in &made[told..] {
        events(Event::Note(format!(
            "frame {frame}: the GPU device was lost ({}); rebuilt on {} and went on from the last finished pair",
            r.reason, r.adapter
        )));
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
    /// Whether the engine was the run before's ([`run_with`]'s `engines`).
    pub engine_reused: bool,
}

/// What [`run`] reports while it works.
#[derive(Clone, Debug, PartialEq)]
pub enum Event {
    /// Something the user should hear about (e.g. files left out of an image folder).
    Note(String),
    /// Something that is probably a mistake but does not stop the run (a principal point
    /// outside the frames).
    Warning(String),
    /// `done` of `total` frames went through the engine.
    Progress { done: usize, total: usize },
}

/// A frame that cannot be read, with the flag that would have left it out.
fn suggest_skipping(e: Error) -> Error {
    match e {
        Error::Image { path, msg } => Error::Image {
            path,
            msg: format!("{msg} (--skip-bad-frames leaves such frames out)"),
        },
        e => e,
    }
}

/// A camera whose principal point lies outside frames of `size` was almost certainly given for
/// another image size (`--intrinsics 500,500,320,240` for 160x120 frames).
fn principal_point_outside(k: &Intrinsics, (w, h): (u32, u32)) -> Option<String> {
    let inside = |c: f64, n: u32| (0.0..n as f64).contains(&c);
    (!(inside(k.cx, w) && inside(k.cy, h))).then(|| {
        format!(
            "the principal point (cx={}, cy={}) is outside the {w}x{h} frames: are the intrinsics for another image size? (--calib scales a file's camera to the frames when it states its size)",
            k.cx, k.cy
        )
    })
}

/// Frames decoded ahead of the stream: enough to hide a decode behind a GPU frame, few enough
/// that a stream of large images stays small in memory.
const DECODE_AHEAD: usize = 3;

/// Runs `posefm run`: loads and checks everything, streams the frames through the engine,
/// writes the outputs into `opts.out`, reporting notes and progress through `events`.
pub fn run(opts: &RunOptions, events: &mut dyn FnMut(Event)) -> Result<RunSummary> {
    run_with(opts, &mut Engines::default(), events)
}

/// [`run`], taking the weights and engine from `engines` when the run before in this process
/// had the same ones, and leaving this run's there for the next (unless its GPU failed).
pub fn run_with(
    opts: &RunOptions,
    engines: &mut Engines,
    events: &mut dyn FnMut(Event),
) -> Result<RunSummary> {
    // A weights file that is plainly something else is told first, before notes on the frames;
    // the weights themselves are loaded after the checks of the inputs.
    Weights::sniff(&opts.weights)?;
    if let Source::Video { path, ffmpeg, .. } = &opts.source {
        if crate::io::video::is_live(path) {
            let weights = Weights::load(&opts.weights)?;
            weights.check_odometry(&opts.weights)?;
            return live::run(opts, path, ffmpeg.as_deref(), &weights, events);
        }
    }
    let seq = load_sequence(
        &opts.source,
        opts.intrinsics,
        &opts.ground_truth,
        opts.frames,
    )?
    .every(opts.stride.max(1));
    if seq.frames.len() < 2 {
        return Err(Error::Invalid(format!(
            "--stride {}: {} keeps 1 frame: at least 2 are needed",
            opts.stride,
            opts.source.path().display()
        )));
    }
    for n in &seq.notes {
        events(Event::Note(n.clone()));
    }
    let (size, mut skipped) = if opts.skip_bad_frames {
        check_images_skipping(&seq.frames)?
    } else {
        (
            check_images(&seq.frames).map_err(suggest_skipping)?,
            Vec::new(),
        )
    };
    for s in &skipped {
        events(Event::Note(s.note()));
    }
    // The size the camera was calibrated at: the --calib file's, else the dataset's own.
    let stated = match opts.intrinsics {
        Some(_) => opts.calibrated_size.as_ref(),
        None => seq.calibrated_size.as_ref(),
    };
    let intrinsics = match stated {
        Some(stated) => stated
            .adapt(seq.intrinsics, size)
            .map_err(|e| match opts.intrinsics {
                Some(_) => e,
                None => Error::Invalid(format!(
                    "{e}; give the camera of these frames with --calib or --intrinsics"
                )),
            })?,
        None => seq.intrinsics,
    };
    if let (Some(_), Some(source)) = (opts.intrinsics, &opts.camera_source) {
        events(Event::Note(source.clone()));
    }
    if let Some(stated) = stated.filter(|_| intrinsics != seq.intrinsics) {
        let k = &intrinsics;
        events(Event::Note(format!(
            "{} states {}x{}, the frames are {}x{}: intrinsics scaled to fx={} fy={} cx={} cy={}",
            stated.source, stated.width, stated.height, size.0, size.1, k.fx, k.fy, k.cx, k.cy
        )));
    }
    if let Some(warning) = principal_point_outside(&intrinsics, size) {
        events(Event::Warning(warning));
    }
    // Distance travelled at each frame, when a file gives the scale: checked before the GPU.
    let odometer = match &opts.scale {
        ScaleChoice::File(path) => {
            // A name that is not a file may be a mistyped keyword (`--scale GT`).
            let text = crate::io::read_text(path).map_err(|e| match e {
                Error::Io { source, .. } => Error::Invalid(format!(
                    "--scale {}: {source} (--scale takes gt, none or a FILE of norms or speeds)",
                    path.display()
                )),
                other => other,
            })?;
            Some(crate::io::scale::odometer(
                &text,
                &path.display().to_string(),
                &seq,
            )?)
        }
        _ => None,
    };
    opts.sampler.validate()?;
    let undistort = crate::ops::Undistort::new(&intrinsics, size.0, opts.undistort_fov)
        .map_err(|e| Error::Invalid(format!("--undistort-fov: {e}")))?;
    if let Some(u) = undistort {
        let p = u.pinhole;
        events(Event::Note(format!(
            "undoing the lens {}: the network sees a pinhole camera fx={} fy={} cx={} cy={}",
            u.lens.distortion, p.fx, p.fy, p.cx, p.cy
        )));
    }
    let flow_dir = check_output_dirs(&opts.out, opts.save_flow, opts.odometry_out.as_deref())?;
    let engines::Taken {
        key,
        loaded,
        mut engine,
        reused,
    } = engines.take(opts)?;
    if reused {
        events(Event::Note(
            "the engine of the run before (same weights, sampler and GPU options) runs this one"
                .into(),
        ));
    }
    let record = merge::record(opts, &loaded, &seq.name);
    engine.set_undistort_fov(opts.undistort_fov);
    let device = match engine.ctx.kernels.precision {
        crate::gpu::Precision::F32 => engine.ctx.gpu.describe(),
        crate::gpu::Precision::F16Matrix => format!(
            "{}, convolutions on f16 cooperative matrices",
            engine.ctx.gpu.describe()
        ),
    };
    // Pair k of the run is pair START + k of the whole sequence: its x0 is the whole run's.
    engine.start_at_pair(seq.frames[0].index / opts.stride.max(1));
    let mut odometry = engine.odometry(intrinsics);
    // Only a recovering stream keeps the weights, to rebuild from.
    if let Some(policy) = &opts.recovery {
        odometry.recover(policy.clone(), loaded.weights.clone())?;
    }
    let start = Instant::now();
    let n = seq.frames.len();
    let mut header_bad = vec![false; n];
    for s in &skipped {
        if let Some(k) = seq.frames.iter().position(|f| f.index == s.frame) {
            header_bad[k] = true;
        }
    }
    // The frames finished, where an interrupt can write them from another thread.
    let stop = opts.stop.clone().unwrap_or_default();
    *stop.lock() = Some(Finished::new(
        &seq,
        opts,
        opts.save_flow.then(|| flow_dir.clone()),
        odometer,
        std::mem::take(&mut skipped),
    ));
    stop.update(|f| f.record = record);
    let mut stopped: Option<Error> = None;
    let interrupted = || stop.is_requested();
    // The stream is pipelined (frame n + 1 submitted before frame n's samples are read) unless
    // --save-flow needs each pair's flow before the next pair overwrites it.
    let pipelined = !opts.save_flow;
    std::thread::scope(|scope| {
        // Frames decode ahead on a worker, in order and at most DECODE_AHEAD at a time, while
        // the GPU works; it stops when the stream does (the receiver is dropped).
        let (decoded, frames) = std::sync::mpsc::sync_channel(DECODE_AHEAD);
        let header_bad = &header_bad;
        let sequence = &seq.frames;
        scope.spawn(move || {
            let mut reader = FrameReader::default();
            for (i, frame) in sequence.iter().enumerate() {
                let img = (!header_bad[i]).then(|| reader.load(frame, size));
                if decoded.send((i, img)).is_err() {
                    break;
                }
            }
        });
        for (i, img) in frames {
            let Some(img) = img else { continue };
            let frame = &seq.frames[i];
            if interrupted() {
                stopped = Some(Error::Interrupted(String::new()));
                break;
            }
            let img = match img {
                Ok(img) => img,
                Err(e) if opts.skip_bad_frames => {
                    let s = Skipped {
                        frame: frame.index,
                        path: frame.path.clone(),
                        reason: reason(&at_frame(e, frame.index, &frame.path)),
                    };
                    events(Event::Note(s.note()));
                    stop.update(|f| f.skipped.push(s));
                    continue;
                }
                Err(e) => {
                    stopped = Some(suggest_skipping(at_frame(e, frame.index, &frame.path)));
                    break;
                }
            };
            if let Some((at, point, times)) = opts.inject_device_loss {
                if odometry.frames() == at {
                    odometry.inject_device_loss(point, times);
                }
            }
            let motion = match pipelined {
                true => odometry.push_pipelined(&img),
                false => odometry.push(&img),
            };
            tell_recoveries(&odometry, frame.index, &stop, events);
            // The flow is read back before the lock is taken: an interrupt never waits for
            // the GPU. The pair is recorded under it, so that an interrupt writes all of a
            // pair or none of it.
            let recorded = motion.and_then(|motion| {
                let flo = match (&motion, opts.save_flow) {
                    (Some(_), true) => Some(odometry.last_flow()?.to_flo()),
                    _ => None,
                };
                stop.update(|f| {
                    if f.written.is_some() {
                        // A second interrupt wrote the outputs; the process is ending.
                        return Ok(());
                    }
                    f.pushed.push(i);
                    let Some(m) = motion else { return Ok(()) };
                    f.motions.push(m);
                    match flo {
                        Some(flo) => write_atomic(
                            &flow_dir.join(format!("{:06}.flo", f.motions.len() - 1)),
                            &flo,
                        ),
                        None => Ok(()),
                    }
                })
            });
            if let Err(e) = recorded {
                stopped = Some(at_frame(e, frame.index, &frame.path));
                break;
            }
            events(Event::Progress {
                done: i + 1,
                total: n,
            });
        }
    });
    // The pair in flight: the frame in progress is finished, also after an interrupt.
    if let Some(last) = stop.update(|f| f.pushed.last().copied()) {
        let motion = odometry.finish();
        let frame = &seq.frames[last];
        tell_recoveries(&odometry, frame.index, &stop, events);
        match motion {
            Ok(motion) => stop.update(|f| f.motions.extend(motion)),
            Err(e) if stopped.is_none() => stopped = Some(at_frame(e, frame.index, &frame.path)),
            Err(_) => {}
        }
    }
    let seconds = start.elapsed().as_secs_f64();
    let gpu_failed = matches!(
        stopped,
        Some(Error::Gpu(_) | Error::DeviceLost(_) | Error::OutOfMemory(_))
    );
    if !gpu_failed {
        engines.keep(key, loaded, odometry);
    }
    if stopped.is_none() && interrupted() {
        // Interrupted during the last frame: everything was done, but the user asked to stop.
        stopped = Some(Error::Interrupted(String::new()));
    }

    // The outputs of the frames done (a pair that failed ends the stream), also when the run
    // stopped early; held under the lock, so that they are written once: here or by a second
    // interrupt, which then ends the process.
    let mut finished = stop.lock();
    let f = finished.as_mut().expect("set before the stream");
    let Some(written) = f.write_once() else {
        return Err(Error::Interrupted(f.written.clone().unwrap_or_default()));
    };
    let ((results, files), skipped) = match (written, stopped) {
        (Ok(Some(w)), None) => (w, f.skipped.clone()),
        (Ok(Some(_)), Some(cause)) => return Err(stop_error(cause, f.description())),
        (Ok(None), cause) => {
            let cause =
                cause.unwrap_or_else(|| Error::Invalid("fewer than 2 frames could be read".into()));
            return Err(stop_error(cause, interrupt::NO_PAIR.into()));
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
        engine_reused: reused,
    })
}
