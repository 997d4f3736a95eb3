//! Trajectory metrics exactly as evo computes them (spec section 7): timestamp association,
//! Umeyama alignment, ATE (`evo_ape -a -s`) and RPE for delta = 1 frame (`evo_rpe --delta 1`).
//!
//! Every step mirrors evo 1.x and the SciPy it calls, so results agree to rounding:
//! - association: for each stamp of the shorter trajectory the nearest stamp of the longer one,
//!   kept when within `max_diff` (0.01 s by default); ties go to the earlier stamp;
//! - Umeyama: means, sigma_x^2 = mean ||x - mu_x||^2, Sigma = mean (y - mu_y)(x - mu_x)^T,
//!   Sigma = U D V^T, S = diag(1, 1, -1) when det(U) det(V) < 0, R = U S V^T,
//!   c = tr(D S) / sigma_x^2, t = mu_y - c R mu_x; the estimate is scaled by c then moved by (R, t);
//! - ATE errors ||p_est - p_ref|| on the aligned estimate;
//! - RPE: E_i = (Q_i^-1 Q_{i+1})^-1 (P_i^-1 P_{i+1}) with inverses through the transpose (as
//!   evo does; KITTI rotations are not quite orthonormal), on the aligned estimate; translation
//!   ||t(E_i)||, rotation the angle of R(E_i) in degrees as SciPy's Rotation.from_matrix
//!   (orthonormalised by SVD when not orthonormal to 1e-12) and as_rotvec compute it, and
//!   evo's `rotation_part` ||R(E_i) - I||_F (unitless; what the published tables call ARE).
//!
//! Beside the estimate as given, [`gt_scaled`] evaluates it by the paper's protocol: every
//! relative motion's translation rescaled to the reference's norm, composed, Sim(3)-aligned.

mod align;
pub mod consistency;
mod statistics;

pub use align::{svd3, umeyama, Sim3};
pub use statistics::{chi2_cdf, chi2_quantile, spearman, Stats};

use glam::{DMat3, DVec3};

use crate::error::{Error, Result};
use crate::geometry::Pose;
use crate::io::association::associate;
use crate::io::trajectory::TrajectoryFile;
use consistency::Consistency;

/// How the estimate is aligned to the reference before the errors are taken.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Align {
    /// Umeyama with scale (`evo_ape -a -s`).
    Sim3,
    /// Umeyama without scale (`evo_ape -a`).
    Se3,
    /// No alignment.
    None,
}

/// Everything `posefm eval` reports.
#[derive(Clone, Debug, PartialEq)]
pub struct Metrics {
    /// Absolute trajectory error (translation, metres) after alignment.
    pub ate: Stats,
    /// Relative pose error for delta = 1 frame: translation (metres) and rotation (degrees).
    pub rpe_trans: Stats,
    pub rpe_rot_deg: Stats,
    /// evo's `rotation_part` of the same errors: ||R - I||_F, unitless (the published "ARE").
    pub rpe_rot_are: Stats,
    /// The alignment applied to the estimate (identity for `Align::None`, and when the
    /// alignment was skipped).
    pub alignment: Sim3,
    /// Why the alignment asked for was not applied: the reference positions are static or
    /// collinear (e.g. two frames), so no rotation is determined. ATE and RPE are then of the
    /// unaligned estimate.
    pub alignment_skipped: Option<String>,
    /// Number of associated poses ("poses" in the JSON; "pairs" there are pairs of frames).
    pub poses: usize,
    /// Per-pose ATE errors and per-pair RPE errors (for plots and checks).
    pub ate_errors: Vec<f64>,
    pub rpe_trans_errors: Vec<f64>,
    pub rpe_rot_errors_deg: Vec<f64>,
    pub rpe_rot_errors_are: Vec<f64>,
    /// The paper's figure for the same estimate ([`gt_scaled`]), where it was computed.
    pub gt_scaled: Option<Box<Metrics>>,
    /// For a run whose trajectory was rescaled (`--scale`): its raw motions composed and
    /// Sim(3)-aligned, the figure without any outside scale.
    pub unscaled: Option<Box<Metrics>>,
    /// Where a run's per-pair scale came from (`gt`, `none` or the `--scale` file).
    pub scale_source: Option<String>,
    /// How well the covariances predict the relative-motion errors, when they were given
    /// (`posefm eval --cov` or `--run`, and every run with ground truth).
    pub uncertainty: Option<Consistency>,
    /// For a run: how many times it rebuilt the engine after a lost GPU device.
    pub device_recoveries: Option<usize>,
}

