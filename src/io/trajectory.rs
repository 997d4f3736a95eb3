//! Trajectory files in the TUM and KITTI formats, read and written the way evo reads them.
//!
//! - TUM: one pose per line, `timestamp tx ty tz qx qy qz qw` (quaternion last, w last).
//! - KITTI: one pose per line, the 12 values of the 3x4 matrix [R | t], row-major; no timestamps.
//!
//! Lines starting with `#` and blank lines are skipped; any other line that does not parse is an
//! error naming the file and line. Numbers are written with the shortest representation that
//! reads back to the same f64, so a file written here and read back gives bit-identical poses.

use std::path::Path;

use glam::{DMat3, DVec3};

use crate::error::{Error, Result};
use crate::geometry::Pose;

/// The two trajectory file formats.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TrajFormat {
    /// `timestamp tx ty tz qx qy qz qw`.
    Tum,
    /// 12 values of [R | t], row-major.
    Kitti,
}

impl TrajFormat {
    pub fn name(self) -> &'static str {
        match self {
            TrajFormat::Tum => "TUM",
            TrajFormat::Kitti => "KITTI",
        }
    }
}

/// Poses read from a trajectory file; `stamps` is `Some` for TUM files.
#[derive(Clone, Debug, PartialEq)]
pub struct TrajectoryFile {
    pub format: TrajFormat,
    pub stamps: Option<Vec<f64>>,
    pub poses: Vec<Pose>,
}

/// Data lines of a text file: (1-based line number, fields), skipping blanks and `#` comments.
pub(crate) fn data_lines(text: &str) -> impl Iterator<Item = (usize, Vec<&str>)> {
    text.lines().enumerate().filter_map(|(i, line)| {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            None
        } else {
            Some((i + 1, line.split_whitespace().collect()))
        }
    })
}

/// Parses fields as finite f64; the error names `origin:line`.
pub(crate) fn numbers(fields: &[&str], origin: &str, line: usize) -> Result<Vec<f64>> {
    fields
        .iter()
        .map(|f| match f.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            _ => Err(Error::Invalid(format!(
                "{origin}:{line}: '{f}' is not a finite number"
            ))),
        })
        .collect()
}

/// Guesses the format from the first data line: 8 fields = TUM, 12 = KITTI.
pub fn detect_format(text: &str) -> Option<TrajFormat> {
    match data_lines(text).next()?.1.len() {
        8 => Some(TrajFormat::Tum),
        12 => Some(TrajFormat::Kitti),
        _ => None,
    }
}

/// Reads a trajectory file; the format is detected from the first data line when not given.
pub fn read(path: &Path, format: Option<TrajFormat>) -> Result<TrajectoryFile> {
    let text = crate::io::read_text(path)?;
    let origin = path.display().to_string();
    let format = match format {
        Some(f) => f,
        None => detect_format(&text).ok_or_else(|| Error::Invalid(format!("{origin}: cannot tell the format: the first data line has neither 8 values (TUM) nor 12 (KITTI); pass --format")))?,
    };
    parse(&text, format, &origin)
}

pub fn parse(text: &str, format: TrajFormat, origin: &str) -> Result<TrajectoryFile> {
    match format {
        TrajFormat::Tum => parse_tum(text, origin),
        TrajFormat::Kitti => parse_kitti(text, origin),
    }
}

/// Parses a TUM trajectory (`timestamp tx ty tz qx qy qz qw` per line).
pub fn parse_tum(text: &str, origin: &str) -> Result<TrajectoryFile> {
    let (mut stamps, mut poses) = (Vec::new(), Vec::new());
    for (line, fields) in data_lines(text) {
        if fields.len() != 8 {
            return Err(Error::Invalid(format!(
                "{origin}:{line}: expected 8 values (timestamp tx ty tz qx qy qz qw), got {}",
                fields.len()
            )));
        }
        let v = numbers(&fields, origin, line)?;
        let pose = pose_from_tum(&[v[1], v[2], v[3]], &[v[4], v[5], v[6], v[7]])
            .ok_or_else(|| Error::Invalid(format!("{origin}:{line}: the quaternion is zero")))?;
        stamps.push(v[0]);
        poses.push(pose);
    }
    if poses.is_empty() {
        return Err(Error::Invalid(format!("{origin}: no poses")));
    }
    Ok(TrajectoryFile {
        format: TrajFormat::Tum,
        stamps: Some(stamps),
        poses,
    })
}

