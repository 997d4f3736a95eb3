//! Small square matrices as row-major arrays, for the 6x6 covariances over (tx, ty, tz, rx, ry,
//! rz): products, congruence A S A^T, blocks, the symmetric eigen decomposition.

use glam::DMat3;

/// A square matrix, row-major: `m[row][column]`.
pub type Mat<const N: usize> = [[f64; N]; N];
/// A covariance or information matrix over (tx, ty, tz, rx, ry, rz).
pub type Mat6 = Mat<6>;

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

/// Sets the 3x3 block of `m` whose top-left entry is (row, col) to `b`.
pub fn set_block(m: &mut Mat6, row: usize, col: usize, b: DMat3) {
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

/// The 21 entries on and above the diagonal, row by row.
pub fn upper_triangle(m: &Mat6) -> Vec<f64> {
    (0..6).flat_map(|i| (i..6).map(move |j| m[i][j])).collect()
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

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// Whether every entry of `a` is within `tol` times the largest entry of `b` of `b`'s.
    pub(crate) fn close<const N: usize>(a: &Mat<N>, b: &Mat<N>, tol: f64) -> bool {
        let scale = b.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
        a.iter()
            .flatten()
            .zip(b.iter().flatten())
            .all(|(x, y)| (x - y).abs() <= tol * scale)
    }

    /// A fixed symmetric positive definite matrix with a spread of eigenvalues.
    pub(crate) fn spd() -> Mat6 {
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
}