impl Metrics {
    /// The JSON of `posefm eval --json` (compact) and of `metrics.json` (pretty), keys in this
    /// order: {"ate":{"rmse","mean","median","max","std"},"rpe":{"trans_rmse","rot_rmse_deg",
    /// "rot_rmse_are"},"scale","poses"}, then where present "scale_source", "gt_scaled" and
    /// "unscaled" (each {"ate","rpe","scale","poses"}, and "alignment_skipped" where it could
    /// not be aligned), "alignment_skipped", "uncertainty"
    /// ([`Consistency::json`]) and a run's "device_recoveries". Numbers are the shortest that read back exactly; NaN is null.
    pub fn json(&self, pretty: bool) -> String {
        let (sep, colon) = if pretty { (", ", ": ") } else { (",", ":") };
        let parts = (self.figure_parts(colon, sep).into_iter())
            .chain(self.scale_source.as_ref().map(|s| {
                format!(
                    "\"scale_source\"{colon}{}",
                    serde_json::Value::from(s.as_str())
                )
            }))
            .chain(
                [("gt_scaled", &self.gt_scaled), ("unscaled", &self.unscaled)]
                    .into_iter()
                    .filter_map(|(key, m)| {
                        m.as_ref()
                            .map(|m| format!("\"{key}\"{colon}{}", m.figures_json(colon, sep)))
                    }),
            )
            .chain(self.alignment_skipped.as_ref().map(|why| {
                format!(
                    "\"alignment_skipped\"{colon}{}",
                    serde_json::Value::from(why.as_str())
                )
            }))
            .chain(
                self.uncertainty
                    .as_ref()
                    .map(|u| format!("\"uncertainty\"{colon}{}", u.json(pretty))),
            )
            .chain(
                self.device_recoveries
                    .map(|n| format!("\"device_recoveries\"{colon}{n}")),
            )
            .collect::<Vec<_>>();
        if pretty {
            format!("{{\n  {}\n}}\n", parts.join(",\n  "))
        } else {
            format!("{{{}}}", parts.join(","))
        }
    }

    /// "ate", "rpe", "scale" and "poses" as JSON members.
    fn figure_parts(&self, colon: &str, sep: &str) -> [String; 4] {
        let num = |v: f64| serde_json::to_string(&v).unwrap_or_else(|_| "null".into());
        let obj = |fields: &[(&str, f64)]| {
            let members: Vec<String> = (fields.iter())
                .map(|(k, v)| format!("\"{k}\"{colon}{}", num(*v)))
                .collect();
            format!("{{{}}}", members.join(sep))
        };
        let a = &self.ate;
        [
            format!(
                "\"ate\"{colon}{}",
                obj(&[
                    ("rmse", a.rmse),
                    ("mean", a.mean),
                    ("median", a.median),
                    ("max", a.max),
                    ("std", a.std)
                ])
            ),
            format!(
                "\"rpe\"{colon}{}",
                obj(&[
                    ("trans_rmse", self.rpe_trans.rmse),
                    ("rot_rmse_deg", self.rpe_rot_deg.rmse),
                    ("rot_rmse_are", self.rpe_rot_are.rmse)
                ])
            ),
            format!("\"scale\"{colon}{}", num(self.alignment.c)),
            format!("\"poses\"{colon}{}", self.poses),
        ]
    }

    /// {"ate","rpe","scale","poses"[,"alignment_skipped"]} on one line.
    fn figures_json(&self, colon: &str, sep: &str) -> String {
        let parts = self.figure_parts(colon, sep);
        let skipped = self.alignment_skipped.iter().map(|why| {
            format!(
                "\"alignment_skipped\"{colon}{}",
                serde_json::Value::from(why.as_str())
            )
        });
        let members: Vec<String> = parts.into_iter().chain(skipped).collect();
        format!("{{{}}}", members.join(sep))
    }

