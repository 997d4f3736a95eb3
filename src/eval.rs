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

use glam::{DMat3, DVec3};

use crate::calibration::Calibration;
use crate::error::{Error, Result};
use crate::geometry::Pose;
use crate::io::association::associate;
use crate::io::trajectory::TrajectoryFile;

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

/// Statistics of a set of errors (evo's: rmse, mean, median, max, population std).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stats {
    pub rmse: f64,
    pub mean: f64,
    pub median: f64,
    pub max: f64,
    pub min: f64,
    pub std: f64,
}

impl Stats {
    pub fn of(errors: &[f64]) -> Stats {
        let n = errors.len() as f64;
        let mean = errors.iter().sum::<f64>() / n;
        let rmse = (errors.iter().map(|e| e * e).sum::<f64>() / n).sqrt();
        let std = (errors.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / n).sqrt();
        let mut sorted = errors.to_vec();
        sorted.sort_by(f64::total_cmp);
        let k = sorted.len();
        let median = if k % 2 == 1 {
            sorted[k / 2]
        } else {
            (sorted[k / 2 - 1] + sorted[k / 2]) / 2.0
        };
        Stats {
            rmse,
            mean,
            median,
            max: sorted[k - 1],
            min: sorted[0],
            std,
        }
    }
}

/// A similarity transform x -> c R x + t.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sim3 {
    pub r: DMat3,
    pub t: DVec3,
    pub c: f64,
}

impl Sim3 {
    pub const IDENTITY: Sim3 = Sim3 {
        r: DMat3::IDENTITY,
        t: DVec3::ZERO,
        c: 1.0,
    };

    /// The pose moved as evo moves it: translation scaled by c, then (R, t) applied on the left.
    pub fn apply(&self, p: &Pose) -> Pose {
        Pose {
            r: self.r * p.r,
            t: self.r * (p.t * self.c) + self.t,
        }
    }

    pub fn apply_point(&self, x: DVec3) -> DVec3 {
        self.r * (x * self.c) + self.t
    }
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
    /// Number of associated poses.
    pub pairs: usize,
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
    pub uncertainty: Option<Calibration>,
}

impl Metrics {
    /// The JSON of `posefm eval --json` (compact) and of `metrics.json` (pretty), keys in this
    /// order: {"ate":{"rmse","mean","median","max","std"},"rpe":{"trans_rmse","rot_rmse_deg",
    /// "rot_rmse_are"},"scale","pairs"}, then where present "scale_source", "gt_scaled" and
    /// "unscaled" (each {"ate","rpe","scale","pairs"}, and "alignment_skipped" where it could
    /// not be aligned), "alignment_skipped" and "uncertainty"
    /// ([`Calibration::json`]). Numbers are the shortest that read back exactly; NaN is null.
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
            .collect::<Vec<_>>();
        if pretty {
            format!("{{\n  {}\n}}\n", parts.join(",\n  "))
        } else {
            format!("{{{}}}", parts.join(","))
        }
    }

    /// "ate", "rpe", "scale" and "pairs" as JSON members.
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
            format!("\"pairs\"{colon}{}", self.pairs),
        ]
    }

    /// {"ate","rpe","scale","pairs"[,"alignment_skipped"]} on one line.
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
            self.pairs, a.rmse, a.mean, a.median, a.max, a.std, self.rpe_trans.rmse, self.rpe_rot_deg.rmse, self.rpe_rot_are.rmse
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

/// Singular value decomposition of a 3x3 matrix by one-sided Jacobi: a = U diag(d) V^T with
/// d descending and non-negative, U and V orthogonal (U completed by a cross product when a
/// has rank 2 or less).
pub fn svd3(a: DMat3) -> (DMat3, [f64; 3], DMat3) {
    let mut w = [a.x_axis, a.y_axis, a.z_axis];
    let mut v = [DVec3::X, DVec3::Y, DVec3::Z];
    for _ in 0..100 {
        let mut rotated = false;
        for (p, q) in [(0, 1), (0, 2), (1, 2)] {
            let (alpha, beta, gamma) =
                (w[p].length_squared(), w[q].length_squared(), w[p].dot(w[q]));
            if gamma == 0.0 || gamma.abs() <= f64::EPSILON * (alpha * beta).sqrt() {
                continue;
            }
            rotated = true;
            let zeta = (beta - alpha) / (2.0 * gamma);
            let t = zeta.signum() / (zeta.abs() + (1.0 + zeta * zeta).sqrt());
            let c = 1.0 / (1.0 + t * t).sqrt();
            let s = c * t;
            let (wp, wq) = (w[p], w[q]);
            w[p] = wp * c - wq * s;
            w[q] = wp * s + wq * c;
            let (vp, vq) = (v[p], v[q]);
            v[p] = vp * c - vq * s;
            v[q] = vp * s + vq * c;
        }
        if !rotated {
            break;
        }
    }
    let mut order = [0usize, 1, 2];
    let norms = w.map(|c| c.length());
    order.sort_by(|&i, &j| norms[j].total_cmp(&norms[i]));
    let d = order.map(|i| norms[i]);
    let mut u = order.map(|i| w[i]);
    let vs = order.map(|i| v[i]);
    let tiny = d[0] * 1e-13;
    if d[0] == 0.0 {
        u = [DVec3::X, DVec3::Y, DVec3::Z];
    } else {
        u[0] /= d[0];
        if d[1] > tiny {
            u[1] /= d[1];
        } else {
            u[1] = u[0].any_orthonormal_vector();
        }
        u[2] = if d[2] > tiny {
            u[2] / d[2]
        } else {
            u[0].cross(u[1])
        };
    }
    (
        DMat3::from_cols(u[0], u[1], u[2]),
        d,
        DMat3::from_cols(vs[0], vs[1], vs[2]),
    )
}

