//! `--scale FILE`: the metric scale of a monocular run from outside (wheel odometry, GPS, a
//! speed topic, as TartanVO's ROS node takes one). Two forms, told apart by the number of
//! values on the first data line (`#` comments and blank lines are skipped; spaces, tabs or
//! commas separate values):
//!
//! - one value per line: the translation norm in metres of each pair of consecutive frames of
//!   the whole sequence (frames - 1 lines), as KITTI's poses file has one pose per frame;
//! - `timestamp speed` per line (seconds, metres per second), increasing in time, at any rate:
//!   a pair's norm is the integral of the linearly interpolated speed between the timestamps
//!   of its two frames (the frames need timestamps: a dataset's, not an image folder's).
//!
//! Both become the distance travelled at each frame; a pair's norm is the difference between
//! its frames', so a pair across a skipped frame gets the distance of both.

use crate::error::{Error, Result};
use crate::io::sequence::Sequence;
use crate::io::trajectory::{data_lines, numbers};

/// The distance travelled at each frame of `seq.frames`, from the first frame of the whole
/// sequence (norms) or of the speeds (speeds), in metres.
pub fn odometer(text: &str, origin: &str, seq: &Sequence) -> Result<Vec<f64>> {
    let text = text.replace(',', " ");
    let mut rows = Vec::new();
    for (line, fields) in data_lines(&text) {
        rows.push((line, numbers(&fields, origin, line)?));
    }
    let Some((_, first)) = rows.first() else {
        return Err(Error::Invalid(format!(
            "{origin}: no values (one translation norm per pair, or `timestamp speed` per line)"
        )));
    };
    let columns = first.len();
    if columns != 1 && columns != 2 {
        return Err(Error::Invalid(format!("{origin}:{}: {columns} values: a scale file has one (a pair's translation norm) or two (timestamp speed) per line", rows[0].0)));
    }
    for (line, v) in &rows {
        if v.len() != columns {
            return Err(Error::Invalid(format!(
                "{origin}:{line}: {} values where the first line has {columns}",
                v.len()
            )));
        }
        if v[columns - 1] < 0.0 {
            let what = if columns == 1 { "norm" } else { "speed" };
            return Err(Error::Invalid(format!(
                "{origin}:{line}: {what} {} is negative",
                v[columns - 1]
            )));
        }
    }
    match columns {
        1 => from_norms(&rows, origin, seq),
        _ => from_speeds(&rows, origin, seq),
    }
}

fn from_norms(rows: &[(usize, Vec<f64>)], origin: &str, seq: &Sequence) -> Result<Vec<f64>> {
    let pairs = seq.total.saturating_sub(1);
    if rows.len() != pairs {
        return Err(Error::Invalid(format!(
            "{origin}: {} translation norms for a sequence of {} frames: one per pair ({pairs}) expected",
            rows.len(),
            seq.total
        )));
    }
    let mut travelled = vec![0.0; seq.total];
    for (k, (_, v)) in rows.iter().enumerate() {
        travelled[k + 1] = travelled[k] + v[0];
    }
    Ok(seq.frames.iter().map(|f| travelled[f.index]).collect())
}

