//! Hyperelastic materials behind one trait: energy, stress and tangent (as in fenris).
//!
//! Every material splits its strain energy into a volumetric part `U(J)` and the rest, `W_iso(F)`
//! (isochoric invariants, plus the fibre terms of anisotropic materials):
//! `W(F) = W_iso(F) + U(J)`, `J = det F`. The element treats `U` with one dilatation per element
//! (mean dilatation), which is what keeps nearly incompressible tissue from locking.
//!
//! Stresses are first Piola-Kirchhoff `P = dW/dF` (MPa); tangents are `A = dP/dF` as 9x9 matrices
//! over `vec(F)` in column-major order: index `i + 3 * j` for `F[(i, j)]` (nalgebra's storage).
//!
//! `W_iso` is evaluated at the element's own `F`; it need not be isochoric: the muscle's fibre
//! terms use the full fibre stretch (see [`muscle`] for why). Their moduli are of the order of the
//! shear modulus, so leaving them out of the mean-dilatation treatment does not lock.
//!
//! Implementations: [`NeoHookean`] (also the large-strain form of the linear elastic model),
//! [`MooneyRivlin`], [`Yeoh`] and the transversely isotropic [`Muscle`]; [`MaterialModel::build`]
//! checks parameters and makes one. [`tissue`] holds literature parameters per facial layer.
//! Every function expects `det F > 0` (the element checks it first); otherwise the results are
//! non-finite (NaN or infinite), never a panic.

pub mod invariants;
pub mod mooney_rivlin;
pub mod muscle;
pub mod neo_hookean;
pub mod tissue;
pub mod volumetric;
pub mod yeoh;

pub use invariants::{InvariantDerivatives, IsochoricKinematics};
pub use mooney_rivlin::MooneyRivlin;
pub use muscle::Muscle;
pub use neo_hookean::NeoHookean;
pub use tissue::Tissue;
pub use volumetric::VolumetricPolynomial;
pub use yeoh::Yeoh;

use nalgebra::{Matrix3, SMatrix, Vector3};

/// The 9x9 tangent `dP/dF`.
pub type Tangent = SMatrix<f64, 9, 9>;

/// What a material may need to know about the point where it is evaluated.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MaterialPoint {
    /// Unit fibre direction in the reference configuration (muscle), if any. Materials normalise
    /// it; a zero vector counts as none. Isotropic materials ignore it.
    pub fibre: Option<Vector3<f64>>,
    /// Muscle activation in [0, 1] (materials clamp it; NaN reads as 0). Passive materials
    /// ignore it.
    pub activation: f64,
}

/// A hyperelastic material with a decoupled volumetric part.
pub trait Hyperelastic: Send + Sync + std::fmt::Debug {
    /// `W_iso(F)`: strain energy density of everything but the volumetric part (MPa).
    fn iso_energy(&self, f: &Matrix3<f64>, at: &MaterialPoint) -> f64;

    /// `P_iso = dW_iso/dF` and `A_iso = dP_iso/dF`.
    fn iso_stress_tangent(&self, f: &Matrix3<f64>, at: &MaterialPoint) -> (Matrix3<f64>, Tangent);

    /// `[U(J), U'(J), U''(J)]`.
    fn volumetric(&self, j: f64) -> [f64; 3];

    /// Initial shear modulus and bulk modulus (MPa), used by small-strain analysis.
    fn small_strain_moduli(&self) -> (f64, f64);

    /// Whether the material reads [`MaterialPoint::fibre`] and `activation` (the muscle does), so
    /// that callers can warn about elements of such a material without a fibre direction.
    fn uses_fibres(&self) -> bool {
        false
    }

    /// `P_iso` alone.
    fn iso_stress(&self, f: &Matrix3<f64>, at: &MaterialPoint) -> Matrix3<f64> {
        self.iso_stress_tangent(f, at).0
    }

    /// The total energy `W_iso(F) + U(det F)` of a compressible point (for tests and reports).
    fn energy(&self, f: &Matrix3<f64>, at: &MaterialPoint) -> f64 {
        self.iso_energy(f, at) + self.volumetric(f.determinant())[0]
    }

    /// The total first Piola-Kirchhoff stress `P_iso + U'(J) J F^-T`.
    fn stress(&self, f: &Matrix3<f64>, at: &MaterialPoint) -> Matrix3<f64> {
        let j = f.determinant();
        self.iso_stress(f, at) + invariants::cofactor(f) * self.volumetric(j)[1]
    }

    /// The total stress and tangent of a compressible point, `U` evaluated at `det F` (for
    /// tests, reports and elements without mean dilatation).
    fn stress_tangent(&self, f: &Matrix3<f64>, at: &MaterialPoint) -> (Matrix3<f64>, Tangent) {
        let (p_iso, a_iso) = self.iso_stress_tangent(f, at);
        let (p_vol, a_vol) =
            invariants::volumetric_stress_tangent(f, self.volumetric(f.determinant()));
        (p_iso + p_vol, a_iso + a_vol)
    }

