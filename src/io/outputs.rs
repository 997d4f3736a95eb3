//! posefm's own output files, written and read back in one place: the per-pair files
//! motions.csv, samples.csv and covariances.csv (which `posefm eval --run` and the recomputation
//! of a run's outputs read), and the per-frame frames.csv and trajectory_cov.csv. Numbers are
//! written as the shortest text that reads back exactly.

use std::path::PathBuf;

use crate::error::{Error, Result};
use crate::geometry::matrix::{upper_triangle, Mat6};
use crate::geometry::{Frame, Motion, AXES};
use crate::io::sequence::{BagMessage, Sequence};
use crate::io::trajectory::{fmt_f32, fmt_f64, numbers};

/// A CSV field, quoted when it holds a comma, quote or line break.
pub fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// motions.csv's columns before the frame indices (the whole header of earlier runs).
const MOTIONS_HEADER: &str =
    "pair,t0,t1,tx,ty,tz,rx,ry,rz,std_tx,std_ty,std_tz,std_rx,std_ry,std_rz";
/// The last columns of motions.csv and samples.csv: the pair's frames, by index in frames.csv.
const FRAME_COLUMNS: &str = "frame0,frame1";

/// Column names `c_A_B` of the entries (row A, column B) that `pairs` lists.
pub fn column_names(pairs: impl Iterator<Item = (usize, usize)>) -> Vec<String> {
    pairs
        .map(|(i, j)| format!("c_{}_{}", AXES[i], AXES[j]))
        .collect()
}

/// A frame of the trajectory: a row of frames.csv.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameRecord {
    /// Index in the whole sequence (as in skipped.csv and `--frames`).
    pub index: usize,
    /// The image file, or the bag; empty where unknown (results recomputed from samples.csv).
    pub path: PathBuf,
    /// In a bag: the message of the image.
    pub message: Option<BagMessage>,
}

impl FrameRecord {
    /// One per frame of `seq`, indexed in the whole sequence.
    pub fn of_sequence(seq: &Sequence) -> Vec<Self> {
        (seq.frames.iter())
            .map(|frame| FrameRecord {
                index: frame.index,
                path: frame.path.clone(),
                message: frame.message.clone(),
            })
            .collect()
    }
}

/// `frame0,frame1` of pair `i`: its frames' indices (frames.csv).
fn pair_frames(frames: &[FrameRecord], i: usize) -> String {
    format!("{},{}", frames[i].index, frames[i + 1].index)
}

/// `motions.csv`: per pair (the frames `timestamps` and `frames` list, one more than the
/// motions), the mean and std of the samples (NED, before scale alignment) and the indices of
/// its frames.
pub fn motions_csv(timestamps: &[f64], frames: &[FrameRecord], motions: &[Motion]) -> String {
    let mut s = format!("{MOTIONS_HEADER},{FRAME_COLUMNS}\n");
    for (i, m) in motions.iter().enumerate() {
        let vals: Vec<String> = [timestamps[i], timestamps[i + 1]]
            .iter()
            .chain(&m.mean)
            .chain(&m.std)
            .map(|v| fmt_f64(*v))
            .collect();
        s.push_str(&format!(
            "{i},{},{}\n",
            vals.join(","),
            pair_frames(frames, i)
        ));
    }
    s
}

/// `samples.csv`: every sample of every pair (NED, pose_std applied, before scale alignment),
/// as f32, the samples' precision
/// ([`motion_from_normalised`](crate::model::sampler::motion_from_normalised)), with the
/// indices of the pair's frames.
pub fn samples_csv(frames: &[FrameRecord], motions: &[Motion]) -> String {
    let mut s = format!("pair,sample,tx,ty,tz,rx,ry,rz,{FRAME_COLUMNS}\n");
    for (i, m) in motions.iter().enumerate() {
        let frames = pair_frames(frames, i);
        for (j, x) in m.samples.iter().enumerate() {
            let vals: Vec<String> = x.iter().map(|v| fmt_f32(*v as f32)).collect();
            s.push_str(&format!("{i},{j},{},{frames}\n", vals.join(",")));
        }
    }
    s
}

