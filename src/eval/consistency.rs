//! How well the covariances predict the errors of the relative motions: NEES, coverage, rank
//! correlation and a reliability curve (`posefm eval --cov` / `--run`, and metrics.json).
//!
//! Each pair of frames has an estimated relative motion (t, r) with covariance S and the
//! ground truth's (t_g, r_g), both in the camera frame of the pair's first frame. As in the
//! paper's protocol the translation is first scaled to the ground-truth norm,
//! s = |t_g| / |t| (0 when t is 0), and S with it: S' = D S D, D = diag(s, s, s, 1, 1, 1).
//! The error is e = (s t - t_g, r - r_g) (rotation vectors, SciPy's `as_rotvec`).
//! - NEES e^T S'^-1 e of the rotation (3 dof), the translation (3 dof) and both (6 dof), each
//!   block inverted after the eigenvalue floor of [`crate::uncertainty`]; a consistent
//!   covariance gives chi-square statistics (mean = dof). The scale alignment takes out the
//!   error along the translation, so the translation NEES of a consistent covariance comes
//!   out below 3.
//! - Coverage at k = 1, 2, 3 sigma: per axis the fraction of pairs with |e_i| <= k sqrt(S'_ii),
//!   jointly the fraction whose NEES is within the chi-square quantile of the same probability
//!   (68.3, 95.4, 99.7%).
//! - Spearman rank correlation (ties share their mean rank) of the predicted std norm
//!   sqrt(tr S'_block) with the error norm |e_block|, translation and rotation.
//! - Reliability: observed against nominal probability of the NEES regions at the 10 levels
//!   0.05, 0.15, ..., 0.95.

use std::path::Path;

use crate::arch::POSE_STD;
use crate::error::{Error, Result};
use crate::eval::rotation_vector;
use crate::eval::{chi2_cdf, chi2_quantile, spearman, Stats};
use crate::geometry::matrix::{block, Mat, Mat6};
use crate::geometry::AXES;
use crate::geometry::{ned_to_camera_motion, Frame, Pose};
use crate::io::association::associate;
use crate::io::outputs::{parse_covariances_csv, parse_motions_csv};
use crate::io::read_text;
use crate::io::trajectory::TrajectoryFile;
use crate::uncertainty::regularised_inverse;

/// The k of the k-sigma coverages.
pub const SIGMAS: [f64; 3] = [1.0, 2.0, 3.0];

/// The parts of a motion evaluated jointly: name, first parameter, degrees of freedom.
pub const GROUPS: [(&str, usize, usize); 3] =
    [("rotation", 3, 3), ("translation", 0, 3), ("pose", 0, 6)];

/// The nominal probabilities of the reliability curve: 0.05, 0.15, ..., 0.95.
pub fn reliability_levels() -> [f64; 10] {
    std::array::from_fn(|k| (2 * k + 1) as f64 / 20.0)
}

/// The probability within k sigma of a normal variable, for k in [`SIGMAS`]: erf(k / sqrt 2).
pub fn nominal_coverage() -> [f64; 3] {
    SIGMAS.map(|k| chi2_cdf(k * k, 1))
}

/// Mean and median of one group's NEES.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Nees {
    pub mean: f64,
    pub median: f64,
    pub dof: usize,
}

impl Nees {
    /// The chi-square median of `dof` degrees of freedom, the median of a consistent NEES (its
    /// mean is `dof`).
    pub fn chi2_median(&self) -> f64 {
        chi2_quantile(0.5, self.dof)
    }
}

/// Everything `posefm eval` reports about the covariances.
#[derive(Clone, Debug, PartialEq)]
pub struct Consistency {
    /// Pairs evaluated.
    pub pairs: usize,
    /// Pairs whose covariance (or a block of it) needed the eigenvalue floor to be inverted.
    pub regularised: usize,
    /// Per group of [`GROUPS`].
    pub nees: [Nees; 3],
    /// Per axis (tx .. rz), the fraction within k sigma for k in [`SIGMAS`].
    pub axis_coverage: [[f64; 3]; 6],
    /// Per group, the fraction whose NEES is within the chi-square region of k sigma.
    pub joint_coverage: [[f64; 3]; 3],
    /// Spearman correlation of predicted std norm and error norm: translation, rotation (NaN
    /// when one of them has no spread, e.g. the zero covariances of TartanVO).
    pub spearman: [f64; 2],
    /// Per group, the observed probability at each of [`reliability_levels`].
    pub reliability: [[f64; 10]; 3],
}