    /// The Cauchy stress `J^-1 P F^T` (MPa).
    fn cauchy_stress(&self, f: &Matrix3<f64>, at: &MaterialPoint) -> Matrix3<f64> {
        self.stress(f, at) * f.transpose() / f.determinant()
    }
}

/// The materials facetwin knows: defined with the face model file that stores them (`mesh`);
/// the laws they build are here.
pub use crate::mesh::material::MaterialModel;

impl MaterialModel {
    /// Checks the parameters and makes the material. Errors name the parameter, its value and
    /// what a usable value is.
    pub fn build(&self) -> crate::Result<Box<dyn Hyperelastic>> {
        Ok(match *self {
            MaterialModel::LinearElastic {
                youngs_modulus,
                poisson_ratio,
            } => {
                let (mu, bulk) = linear_moduli(youngs_modulus, poisson_ratio)?;
                Box::new(NeoHookean::from_moduli(mu, bulk))
            }
            MaterialModel::NeoHookean { c10, d1 } => {
                positive(
                    "neo-Hookean",
                    "C10",
                    c10,
                    "it is half the shear modulus (mu = 2 C10)",
                )?;
                compressibility("neo-Hookean", "D1", d1)?;
                Box::new(NeoHookean::new(c10, d1))
            }
            MaterialModel::MooneyRivlin { c10, c01, d1 } => {
                positive("Mooney-Rivlin", "C10", c10, "mu = 2 (C10 + C01)")?;
                finite("Mooney-Rivlin", "C01", c01)?;
                if c10 + c01 <= 0.0 {
                    return Err(invalid(format!(
                        "Mooney-Rivlin: C10 + C01 = {} MPa must be positive (the shear modulus is \
                         mu = 2 (C10 + C01)); make C01 >= 0 or refit",
                        c10 + c01
                    )));
                }
                compressibility("Mooney-Rivlin", "D1", d1)?;
                Box::new(MooneyRivlin::new(c10, c01, d1))
            }
            MaterialModel::Yeoh {
                c10,
                c20,
                c30,
                d1,
                d2,
                d3,
            } => {
                yeoh_coefficients(c10, c20, c30)?;
                compressibility("Yeoh", "D1", d1)?;
                for (name, d) in [("D2", d2), ("D3", d3)] {
                    if d.is_nan() || d < 0.0 {
                        return Err(invalid(format!(
                            "Yeoh: {name} = {d} 1/MPa must be positive, or 0 for no such term"
                        )));
                    }
                }
                Box::new(Yeoh::new([c10, c20, c30], [d1, d2, d3]))
            }
            MaterialModel::Muscle {
                c10,
                d1,
                fibre_modulus_rest,
                fibre_modulus_active,
                max_active_stress,
            } => {
                positive("muscle", "C10", c10, "it is half the matrix shear modulus")?;
                compressibility("muscle", "D1", d1)?;
                for (name, v) in [
                    ("fibre_modulus_rest", fibre_modulus_rest),
                    ("fibre_modulus_active", fibre_modulus_active),
                    ("max_active_stress", max_active_stress),
                ] {
                    if !v.is_finite() || v < 0.0 {
                        return Err(invalid(format!(
                            "muscle: {name} = {v} MPa must be zero or positive (e.g. 0.006, 0.11 \
                             and 0.3 MPa for the rest and active fibre moduli and peak stress)"
                        )));
                    }
                }
                Box::new(Muscle::new(
                    c10,
                    d1,
                    fibre_modulus_rest,
                    fibre_modulus_active,
                    max_active_stress,
                ))
            }
        })
    }