/// `frames.csv`: per frame of the trajectory (row i is pose i of trajectory.tum), its index in
/// the sequence, timestamp, and image: the file, or the bag with topic and message index.
pub fn frames_csv(timestamps: &[f64], frames: &[FrameRecord]) -> String {
    let mut s = String::from("frame,timestamp,file,topic,message\n");
    for (f, t) in frames.iter().zip(timestamps) {
        let (topic, message) = match &f.message {
            Some(m) => (csv_field(&m.topic), m.index.to_string()),
            None => (String::new(), String::new()),
        };
        s.push_str(&format!(
            "{},{},{},{topic},{message}\n",
            f.index,
            fmt_f64(*t),
            csv_field(&f.path.display().to_string())
        ));
    }
    s
}

/// `covariances.csv`: per pair, the 6x6 covariance of its samples (pose_std applied, ddof 0,
/// before scale alignment: the diagonal is the square of motions.csv's std) in the camera
/// frame, row-major over (tx, ty, tz, rx, ry, rz) as a ROS twist covariance.
pub fn covariances_csv(timestamps: &[f64], motions: &[Motion]) -> String {
    let all = (0..6).flat_map(|i| (0..6).map(move |j| (i, j)));
    let mut s = format!("pair,t0,t1,{}\n", column_names(all).join(","));
    for (i, m) in motions.iter().enumerate() {
        let c = m.covariance(Frame::Camera);
        s.push_str(&csv_row(
            &i.to_string(),
            &[timestamps[i], timestamps[i + 1]],
            c.iter().flatten(),
        ));
    }
    s
}

/// `trajectory_cov.csv`: per frame (by its index in frames.csv), the 21 entries on and above
/// the diagonal of the pose's covariance, row by row.
pub fn trajectory_cov_csv(
    timestamps: &[f64],
    frames: &[FrameRecord],
    covariances: &[Mat6],
) -> String {
    let upper = (0..6).flat_map(|i| (i..6).map(move |j| (i, j)));
    let mut s = format!("frame,t,{}\n", column_names(upper).join(","));
    for (i, c) in covariances.iter().enumerate() {
        s.push_str(&csv_row(
            &frames[i].index.to_string(),
            &[timestamps[i]],
            upper_triangle(c).iter(),
        ));
    }
    s
}

/// Parses `samples.csv` back into motions (one per pair), e.g. to recompute the outputs: the
/// samples are read as the f32 values they were written from, so the motions are the run's;
/// the frame columns are optional (earlier runs wrote none).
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
        if f.len() != 8 && f.len() != 10 {
            return Err(bad());
        }
        let pair: usize = f[0].parse().map_err(|_| bad())?;
        let v: Vec<f64> = f[2..]
            .iter()
            .map(|s| s.parse::<f32>().map(f64::from))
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

/// A CSV row: `lead`, then `stamps` and `values` as round-trip numbers.
fn csv_row<'a>(lead: &str, stamps: &'a [f64], values: impl Iterator<Item = &'a f64>) -> String {
    let fields: Vec<String> = std::iter::once(lead.to_string())
        .chain(stamps.iter().chain(values).map(|v| fmt_f64(*v)))
        .collect();
    fields.join(",") + "\n"
}

/// One row of motions.csv or covariances.csv: the stamps of the pair's frames and its values.
#[derive(Clone, Debug, PartialEq)]
pub struct PairRow<T> {
    pub t0: f64,
    pub t1: f64,
    pub value: T,
}

/// A data row of a per-pair CSV file, with its line number.
struct NumberedRow {
    line: usize,
    t0: f64,
    t1: f64,
    values: Vec<f64>,
}