/// Umeyama's least-squares similarity (with scale) or rigid transform (without) taking the
/// points `x` onto `y`, as evo's geometry.umeyama_alignment.
pub fn umeyama(x: &[DVec3], y: &[DVec3], with_scale: bool) -> Result<Sim3> {
    if x.len() != y.len() || x.is_empty() {
        return Err(Error::Invalid(format!(
            "alignment needs two equally long, non-empty point sets, got {} and {}",
            x.len(),
            y.len()
        )));
    }
    let n = x.len() as f64;
    let mx = x.iter().sum::<DVec3>() / n;
    let my = y.iter().sum::<DVec3>() / n;
    let sigma_x = x.iter().map(|p| (*p - mx).length_squared()).sum::<f64>() / n;
    let mut cov = DMat3::ZERO;
    for (a, b) in x.iter().zip(y) {
        let (dx, dy) = (*a - mx, *b - my);
        cov += DMat3::from_cols(dy * dx.x, dy * dx.y, dy * dx.z);
    }
    cov *= 1.0 / n;
    let (u, d, v) = svd3(cov);
    if d.iter().filter(|s| **s > f64::EPSILON).count() < 2 {
        return Err(Error::Invalid(format!("degenerate point configuration ({} poses, singular values {d:?}): the positions are static or collinear, so Umeyama alignment is not possible", x.len())));
    }
    let flip = u.determinant() * v.determinant() < 0.0;
    let s = DVec3::new(1.0, 1.0, if flip { -1.0 } else { 1.0 });
    let r = u * DMat3::from_diagonal(s) * v.transpose();
    let c = if with_scale {
        (d[0] * s.x + d[1] * s.y + d[2] * s.z) / sigma_x
    } else {
        1.0
    };
    Ok(Sim3 {
        r,
        t: my - r * mx * c,
        c,
    })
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
        pairs: est.len(),
        ate_errors,
        rpe_trans_errors: rpe_t,
        rpe_rot_errors_deg: rpe_r,
        rpe_rot_errors_are: rpe_are,
        gt_scaled: None,
        unscaled: None,
        scale_source: None,
        uncertainty: None,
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

    fn close(a: DMat3, b: DMat3, tol: f64) -> bool {
        (a - b).to_cols_array().iter().all(|v| v.abs() <= tol)
    }

    #[test]
    fn svd_reconstructs_including_rank_deficient() {
        let mats = [
            DMat3::from_cols_array(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.5, -7.0, 8.0, 0.1]),
            DMat3::from_cols_array(&[1.0, 2.0, 3.0, 2.0, 4.0, 6.0, 0.5, -1.0, 2.0]),
            DMat3::from_cols_array(&[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0]),
            rodrigues(DVec3::new(0.3, -2.0, 1.0)),
        ];
        for a in mats {
            let (u, d, v) = svd3(a);
            assert!(d[0] >= d[1] && d[1] >= d[2] && d[2] >= 0.0);
            assert!(
                close(
                    u * DMat3::from_diagonal(DVec3::from_array(d)) * v.transpose(),
                    a,
                    1e-14
                ),
                "{a}"
            );
            assert!(
                close(u.transpose() * u, DMat3::IDENTITY, 1e-14)
                    && close(v.transpose() * v, DMat3::IDENTITY, 1e-14)
            );
        }
    }

    #[test]
    fn umeyama_recovers_a_similarity_and_refuses_a_line() {
        let x: Vec<DVec3> = (0..10)
            .map(|i| DVec3::new(i as f64, (i * i) as f64 * 0.1, (i as f64).sin()))
            .collect();
        let truth = Sim3 {
            r: rodrigues(DVec3::new(0.2, 0.5, -0.3)),
            t: DVec3::new(1.0, -2.0, 3.0),
            c: 2.5,
        };
        let y: Vec<DVec3> = x.iter().map(|p| truth.apply_point(*p)).collect();
        let s = umeyama(&x, &y, true).unwrap();
        assert!(
            close(s.r, truth.r, 1e-12)
                && (s.t - truth.t).length() < 1e-11
                && (s.c - 2.5).abs() < 1e-12
        );
        // A mirrored copy needs the reflection guard: the result is a rotation.
        let mirrored: Vec<DVec3> = y.iter().map(|p| DVec3::new(p.x, p.y, -p.z)).collect();
        let s = umeyama(&x, &mirrored, true).unwrap();
        assert!((s.r.determinant() - 1.0).abs() < 1e-12);
        let line: Vec<DVec3> = (0..5).map(|i| DVec3::X * i as f64).collect();
        assert!(umeyama(&line, &line, true).is_err());
    }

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