    /// Human-readable lines.
    pub fn summary(&self, align: Align) -> String {
        let a = &self.ate;
        let align = match (align, &self.alignment_skipped) {
            (_, Some(why)) => format!("none ({why})"),
            (Align::Sim3, None) => format!("Sim(3) Umeyama, scale {:.6}", self.alignment.c),
            (Align::Se3, None) => "SE(3) Umeyama".to_string(),
            (Align::None, None) => "none".to_string(),
        };
        let mut text = format!(
            "associated poses: {}\nalignment: {align}\nATE [m]: rmse {:.6}  mean {:.6}  median {:.6}  max {:.6}  std {:.6}\nRPE (delta 1 frame): translation rmse {:.6} m, rotation rmse {:.6} deg, ARE (||R - I||_F) rmse {:.6}\n",
            self.poses, a.rmse, a.mean, a.median, a.max, a.std, self.rpe_trans.rmse, self.rpe_rot_deg.rmse, self.rpe_rot_are.rmse
        );
        let lines = [
            ("the paper's protocol (each pair's translation rescaled to the reference's norm, then Sim(3))", &self.gt_scaled),
            ("the raw motions, Sim(3)-aligned without outside scale", &self.unscaled),
        ];
        for (what, m) in lines {
            if let Some(m) = m {
                let aligned = match &m.alignment_skipped {
                    Some(why) => format!("not aligned: {why}"),
                    None => format!("scale {:.6}", m.alignment.c),
                };
                text.push_str(&format!(
                    "{what}: ATE rmse {:.6} m ({aligned}), RPE translation rmse {:.6} m, rotation rmse {:.6} deg, ARE rmse {:.6}\n",
                    m.ate.rmse, m.rpe_trans.rmse, m.rpe_rot_deg.rmse, m.rpe_rot_are.rmse
                ));
            }
        }
        text
    }
}

/// evo's inverse through the transpose and relative pose a^-1 b.
fn relative(a: &Pose, b: &Pose) -> Pose {
    let rt = a.r.transpose();
    let inv = Pose {
        r: rt,
        t: -(rt * a.t),
    };
    inv.compose(b)
}

/// The rotation angle in radians of a (nearly) rotation matrix, as
/// `np.linalg.norm(Rotation.from_matrix(m).as_rotvec())` in SciPy 1.17.
pub fn rotation_angle(m: DMat3) -> f64 {
    let (q, angle) = scipy_quaternion(m);
    rotvec_scale(angle) * (q[0] * q[0] + q[1] * q[1] + q[2] * q[2]).sqrt()
}

/// The rotation vector of a (nearly) rotation matrix, as SciPy's
/// `Rotation.from_matrix(m).as_rotvec()`.
pub fn rotation_vector(m: DMat3) -> DVec3 {
    let (q, angle) = scipy_quaternion(m);
    let sign = if q[3] < 0.0 { -1.0 } else { 1.0 };
    DVec3::new(q[0], q[1], q[2]) * (sign * rotvec_scale(angle))
}

/// angle / sin(angle / 2), with SciPy's series for small angles.
fn rotvec_scale(angle: f64) -> f64 {
    if angle <= 1e-3 {
        let a2 = angle * angle;
        2.0 + a2 / 12.0 + 7.0 * a2 * a2 / 2880.0
    } else {
        angle / (angle / 2.0).sin()
    }
}

