//! The material laws a face model's layers name, with their parameters: the data of the model
//! file. The laws themselves (stress, tangent, the checks of the parameters) are the solver's,
//! in `fem::material`.

use serde::{Deserialize, Serialize};

/// The materials facetwin knows, with CalculiX's parameter names and order (MPa, 1/MPa).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum MaterialModel {
    /// Small-strain isotropic elasticity (`*ELASTIC`): Young's modulus (MPa) and Poisson's ratio
    /// (in (-1, 0.5)), so `mu = E / (2 (1 + nu))`, `K = E / (3 (1 - 2 nu))`. Under large strain
    /// (NLGEOM) it is the decoupled compressible neo-Hookean solid with the same moduli,
    /// `C10 = mu / 2`, `D1 = 2 / K`, which agrees with linear elasticity to first order in the
    /// strain and stays objective and well-posed at large strain (St. Venant-Kirchhoff does not).
    LinearElastic {
        youngs_modulus: f64,
        poisson_ratio: f64,
    },
    /// `W = C10 (I1bar - 3) + (J - 1)^2 / D1` (`*HYPERELASTIC, NEO HOOKE`): `mu = 2 C10`,
    /// `K = 2 / D1`. C10 in MPa, D1 in 1/MPa, both > 0.
    NeoHookean { c10: f64, d1: f64 },
    /// `W = C10 (I1bar - 3) + C01 (I2bar - 3) + (J - 1)^2 / D1` (`*HYPERELASTIC, MOONEY-RIVLIN`):
    /// `mu = 2 (C10 + C01)`, `K = 2 / D1`. Needs C10 > 0, C10 + C01 > 0, D1 > 0.
    MooneyRivlin { c10: f64, c01: f64, d1: f64 },
    /// `W = sum_i Ci0 (I1bar - 3)^i + sum_i (J - 1)^(2i) / Di`, i = 1..3
    /// (`*HYPERELASTIC, YEOH`, data line `C10, C20, C30, D1, D2, D3`): `mu = 2 C10`, `K = 2 / D1`.
    /// D1 > 0 is required; a D2 or D3 of 0 (CalculiX's blank) or infinity means no such term.
    /// Needs C10 > 0 and `dW/dI1bar > 0` at every strain (C30 >= 0; with C20 < 0, C30 > 0 and
    /// C10 > C20^2 / (3 C30)).
    Yeoh {
        c10: f64,
        c20: f64,
        c30: f64,
        d1: f64,
        d2: f64,
        d3: f64,
    },
    /// Transversely isotropic muscle (`fem::material::Muscle`): a neo-Hookean matrix (C10 in MPa, D1 in 1/MPa)
    /// plus a tension-only fibre term along the material point's fibre direction whose modulus rises linearly
    /// with activation from `fibre_modulus_rest` to `fibre_modulus_active` (MPa), plus an active
    /// fibre stress `activation * max_active_stress * f(lambda)` (MPa) with a force-length curve
    /// `f` peaking at the reference fibre length. Without a fibre direction it is the matrix.
    Muscle {
        c10: f64,
        d1: f64,
        fibre_modulus_rest: f64,
        fibre_modulus_active: f64,
        max_active_stress: f64,
    },
}
