//! Transversely isotropic skeletal muscle: an isotropic neo-Hookean matrix plus passive and active
//! fibre terms along the reference unit fibre direction `a0`.
//!
//! ```text
//! W = C10 (I1bar - 3) + (J - 1)^2 / D1                    matrix (decoupled, as neo-Hookean)
//!   + E_f(a) / 8 * g(I4 - 1)                              passive fibres, tension only
//!   + a * sigma_max / lambda_opt * integral_1^lambda f(s) ds   active fibres
//! I4 = a0 . C a0 = lambda^2,   E_f(a) = E_rest + a (E_active - E_rest)
//! ```
//!
//! * **Full, not isochoric, fibre stretch.** `I4` is the full invariant `a0 . C a0`. With the
//!   isochoric `I4bar = J^(-2/3) I4` a compressible anisotropic solid under hydrostatic tension
//!   stays spherical and its fibres carry no load, which is unphysical (Sansour 2008, Eur J Mech
//!   A/Solids 27:28-39; Helfenstein et al. 2010, Int J Solids Struct 47:2056-2061; Nolan et al.
//!   2014, J Mech Behav Biomed Mater 39:48-60). The fibre moduli are of
//!   the order of the matrix shear modulus, far below `K`, so keeping the fibre terms out of the
//!   element's mean-dilatation treatment causes no locking; near incompressibility `I4 = I4bar`.
//! * **Fibre stiffness.** `E_f` is the tangent modulus `dS_ff / dE_ff` of the passive fibre term
//!   (second Piola-Kirchhoff fibre stress over Green-Lagrange fibre strain `E_ff = (I4 - 1)/2`),
//!   which equals the small-strain Young's modulus along the fibre contributed by the fibres. It
//!   rises linearly with activation from 6 kPa at rest to 110 kPa fully active (the defaults of
//!   [`super::tissue`]): the relaxed and contracted muscle moduli of about 6.2 and 110 kPa that
//!   Duck (1990, Physical Properties of Tissue) tabulates and face models such as Nazari et al.
//!   (2010) use.
//! * **Tension only, smoothly.** `g(x) = 0` for `x <= 0`, `x^2` for `x >= delta` (the sharp
//!   tension-only St. Venant-Kirchhoff fibre, `S_ff = E_f E_ff`), and in between the quintic
//!   `delta^2 (3 t^3 - 3 t^4 + t^5)`, `t = x / delta`, which matches value, slope and curvature at
//!   both ends and is convex: `g` is C2, so the stress is C1 and the tangent continuous through
//!   `I4 = 1`, which Newton needs. `delta` = [`FIBRE_SMOOTHING`] (0.01 in `I4 - 1`, i.e. 0.5 %
//!   fibre strain); beyond it the fibre stress and tangent are exactly the sharp ones.
//! * **Active stress as energy.** The fibre's Cauchy stress is
//!   `a sigma_max f(lambda) lambda / (lambda_opt J)` (`f(lambda_opt) = 1`, so it is `sigma_max` at
//!   the optimal length), the form of Blemker, Pinsky & Delp (2005, J Biomech 38:657-665); it is
//!   derived from an energy so the tangent stays symmetric. Blemker's active force-length curve is
//!   piecewise quadratic, zero outside `[0.4, 1.6] lambda_opt` but only C0 at its joints; here
//!   `f = (1 - u^2)^2`, `u = (lambda / lambda_opt - 1) / w`, `w` = [`FORCE_LENGTH_WIDTH`] = 0.6:
//!   the same support, C1, so the tangent is continuous.
//! * **Descending limb.** Beyond the optimal stretch the active stress falls with stretch, so the
//!   along-fibre tangent of an active fibre is `E_f + a sigma_max f'(lambda)` (plus the matrix),
//!   and `f'` reaches -2.6 at `u = 1/sqrt(3)`. With the defaults (`sigma_max` = 0.3 MPa) it turns
//!   negative once an active fibre is stretched about 4-5 % past its optimal length. That is the
//!   physical Hill-type instability, not a bug: the element tangent can then be indefinite, so the
//!   solver must not assume it is positive definite. Shortening muscle (the usual case in facial
//!   expressions) is on the stable ascending limb.
//! * Without a fibre direction (or with a zero vector) the fibre terms vanish and the material is
//!   the neo-Hookean matrix. Activation is clamped to [0, 1] (NaN reads as 0).

