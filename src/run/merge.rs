//! `posefm merge OUT CHUNK...`: the files of one run from the folders of runs of its chunks.
//!
//! PoseFM is frame to frame: a pair's motion depends on its two frames and its x0 alone, and a
//! run of `--frames START:END` draws the whole run's x0 for its pairs (`Engine::start_at_pair`).
//! So chunks that overlap by one frame (`--frames 0:101`, `100:201`, ...) hold the whole run's
//! samples, and everything else a run writes is computed from the samples, the frames and the
//! ground truth, by the same code here as in the run: the merged folder is the one-process
//! run's, byte for byte. Each run's run.json says what made it (model, weights, sampler, scale,
//! stride); chunks that differ there, leave a gap or overlap otherwise are refused.

use std::path::{Path, PathBuf};

use serde_json::{json, Value};

use super::engines::Loaded;
use super::files::write_outputs;
use super::{PairScale, Results, RunOptions, ScaleChoice};
use crate::error::{Error, Result};
use crate::geometry::{Motion, Pose};
use crate::io::outputs::{parse_samples_csv, FrameRecord};
use crate::io::sequence::BagMessage;
use crate::io::trajectory::{self, TrajFormat};
use crate::io::write_atomic;
use crate::model::sampler::InitialSamples;

/// The file of a run's folder that says what made it.
pub const RECORD: &str = "run.json";

/// What of run.json must be the same in every chunk of one run.
const SAME_IN_EVERY_CHUNK: [&str; 6] = ["name", "model", "weights", "sampler", "scale", "stride"];

/// run.json of a run: the sequence's name, the model, the weights file (its bytes and their
/// FNV-1a hash, so that a copy elsewhere matches), the sampler, the scale and the stride.
pub(super) fn record(opts: &RunOptions, loaded: &Loaded, name: &str) -> String {
    let x0 = match &opts.sampler.init {
        InitialSamples::Seed(seed) => json!({ "seed": seed }),
        InitialSamples::Given(x0) => {
            let values: Vec<u8> = x0.iter().flatten().flat_map(|v| v.to_le_bytes()).collect();
            json!({ "given_fnv1a64": format!("{:016x}", crate::synth::fnv1a64(&values)) })
        }
    };
    let record = json!({
        "posefm": env!("CARGO_PKG_VERSION"),
        "name": name,
        "model": loaded.weights.model.name(),
        "weights": {
            "file": opts.weights.display().to_string(),
            "bytes": loaded.bytes,
            "fnv1a64": format!("{:016x}", loaded.fnv1a64),
        },
        "sampler": { "samples": opts.sampler.samples, "steps": opts.sampler.num_t, "x0": x0 },
        "scale": match &opts.scale {
            ScaleChoice::GroundTruth => "gt".to_string(),
            ScaleChoice::None => "none".to_string(),
            ScaleChoice::File(path) => format!("file:{}", path.display()),
        },
        "stride": opts.stride,
    });
    format!("{record:#}\n")
}

/// A chunk's folder, read back.
struct Chunk {
    dir: PathBuf,
    record: Value,
    /// run.json as written, for the merged folder.
    record_text: String,
    timestamps: Vec<f64>,
    frames: Vec<FrameRecord>,
    motions: Vec<Motion>,
    ground_truth: Option<Vec<Pose>>,
    device_recoveries: u64,
}