/// Parses a KITTI pose file (12 values of [R | t] per line, row-major). The rotation is taken
/// as written, like evo does (KITTI files carry about 6 significant digits).
pub fn parse_kitti(text: &str, origin: &str) -> Result<TrajectoryFile> {
    let mut poses = Vec::new();
    for (line, fields) in data_lines(text) {
        if fields.len() != 12 {
            return Err(Error::Invalid(format!(
                "{origin}:{line}: expected 12 values (3x4 matrix, row-major), got {}",
                fields.len()
            )));
        }
        let v = numbers(&fields, origin, line)?;
        poses.push(pose_from_rows(&v));
    }
    if poses.is_empty() {
        return Err(Error::Invalid(format!("{origin}: no poses")));
    }
    Ok(TrajectoryFile {
        format: TrajFormat::Kitti,
        stamps: None,
        poses,
    })
}

/// A pose from 12 row-major values of [R | t].
pub fn pose_from_rows(v: &[f64]) -> Pose {
    let r = DMat3::from_cols(
        DVec3::new(v[0], v[4], v[8]),
        DVec3::new(v[1], v[5], v[9]),
        DVec3::new(v[2], v[6], v[10]),
    );
    Pose {
        r,
        t: DVec3::new(v[3], v[7], v[11]),
    }
}

/// A pose from a position and a quaternion (x, y, z, w), normalised as evo does
/// (transformations.quaternion_matrix). None for a zero quaternion.
pub fn pose_from_tum(t: &[f64; 3], q: &[f64; 4]) -> Option<Pose> {
    Some(Pose {
        r: quat_to_mat(q[3], q[0], q[1], q[2])?,
        t: DVec3::from_array(*t),
    })
}

/// Rotation matrix of the quaternion w + xi + yj + zk (any norm but zero).
pub fn quat_to_mat(w: f64, x: f64, y: f64, z: f64) -> Option<DMat3> {
    let n = w * w + x * x + y * y + z * z;
    if !n.is_finite() || n <= 4.0 * f64::EPSILON {
        return None;
    }
    let s = (2.0 / n).sqrt();
    let (w, x, y, z) = (w * s, x * s, y * s, z * s);
    let rows = [
        [1.0 - y * y - z * z, x * y - z * w, x * z + y * w],
        [x * y + z * w, 1.0 - x * x - z * z, y * z - x * w],
        [x * z - y * w, y * z + x * w, 1.0 - x * x - y * y],
    ];
    Some(DMat3::from_cols(
        DVec3::new(rows[0][0], rows[1][0], rows[2][0]),
        DVec3::new(rows[0][1], rows[1][1], rows[2][1]),
        DVec3::new(rows[0][2], rows[1][2], rows[2][2]),
    ))
}

/// The shortest text that reads back to `v` (exponent notation for very small or large values).
pub fn fmt_f64(v: f64) -> String {
    let a = v.abs();
    if a == 0.0 || (1e-5..1e16).contains(&a) {
        format!("{v}")
    } else {
        format!("{v:e}")
    }
}

/// [`fmt_f64`] for an f32: the shortest text that reads back (as f32) to `v`.
pub fn fmt_f32(v: f32) -> String {
    let a = v.abs();
    if a == 0.0 || (1e-5..1e16).contains(&a) {
        format!("{v}")
    } else {
        format!("{v:e}")
    }
}

/// Appends `vals` as one line of round-trip numbers separated by spaces.
fn push_line(out: &mut String, vals: &[f64]) {
    let line: Vec<String> = vals.iter().map(|v| fmt_f64(*v)).collect();
    out.push_str(&line.join(" "));
    out.push('\n');
}

/// A TUM trajectory: one `timestamp tx ty tz qx qy qz qw` line per pose.
pub fn tum_string(stamps: &[f64], poses: &[Pose]) -> String {
    let mut out = String::new();
    for (s, p) in stamps.iter().zip(poses) {
        let q = p.quaternion();
        let vals = [*s, p.t.x, p.t.y, p.t.z, q.x, q.y, q.z, q.w];
        push_line(&mut out, &vals);
    }
    out
}

