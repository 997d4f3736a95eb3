//! The alignment evo applies before ATE and RPE: a similarity transform fitted by Umeyama's
//! method, on a 3x3 SVD by one-sided Jacobi.

use glam::{DMat3, DVec3};

use crate::error::{Error, Result};
use crate::geometry::Pose;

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
}
