//! `posefm.eval`: ATE, RPE and their statistics, as evo reports them.

use std::path::PathBuf;

use glam::{DMat3, DVec3};
use numpy::ndarray::{Array1, Array2};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyUntypedArray};
use pyo3::prelude::*;

use posefm::eval::{self, Align};
use posefm::io::trajectory::{self, TrajFormat, TrajectoryFile};
use posefm::Pose;

use crate::convert::{float_array, shape_str, type_name};
use crate::engine::Odometry;
use crate::{bad, to_py};

/// Error statistics, as evo reports them.
#[pyclass(frozen, module = "posefm.eval")]
pub(crate) struct Stats {
    stats: eval::Stats,
    errors: Vec<f64>,
}

/// The `#[pymethods]` of `Stats`: a getter per statistic of `eval::Stats` (each field named once,
/// with its doc), `errors`, and the repr listing the statistics.
macro_rules! stats_methods {
    ($($(#[doc = $doc:expr])* $field:ident),+) => {
        #[pymethods]
        impl Stats {
            $(
                $(#[doc = $doc])*
                #[getter]
                fn $field(&self) -> f64 {
                    self.stats.$field
                }
            )+
            /// Every error (per pose for ATE, per pair for RPE).
            #[getter]
            fn errors<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
                Array1::from_vec(self.errors.clone()).into_pyarray(py)
            }
            fn __repr__(&self) -> String {
                let s = &self.stats;
                let fields = [$(format!(concat!(stringify!($field), "={}"), s.$field)),+];
                format!("Stats({})", fields.join(", "))
            }
        }
    };
}

stats_methods!(
    rmse,
    mean,
    median,
    max,
    min,
    /// Population standard deviation.
    std
);

impl Stats {
    fn new(stats: eval::Stats, errors: &[f64]) -> Stats {
        Stats {
            stats,
            errors: errors.to_vec(),
        }
    }
}

/// Everything `posefm eval` reports.
#[pyclass(frozen, module = "posefm.eval")]
pub(crate) struct Metrics(eval::Metrics);

#[pymethods]
impl Metrics {
    /// Absolute trajectory error (metres) after alignment.
    #[getter]
    fn ate(&self) -> Stats {
        Stats::new(self.0.ate, &self.0.ate_errors)
    }
    /// Relative pose error, delta 1 frame: translation (metres).
    #[getter]
    fn rpe_trans(&self) -> Stats {
        Stats::new(self.0.rpe_trans, &self.0.rpe_trans_errors)
    }
    /// Relative pose error, delta 1 frame: rotation (degrees).
    #[getter]
    fn rpe_rot_deg(&self) -> Stats {
        Stats::new(self.0.rpe_rot_deg, &self.0.rpe_rot_errors_deg)
    }
    /// Scale of the alignment (1 unless sim3).
    #[getter]
    fn scale(&self) -> f64 {
        self.0.alignment.c
    }
    /// The alignment x -> c R x + t applied to the estimate, as a 4x4 matrix [[c R, t], [0, 1]].
    #[getter]
    fn alignment<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let a = &self.0.alignment;
        Array2::from_shape_fn((4, 4), |(r, c)| match (r, c) {
            (3, 3) => 1.0,
            (3, _) => 0.0,
            (_, 3) => a.t[r],
            _ => a.c * a.r.col(c)[r],
        })
        .into_pyarray(py)
    }
    /// Number of associated poses.
    #[getter]
    fn poses(&self) -> usize {
        self.0.poses
    }
    /// The JSON `posefm eval --json` prints (without the newline).
    fn json(&self) -> String {
        self.0.json(false)
    }
    fn __repr__(&self) -> String {
        format!(
            "Metrics(poses={}, ate_rmse={}, rpe_trans_rmse={}, rpe_rot_rmse_deg={}, scale={})",
            self.0.poses,
            self.0.ate.rmse,
            self.0.rpe_trans.rmse,
            self.0.rpe_rot_deg.rmse,
            self.0.alignment.c
        )
    }
}

const TRAJ_KINDS: &str = "an (n, 4, 4) or (n, 3, 4) array of camera poses, an Odometry stream or a trajectory file (TUM or KITTI)";

/// A trajectory argument and the name errors give it: a file read as `posefm eval` reads it,
/// an Odometry stream, or poses (one per frame, like a KITTI file, unless `stamps` gives
/// their times). A stream is timed by the stamps its frames were pushed with; without them,
/// by the frames' indices where `timed_reference` (as `posefm eval --run` takes
/// trajectory.tum against a TUM reference, trajectory.kitti against a KITTI one).
pub(crate) fn trajectory_arg(
    obj: &Bound<'_, PyAny>,
    name: &str,
    format: Option<TrajFormat>,
    stamps: Option<Vec<f64>>,
    timed_reference: bool,
) -> PyResult<(TrajectoryFile, String)> {
    if let Ok(stream) = obj.cast::<Odometry>() {
        if stamps.is_some() {
            return Err(bad(format!(
                "{name}: an Odometry stream has its own stamps; stamps= is for an array of poses"
            )));
        }
        let (poses, times, pushed) = stream.get().with_stream(obj.py(), |s| {
            let pushed = s.stamps.first().is_some_and(Option::is_some);
            (s.poses(), s.stamps(), pushed)
        })?;
        let timed = pushed || timed_reference;
        let file = TrajectoryFile {
            format: if timed {
                TrajFormat::Tum
            } else {
                TrajFormat::Kitti
            },
            stamps: timed.then_some(times),
            poses,
        };
        return Ok((file, format!("the {name} stream")));
    }
    let Ok(arr) = obj.cast::<PyUntypedArray>() else {
        if stamps.is_some() {
            return Err(bad(format!(
                "{name}: a file has its own timestamps (or none); stamps= is for an array of poses"
            )));
        }
        let path = obj.extract::<PathBuf>().map_err(|_| {
            bad(format!(
                "{name}: expected {TRAJ_KINDS}, got {}",
                type_name(obj)
            ))
        })?;
        let file = trajectory::read(&path, format).map_err(to_py)?;
        return Ok((file, path.display().to_string()));
    };
    let (shape, v) = float_array(arr, name)?;
    let rows = match shape[..] {
        [n, 4, 4] if n > 0 => 4,
        [n, 3, 4] if n > 0 => 3,
        _ => {
            return Err(bad(format!(
                "{name}: an array of shape {}; expected {TRAJ_KINDS}",
                shape_str(&shape)
            )))
        }
    };
    let poses = v
        .chunks_exact(rows * 4)
        .enumerate()
        .map(|(i, m)| {
            if m.iter().any(|x| !x.is_finite()) {
                return Err(bad(format!("{name}[{i}]: not every value is finite")));
            }
            if rows == 4 && m[12..] != [0.0, 0.0, 0.0, 1.0] {
                return Err(bad(format!(
                    "{name}[{i}]: the last row is {:?}, expected [0, 0, 0, 1]",
                    &m[12..]
                )));
            }
            let at = |r: usize, c: usize| m[r * 4 + c];
            Ok(Pose {
                r: DMat3::from_cols(
                    DVec3::new(at(0, 0), at(1, 0), at(2, 0)),
                    DVec3::new(at(0, 1), at(1, 1), at(2, 1)),
                    DVec3::new(at(0, 2), at(1, 2), at(2, 2)),
                ),
                t: DVec3::new(at(0, 3), at(1, 3), at(2, 3)),
            })
        })
        .collect::<PyResult<Vec<Pose>>>()?;
    if let Some(t) = &stamps {
        if t.len() != poses.len() {
            return Err(bad(format!(
                "stamps: {} times for the {} poses of {name}",
                t.len(),
                poses.len()
            )));
        }
        if let Some(i) = t.iter().position(|v| !v.is_finite()) {
            return Err(bad(format!("stamps[{i}]: not a finite time")));
        }
    }
    let file = TrajectoryFile {
        format: match stamps {
            Some(_) => TrajFormat::Tum,
            None => TrajFormat::Kitti,
        },
        stamps,
        poses,
    };
    Ok((file, format!("the {name} array")))
}

// The default of `max_diff` below, written out so that Python's signature shows it.
const _: () = assert!(posefm::io::association::MAX_DIFF == 0.01);

/// ATE and RPE of `est` against `ref`, as `posefm eval` computes them. `stamps`: the times
/// (seconds) of the poses of an `est` array, for a TUM reference.
#[pyfunction]
#[pyo3(signature = (r#ref, est, align="sim3", max_diff=0.01, format=None, *, stamps=None))]
pub(crate) fn evaluate(
    py: Python<'_>,
    r#ref: &Bound<'_, PyAny>,
    est: &Bound<'_, PyAny>,
    align: &str,
    max_diff: f64,
    format: Option<&str>,
    stamps: Option<Vec<f64>>,
) -> PyResult<Metrics> {
    let align = match align {
        "sim3" => Align::Sim3,
        "se3" => Align::Se3,
        "none" => Align::None,
        other => return Err(bad(format!("align='{other}': expected sim3, se3 or none"))),
    };
    if !(max_diff >= 0.0 && max_diff.is_finite()) {
        return Err(bad(format!(
            "max_diff={max_diff}: must be a non-negative number of seconds"
        )));
    }
    let format = match format {
        None => None,
        Some("tum") => Some(TrajFormat::Tum),
        Some("kitti") => Some(TrajFormat::Kitti),
        Some(other) => {
            return Err(bad(format!(
                "format='{other}': expected tum, kitti or None (detected from the file)"
            )))
        }
    };
    let (reference, r) = trajectory_arg(r#ref, "ref", format, None, false)?;
    let timed = reference.stamps.is_some();
    let (estimate, e) = trajectory_arg(est, "est", format, stamps, timed)?;
    // An array has no timestamps of its own: say how to give them (or leave them out).
    let is_array = |obj: &Bound<'_, PyAny>| obj.cast::<PyUntypedArray>().is_ok();
    match (reference.stamps.is_some(), estimate.stamps.is_some()) {
        (true, false) if is_array(est) => {
            return Err(bad(format!(
                "{r} is TUM, associated by timestamp, but {e} has none: give stamps= (one time in seconds per pose), or the Odometry stream itself (its frames' stamps, else their indices)"
            )))
        }
        (false, true) if is_array(est) => {
            return Err(bad(format!(
                "{r} is KITTI, one pose per frame without timestamps: leave out stamps= to compare {e} pose by pose"
            )))
        }
        (false, true) if is_array(r#ref) => {
            return Err(bad(format!(
                "{e} is TUM, with timestamps, but {r} has none: give the reference as a TUM file"
            )))
        }
        _ => {}
    }
    py.detach(|| eval::evaluate_files(&reference, &estimate, align, max_diff, (&r, &e)))
        .map(Metrics)
        .map_err(to_py)
}

/// The ATE statistics of [`evaluate`].
#[pyfunction]
#[pyo3(signature = (r#ref, est, align="sim3", max_diff=0.01, format=None, *, stamps=None))]
pub(crate) fn ate(
    py: Python<'_>,
    r#ref: &Bound<'_, PyAny>,
    est: &Bound<'_, PyAny>,
    align: &str,
    max_diff: f64,
    format: Option<&str>,
    stamps: Option<Vec<f64>>,
) -> PyResult<Stats> {
    evaluate(py, r#ref, est, align, max_diff, format, stamps).map(|m| m.ate())
}

/// The RPE statistics of [`evaluate`]: (translation in metres, rotation in degrees).
#[pyfunction]
#[pyo3(signature = (r#ref, est, align="sim3", max_diff=0.01, format=None, *, stamps=None))]
pub(crate) fn rpe(
    py: Python<'_>,
    r#ref: &Bound<'_, PyAny>,
    est: &Bound<'_, PyAny>,
    align: &str,
    max_diff: f64,
    format: Option<&str>,
    stamps: Option<Vec<f64>>,
) -> PyResult<(Stats, Stats)> {
    evaluate(py, r#ref, est, align, max_diff, format, stamps)
        .map(|m| (m.rpe_trans(), m.rpe_rot_deg()))
}
