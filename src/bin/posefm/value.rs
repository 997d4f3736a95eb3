//! The value parsers of the flags whose type alone does not say what is well formed. Each
//! error says the form expected; clap puts the flag before it ("invalid value 'x' for
//! '--flag <FORM>': ...").

use std::path::PathBuf;

use posefm::io::calib;
use posefm::run::ScaleChoice;
use posefm::SamplerConfig;

use crate::run::IntrinsicsArg;

pub fn whole_number(s: &str) -> Result<usize, String> {
    s.parse()
        .map_err(|_| "expected a whole number (0, 1, 2, ...)".to_string())
}

/// `kernels --matrix`: the square f16 cooperative-matrix shape a device would have, and its
/// subgroup size (`16x16x16@64`: RDNA3's matrices in wave64); the side and the lanes.
pub fn matrix_device(s: &str) -> Result<(u32, u32), String> {
    let form = "expected 8x8x8@LANES or 16x16x16@LANES (a square f16 shape WGSL has, and the subgroup size)";
    let (shape, lanes) = s.split_once('@').ok_or(form)?;
    let sides: Vec<&str> = shape.split('x').collect();
    let lanes: u32 = lanes.parse().map_err(|_| form)?;
    match (&sides[..], lanes) {
        ([m, n, k], 1..=128) if m == n && n == k && (*m == "8" || *m == "16") => {
            Ok((m.parse().unwrap(), lanes))
        }
        _ => Err(form.into()),
    }
}

/// `run --stride`: every Nth frame, N at least 1.
pub fn stride(s: &str) -> Result<usize, String> {
    match whole_number(s) {
        Ok(0) | Err(_) => {
            Err("expected a whole number of source frames per kept frame, at least 1".into())
        }
        Ok(n) => Ok(n),
    }
}

/// Timed frames of `bench`: at least one, or there is nothing to report.
pub fn frame_count(s: &str) -> Result<usize, String> {
    match whole_number(s)? {
        0 => Err("expected a whole number of frames, at least 1".into()),
        n => Ok(n),
    }
}

/// m, in the range the sampler takes ([`SamplerConfig::validate`] says it).
pub fn samples(s: &str) -> Result<usize, String> {
    sampler_field(s, "samples per pair", |c, m| c.samples = m)
}

/// num_t, in the range the sampler takes.
pub fn steps(s: &str) -> Result<usize, String> {
    sampler_field(s, "points of the time grid", |c, n| c.num_t = n)
}

/// A whole number of `what`, set into the default sampler by `set` and checked by its
/// `validate`, which says the range.
fn sampler_field(s: &str, what: &str, set: fn(&mut SamplerConfig, usize)) -> Result<usize, String> {
    let expected = format!("expected a whole number of {what}");
    let n = s.parse().map_err(|_| expected.clone())?;
    let mut sampler = SamplerConfig::default();
    set(&mut sampler, n);
    sampler.validate().map_err(|e| format!("{expected}; {e}"))?;
    Ok(n)
}

pub fn seed(s: &str) -> Result<u64, String> {
    s.parse()
        .map_err(|_| format!("expected a whole number from 0 to {}", u64::MAX))
}

/// A time that must pass: seconds above 0 (and below a day, so that a Duration holds it).
pub fn positive_seconds(s: &str) -> Result<f64, String> {
    s.parse::<f64>()
        .ok()
        .filter(|t| *t > 0.0 && *t <= 86_400.0)
        .ok_or_else(|| "expected a number of seconds above 0 (at most 86400)".to_string())
}

pub fn seconds(s: &str) -> Result<f64, String> {
    s.parse::<f64>()
        .ok()
        .filter(|v| *v >= 0.0 && v.is_finite())
        .ok_or_else(|| "expected a non-negative number of seconds".to_string())
}

pub fn field_of_view(s: &str) -> Result<f64, String> {
    s.parse::<f64>()
        .ok()
        .filter(|v| *v > 0.0 && *v < 180.0)
        .ok_or_else(|| "expected degrees strictly between 0 and 180".to_string())
}

/// `START:END`, `START:` or `:END`: a range that holds a frame (END exclusive).
pub fn frame_range(s: &str) -> Result<(usize, Option<usize>), String> {
    const FORM: &str = "expected START:END, START: or :END (frame indices from 0, END excluded)";
    let index = |t: &str| match t.trim() {
        "" => Ok(None),
        t => t.parse::<usize>().map(Some).map_err(|_| FORM.to_string()),
    };
    let (a, b) = s.split_once(':').ok_or_else(|| FORM.to_string())?;
    let (start, end) = (index(a)?.unwrap_or(0), index(b)?);
    match end {
        Some(end) if end <= start => Err(format!(
            "{FORM}; {start}:{end} holds no frame: END must be greater than START"
        )),
        _ => Ok((start, end)),
    }
}

/// `gt`, `none`, or a file of norms or speeds (whether it exists is the run's to say).
pub fn scale(s: &str) -> Result<ScaleChoice, String> {
    match s {
        "gt" => Ok(ScaleChoice::GroundTruth),
        "none" => Ok(ScaleChoice::None),
        "" => Err("expected gt, none or a FILE of per-pair norms or timestamped speeds".into()),
        file => Ok(ScaleChoice::File(PathBuf::from(file))),
    }
}

/// A camera key of a Kalibr camchain.
pub fn camera(s: &str) -> Result<String, String> {
    let digits = s.strip_prefix("cam").unwrap_or("");
    match !digits.is_empty() && digits.bytes().all(|b| b.is_ascii_digit()) {
        true => Ok(s.to_string()),
        false => Err("expected camN, a camera of a Kalibr camchain (cam0, cam1, ...)".into()),
    }
}

pub fn mcap_file(s: &str) -> Result<PathBuf, String> {
    match s.ends_with(".mcap") && s.len() > ".mcap".len() {
        true => Ok(PathBuf::from(s)),
        false => Err("expected FILE.mcap, a file name ending in .mcap".into()),
    }
}

/// fx,fy,cx,cy[,k1,k2,p1,p2[,k3]] or a published camera's name.
pub fn intrinsics(s: &str) -> Result<IntrinsicsArg, String> {
    const FORM: &str = "expected fx,fy,cx,cy[,k1,k2,p1,p2[,k3]] (separated by commas) or published-kitti, published-tum or published-tartanair";
    let words: Vec<&str> = s.split_whitespace().collect();
    if !s.contains(',') && words.len() > 1 {
        // The one-line calibration file separates its values by spaces; this flag does not.
        return Err(format!("{FORM}; commas, not spaces: {}", words.join(",")));
    }
    let intrinsics = calib::parse_intrinsics_arg(s).map_err(|e| {
        let e = e.to_string();
        let detail = e
            .strip_prefix(&format!("--intrinsics '{s}': "))
            .unwrap_or(&e);
        match detail.starts_with("expected") {
            // The form itself was wrong: a name that is none of the published ones, or
            // another count of values.
            true if s.contains(',') => format!("{FORM}; {} values given", s.split(',').count()),
            true => FORM.to_string(),
            false => format!("{FORM}; {detail}"),
        }
    })?;
    Ok(IntrinsicsArg {
        given: s.to_string(),
        intrinsics,
    })
}
