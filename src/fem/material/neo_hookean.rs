//! Neo-Hookean: `W = C10 (I1bar - 3) + (J - 1)^2 / D1`, so `mu = 2 C10`, `K = 2 / D1`.

use nalgebra::Matrix3;

use super::invariants::{self, InvariantDerivatives, IsochoricKinematics};
use super::volumetric::VolumetricPolynomial;
use super::{Hyperelastic, MaterialPoint, Tangent};

/// The decoupled neo-Hookean solid (CalculiX `*HYPERELASTIC, NEO HOOKE`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NeoHookean {
    /// `C10 = mu / 2` (MPa).
    pub c10: f64,
    pub volumetric: VolumetricPolynomial,
}

impl NeoHookean {
    /// From `C10` (MPa) and `D1` (1/MPa); parameters are checked by `MaterialModel::build`.
    pub fn new(c10: f64, d1: f64) -> Self {
        NeoHookean {
            c10,
            volumetric: VolumetricPolynomial::quadratic(d1),
        }
    }

    /// From the small-strain shear and bulk moduli (MPa): `C10 = mu / 2`, `D1 = 2 / K`.
    pub fn from_moduli(mu: f64, bulk: f64) -> Self {
        NeoHookean::new(0.5 * mu, 2.0 / bulk)
    }
}

impl NeoHookean {
    /// `W1, W2, W11, W12, W22` (constant for this model).
    fn derivatives(&self, _k: &IsochoricKinematics) -> InvariantDerivatives {
        InvariantDerivatives {
            w1: self.c10,
            ..Default::default()
        }
    }
}

impl Hyperelastic for NeoHookean {
    fn iso_energy(&self, f: &Matrix3<f64>, _at: &MaterialPoint) -> f64 {
        self.c10 * (invariants::i1bar(f) - 3.0)
    }

    fn iso_stress_tangent(&self, f: &Matrix3<f64>, _at: &MaterialPoint) -> (Matrix3<f64>, Tangent) {
        let k = IsochoricKinematics::new(f);
        let d = self.derivatives(&k);
        (k.stress(&d), k.tangent(&d))
    }

    fn iso_stress(&self, f: &Matrix3<f64>, _at: &MaterialPoint) -> Matrix3<f64> {
        invariants::first_invariant(f).1 * self.c10
    }

    fn volumetric(&self, j: f64) -> [f64; 3] {
        self.volumetric.evaluate(j)
    }

    fn small_strain_moduli(&self) -> (f64, f64) {
        (2.0 * self.c10, self.volumetric.bulk_modulus())
    }
}
