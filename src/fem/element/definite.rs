//! Projection of an element stiffness onto the positive semi-definite matrices.
//!
//! A hyperelastic element's exact tangent is indefinite wherever the element is compressed or
//! its volumetric pressure is large (the geometric stress term and `U' d2J`), even though the
//! assembled tangent at a stable equilibrium is positive definite. Newton directions from an
//! indefinite tangent need not descend in energy: on soft, thread-loaded tissue they overshoot,
//! turn elements inside out and force load cutbacks, and every indefinite matrix costs a failed
//! Cholesky before the LDLT fallback. Clamping each element's negative eigenvalues to zero
//! (Teran, Sifakis, Irving & Fedkiw 2005, "Robust quasistatic finite elements and flesh
//! simulation", SCA) keeps the assembled tangent positive semi-definite, so every direction is a
//! descent direction; the residual stays exact, so the converged answer does not change, and
//! quasi-Newton updates recover the curvature that the clamp removes.

use nalgebra::{DMatrix, SymmetricEigen};

use super::MAX_DOFS;

/// Tolerance of the positive-definiteness test, relative to the largest diagonal entry: an
/// element whose eigenvalues all exceed `-SHIFT * max |K_ii|` is kept exact. Rigid-body modes
/// are zero only to round-off, so the tolerance must be well above 1e-16; slightly negative
/// curvature is harmless to Newton and keeping it exact keeps convergence fast. Much smaller
/// values project most element evaluations for nothing (slower); at 1e-2 too much negative
/// curvature is left and the cheek-thread solve needs load cutbacks again.
const SHIFT: f64 = 1e-4;

/// Projects the leading `nd x nd` block of the row-major `stiffness` onto the positive
/// semi-definite matrices in place (negative eigenvalues clamped to zero). Returns whether it
/// had to change anything.
pub fn project_semidefinite(stiffness: &mut [f64; MAX_DOFS * MAX_DOFS], nd: usize) -> bool {
    let k = DMatrix::from_fn(nd, nd, |i, j| {
        0.5 * (stiffness[i * MAX_DOFS + j] + stiffness[j * MAX_DOFS + i])
    });
    let scale = (0..nd).map(|i| k[(i, i)].abs()).fold(0.0, f64::max);
    if scale == 0.0 || !scale.is_finite() {
        return false;
    }
    let shifted = &k + DMatrix::identity(nd, nd) * (SHIFT * scale);
    if shifted.cholesky().is_some() {
        return false;
    }
    let eigen = SymmetricEigen::new(k);
    let clamped = eigen.eigenvalues.map(|l| l.max(0.0));
    let q = &eigen.eigenvectors;
    let projected = q * DMatrix::from_diagonal(&clamped) * q.transpose();
    for i in 0..nd {
        for j in 0..nd {
            stiffness[i * MAX_DOFS + j] = projected[(i, j)];
        }
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    fn matrix(nd: usize, f: impl Fn(usize, usize) -> f64) -> Box<[f64; MAX_DOFS * MAX_DOFS]> {
        let mut k = Box::new([0.0; MAX_DOFS * MAX_DOFS]);
        for i in 0..nd {
            for j in 0..nd {
                k[i * MAX_DOFS + j] = f(i, j);
            }
        }
        k
    }

    #[test]
    fn a_definite_matrix_is_left_alone() {
        let f = |i: usize, j: usize| {
            if i == j {
                4.0
            } else {
                1.0 / (1.0 + (i + j) as f64)
            }
        };
        let mut k = matrix(6, f);
        let before = k.clone();
        assert!(!project_semidefinite(&mut k, 6));
        assert_eq!(k[..], before[..]);
    }

    #[test]
    fn negative_eigenvalues_are_clamped_and_the_rest_kept() {
        // diag(3, -2) rotated by 30 degrees: the projection must give 3 v v^T, v = (cos, sin).
        let (c, s) = (30f64.to_radians().cos(), 30f64.to_radians().sin());
        let a = |i: usize, j: usize| {
            let v = [[c, -s], [s, c]];
            3.0 * v[i][0] * v[j][0] - 2.0 * v[i][1] * v[j][1]
        };
        let mut k = matrix(2, a);
        assert!(project_semidefinite(&mut k, 2));
        let expected = [[3.0 * c * c, 3.0 * c * s], [3.0 * s * c, 3.0 * s * s]];
        for i in 0..2 {
            for j in 0..2 {
                // Measured 4.4e-16: bound 10 ulp of 3.
                assert!((k[i * MAX_DOFS + j] - expected[i][j]).abs() < 5e-15);
            }
        }
    }
}