/// Quadratic form x^T A x.
fn quadratic<const N: usize>(a: &Mat<N>, x: &[f64; N]) -> f64 {
    (0..N)
        .map(|i| (0..N).map(|j| x[i] * a[i][j] * x[j]).sum::<f64>())
        .sum()
}

fn fraction(hits: usize, n: usize) -> f64 {
    hits as f64 / n as f64
}

/// Evaluates estimated relative motions with their covariances (camera frame) against the
/// ground truth's relative motions, pair by pair.
pub fn evaluate(estimates: &[(Pose, Mat6)], truths: &[Pose]) -> Result<Consistency> {
    if estimates.len() != truths.len() || estimates.is_empty() {
        return Err(Error::Invalid(format!(
            "{} estimated motions and {} ground-truth motions: the uncertainty needs one or more pairs, one to one",
            estimates.len(),
            truths.len()
        )));
    }
    let n = estimates.len();
    let mut nees: [Vec<f64>; 3] = Default::default();
    let mut axis_hits = [[0usize; 3]; 6];
    let (mut std_norms, mut error_norms) = ([vec![], vec![]], [vec![], vec![]]);
    let mut regularised = 0;
    for ((est, cov), truth) in estimates.iter().zip(truths) {
        let norm = est.t.length();
        let s = if norm > 0.0 {
            truth.t.length() / norm
        } else {
            0.0
        };
        let d = [s, s, s, 1.0, 1.0, 1.0];
        let cov: Mat6 = std::array::from_fn(|i| std::array::from_fn(|j| cov[i][j] * d[i] * d[j]));
        let (e_t, e_r) = (
            est.t * s - truth.t,
            rotation_vector(est.r) - rotation_vector(truth.r),
        );
        let e = [e_t.x, e_t.y, e_t.z, e_r.x, e_r.y, e_r.z];
        let mut raised = false;
        for (g, &(_, first, dof)) in GROUPS.iter().enumerate() {
            let (value, r) = if dof == 6 {
                let (inv, r) = regularised_inverse(&cov, &POSE_STD);
                (quadratic(&inv, &e), r)
            } else {
                let units = [POSE_STD[first]; 3];
                let (inv, r) = regularised_inverse(&block(&cov, first, first), &units);
                (quadratic(&inv, &[e[first], e[first + 1], e[first + 2]]), r)
            };
            nees[g].push(value);
            raised |= r;
        }
        regularised += raised as usize;
        for (axis, hits) in axis_hits.iter_mut().enumerate() {
            for (k, sigma) in SIGMAS.iter().enumerate() {
                hits[k] += (e[axis].abs() <= sigma * cov[axis][axis].sqrt()) as usize;
            }
        }
        for (b, first) in [0, 3].into_iter().enumerate() {
            std_norms[b].push(
                (cov[first][first] + cov[first + 1][first + 1] + cov[first + 2][first + 2]).sqrt(),
            );
            error_norms[b].push(if first == 0 { e_t } else { e_r }.length());
        }
    }
    let region = |p: f64, dof: usize, values: &[f64]| {
        let q = chi2_quantile(p, dof);
        fraction(values.iter().filter(|&&v| v <= q).count(), n)
    };
    let nominal = nominal_coverage();
    let levels = reliability_levels();
    Ok(Consistency {
        pairs: n,
        regularised,
        nees: std::array::from_fn(|g| {
            let s = Stats::of(&nees[g]);
            Nees {
                mean: s.mean,
                median: s.median,
                dof: GROUPS[g].2,
            }
        }),
        axis_coverage: axis_hits.map(|h| h.map(|c| fraction(c, n))),
        joint_coverage: std::array::from_fn(|g| nominal.map(|p| region(p, GROUPS[g].2, &nees[g]))),
        spearman: std::array::from_fn(|b| spearman(&std_norms[b], &error_norms[b])),
        reliability: std::array::from_fn(|g| levels.map(|p| region(p, GROUPS[g].2, &nees[g]))),
    })
}