/// The rows of a run's per-pair CSV file (header `header`, `width` values after pair,t0,t1),
/// pairs numbered from 0, each starting at the frame where the one before ended.
fn parse_pair_rows(
    text: &str,
    origin: &str,
    header: &str,
    width: usize,
) -> Result<Vec<NumberedRow>> {
    let mut lines = text.lines().enumerate();
    if lines.next().map(|(_, l)| l.trim()) != Some(header) {
        return Err(Error::Invalid(format!(
            "{origin}:1: expected the header {header}"
        )));
    }
    let mut rows: Vec<NumberedRow> = Vec::new();
    for (i, line) in lines {
        let n = i + 1;
        if line.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        if f.len() != width + 3 {
            return Err(Error::Invalid(format!(
                "{origin}:{n}: expected {} values (pair,t0,t1 and {width} more), got {}",
                width + 3,
                f.len()
            )));
        }
        if f[0].parse::<usize>().ok() != Some(rows.len()) {
            return Err(Error::Invalid(format!(
                "{origin}:{n}: pair '{}' where pair {} was expected (pairs in order from 0)",
                f[0],
                rows.len()
            )));
        }
        let v = numbers(&f[1..], origin, n)?;
        if let Some(prev) = rows.last().map(|r| r.t1) {
            if v[0] != prev {
                return Err(Error::Invalid(format!("{origin}:{n}: t0 = {} is not the t1 of the pair before ({prev}): each pair starts at the frame where the one before ended, as a run writes them", v[0])));
            }
        }
        rows.push(NumberedRow {
            line: n,
            t0: v[0],
            t1: v[1],
            values: v[2..].to_vec(),
        });
    }
    if rows.is_empty() {
        return Err(Error::Invalid(format!("{origin}: no pairs")));
    }
    Ok(rows)
}

/// Parses `motions.csv`: per pair its stamps and mean (t, r) in the NED frame (the std and
/// frame indices are checked to be numbers, not returned: covariances.csv holds the spread).
/// Files of earlier runs, without the frame columns, are read too.
pub fn parse_motions_csv(text: &str, origin: &str) -> Result<Vec<PairRow<[f64; 6]>>> {
    let with_frames = format!("{MOTIONS_HEADER},{FRAME_COLUMNS}");
    let (header, width) = match text.lines().next().map(str::trim) {
        Some(h) if h == MOTIONS_HEADER => (MOTIONS_HEADER, 12),
        _ => (with_frames.as_str(), 14),
    };
    Ok(parse_pair_rows(text, origin, header, width)?
        .into_iter()
        .map(|r| PairRow {
            t0: r.t0,
            t1: r.t1,
            value: std::array::from_fn(|k| r.values[k]),
        })
        .collect())
}

/// Parses `covariances.csv`: per pair its stamps and covariance (camera frame). A covariance
/// must have no negative variance and be symmetric to 1e-9 of its largest variance (it is
/// then made exactly symmetric).
pub fn parse_covariances_csv(text: &str, origin: &str) -> Result<Vec<PairRow<Mat6>>> {
    let all = (0..6).flat_map(|i| (0..6).map(move |j| (i, j)));
    let header = format!("pair,t0,t1,{}", column_names(all).join(","));
    let mut out = Vec::new();
    for row in parse_pair_rows(text, origin, &header, 36)? {
        let (n, v) = (row.line, &row.values);
        let c: Mat6 = std::array::from_fn(|i| std::array::from_fn(|j| v[6 * i + j]));
        let largest = (0..6).map(|k| c[k][k]).fold(0.0, f64::max);
        for i in 0..6 {
            if c[i][i] < 0.0 {
                return Err(Error::Invalid(format!(
                    "{origin}:{n}: c_{a}_{a} = {}: a variance cannot be negative",
                    c[i][i],
                    a = AXES[i]
                )));
            }
            for j in i + 1..6 {
                if (c[i][j] - c[j][i]).abs() > 1e-9 * largest {
                    return Err(Error::Invalid(format!(
                        "{origin}:{n}: c_{a}_{b} = {} but c_{b}_{a} = {}: a covariance is symmetric",
                        c[i][j],
                        c[j][i],
                        a = AXES[i],
                        b = AXES[j]
                    )));
                }
            }
        }
        out.push(PairRow {
            t0: row.t0,
            t1: row.t1,
            value: std::array::from_fn(|i| std::array::from_fn(|j| (c[i][j] + c[j][i]) / 2.0)),
        });
    }
    Ok(out)
}
