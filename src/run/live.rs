//! `posefm run --video URL|DEVICE`: a live source (a network stream, a camera) read in real
//! time. Decoding runs ahead on its own thread and keeps only the newest frame
//! ([`LiveFrames`]), so frames that arrive while the GPU is busy are dropped and counted, as
//! `posefm node` does; a motion pairs two consecutive processed frames. The run ends when the
//! stream ends, sends nothing for `--stream-timeout`, or on Ctrl-C, and then writes the files of
//! every finished pair, as a file's run does, with the counts in metrics.json.

use std::path::Path;
use std::time::{Duration, Instant};

use super::interrupt::Finished;
use super::{Event, RunOptions, RunSummary};
use crate::error::{Error, Result};
use crate::gpu::Context;
use crate::io::outputs::FrameRecord;
use crate::io::video::{Ffmpeg, LiveFrames};
use crate::io::write_atomic;
use crate::{Engine, Weights};

/// How often the status line is printed.
const STATUS_EVERY: Duration = Duration::from_secs(10);

/// Runs a live source; `weights` loaded and checked by [`super::run`].
pub(super) fn run(
    opts: &RunOptions,
    source: &Path,
    ffmpeg: Option<&Path>,
    weights: &Weights,
    events: &mut dyn FnMut(Event),
) -> Result<RunSummary> {
    let k = opts.intrinsics.ok_or_else(|| {
        Error::Invalid(
            "--video needs the camera: --calib FILE or --intrinsics fx,fy,cx,cy (a stream does not say which lens took it)".into(),
        )
    })?;
    if opts.frames.is_some() || opts.stride > 1 || opts.save_flow || opts.skip_bad_frames {
        return Err(Error::Invalid(format!(
            "{}: --frames, --stride, --save-flow and --skip-bad-frames are for files; a live source is read as it comes",
            source.display()
        )));
    }
    opts.sampler.validate()?;
    let ffmpeg = Ffmpeg::locate(ffmpeg)?;
    let created = !opts.out.exists();
    super::check_output_dirs(&opts.out, false, opts.odometry_out.as_deref())?;
    let timeout = opts.stream_timeout;
    let live = LiveFrames::open(&ffmpeg, source, timeout).inspect_err(|_| {
        // A stream that never sent a frame wrote nothing: the folder made for it goes again
        // (remove_dir takes only an empty one).
        if created {
            let _ = std::fs::remove_dir(&opts.out);
        }
    })?;
    if let Some(w) = super::principal_point_outside(&k, (live.width, live.height)) {
        events(Event::Warning(w));
    }
    let ctx = Context::with_options(&opts.gpu)?;
    let mut engine = Engine::new(ctx, weights, opts.sampler.clone())?;
    engine.set_undistort_fov(opts.undistort_fov);
    let device = engine.ctx.gpu.describe();
    let mut odometry = engine.odometry(k);
    events(Event::Note(format!(
        "{}: live, {}x{}; frames that arrive while the GPU is busy are dropped (Ctrl-C ends the run)",
        source.display(),
        live.width,
        live.height
    )));
    let stop = opts.stop.clone().unwrap_or_default();
    // The frames finished, where a second interrupt writes them at once, as in a file's run.
    *stop.lock() = Some(Finished::live(opts, source.display().to_string()));
    let start = Instant::now();
    let mut last_status = Instant::now();
    let mut failed = None;
    let mut processed = 0;
    while let Some(frame) = live.next(timeout, &|| stop.is_requested()) {
        let motion = match odometry.push(&frame.image) {
            Ok(motion) => motion,
            Err(e) => {
                failed = Some(e);
                break;
            }
        };
        let record = FrameRecord {
            index: frame.index,
            path: source.to_path_buf(),
            message: None,
        };
        stop.update(|f| f.push_live(frame.stamp, record, motion));
        processed += 1;
        if last_status.elapsed() >= STATUS_EVERY {
            let (received, dropped, _) = live.counts();
            events(Event::Note(status_line(
                source, processed, dropped, received,
            )));
            last_status = Instant::now();
        }
        if stop.is_requested() {
            break;
        }
    }
    let seconds = start.elapsed().as_secs_f64();
    let (received, dropped, ended) = live.counts();
    drop(live);
    let ended = match (&failed, stop.is_requested()) {
        (Some(e), _) => format!("stopped at frame {processed}: {e}"),
        (None, true) => "interrupted".to_string(),
        (None, false) => ended.unwrap_or_else(|| "the stream ended".into()),
    };
    events(Event::Note(format!(
        "{} ({ended})",
        status_line(source, processed, dropped, received)
    )));
    // Written here, or by a second interrupt that came first (which then ends the process).
    let mut finished = stop.lock();
    let f = finished.as_mut().expect("set before the stream");
    let Some(written) = f.write_once() else {
        return Err(Error::Interrupted(f.written.clone().unwrap_or_default()));
    };
    let (results, mut files) = match written {
        Ok(Some(w)) => w,
        Ok(None) => {
            return Err(failed.unwrap_or_else(|| {
                Error::Invalid(format!(
                    "{}: {processed} frame(s) processed before the end ({ended}): at least 2 are needed for a pair",
                    source.display(),
                ))
            }))
        }
        Err(e) => return Err(e),
    };
    let metrics = serde_json::json!({
        "live": {
            "source": source.display().to_string(),
            "frames_received": received,
            "frames_processed": results.timestamps.len(),
            "frames_dropped": dropped,
            "ended": ended,
            "seconds": seconds,
        }
    });
    let path = opts.out.join("metrics.json");
    write_atomic(&path, format!("{metrics:#}\n").as_bytes())?;
    if !files.contains(&path) {
        files.push(path);
    }
    match failed {
        Some(e) => Err(Error::Stopped {
            cause: Box::new(e),
            outputs: f.description(),
        }),
        None if stop.is_requested() => Err(Error::Interrupted(f.description())),
        None => Ok(RunSummary {
            results,
            files,
            seconds,
            device,
            skipped: Vec::new(),
            engine_reused: false,
        }),
    }
}

/// "SOURCE: processed 12, dropped 30 of 42 frames".
fn status_line(source: &Path, processed: usize, dropped: usize, received: usize) -> String {
    format!(
        "{}: processed {processed}, dropped {dropped} of {received} frames",
        source.display()
    )
}
