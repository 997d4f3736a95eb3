//! What fusion back-ends take from the per-pair covariances: the eigenvalue floor that makes a
//! singular covariance invertible, the information matrix of a g2o `EDGE_SE3:QUAT`, and the
//! first-order propagation of the pose covariance along the trajectory.
//!
//! Covariances are over (tx, ty, tz, rx, ry, rz): a motion's translation and rotation vector,
//! the parameters the samples have (spec section 6: R = exp(r), the translation as is).
//! Matrices are row-major arrays.

use glam::DVec3;

use crate::arch::POSE_STD;
use crate::geometry::matrix::{
    add, block_diag, congruence, identity, set_block, symmetric_eigen, transpose, Mat, Mat6,
};
use crate::geometry::{right_jacobian, rodrigues, skew, Pose};

/// Before a covariance is inverted, its eigenvalues in the network's normalised units
/// (translation / 0.13 m, rotation / 0.013 rad: `POSE_STD`, where both parts are of one size)
/// are raised to at least this: a std of 1e-3 normalised units, 0.13 mm and 0.013 mrad. A
/// singular covariance (fewer than 7 samples, identical samples, TartanVO's single sample)
/// then still has an information matrix; a covariance of 7 or more distinct samples of the
/// network is far above it.
pub const EIGENVALUE_FLOOR: f64 = 1e-6;

/// The inverse of the covariance `s` after its eigenvalues, in the units `units` (the std of
/// each parameter that counts as 1), are raised to at least [`EIGENVALUE_FLOOR`]; and whether
/// any had to be.
pub fn regularised_inverse<const N: usize>(s: &Mat<N>, units: &[f64; N]) -> (Mat<N>, bool) {
    let scaled: Mat<N> =
        std::array::from_fn(|i| std::array::from_fn(|j| s[i][j] / (units[i] * units[j])));
    let (values, vectors) = symmetric_eigen(&scaled);
    let raised = values.iter().any(|&l| l < EIGENVALUE_FLOOR);
    let inverse = std::array::from_fn(|i| {
        std::array::from_fn(|j| {
            (0..N)
                .map(|k| vectors[i][k] * vectors[j][k] / values[k].max(EIGENVALUE_FLOOR))
                .sum::<f64>()
                / (units[i] * units[j])
        })
    });
    (inverse, raised)
}

/// The information matrix of a g2o `EDGE_SE3:QUAT` whose measurement is the motion `mean`
/// (t, r) with covariance `cov` (both in one frame), in g2o's own error convention: the error
/// of a relative pose X is (translation, vector part of the unit quaternion with w >= 0) of
/// Z^-1 X, Z the measurement. To first order about the mean that error is G (dt, dr) with
/// G = blockdiag(R^T, J_r(r) / 2) (R = exp(r), J_r the right Jacobian of SO(3)), so the
/// information is G^-T S^-1 G^-1, S^-1 the regularised inverse of `cov`. Also returns whether
/// the floor raised an eigenvalue.
pub fn g2o_information(mean: &[f64; 6], cov: &Mat6) -> (Mat6, bool) {
    let r = DVec3::new(mean[3], mean[4], mean[5]);
    let (information, raised) = regularised_inverse(cov, &POSE_STD);
    let g_inverse = block_diag(rodrigues(r), right_jacobian(r).inverse() * 2.0);
    (congruence(&transpose(&g_inverse), &information), raised)
}

/// The covariance of every pose of a trajectory, propagated to first order from the
/// covariances of its motions, taken as independent. `poses` are the composed poses (one more
/// than the motions), `motions` the (t, r) each step composes, all in one frame. A pose's error
/// is (dp, dth) in the frame of the first pose: p = p^ + dp, R = exp(dth) R^. Step n maps it
/// through the SE(3) adjoint of the step's translation and adds the motion's error:
///   dth' = dth + R_{n+1} J_r(r_n) dr
///   dp'  = dp - [R_n t_n]x dth + R_n dt
/// so S' = A S A^T + B C B^T with A = [[I, -[R_n t_n]x], [0, I]], B = blockdiag(R_n,
/// R_{n+1} J_r(r_n)). The first pose has no error.
pub fn propagate(poses: &[Pose], motions: &[[f64; 6]], covariances: &[Mat6]) -> Vec<Mat6> {
    let mut sigma = [[0.0; 6]; 6];
    let mut out = vec![sigma];
    for ((step, m), c) in poses.windows(2).zip(motions).zip(covariances) {
        sigma = propagate_step(&sigma, &step[0], &step[1], m, c);
        out.push(sigma);
    }
    out
}