impl Chunk {
    fn read(dir: &Path) -> Result<Chunk> {
        let path = dir.join(RECORD);
        if !path.is_file() {
            return Err(Error::Invalid(format!(
                "{}: no {RECORD}: not the folder of a finished posefm run",
                dir.display()
            )));
        }
        let record_text = crate::io::read_text(&path)?;
        let record: Value = serde_json::from_str(&record_text)
            .map_err(|e| Error::Invalid(format!("{}: {e}", path.display())))?;
        if dir.join("skipped.csv").exists() {
            return Err(Error::Invalid(format!(
                "{}: a run with --skip-bad-frames: merge does not join skipped frames yet",
                dir.display()
            )));
        }
        let frames_path = dir.join("frames.csv");
        let (timestamps, frames) =
            parse_frames_csv(&crate::io::read_text(&frames_path)?, &frames_path)?;
        let samples_path = dir.join("samples.csv");
        let motions = parse_samples_csv(
            &crate::io::read_text(&samples_path)?,
            &samples_path.display().to_string(),
        )?;
        if motions.len() + 1 != frames.len() {
            return Err(Error::Invalid(format!(
                "{}: {} pairs in samples.csv for {} frames in frames.csv",
                dir.display(),
                motions.len(),
                frames.len()
            )));
        }
        let gt_path = dir.join("groundtruth.kitti");
        let ground_truth = match gt_path.is_file() {
            true => Some(trajectory::read(&gt_path, Some(TrajFormat::Kitti))?.poses),
            false => None,
        };
        let metrics = dir.join("metrics.json");
        let device_recoveries = match metrics.is_file() {
            true => serde_json::from_str::<Value>(&crate::io::read_text(&metrics)?)
                .ok()
                .and_then(|m| m["device_recoveries"].as_u64())
                .unwrap_or(0),
            false => 0,
        };
        Ok(Chunk {
            dir: dir.to_path_buf(),
            record,
            record_text,
            timestamps,
            frames,
            motions,
            ground_truth,
            device_recoveries,
        })
    }
}

/// frames.csv back into timestamps and frame records (a bag's message by topic and index,
/// which is all frames.csv and the files computed here hold of it).
fn parse_frames_csv(text: &str, path: &Path) -> Result<(Vec<f64>, Vec<FrameRecord>)> {
    let bad = |line: usize, why: &str| Error::Invalid(format!("{}:{line}: {why}", path.display()));
    let mut lines = text.lines();
    if lines.next() != Some("frame,timestamp,file,topic,message") {
        return Err(bad(1, "not posefm's frames.csv (its header differs)"));
    }
    let (mut stamps, mut frames) = (Vec::new(), Vec::new());
    for (i, line) in lines.enumerate() {
        let f = csv_row(line);
        let [index, stamp, file, topic, message] = &f[..] else {
            return Err(bad(i + 2, "expected 5 fields"));
        };
        let index: usize = index
            .parse()
            .map_err(|_| bad(i + 2, "frame: not a whole number"))?;
        let stamp: f64 = stamp
            .parse()
            .map_err(|_| bad(i + 2, "timestamp: not a number"))?;
        let message = match topic.is_empty() {
            true => None,
            false => Some(BagMessage {
                topic: topic.clone(),
                channel: 0,
                index: message
                    .parse()
                    .map_err(|_| bad(i + 2, "message: not a whole number"))?,
                stamp: (0, 0),
                header: Ok((0, 0)),
            }),
        };
        stamps.push(stamp);
        frames.push(FrameRecord {
            index,
            path: PathBuf::from(file),
            message,
        });
    }
    Ok((stamps, frames))
}

/// The fields of a CSV line, `"..."` quoting (with `""` inside) undone.
fn csv_row(line: &str) -> Vec<String> {
    let (mut fields, mut field, mut quoted) = (Vec::new(), String::new(), false);
    let mut chars = line.chars().peekable();
    while let Some(c) = chars.next() {
        match (c, quoted) {
            ('"', true) if chars.peek() == Some(&'"') => {
                field.push('"');
                chars.next();
            }
            ('"', _) => quoted = !quoted,
            (',', false) => fields.push(std::mem::take(&mut field)),
            (c, _) => field.push(c),
        }
    }
    fields.push(field);
    fields
}