fn from_speeds(rows: &[(usize, Vec<f64>)], origin: &str, seq: &Sequence) -> Result<Vec<f64>> {
    let samples: Vec<(f64, f64)> = rows.iter().map(|(_, v)| (v[0], v[1])).collect();
    for (w, r) in samples.windows(2).zip(&rows[1..]) {
        if w[1].0 <= w[0].0 {
            return Err(Error::Invalid(format!(
                "{origin}:{}: timestamp {} is not after the one before ({}): speeds in time order",
                r.0, w[1].0, w[0].0
            )));
        }
    }
    if samples.len() < 2 {
        return Err(Error::Invalid(format!(
            "{origin}: one `timestamp speed` line: at least two are needed to integrate the speed between frames"
        )));
    }
    let (t0, t1) = (samples[0].0, samples[samples.len() - 1].0);
    // The distance at each sample (trapezoids), then the integral of the speed from t0 to t,
    // the speed linear between samples.
    let mut at_sample = vec![0.0; samples.len()];
    for k in 1..samples.len() {
        let ((ta, va), (tb, vb)) = (samples[k - 1], samples[k]);
        at_sample[k] = at_sample[k - 1] + (tb - ta) * (va + vb) / 2.0;
    }
    let distance = |t: f64| {
        let k = samples
            .partition_point(|s| s.0 <= t)
            .clamp(1, samples.len() - 1);
        let ((ta, va), (tb, vb)) = (samples[k - 1], samples[k]);
        let v = va + (vb - va) * (t - ta) / (tb - ta);
        at_sample[k - 1] + (t - ta) * (va + v) / 2.0
    };
    seq.frames
        .iter()
        .map(|frame| {
            let Some(t) = frame.timestamp else {
                return Err(Error::Invalid(format!("{origin}: speeds need the frames' timestamps, and {} has none (an image folder): give one translation norm per pair instead", seq.name)));
            };
            if t < t0 || t > t1 {
                return Err(Error::Invalid(format!(
                    "{origin}: the speeds cover {t0} to {t1} s, frame {} is at {t} s",
                    frame.index
                )));
            }
            Ok(distance(t))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::sequence::Frame;
    use crate::Intrinsics;

    fn seq(stamps: &[Option<f64>], first: usize, total: usize) -> Sequence {
        Sequence {
            name: "s".into(),
            frames: stamps
                .iter()
                .enumerate()
                .map(|(k, t)| Frame {
                    index: first + k,
                    path: "f.png".into(),
                    timestamp: *t,
                    message: None,
                    video: None,
                })
                .collect(),
            first,
            total,
            intrinsics: Intrinsics::new(1.0, 1.0, 0.0, 0.0).unwrap(),
            calibrated_size: None,
            gt: None,
            notes: Vec::new(),
        }
    }

    #[test]
    fn norms_and_speeds() {
        // Frames 1..4 of 5: distances from frame 0 of the whole sequence.
        let s = seq(&[None; 3], 1, 5);
        let d = odometer("# norms\n0.5\n1.0\n1.5\n2.0\n", "n.txt", &s).unwrap();
        assert_eq!(d, [0.5, 1.5, 3.0]);
        let e = odometer("0.5\n1.0\n", "n.txt", &s).unwrap_err().to_string();
        assert_eq!(
            e,
            "n.txt: 2 translation norms for a sequence of 5 frames: one per pair (4) expected"
        );
        // Speed 2 m/s rising to 4 m/s over 0..2 s: frames at 0.5 s and 1.5 s are 1 m + 0.25 m
        // and 3 m + 0.75 m from the start (the integral of 2 + t).
        let s = seq(&[Some(0.5), Some(1.5)], 0, 2);
        let d = odometer("0 2\n1 3\n2 4\n", "v.txt", &s).unwrap();
        assert_eq!(d, [1.125, 1.5 * 2.0 + 1.5 * 1.5 / 2.0]);
        let e = odometer("0 2\n1 3\n", "v.txt", &s).unwrap_err().to_string();
        assert_eq!(e, "v.txt: the speeds cover 0 to 1 s, frame 1 is at 1.5 s");
        let e = odometer("0 2\n1\n", "v.txt", &s).unwrap_err().to_string();
        assert_eq!(e, "v.txt:2: 1 values where the first line has 2");
        let e = odometer("0 2\n1 3\n", "v.txt", &seq(&[None; 2], 0, 2))
            .unwrap_err()
            .to_string();
        assert!(e.contains("need the frames' timestamps"), "{e}");
        let e = odometer("0.5 2\n", "v.txt", &s).unwrap_err().to_string();
        assert!(e.contains("at least two are needed"), "{e}");
    }
}