/// One step of [`propagate`]: the covariance of `next` = `pose` composed with motion `m` of
/// covariance `c`, from `sigma`, the covariance of `pose` (a live stream's way).
pub fn propagate_step(sigma: &Mat6, pose: &Pose, next: &Pose, m: &[f64; 6], c: &Mat6) -> Mat6 {
    let mut a = identity::<6>();
    set_block(&mut a, 0, 3, -skew(pose.r * DVec3::new(m[0], m[1], m[2])));
    let b = block_diag(
        pose.r,
        next.r * right_jacobian(DVec3::new(m[3], m[4], m[5])),
    );
    add(&congruence(&a, sigma), &congruence(&b, c))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::matrix::mul;
    use crate::geometry::matrix::tests::{close, spd};
    use crate::geometry::Trajectory;

    #[test]
    fn regularised_inverse_is_the_inverse_above_the_floor() {
        let s = spd().map(|row| row.map(|v| v * 1e-3));
        let (inv, raised) = regularised_inverse(&s, &POSE_STD);
        assert!(!raised);
        assert!(close(&mul(&s, &inv), &identity::<6>(), 1e-12));
        // Zero covariance: the floor in normalised units.
        let (inv, raised) = regularised_inverse(&[[0.0; 6]; 6], &POSE_STD);
        assert!(raised);
        let want: Mat6 = std::array::from_fn(|i| {
            std::array::from_fn(|j| {
                if i == j {
                    1.0 / (EIGENVALUE_FLOOR * POSE_STD[i] * POSE_STD[i])
                } else {
                    0.0
                }
            })
        });
        assert!(close(&inv, &want, 1e-15));
    }

    /// The propagated covariance against Monte Carlo: motions drawn around their means, the
    /// trajectory composed, the empirical covariance of (position, rotation error).
    #[test]
    fn propagation_matches_monte_carlo() {
        let means = [
            [0.5, 0.1, 1.0, 0.02, -0.3, 0.05],
            [0.2, -0.1, 1.2, -0.01, 0.4, 0.02],
            [-0.3, 0.05, 0.8, 0.03, 0.2, -0.04],
        ];
        let c = spd().map(|row| row.map(|v| v * 1e-6));
        let chol = cholesky(&c);
        let mut nominal = Trajectory::new();
        means.iter().for_each(|m| nominal.push(m));
        let poses = nominal.ned().to_vec();
        let want = propagate(&poses, &means, &[c; 3]);
        let mut gen = crate::model::sampler::X0Generator::new(3);
        let n = 40000;
        let last = poses[3];
        let mut acc = [[0.0; 6]; 6];
        for _ in 0..n {
            let mut t = Trajectory::new();
            for m in &means {
                let z = gen.sample().map(|v| v as f64); // first three are N(0, 1)
                let w = gen.sample().map(|v| v as f64);
                let z = [z[0], z[1], z[2], w[0], w[1], w[2]];
                let d: [f64; 6] = std::array::from_fn(|i| (0..6).map(|k| chol[i][k] * z[k]).sum());
                t.push(&std::array::from_fn(|i| m[i] + d[i]));
            }
            let p = t.ned()[3];
            let dp = p.t - last.t;
            let e = p.r * last.r.transpose();
            let dth = DVec3::new(
                e.y_axis.z - e.z_axis.y,
                e.z_axis.x - e.x_axis.z,
                e.x_axis.y - e.y_axis.x,
            ) / 2.0;
            let x = [dp.x, dp.y, dp.z, dth.x, dth.y, dth.z];
            for i in 0..6 {
                for j in 0..6 {
                    acc[i][j] += x[i] * x[j] / n as f64;
                }
            }
        }
        // Monte Carlo error of a covariance entry: about sqrt(2 / n) of the diagonal scale.
        assert!(close(&acc, &want[3], 0.03), "{acc:?}\nvs\n{:?}", want[3]);
    }

    fn cholesky(s: &Mat6) -> Mat6 {
        let mut l = [[0.0; 6]; 6];
        for i in 0..6 {
            for j in 0..=i {
                let sum: f64 = (0..j).map(|k| l[i][k] * l[j][k]).sum();
                l[i][j] = if i == j {
                    (s[i][i] - sum).sqrt()
                } else {
                    (s[i][j] - sum) / l[j][j]
                };
            }
        }
        l
    }
}