use nalgebra::{Matrix3, Vector3};

use super::invariants::{self, InvariantDerivatives, IsochoricKinematics};
use super::volumetric::VolumetricPolynomial;
use super::{Hyperelastic, MaterialPoint, Tangent};

/// Width of the tension-only transition of the passive fibre term, in `I4 - 1`.
pub const FIBRE_SMOOTHING: f64 = 0.01;
/// Half-width of the active force-length curve, as a fraction of the optimal stretch.
pub const FORCE_LENGTH_WIDTH: f64 = 0.6;

/// A transversely isotropic, activatable muscle (see the module documentation for the energy).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Muscle {
    /// Matrix `C10` (MPa).
    pub c10: f64,
    pub volumetric: VolumetricPolynomial,
    /// Passive fibre modulus at activation 0 (MPa).
    pub fibre_modulus_rest: f64,
    /// Fibre modulus at activation 1 (MPa).
    pub fibre_modulus_active: f64,
    /// Peak active fibre stress at the optimal stretch and activation 1 (MPa).
    pub max_active_stress: f64,
    /// Fibre stretch (relative to the reference configuration) of peak active force.
    pub optimal_stretch: f64,
    /// Half-width of the force-length curve, a fraction of `optimal_stretch`.
    pub force_length_width: f64,
}

/// The fibre energy and its first two derivatives with respect to `I4`.
struct FibreEnergy {
    psi: f64,
    d_psi: f64,
    d2_psi: f64,
}

impl Muscle {
    /// From the matrix `C10` (MPa), `D1` (1/MPa), the fibre modulus at rest and fully active
    /// (MPa) and the peak active stress (MPa); optimal stretch 1 (the reference configuration is
    /// at optimal length) and force-length width [`FORCE_LENGTH_WIDTH`]. Checked by
    /// `MaterialModel::build`.
    pub fn new(
        c10: f64,
        d1: f64,
        fibre_modulus_rest: f64,
        fibre_modulus_active: f64,
        max_active_stress: f64,
    ) -> Self {
        Muscle {
            c10,
            volumetric: VolumetricPolynomial::quadratic(d1),
            fibre_modulus_rest,
            fibre_modulus_active,
            max_active_stress,
            optimal_stretch: 1.0,
            force_length_width: FORCE_LENGTH_WIDTH,
        }
    }

    /// The passive fibre modulus `E_f(a)` (MPa) at activation `a` (clamped to [0, 1]).
    pub fn fibre_modulus(&self, activation: f64) -> f64 {
        let a = clamp_activation(activation);
        self.fibre_modulus_rest + a * (self.fibre_modulus_active - self.fibre_modulus_rest)
    }

    /// The active force-length factor `f(lambda)` (1 at the optimal stretch).
    pub fn force_length(&self, stretch: f64) -> f64 {
        self.force_length_terms(stretch)[1]
    }

    /// `[integral_1^lambda f ds, f, f']` of the force-length curve.
    fn force_length_terms(&self, stretch: f64) -> [f64; 3] {
        let (lo, w) = (self.optimal_stretch, self.force_length_width);
        let antiderivative = |u: f64| {
            let u = u.clamp(-1.0, 1.0);
            lo * w * (u - 2.0 / 3.0 * u.powi(3) + 0.2 * u.powi(5))
        };
        let u_of = |s: f64| (s / lo - 1.0) / w;
        let u = u_of(stretch);
        let integral = antiderivative(u) - antiderivative(u_of(1.0));
        if u.abs() >= 1.0 {
            return [integral, 0.0, 0.0];
        }
        let one_minus = 1.0 - u * u;
        [
            integral,
            one_minus * one_minus,
            -4.0 * u * one_minus / (lo * w),
        ]
    }