/// The estimated relative motions of a run's pairs with their covariances, as
/// [`evaluate_pairs`] takes them.
#[derive(Clone, Debug, PartialEq)]
pub struct PairEstimates {
    /// The covariances' file, for errors.
    pub origin: String,
    /// (t0, t1) of every pair, each pair starting at the frame where the one before ended.
    pub stamps: Vec<(f64, f64)>,
    /// Camera frame.
    pub covariances: Vec<Mat6>,
    /// The motions (t, r) in the camera frame (motions.csv's means); when `None`, the relative
    /// poses of the estimated trajectory between the pairs' frames.
    pub means: Option<Vec<[f64; 6]>>,
}

impl PairEstimates {
    /// covariances.csv alone: the motions will come from the estimated trajectory.
    pub fn read_covariances(path: &Path) -> Result<Self> {
        let origin = path.display().to_string();
        let rows = parse_covariances_csv(&read_text(path)?, &origin)?;
        Ok(PairEstimates {
            origin,
            stamps: rows.iter().map(|r| (r.t0, r.t1)).collect(),
            covariances: rows.iter().map(|r| r.value).collect(),
            means: None,
        })
    }

    /// A run's folder: covariances.csv with the means of motions.csv (the raw motions the
    /// covariances describe, before any ground-truth scale alignment), pair by pair.
    pub fn read_run(dir: &Path) -> Result<Self> {
        let mut pairs = Self::read_covariances(&dir.join("covariances.csv"))?;
        let path = dir.join("motions.csv");
        let origin = path.display().to_string();
        let rows = parse_motions_csv(&read_text(&path)?, &origin)?;
        if rows.len() != pairs.stamps.len() {
            return Err(Error::Invalid(format!(
                "{origin} has {} pairs and {} has {}: they must be of one run",
                rows.len(),
                pairs.origin,
                pairs.stamps.len()
            )));
        }
        for (i, (row, &(t0, t1))) in rows.iter().zip(&pairs.stamps).enumerate() {
            if (row.t0, row.t1) != (t0, t1) {
                return Err(Error::Invalid(format!(
                    "pair {i} is frames {} to {} in {origin} but {t0} to {t1} in {}: they must be of one run",
                    row.t0, row.t1, pairs.origin
                )));
            }
        }
        pairs.means = Some(
            rows.iter()
                .map(|r| ned_to_camera_motion(&r.value))
                .collect(),
        );
        Ok(pairs)
    }
}

/// For every frame (by its stamp), the index of its pose in `traj`: by evo's timestamp
/// association within `max_diff` for TUM files, one to one for KITTI files.
fn locate(
    traj: &TrajectoryFile,
    frames: &[f64],
    max_diff: f64,
    origin: &str,
) -> Result<Vec<Option<usize>>> {
    match &traj.stamps {
        Some(stamps) => {
            let (in_frames, in_traj) = associate(frames, stamps, max_diff);
            let mut found = vec![None; frames.len()];
            for (f, t) in in_frames.into_iter().zip(in_traj) {
                found[f] = Some(t);
            }
            Ok(found)
        }
        None if traj.poses.len() == frames.len() => Ok((0..frames.len()).map(Some).collect()),
        None => Err(Error::Invalid(format!(
            "{origin} has {} poses for the {} frames of the covariances: KITTI files carry no timestamps, so they must have one pose per frame",
            traj.poses.len(),
            frames.len()
        ))),
    }
}

/// Pairs each estimated motion with the ground truth's relative motion between the same two
/// frames and evaluates the pairs whose frames were both found: in `reference`, and in
/// `estimate` when the motions come from it (by evo's timestamp association within
/// `max_diff` for TUM files, one pose per frame for KITTI files). `origins` name the estimate
/// and the reference in errors.
pub fn evaluate_pairs(
    pairs: &PairEstimates,
    estimate: &TrajectoryFile,
    reference: &TrajectoryFile,
    max_diff: f64,
    origins: (&str, &str),
) -> Result<Consistency> {
    let n = pairs.stamps.len();
    if pairs.covariances.len() != n || pairs.means.as_ref().is_some_and(|m| m.len() != n) {
        return Err(Error::Invalid(format!(
            "{}: {n} pairs but {} covariances{}",
            pairs.origin,
            pairs.covariances.len(),
            pairs
                .means
                .as_ref()
                .map_or(String::new(), |m| format!(" and {} means", m.len()))
        )));
    }
    let frames: Vec<f64> = pairs
        .stamps
        .iter()
        .map(|p| p.0)
        .chain(pairs.stamps.last().map(|p| p.1))
        .collect();
    let in_ref = locate(reference, &frames, max_diff, origins.1)?;
    let in_est = match &pairs.means {
        Some(_) => None,
        None => Some(locate(estimate, &frames, max_diff, origins.0)?),
    };
    let relative = |poses: &[Pose], a: usize, b: usize| poses[a].inverse().compose(&poses[b]);
    let (mut estimates, mut truths) = (Vec::new(), Vec::new());
    for (i, cov) in pairs.covariances.iter().enumerate() {
        let (Some(r0), Some(r1)) = (in_ref[i], in_ref[i + 1]) else {
            continue;
        };
        let motion = match &pairs.means {
            Some(means) => Pose::from_motion(&means[i]),
            None => match in_est
                .as_ref()
                .and_then(|found| Some((found[i]?, found[i + 1]?)))
            {
                Some((a, b)) => relative(&estimate.poses, a, b),
                None => continue,
            },
        };
        estimates.push((motion, *cov));
        truths.push(relative(&reference.poses, r0, r1));
    }
    if estimates.is_empty() {
        return Err(Error::Invalid(format!(
            "no pair of {} has both its frames in {} (within {max_diff} s){}",
            pairs.origin,
            origins.1,
            if pairs.means.is_none() {
                format!(" and in {}", origins.0)
            } else {
                String::new()
            }
        )));
    }
    evaluate(&estimates, &truths)
}

