//! Default material parameters per facial tissue layer (MPa, 1/MPa), from the literature.
//!
//! To be checked: the values were entered from the cited papers without the papers at hand;
//! verify them against the sources before clinical use.
//!
//! | layer        | model  | C10 (MPa) | C20 (MPa) | D1 (1/MPa) | other                                         |
//! |--------------|--------|-----------|-----------|------------|-----------------------------------------------|
//! | `Skin`       | Yeoh   | 0.010     | 0.0047    | 0.2        |                                               |
//! | `Dermis`     | Yeoh   | 0.0025    | 0.001175  | 0.8        |                                               |
//! | `Hypodermis` | Yeoh   | 0.00054   | 0.00108   | 3.7037     |                                               |
//! | `Muscle`     | Muscle | 0.001     | -         | 2.0        | E_f 0.006 (rest) to 0.110 (active), sigma_max 0.3 |
//!
//! Every layer is quasi-incompressible with `K = ` [`BULK_TO_SHEAR`]` * mu` (`K / mu = 500`,
//! Poisson's ratio 0.499): `D1 = 2 / K`, [`quasi_incompressible_d1`]. The FE element treats the
//! volumetric part with one dilatation per element, so this does not lock.
//!
//! Sources and how the numbers follow from them (verify against the papers before clinical use):
//! * `Dermis`: the Yeoh (two-term "Mooney-Rivlin") parameters `C10 = 2.5 kPa, C20 = 1.175 kPa` of
//!   Chabanas, Luboz & Payan (2003, Med Image Anal 7:131-151) for facial soft tissue, also used for
//!   the dermis layer of the face model of Nazari et al. (2010, Comput Methods Biomech Biomed Eng
//!   13:469-482).
//! * `Skin` (epidermis plus superficial dermis as one layer, when modelled separately): stiffer
//!   than the bulk soft tissue; in vivo suction and indentation tests of facial skin (Barbarino et
//!   al. 2011, Skin Res Technol 17:434-444; Luboz et al. 2014; Flynn et al. 2013, J Mech Behav
//!   Biomed Mater 28:484-494) give small-strain moduli of tens of kPa; we take `mu = 20 kPa`
//!   (`C10 = 10 kPa`) with Chabanas' stiffening ratio `C20 / C10 = 0.47`.
//! * `Hypodermis` (subcutaneous fat): Young's modulus about 3.25 kPa for fat (Samani, Zubovits &
//!   Plewes 2007, Phys Med Biol 52:1565-1576); `C10 = E / 6 = 0.54 kPa`. Fat stiffens strongly
//!   in compression: MR elastography of compressed gluteal fat in ten subjects ("Strain-dependent
//!   shear properties of human adipose tissue in vivo", J Mech Behav Biomed Mater 2023) gives
//!   `G = 748.5 C^-1.18 Pa` with `C` the compressive stretch squared. Yeoh's shear modulus in
//!   incompressible uniaxial compression is `mu(1 + 2 (C20 / C10)(I1 - 3))`; `C20 = 2 C10 =
//!   1.08 kPa` follows that law within 13 % from 20 % to 40 % compression (the tissue ahead of a
//!   thread's cones). Without the term the fat ahead of a pulled cone collapses (an element turns
//!   inside out) at forces a thread carries.
//! * `Muscle`: matrix `E = 6 kPa` (`C10 = 1 kPa`) for relaxed muscle and fibre moduli of 6 kPa at
//!   rest and 110 kPa fully active (Duck 1990, Physical Properties of Tissue; used by Nazari et al.
//!   2010); peak active stress 0.3 MPa, the specific tension used by Blemker, Pinsky & Delp (2005,
//!   J Biomech 38:657-665). See [`super::muscle`].
//!
//! Densities: [`Tissue::density`]. The geometry-independent facts (units, model, positivity) are
//! tested; the values themselves are defaults meant to be fitted per patient.

use serde::{Deserialize, Serialize};

use super::MaterialModel;
use crate::fem::problem::NamedMaterial;

/// Bulk-to-shear modulus ratio of the quasi-incompressible defaults (Poisson's ratio 0.499).
pub const BULK_TO_SHEAR: f64 = 500.0;

/// `D1 = 2 / K` with `K = BULK_TO_SHEAR * mu`, for a shear modulus `mu` (MPa); in 1/MPa.
pub fn quasi_incompressible_d1(mu: f64) -> f64 {
    2.0 / (BULK_TO_SHEAR * mu)
}

/// A layer of the facial soft tissue.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Tissue {
    /// Epidermis and superficial dermis, the outermost layer.
    Skin,
    Dermis,
    /// Subcutaneous fat (and the superficial fascia within it).
    Hypodermis,
    /// Mimetic and masticatory muscle, with fibres.
    Muscle,
}

impl Tissue {
    /// All layers, from the surface inwards.
    pub const ALL: [Tissue; 4] = [
        Tissue::Skin,
        Tissue::Dermis,
        Tissue::Hypodermis,
        Tissue::Muscle,
    ];

    /// A short lower-case name (used for material and element set names).
    pub fn name(self) -> &'static str {
        match self {
            Tissue::Skin => "skin",
            Tissue::Dermis => "dermis",
            Tissue::Hypodermis => "hypodermis",
            Tissue::Muscle => "muscle",
        }
    }

    /// The layer of a name as [`Tissue::name`] gives it (case-insensitive); `fat` and
    /// `subcutaneous` also mean the hypodermis.
    pub fn from_name(name: &str) -> Option<Tissue> {
        match name.trim().to_ascii_lowercase().as_str() {
            "skin" | "epidermis" => Some(Tissue::Skin),
            "dermis" => Some(Tissue::Dermis),
            "hypodermis" | "fat" | "subcutaneous" => Some(Tissue::Hypodermis),
            "muscle" => Some(Tissue::Muscle),
            _ => None,
        }
    }

    /// Mass density (t/mm^3; 1000 kg/m^3 = 1e-9 t/mm^3): skin and dermis 1100 kg/m^3, fat
    /// 920 kg/m^3, muscle 1060 kg/m^3 (typical values, e.g. ICRP Publication 23 and Duck 1990).
    pub fn density(self) -> f64 {
        match self {
            Tissue::Skin | Tissue::Dermis => 1.10e-9,
            Tissue::Hypodermis => 0.92e-9,
            Tissue::Muscle => 1.06e-9,
        }
    }

    /// The default material with its name and density, ready for a [`Problem`].
    ///
    /// [`Problem`]: crate::fem::Problem
    pub fn named_material(self) -> NamedMaterial {
        NamedMaterial {
            name: self.name().to_string(),
            model: self.default_material(),
            density: self.density(),
        }
    }

    /// The default material of this layer (see the module table; MPa, 1/MPa).
    pub fn default_material(self) -> MaterialModel {
        match self {
            Tissue::Skin => yeoh(0.010, 0.0047),
            Tissue::Dermis => yeoh(0.0025, 0.001175),
            Tissue::Hypodermis => yeoh(0.00054, 0.00108),
            Tissue::Muscle => MaterialModel::Muscle {
                c10: 0.001,
                d1: quasi_incompressible_d1(0.002),
                fibre_modulus_rest: 0.006,
                fibre_modulus_active: 0.110,
                max_active_stress: 0.3,
            },
        }
    }
}

fn yeoh(c10: f64, c20: f64) -> MaterialModel {
    MaterialModel::Yeoh {
        c10,
        c20,
        c30: 0.0,
        d1: quasi_incompressible_d1(2.0 * c10),
        d2: 0.0,
        d3: 0.0,
    }
}