/// SciPy's unit quaternion (x, y, z, w) of a matrix (orthonormalised by SVD when it is not
/// orthonormal to 1e-12) and the rotation angle.
fn scipy_quaternion(m: DMat3) -> ([f64; 4], f64) {
    let g = m * m.transpose();
    let orthogonal = (0..3).all(|i| {
        (0..3).all(|j| {
            let e = if i == j { 1.0 } else { 0.0 };
            (g.col(j)[i] - e).abs() <= 1e-12 + 1e-5 * e
        })
    });
    let m = if orthogonal {
        m
    } else {
        let (u, _, v) = svd3(m);
        u * v.transpose()
    };
    let at = |i: usize, j: usize| m.col(j)[i];
    let tr = at(0, 0) + at(1, 1) + at(2, 2);
    let decision = [at(0, 0), at(1, 1), at(2, 2), tr];
    let mut choice = 0;
    for k in 1..4 {
        if decision[k] > decision[choice] {
            choice = k;
        }
    }
    let q = match choice {
        0 => [
            1.0 - tr + 2.0 * at(0, 0),
            at(1, 0) + at(0, 1),
            at(2, 0) + at(0, 2),
            at(2, 1) - at(1, 2),
        ],
        1 => [
            at(1, 0) + at(0, 1),
            1.0 - tr + 2.0 * at(1, 1),
            at(2, 1) + at(1, 2),
            at(0, 2) - at(2, 0),
        ],
        2 => [
            at(2, 0) + at(0, 2),
            at(2, 1) + at(1, 2),
            1.0 - tr + 2.0 * at(2, 2),
            at(1, 0) - at(0, 1),
        ],
        _ => [
            at(2, 1) - at(1, 2),
            at(0, 2) - at(2, 0),
            at(1, 0) - at(0, 1),
            1.0 + tr,
        ],
    };
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    let q = q.map(|v| v / n);
    let ax = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2]).sqrt();
    (q, 2.0 * ax.atan2(q[3].abs()))
}

/// The estimate rescaled by the paper's protocol: each relative motion's translation to the
/// norm of the reference's between the same poses (a motion of length zero stays zero), then
/// composed again from the estimate's first pose.
pub fn gt_scaled(reference: &[Pose], estimate: &[Pose]) -> Vec<Pose> {
    let mut poses = Vec::with_capacity(estimate.len());
    let Some(first) = estimate.first() else {
        return poses;
    };
    poses.push(*first);
    for (e, r) in estimate.windows(2).zip(reference.windows(2)) {
        let mut motion = relative(&e[0], &e[1]);
        let (norm, want) = (motion.t.length(), relative(&r[0], &r[1]).t.length());
        motion.t *= if norm > 0.0 { want / norm } else { 0.0 };
        let last = poses[poses.len() - 1];
        poses.push(last.compose(&motion));
    }
    poses
}

/// ATE and RPE (delta = 1) of `estimate` against `reference`, pose i with pose i, and the
/// paper's GT-scaled figure of the same estimate ([`gt_scaled`], Sim(3)) in `gt_scaled`.
pub fn evaluate(reference: &[Pose], estimate: &[Pose], align: Align) -> Result<Metrics> {
    let mut m = evaluate_as_given(reference, estimate, align)?;
    let scaled = gt_scaled(reference, estimate);
    // The same poses as the estimate's, so it cannot fail where the estimate did not; a
    // rescaled estimate that cannot be aligned says so in its alignment_skipped.
    m.gt_scaled = evaluate_as_given(reference, &scaled, Align::Sim3)
        .ok()
        .map(Box::new);
    Ok(m)
}