/// Joins the chunk folders, in order, into `out`: the files of the one-process run. Returns the
/// results and the files written.
pub fn merge(out: &Path, dirs: &[PathBuf]) -> Result<(Results, Vec<PathBuf>)> {
    if dirs.is_empty() {
        return Err(Error::Invalid("merge: no chunk folders given".into()));
    }
    let chunks = dirs
        .iter()
        .map(|d| Chunk::read(d))
        .collect::<Result<Vec<_>>>()?;
    let first = &chunks[0];
    for c in &chunks[1..] {
        for key in SAME_IN_EVERY_CHUNK {
            let (a, b) = (&first.record[key], &c.record[key]);
            // The weights file may be a copy elsewhere: its bytes decide.
            let same = match key {
                "weights" => (a["bytes"] == b["bytes"]) && (a["fnv1a64"] == b["fnv1a64"]),
                _ => a == b,
            };
            if !same {
                return Err(Error::Invalid(format!(
                    "{} and {} are not chunks of one run: their {key} differ ({a} and {b})",
                    first.dir.display(),
                    c.dir.display()
                )));
            }
        }
        if c.ground_truth.is_some() != first.ground_truth.is_some() {
            return Err(Error::Invalid(format!(
                "{} and {}: one has ground truth (groundtruth.kitti) and the other not",
                first.dir.display(),
                c.dir.display()
            )));
        }
    }
    let scale = match first.record["scale"].as_str() {
        Some("gt") => PairScale::GroundTruth,
        Some("none") => PairScale::None,
        _ => {
            return Err(Error::Invalid(format!(
                "{}: a run with --scale FILE: merge joins runs with --scale gt or none",
                first.dir.display()
            )))
        }
    };
    let mut timestamps = first.timestamps.clone();
    let mut frames = first.frames.clone();
    let mut motions = first.motions.clone();
    let mut ground_truth = first.ground_truth.clone();
    let mut device_recoveries = first.device_recoveries;
    for (prev, c) in chunks.iter().zip(&chunks[1..]) {
        let (last, next) = (frames.last().expect("a chunk has frames"), &c.frames[0]);
        let shared = (last, timestamps.last()) == (next, c.timestamps.first());
        if !shared {
            let why = match next.index.cmp(&last.index) {
                std::cmp::Ordering::Greater => {
                    "a gap: chunks overlap by one frame (--frames 0:101, then 100:201)"
                }
                std::cmp::Ordering::Less => {
                    "an overlap of more than one frame: chunks share exactly one frame"
                }
                std::cmp::Ordering::Equal => {
                    "the frame they share differs (its timestamp or image)"
                }
            };
            return Err(Error::Invalid(format!(
                "{} ends at frame {} and {} starts at frame {}: {why}",
                prev.dir.display(),
                last.index,
                c.dir.display(),
                next.index
            )));
        }
        if let (Some(gt), Some(more)) = (&mut ground_truth, &c.ground_truth) {
            if gt.last() != more.first() {
                return Err(Error::Invalid(format!(
                    "{} and {}: the ground truth of the frame they share differs",
                    prev.dir.display(),
                    c.dir.display()
                )));
            }
            gt.extend_from_slice(&more[1..]);
        }
        timestamps.extend_from_slice(&c.timestamps[1..]);
        frames.extend_from_slice(&c.frames[1..]);
        motions.extend_from_slice(&c.motions);
        device_recoveries += c.device_recoveries;
    }
    let name = first.record["name"]
        .as_str()
        .unwrap_or("merged")
        .to_string();
    let mut results =
        Results::with_scale(name, timestamps, motions, ground_truth, scale)?.with_frames(frames)?;
    if let Some(m) = results.metrics.as_mut() {
        m.device_recoveries = Some(device_recoveries as usize);
    }
    if let Some(e) = &results.metrics_error {
        return Err(Error::Invalid(format!(
            "{}: no metrics: {e}",
            out.display()
        )));
    }
    crate::io::check_writable_dir(out, "output folder")?;
    let mut files = write_outputs(&results, out, None, None, None)?;
    let record = out.join(RECORD);
    write_atomic(&record, first.record_text.as_bytes())?;
    files.push(record);
    Ok((results, files))
}