    /// The same model with every modulus multiplied by `factor` (> 0): stresses scale by `factor`
    /// at every deformation, `K / mu` and the shape of the response are kept (C's and fibre
    /// moduli times `factor`, D's divided by it). For stiffness sweeps and ageing scenarios.
    pub fn scaled(&self, factor: f64) -> MaterialModel {
        let d = |d: f64| {
            if d == 0.0 || d.is_infinite() {
                d
            } else {
                d / factor
            }
        };
        match *self {
            MaterialModel::LinearElastic {
                youngs_modulus,
                poisson_ratio,
            } => MaterialModel::LinearElastic {
                youngs_modulus: youngs_modulus * factor,
                poisson_ratio,
            },
            MaterialModel::NeoHookean { c10, d1 } => MaterialModel::NeoHookean {
                c10: c10 * factor,
                d1: d(d1),
            },
            MaterialModel::MooneyRivlin { c10, c01, d1 } => MaterialModel::MooneyRivlin {
                c10: c10 * factor,
                c01: c01 * factor,
                d1: d(d1),
            },
            MaterialModel::Yeoh {
                c10,
                c20,
                c30,
                d1,
                d2,
                d3,
            } => MaterialModel::Yeoh {
                c10: c10 * factor,
                c20: c20 * factor,
                c30: c30 * factor,
                d1: d(d1),
                d2: d(d2),
                d3: d(d3),
            },
            MaterialModel::Muscle {
                c10,
                d1,
                fibre_modulus_rest,
                fibre_modulus_active,
                max_active_stress,
            } => MaterialModel::Muscle {
                c10: c10 * factor,
                d1: d(d1),
                fibre_modulus_rest: fibre_modulus_rest * factor,
                fibre_modulus_active: fibre_modulus_active * factor,
                max_active_stress: max_active_stress * factor,
            },
        }
    }

    /// The small-strain shear and bulk moduli (MPa) the parameters imply, without checking them.
    pub fn small_strain_moduli(&self) -> (f64, f64) {
        match *self {
            MaterialModel::LinearElastic {
                youngs_modulus: e,
                poisson_ratio: nu,
            } => (e / (2.0 * (1.0 + nu)), e / (3.0 * (1.0 - 2.0 * nu))),
            MaterialModel::NeoHookean { c10, d1 }
            | MaterialModel::Yeoh { c10, d1, .. }
            | MaterialModel::Muscle { c10, d1, .. } => (2.0 * c10, 2.0 / d1),
            MaterialModel::MooneyRivlin { c10, c01, d1 } => (2.0 * (c10 + c01), 2.0 / d1),
        }
    }
}

/// `mu = E / (2 (1 + nu))`, `K = E / (3 (1 - 2 nu))`, checked.
fn linear_moduli(e: f64, nu: f64) -> crate::Result<(f64, f64)> {
    positive(
        "linear elastic",
        "Young's modulus E",
        e,
        "soft tissue is about 0.001-0.1 MPa",
    )?;
    if !(nu > -1.0 && nu < 0.5) {
        return Err(invalid(format!(
            "linear elastic: Poisson's ratio nu = {nu} must lie in (-1, 0.5); for nearly \
             incompressible tissue use 0.45-0.499 (0.5 would make the bulk modulus infinite)"
        )));
    }
    Ok((e / (2.0 * (1.0 + nu)), e / (3.0 * (1.0 - 2.0 * nu))))
}

/// Yeoh needs `C10 > 0` and `W1 = C10 + 2 C20 x + 3 C30 x^2 > 0` for every `x = I1bar - 3 >= 0`,
/// or the material softens to a negative shear stiffness at large strain.
fn yeoh_coefficients(c10: f64, c20: f64, c30: f64) -> crate::Result<()> {
    positive(
        "Yeoh",
        "C10",
        c10,
        "it is half the shear modulus (mu = 2 C10)",
    )?;
    finite("Yeoh", "C20", c20)?;
    finite("Yeoh", "C30", c30)?;
    let unstable = if c30 < 0.0 {
        true
    } else if c20 >= 0.0 {
        false
    } else if c30 == 0.0 {
        true
    } else {
        c10 - c20 * c20 / (3.0 * c30) <= 0.0
    };
    if unstable {
        return Err(invalid(format!(
            "Yeoh: C10 = {c10}, C20 = {c20}, C30 = {c30} MPa give dW/dI1bar <= 0 at large strain \
             (the material would lose stability); use C30 >= 0 and, with C20 < 0, C30 > 0 and \
             C10 > C20^2 / (3 C30)"
        )));
    }
    Ok(())
}

fn invalid(message: String) -> crate::Error {
    crate::Error::Invalid(message)
}

fn finite(model: &str, name: &str, value: f64) -> crate::Result<()> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(invalid(format!(
            "{model}: {name} = {value} must be a finite number (MPa)"
        )))
    }
}

fn positive(model: &str, name: &str, value: f64, why: &str) -> crate::Result<()> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(invalid(format!(
            "{model}: {name} = {value} MPa must be positive ({why})"
        )))
    }
}

/// `D1 > 0`: incompressibility (`D1 = 0`) is not supported; a large `K / mu` is.
fn compressibility(model: &str, name: &str, d1: f64) -> crate::Result<()> {
    if d1.is_finite() && d1 > 0.0 {
        Ok(())
    } else {
        Err(invalid(format!(
            "{model}: {name} = {d1} 1/MPa must be positive and finite (K = 2 / D1); exact \
             incompressibility (D1 = 0) is not supported: for nearly incompressible tissue take \
             D1 = 2 / K with K = 100 to 1000 times the shear modulus"
        )))
    }
}
