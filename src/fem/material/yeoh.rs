//! Yeoh (reduced polynomial of order 3):
//! `W = sum_i Ci0 (I1bar - 3)^i + sum_i (J - 1)^(2i) / Di`, i = 1..3, so `mu = 2 C10` and
//! `K = 2 / D1` (the higher volumetric terms have no second derivative at `J = 1`).

use nalgebra::Matrix3;

use super::invariants::{self, InvariantDerivatives, IsochoricKinematics};
use super::volumetric::VolumetricPolynomial;
use super::{Hyperelastic, MaterialPoint, Tangent};

/// The Yeoh solid (CalculiX `*HYPERELASTIC, YEOH`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Yeoh {
    /// `C10, C20, C30` (MPa).
    pub c: [f64; 3],
    pub volumetric: VolumetricPolynomial,
}

impl Yeoh {
    /// From `C10, C20, C30` (MPa) and `D1, D2, D3` (1/MPa; a `D2` or `D3` of 0 or infinity means
    /// no such term). Checked by `MaterialModel::build`.
    pub fn new(c: [f64; 3], d: [f64; 3]) -> Self {
        Yeoh {
            c,
            volumetric: VolumetricPolynomial::from_d(d),
        }
    }

    /// `[W, W1, W11]` as functions of `x = I1bar - 3`.
    fn polynomial(&self, x: f64) -> [f64; 3] {
        let [c1, c2, c3] = self.c;
        [
            x * (c1 + x * (c2 + x * c3)),
            c1 + x * (2.0 * c2 + 3.0 * c3 * x),
            2.0 * c2 + 6.0 * c3 * x,
        ]
    }
}

impl Yeoh {
    /// `W1, W2, W11, W12, W22` at the given invariants.
    fn derivatives(&self, k: &IsochoricKinematics) -> InvariantDerivatives {
        let [_, w1, w11] = self.polynomial(k.i1bar - 3.0);
        InvariantDerivatives {
            w1,
            w11,
            ..Default::default()
        }
    }
}

impl Hyperelastic for Yeoh {
    fn iso_energy(&self, f: &Matrix3<f64>, _at: &MaterialPoint) -> f64 {
        self.polynomial(invariants::i1bar(f) - 3.0)[0]
    }

    fn iso_stress_tangent(&self, f: &Matrix3<f64>, _at: &MaterialPoint) -> (Matrix3<f64>, Tangent) {
        let k = IsochoricKinematics::new(f);
        let d = self.derivatives(&k);
        (k.stress(&d), k.tangent(&d))
    }

    fn iso_stress(&self, f: &Matrix3<f64>, _at: &MaterialPoint) -> Matrix3<f64> {
        let (i1bar, g1) = invariants::first_invariant(f);
        g1 * self.polynomial(i1bar - 3.0)[1]
    }

    fn volumetric(&self, j: f64) -> [f64; 3] {
        self.volumetric.evaluate(j)
    }

    fn small_strain_moduli(&self) -> (f64, f64) {
        (2.0 * self.c[0], self.volumetric.bulk_modulus())
    }
}