/// A KITTI pose file: one line of 12 values (row-major [R | t]) per pose.
pub fn kitti_string(poses: &[Pose]) -> String {
    let mut out = String::new();
    for p in poses {
        let (r, t) = (p.r, p.t);
        let vals = [
            r.x_axis.x, r.y_axis.x, r.z_axis.x, t.x, r.x_axis.y, r.y_axis.y, r.z_axis.y, t.y,
            r.x_axis.z, r.y_axis.z, r.z_axis.z, t.z,
        ];
        push_line(&mut out, &vals);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tum_and_kitti_round_trip_exactly() {
        let mut poses = Vec::new();
        let mut traj = crate::Trajectory::new();
        for i in 0..5 {
            traj.push(&[0.3 * i as f64, 0.01, -0.02, 0.01 * i as f64, -0.02, 0.03]);
        }
        poses.extend(traj.camera());
        let stamps: Vec<f64> = (0..poses.len())
            .map(|i| 1305031102.175304 + 0.033 * i as f64)
            .collect();
        let k = parse_kitti(&kitti_string(&poses), "k").unwrap();
        assert_eq!(k.poses, poses);
        let t = parse_tum(&tum_string(&stamps, &poses), "t").unwrap();
        assert_eq!(t.stamps.as_deref(), Some(&stamps[..]));
        for (a, b) in t.poses.iter().zip(&poses) {
            assert_eq!(a.t, b.t);
            assert!((a.r - b.r).to_cols_array().iter().all(|v| v.abs() < 1e-15));
        }
        assert_eq!(fmt_f64(1e-20).parse::<f64>().unwrap(), 1e-20);
        assert_eq!(fmt_f64(0.1), "0.1");
    }

    /// Every number written is the shortest text that reads back to the same value of its own
    /// type: f64 for poses and statistics, f32 for samples (0.1f32 is "0.1", not the
    /// "0.10000000149011612" of its f64 value).
    #[test]
    fn numbers_round_trip_in_their_own_type() {
        let mut bits = 0x9E37_79B9_7F4A_7C15u64;
        for _ in 0..100_000 {
            bits ^= bits << 13;
            bits ^= bits >> 7;
            bits ^= bits << 17;
            let (x, y) = (f64::from_bits(bits), f32::from_bits(bits as u32));
            if x.is_finite() {
                assert_eq!(fmt_f64(x).parse::<f64>().unwrap().to_bits(), x.to_bits());
            }
            if y.is_finite() {
                let text = fmt_f32(y);
                assert_eq!(
                    text.parse::<f32>().unwrap().to_bits(),
                    y.to_bits(),
                    "{text}"
                );
                // At most 9 significant digits: an f32 never needs more.
                let digits = text
                    .split('e')
                    .next()
                    .unwrap()
                    .trim_start_matches(['-', '0', '.'])
                    .trim_end_matches(['0', '.'])
                    .chars()
                    .filter(char::is_ascii_digit)
                    .count();
                assert!(digits <= 9, "{text}");
            }
        }
        assert_eq!(fmt_f32(0.1), "0.1");
        assert_eq!(fmt_f32(-0.013), "-0.013");
        assert_eq!(fmt_f32(1e-7), "1e-7");
        assert_eq!(fmt_f64(0.1f32 as f64), "0.10000000149011612");
    }

    #[test]
    fn errors_name_file_and_line() {
        let e = parse_tum("# c\n0 0 0 0 0 0 0 1\n1 0 0 0 0 0 1\n", "a.txt")
            .unwrap_err()
            .to_string();
        assert!(e.contains("a.txt:3") && e.contains("8 values"), "{e}");
        let e = parse_tum("0 0 0 0 0 0 0 0\n", "a.txt")
            .unwrap_err()
            .to_string();
        assert!(e.contains("a.txt:1") && e.contains("zero"), "{e}");
        let e = parse_kitti("1 0 0 0 0 1 0 0 0 0 1 x\n", "k.txt")
            .unwrap_err()
            .to_string();
        assert!(e.contains("k.txt:1") && e.contains("'x'"), "{e}");
        assert!(parse_kitti("\n# nothing\n", "k.txt").is_err());
        assert_eq!(
            detect_format("# x\n1 2 3 4 5 6 7 8\n"),
            Some(TrajFormat::Tum)
        );
        assert_eq!(
            detect_format("1 0 0 0 0 1 0 0 0 0 1 0"),
            Some(TrajFormat::Kitti)
        );
    }
}