fn percent(v: f64) -> String {
    format!("{:.1}%", 100.0 * v)
}

impl Consistency {
    /// The value of `"uncertainty"` in `posefm eval --json` and metrics.json:
    /// ```text
    /// {"pairs","regularised",
    ///  "nees":{GROUP:{"mean","median","chi2_mean","chi2_median"}},
    ///  "coverage":{"sigma":[1,2,3],"nominal":[..],"tx".."rz":[..],GROUP:[..]},
    ///  "spearman":{"translation","rotation"},
    ///  "reliability":{"nominal":[10 levels],GROUP:[..]}}
    /// ```
    /// with GROUP rotation, translation, pose. `pretty` puts each key on its own line.
    pub fn json(&self, pretty: bool) -> String {
        let num = |v: f64| serde_json::to_string(&v).unwrap_or_else(|_| "null".into());
        let (sep, colon) = if pretty { (", ", ": ") } else { (",", ":") };
        let list = |v: &[f64]| {
            format!(
                "[{}]",
                v.iter().map(|x| num(*x)).collect::<Vec<_>>().join(sep)
            )
        };
        let obj = |fields: Vec<(&str, String)>| {
            format!(
                "{{{}}}",
                fields
                    .iter()
                    .map(|(k, v)| format!("\"{k}\"{colon}{v}"))
                    .collect::<Vec<_>>()
                    .join(sep)
            )
        };
        let groups = |per: &dyn Fn(usize) -> String| -> Vec<(&str, String)> {
            GROUPS
                .iter()
                .enumerate()
                .map(|(g, (name, _, _))| (*name, per(g)))
                .collect()
        };
        let nees = obj(groups(&|g| {
            let n = &self.nees[g];
            obj(vec![
                ("mean", num(n.mean)),
                ("median", num(n.median)),
                ("chi2_mean", num(n.dof as f64)),
                ("chi2_median", num(n.chi2_median())),
            ])
        }));
        let mut coverage = vec![
            ("sigma", list(&SIGMAS)),
            ("nominal", list(&nominal_coverage())),
        ];
        coverage.extend(
            AXES.iter()
                .zip(&self.axis_coverage)
                .map(|(a, c)| (*a, list(c))),
        );
        coverage.extend(groups(&|g| list(&self.joint_coverage[g])));
        let mut reliability = vec![("nominal", list(&reliability_levels()))];
        reliability.extend(groups(&|g| list(&self.reliability[g])));
        let parts = [
            ("pairs", self.pairs.to_string()),
            ("regularised", self.regularised.to_string()),
            ("nees", nees),
            ("coverage", obj(coverage)),
            (
                "spearman",
                obj(vec![
                    ("translation", num(self.spearman[0])),
                    ("rotation", num(self.spearman[1])),
                ]),
            ),
            ("reliability", obj(reliability)),
        ];
        let parts: Vec<String> = parts
            .iter()
            .map(|(k, v)| format!("\"{k}\"{colon}{v}"))
            .collect();
        if pretty {
            format!("{{\n    {}\n  }}", parts.join(",\n    "))
        } else {
            format!("{{{}}}", parts.join(","))
        }
    }