/// [`evaluate`] without the GT-scaled figure.
pub fn evaluate_as_given(reference: &[Pose], estimate: &[Pose], align: Align) -> Result<Metrics> {
    if reference.len() != estimate.len() {
        return Err(Error::Invalid(format!(
            "the reference has {} poses and the estimate {}: they must correspond one to one",
            reference.len(),
            estimate.len()
        )));
    }
    if reference.len() < 2 {
        return Err(Error::Invalid(format!(
            "{} associated poses: at least 2 are needed",
            reference.len()
        )));
    }
    let x: Vec<DVec3> = estimate.iter().map(|p| p.t).collect();
    let y: Vec<DVec3> = reference.iter().map(|p| p.t).collect();
    // The point sets are equally long and not empty, so Umeyama fails only on a degenerate
    // configuration: the errors are then taken without alignment, and the reason is kept.
    let (alignment, alignment_skipped) = match align {
        Align::Sim3 | Align::Se3 => match umeyama(&x, &y, align == Align::Sim3) {
            Ok(a) => (Some(a), None),
            Err(e) => (None, Some(format!("alignment skipped: {e}"))),
        },
        Align::None => (None, None),
    };
    let est: Vec<Pose> = match alignment {
        Some(a) => estimate.iter().map(|p| a.apply(p)).collect(),
        None => estimate.to_vec(),
    };
    let alignment = alignment.unwrap_or(Sim3::IDENTITY);
    let ate_errors: Vec<f64> = est
        .iter()
        .zip(reference)
        .map(|(e, r)| (e.t - r.t).length())
        .collect();
    let (mut rpe_t, mut rpe_r, mut rpe_are) = (Vec::new(), Vec::new(), Vec::new());
    for i in 0..est.len() - 1 {
        let q_rel = relative(&reference[i], &reference[i + 1]);
        let p_rel = relative(&est[i], &est[i + 1]);
        let e = relative(&q_rel, &p_rel);
        rpe_t.push(e.t.length());
        rpe_r.push(rotation_angle(e.r).to_degrees());
        let d = e.r - DMat3::IDENTITY;
        rpe_are.push(
            (d.x_axis.length_squared() + d.y_axis.length_squared() + d.z_axis.length_squared())
                .sqrt(),
        );
    }
    Ok(Metrics {
        ate: Stats::of(&ate_errors),
        rpe_trans: Stats::of(&rpe_t),
        rpe_rot_deg: Stats::of(&rpe_r),
        rpe_rot_are: Stats::of(&rpe_are),
        alignment,
        alignment_skipped,
        poses: est.len(),
        ate_errors,
        rpe_trans_errors: rpe_t,
        rpe_rot_errors_deg: rpe_r,
        rpe_rot_errors_are: rpe_are,
        gt_scaled: None,
        unscaled: None,
        scale_source: None,
        uncertainty: None,
        device_recoveries: None,
    })
}

/// Associates two trajectory files (by timestamp when both are TUM, else one to one) and
/// evaluates; `origins` name the files in errors.
pub fn evaluate_files(
    reference: &TrajectoryFile,
    estimate: &TrajectoryFile,
    align: Align,
    max_diff: f64,
    origins: (&str, &str),
) -> Result<Metrics> {
    match (&reference.stamps, &estimate.stamps) {
        (Some(rs), Some(es)) => {
            let (ir, ie) = associate(rs, es, max_diff);
            if ir.is_empty() {
                return Err(Error::Invalid(format!(
                    "no timestamps of {} and {} are within {max_diff} s of each other",
                    origins.0, origins.1
                )));
            }
            let r: Vec<Pose> = ir.iter().map(|&i| reference.poses[i]).collect();
            let e: Vec<Pose> = ie.iter().map(|&i| estimate.poses[i]).collect();
            evaluate(&r, &e, align)
        }
        (None, None) => {
            if reference.poses.len() != estimate.poses.len() {
                return Err(Error::Invalid(format!(
                    "{} has {} poses and {} has {}: KITTI files carry no timestamps, so they must have one pose per frame each",
                    origins.0,
                    reference.poses.len(),
                    origins.1,
                    estimate.poses.len()
                )));
            }
            evaluate(&reference.poses, &estimate.poses, align)
        }
        _ => Err(Error::Invalid(format!(
            "{} is {} and {} is {}: both must have timestamps (TUM) or neither (KITTI)",
            origins.0,
            reference.format.name(),
            origins.1,
            estimate.format.name()
        ))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::rodrigues;

    #[test]
    fn rotation_angle_of_exact_and_noisy_rotations() {
        for r in [
            DVec3::new(0.001, -0.002, 0.0005),
            DVec3::new(1.0, 2.0, -0.5),
            DVec3::new(0.0, 3.1, 0.0),
            DVec3::ZERO,
        ] {
            assert!(
                (rotation_angle(rodrigues(r)) - r.length()).abs() < 1e-12,
                "{r}"
            );
            assert!((rotation_vector(rodrigues(r)) - r).length() < 1e-12, "{r}");
        }
    }
}
