//! Per-pair covariances and what fusion back-ends take from them: the camera frame, the
//! eigenvalue floor that makes a singular covariance invertible, the information matrix of a
//! g2o `EDGE_SE3:QUAT`, and the first-order propagation of the pose covariance along the
//! trajectory.
//!
//! Covariances are over (tx, ty, tz, rx, ry, rz): a motion's translation and rotation vector,
//! the parameters the samples have (spec section 6: R = exp(r), the translation as is).
//! Matrices are row-major arrays.

use glam::{DMat3, DVec3};

use crate::geometry::{right_jacobian, rodrigues, skew, Pose, NED_TO_CAMERA};
use crate::model::sampler::POSE_STD;

/// A square matrix, row-major: `m[row][column]`.
pub type Mat<const N: usize> = [[f64; N]; N];
/// A covariance or information matrix over (tx, ty, tz, rx, ry, rz).
pub type Mat6 = Mat<6>;

/// The axis names of a motion, in the order of its parameters and of the CSV columns.
pub const AXES: [&str; 6] = ["tx", "ty", "tz", "rx", "ry", "rz"];

/// Before a covariance is inverted, its eigenvalues in the network's normalised units
/// (translation / 0.13 m, rotation / 0.013 rad: `POSE_STD`, where both parts are of one size)
/// are raised to at least this: a std of 1e-3 normalised units, 0.13 mm and 0.013 mrad. A
/// singular covariance (fewer than 7 samples, identical samples, TartanVO's single sample)
/// then still has an information matrix; a covariance of 7 or more distinct samples of the
/// network is far above it.
pub const EIGENVALUE_FLOOR: f64 = 1e-6;

pub fn identity<const N: usize>() -> Mat<N> {
    std::array::from_fn(|i| std::array::from_fn(|j| if i == j { 1.0 } else { 0.0 }))
}

pub fn transpose<const N: usize>(a: &Mat<N>) -> Mat<N> {
    std::array::from_fn(|i| std::array::from_fn(|j| a[j][i]))
}

pub fn mul<const N: usize>(a: &Mat<N>, b: &Mat<N>) -> Mat<N> {
    std::array::from_fn(|i| std::array::from_fn(|j| (0..N).map(|k| a[i][k] * b[k][j]).sum()))
}

pub fn add<const N: usize>(a: &Mat<N>, b: &Mat<N>) -> Mat<N> {
    std::array::from_fn(|i| std::array::from_fn(|j| a[i][j] + b[i][j]))
}

/// A S A^T: the covariance of A x when S is that of x.
pub fn congruence<const N: usize>(a: &Mat<N>, s: &Mat<N>) -> Mat<N> {
    mul(&mul(a, s), &transpose(a))
}

/// The 3x3 block of `m` whose top-left entry is (row, col).
pub fn block(m: &Mat6, row: usize, col: usize) -> Mat<3> {
    std::array::from_fn(|i| std::array::from_fn(|j| m[row + i][col + j]))
}

fn set_block(m: &mut Mat6, row: usize, col: usize, b: DMat3) {
    for i in 0..3 {
        for j in 0..3 {
            m[row + i][col + j] = b.col(j)[i];
        }
    }
}

/// [[a, 0], [0, b]].
pub fn block_diag(a: DMat3, b: DMat3) -> Mat6 {
    let mut m = [[0.0; 6]; 6];
    set_block(&mut m, 0, 0, a);
    set_block(&mut m, 3, 3, b);
    m
}

/// J S J^T with J = blockdiag(M, M), M = [`NED_TO_CAMERA`]: a covariance of NED motions as one
/// of the same motions in the camera frame (M maps translations and rotation vectors alike).
pub fn ned_to_camera(s: &Mat6) -> Mat6 {
    congruence(&block_diag(NED_TO_CAMERA, NED_TO_CAMERA), s)
}