    /// The lines `posefm eval` prints.
    pub fn summary(&self) -> String {
        let mut s = format!(
            "uncertainty: {} pairs, translation at each pair's ground-truth scale; {} covariance(s) regularised\n",
            self.pairs, self.regularised
        );
        s.push_str("  NEES                 mean      median    (chi-square: mean, median)\n");
        for (g, (name, _, dof)) in GROUPS.iter().enumerate() {
            let n = &self.nees[g];
            s.push_str(&format!(
                "  {:<20} {:<9.4} {:<9.4} ({dof}, {:.4})\n",
                format!("{name} ({dof})"),
                n.mean,
                n.median,
                n.chi2_median()
            ));
        }
        let row = |label: &str, v: &[f64; 3]| {
            format!(
                "  {label:<20} {}\n",
                v.iter()
                    .map(|x| format!("{:<10}", percent(*x)))
                    .collect::<String>()
                    .trim_end()
            )
        };
        s.push_str("  coverage             1 sigma   2 sigma   3 sigma\n");
        s.push_str(&row("nominal", &nominal_coverage()));
        for (a, c) in AXES.iter().zip(&self.axis_coverage) {
            s.push_str(&row(a, c));
        }
        for (g, (name, _, _)) in GROUPS.iter().enumerate() {
            s.push_str(&row(&format!("{name} (joint)"), &self.joint_coverage[g]));
        }
        s.push_str(&format!(
            "  Spearman (predicted std norm vs error norm): translation {:.4}, rotation {:.4}\n",
            self.spearman[0], self.spearman[1]
        ));
        s
    }

    /// The line `posefm run` prints: median NEES and joint 2-sigma coverage per group.
    pub fn brief(&self) -> String {
        let names = GROUPS.map(|g| g.0);
        let medians: Vec<String> = (0..3)
            .map(|g| format!("{} {:.3}", names[g], self.nees[g].median))
            .collect();
        let chi2: Vec<String> = self
            .nees
            .iter()
            .map(|n| format!("{:.3}", n.chi2_median()))
            .collect();
        let cover: Vec<String> = (0..3)
            .map(|g| format!("{} {}", names[g], percent(self.joint_coverage[g][1])))
            .collect();
        format!(
            "uncertainty ({} pairs): median NEES {} (chi-square {}); 2-sigma coverage {} (nominal {})\n",
            self.pairs,
            medians.join(", "),
            chi2.join(", "),
            cover.join(", "),
            percent(nominal_coverage()[1])
        )
    }
}

impl Consistency {
    /// The reliability diagram (`posefm eval --plot`): per group, the observed against the
    /// nominal probability of its NEES region at the 10 levels.
    #[cfg(not(target_arch = "wasm32"))]
    pub fn reliability_png(&self, title: &str) -> Result<Vec<u8>> {
        let curves = GROUPS
            .iter()
            .zip(&self.reliability)
            .map(|((name, _, dof), r)| (format!("{name} ({dof} dof)"), r.to_vec()))
            .collect();
        crate::plot::reliability_png(&crate::plot::ReliabilityInput {
            title: title.to_string(),
            note: Some(format!(
                "{} pairs; median NEES rotation {:.3}, translation {:.3}, pose {:.3}",
                self.pairs, self.nees[0].median, self.nees[1].median, self.nees[2].median
            )),
            nominal: &reliability_levels(),
            curves,
        })
    }
}

/// The estimated relative motion of a [`crate::Motion`]'s mean in the camera frame, with its
/// covariance: what [`evaluate`] takes.
pub fn camera_estimate(m: &crate::Motion) -> (Pose, Mat6) {
    (
        Pose::from_motion(&m.mean_in(Frame::Camera)),
        m.covariance(Frame::Camera),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inconsistent_pairs_are_an_error() {
        let traj = TrajectoryFile {
            format: crate::io::trajectory::TrajFormat::Kitti,
            stamps: None,
            poses: vec![Pose::IDENTITY; 3],
        };
        let pairs = PairEstimates {
            origin: "c.csv".into(),
            stamps: vec![(0.0, 1.0), (1.0, 2.0)],
            covariances: vec![[[0.0; 6]; 6]],
            means: None,
        };
        let e = evaluate_pairs(&pairs, &traj, &traj, 0.01, ("e", "r")).unwrap_err();
        assert_eq!(e.to_string(), "c.csv: 2 pairs but 1 covariances");
    }
}