    fn fibre_energy(&self, i4: f64, activation: f64) -> FibreEnergy {
        let a = clamp_activation(activation);
        let [g, dg, d2g] = smooth_ramp_squared(i4 - 1.0, FIBRE_SMOOTHING);
        let e = self.fibre_modulus(a) / 8.0;
        let mut out = FibreEnergy {
            psi: e * g,
            d_psi: e * dg,
            d2_psi: e * d2g,
        };
        // Per unit optimal stretch, so that the Cauchy stress at the optimal length is sigma_max.
        let active = a * self.max_active_stress / self.optimal_stretch;
        if active != 0.0 {
            let lambda = i4.sqrt();
            let [integral, fl, dfl] = self.force_length_terms(lambda);
            out.psi += active * integral;
            out.d_psi += active * fl / (2.0 * lambda);
            out.d2_psi += active * (dfl / (4.0 * lambda * lambda) - fl / (4.0 * lambda.powi(3)));
        }
        out
    }

    fn matrix_derivatives(&self) -> InvariantDerivatives {
        InvariantDerivatives {
            w1: self.c10,
            ..Default::default()
        }
    }
}

fn clamp_activation(a: f64) -> f64 {
    if a.is_nan() {
        0.0
    } else {
        a.clamp(0.0, 1.0)
    }
}

/// The unit reference fibre direction, if there is a usable one.
fn unit_fibre(at: &MaterialPoint) -> Option<Vector3<f64>> {
    let a0 = at.fibre?;
    let n = a0.norm();
    (n > 1e-12 && n.is_finite()).then(|| a0 / n)
}

/// `[g, g', g'']` of the C2 tension-only ramp `g ~ max(x, 0)^2` (see the module documentation).
fn smooth_ramp_squared(x: f64, delta: f64) -> [f64; 3] {
    if x <= 0.0 {
        [0.0, 0.0, 0.0]
    } else if x < delta {
        let t = x / delta;
        let t2 = t * t;
        [
            delta * delta * t2 * t * (3.0 - 3.0 * t + t2),
            delta * t2 * (9.0 - 12.0 * t + 5.0 * t2),
            t * (18.0 - 36.0 * t + 20.0 * t2),
        ]
    } else {
        [x * x, 2.0 * x, 2.0]
    }
}

impl Hyperelastic for Muscle {
    fn iso_energy(&self, f: &Matrix3<f64>, at: &MaterialPoint) -> f64 {
        let matrix = self.c10 * (invariants::i1bar(f) - 3.0);
        match unit_fibre(at) {
            Some(a0) => {
                matrix
                    + self
                        .fibre_energy((f * a0).norm_squared(), at.activation)
                        .psi
            }
            None => matrix,
        }
    }

    fn iso_stress_tangent(&self, f: &Matrix3<f64>, at: &MaterialPoint) -> (Matrix3<f64>, Tangent) {
        let k = IsochoricKinematics::new(f);
        let d = self.matrix_derivatives();
        let (mut p, mut a) = (k.stress(&d), k.tangent(&d));
        if let Some(a0) = unit_fibre(at) {
            let fa0 = f * a0;
            let fib = self.fibre_energy(fa0.norm_squared(), at.activation);
            // dI4/dF = 2 (F a0) a0^T; d2 I4 / dF_ij dF_kl = 2 delta_ik a0_j a0_l.
            let n = fa0 * a0.transpose() * 2.0;
            p += n * fib.d_psi;
            let nv = invariants::vec9(&n);
            a += nv * (nv * fib.d2_psi).transpose();
            let a0a0 = a0 * a0.transpose();
            invariants::add_kronecker_with_identity(&mut a, &a0a0, 2.0 * fib.d_psi);
        }
        (p, a)
    }

    fn uses_fibres(&self) -> bool {
        true
    }

    fn iso_stress(&self, f: &Matrix3<f64>, at: &MaterialPoint) -> Matrix3<f64> {
        // The matrix is neo-Hookean (`W2 = 0`): its stress is `W1 G1`.
        let mut p = invariants::first_invariant(f).1 * self.matrix_derivatives().w1;
        if let Some(a0) = unit_fibre(at) {
            let fa0 = f * a0;
            let fib = self.fibre_energy(fa0.norm_squared(), at.activation);
            p += fa0 * a0.transpose() * (2.0 * fib.d_psi);
        }
        p
    }

    fn volumetric(&self, j: f64) -> [f64; 3] {
        self.volumetric.evaluate(j)
    }

    /// The matrix moduli (the fibres add `E_f` along the fibre only).
    fn small_strain_moduli(&self) -> (f64, f64) {
        (2.0 * self.c10, self.volumetric.bulk_modulus())
    }
}