/// Eigenvalues and eigenvectors of a symmetric matrix by cyclic Jacobi rotations (accurate to
/// rounding for the small matrices here): `vectors[i][k]` is component i of the eigenvector of
/// `values[k]`.
pub fn symmetric_eigen<const N: usize>(s: &Mat<N>) -> ([f64; N], Mat<N>) {
    let mut a = *s;
    let mut v = identity::<N>();
    let total: f64 = a.iter().flatten().map(|x| x * x).sum();
    for _sweep in 0..64 {
        let off: f64 = (0..N)
            .flat_map(|i| (0..N).filter(move |&j| j != i).map(move |j| (i, j)))
            .map(|(i, j)| a[i][j] * a[i][j])
            .sum();
        if off <= 1e-36 * total {
            break;
        }
        for p in 0..N {
            for q in p + 1..N {
                if a[p][q] == 0.0 {
                    continue;
                }
                // The rotation that zeroes a[p][q] (Numerical Recipes' jacobi).
                let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for row in a.iter_mut() {
                    let (x, y) = (row[p], row[q]);
                    row[p] = c * x - s * y;
                    row[q] = s * x + c * y;
                }
                let (row_p, row_q) = (a[p], a[q]);
                a[p] = std::array::from_fn(|k| c * row_p[k] - s * row_q[k]);
                a[q] = std::array::from_fn(|k| s * row_p[k] + c * row_q[k]);
                for row in v.iter_mut() {
                    let (x, y) = (row[p], row[q]);
                    row[p] = c * x - s * y;
                    row[q] = s * x + c * y;
                }
            }
        }
    }
    (std::array::from_fn(|k| a[k][k]), v)
}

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
        let (pose, next) = (step[0], step[1]);
        let mut a = identity::<6>();
        set_block(&mut a, 0, 3, -skew(pose.r * DVec3::new(m[0], m[1], m[2])));
        let b = block_diag(
            pose.r,
            next.r * right_jacobian(DVec3::new(m[3], m[4], m[5])),
        );
        sigma = add(&congruence(&a, &sigma), &congruence(&b, c));
        out.push(sigma);
    }
    out
}

/// The 21 entries on and above the diagonal, row by row.
pub fn upper_triangle(m: &Mat6) -> Vec<f64> {
    (0..6).flat_map(|i| (i..6).map(move |j| m[i][j])).collect()
}

/// Column names `c_A_B` of the entries (row A, column B) that `pairs` lists.
pub fn column_names(pairs: impl Iterator<Item = (usize, usize)>) -> Vec<String> {
    pairs
        .map(|(i, j)| format!("c_{}_{}", AXES[i], AXES[j]))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Trajectory;

    fn close<const N: usize>(a: &Mat<N>, b: &Mat<N>, tol: f64) -> bool {
        let scale = b.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
        a.iter()
            .flatten()
            .zip(b.iter().flatten())
            .all(|(x, y)| (x - y).abs() <= tol * scale)
    }

    /// A fixed symmetric positive definite matrix with a spread of eigenvalues.
    fn spd() -> Mat6 {
        let l: Mat6 = std::array::from_fn(|i| {
            std::array::from_fn(|j| {
                if j > i {
                    0.0
                } else {
                    ((i * 7 + j * 3) % 5) as f64 * 0.1 + if i == j { 0.5 + i as f64 } else { 0.0 }
                }
            })
        });
        mul(&l, &transpose(&l))
    }

    #[test]
    fn eigen_decomposition_reconstructs() {
        for s in [spd(), [[0.0; 6]; 6], identity::<6>()] {
            let (values, v) = symmetric_eigen(&s);
            let d: Mat6 = std::array::from_fn(|i| {
                std::array::from_fn(|j| if i == j { values[i] } else { 0.0 })
            });
            assert!(close(&mul(&mul(&v, &d), &transpose(&v)), &s, 1e-14));
            assert!(close(&mul(&transpose(&v), &v), &identity::<6>(), 1e-14));
        }
    }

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

    #[test]
    fn camera_covariance_permutes_the_axes() {
        let mut s = [[0.0; 6]; 6];
        s[0][0] = 4.0; // NED x (forward) is camera z
        s[5][5] = 9.0; // NED yaw (about down) is camera ry
        s[0][5] = 1.0;
        s[5][0] = 1.0;
        let c = ned_to_camera(&s);
        assert_eq!((c[2][2], c[4][4], c[2][4], c[4][2]), (4.0, 9.0, 1.0, 1.0));
        assert_eq!(c.iter().flatten().sum::<f64>(), 15.0);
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
