//! The four tissue layers, their thicknesses and their default materials.
//!
//! From the skin surface inwards (one hexahedron per layer through the thickness, except the
//! hypodermis, split into [`DEFAULT_HYPODERMIS_LAYERS`] hexahedra: see [`element_layers`]):
//!
//! | layer        | thickness                                   | source                           |
//! |--------------|---------------------------------------------|----------------------------------|
//! | `skin`       | 0.3 mm: epidermis (30-63 µm) plus papillary dermis | Chopra et al. 2015 (below) |
//! | `dermis`     | 1.0 mm: reticular dermis (total dermis 0.76-1.97 mm on the face) | Chopra et al. 2015 |
//! | `hypodermis` | the rest: depth − skin − dermis − muscle    | De Greef et al. 2006 depth       |
//! | `muscle`     | by region, [`super::depth::DEPTH_TABLE`]    | estimates, see below             |
//!
//! * Chopra K, Calva D, Sosin M, et al. "A comprehensive examination of topographic thickness of
//!   skin in the human face". Aesthet Surg J 2015;35(8):1007-1013: punch biopsies at 39 facial
//!   sites; epidermis 29.6 to 62.6 µm, dermis 758.9 (upper eyelid) to 1969.2 µm (lower nasal
//!   sidewall).
//! * The muscle layer (mimetic muscles with the SMAS, and masseter/buccinator in the cheek) is given
//!   per region as a modelling estimate of the order of published ultrasound thicknesses (about
//!   1-2 mm for frontalis and orbicularis oculi, 5-6 mm for orbicularis oris in the lips, 4 mm
//!   in the cheek); these are not from a single table and are the weakest numbers of the model.
//! * Where the depth is small (the nasal dorsum), skin, dermis and muscle shrink together so that
//!   the hypodermis keeps at least [`MIN_HYPODERMIS_FRACTION`] of the depth.
//!
//! Default materials per layer (MPa, 1/MPa) are those of the material module
//! (`fem::material::tissue`: Yeoh for skin, dermis and fat; the transversely isotropic muscle),
//! collected with their sources by [`default_layer_materials`].

use std::collections::BTreeMap;

use crate::fem::material::tissue::Tissue;
use crate::mesh::face_model::LayerMaterial;

use super::depth::TissueDepth;

/// The layers from the surface inwards; element set names.
pub const LAYERS: [&str; 4] = ["skin", "dermis", "hypodermis", "muscle"];

/// Epidermis plus papillary dermis (mm).
pub const SKIN_THICKNESS: f64 = 0.3;
/// Reticular dermis (mm).
pub const DERMIS_THICKNESS: f64 = 1.0;
/// The hypodermis keeps at least this fraction of the depth.
pub const MIN_HYPODERMIS_FRACTION: f64 = 0.2;

/// Hexahedra through the hypodermis by default. The cheek fat is up to 16 mm thick under a
/// 3 mm grid: one trilinear hexahedron through it is too stiff in bending and shear between a
/// thread's cones at mid-depth and the skin. An even count puts a node layer at mid-fat, the
/// default depth of a thread; two is the smallest count whose thread response agrees with a
/// four-layer model to about a percent in a through-thickness convergence study.
pub const DEFAULT_HYPODERMIS_LAYERS: usize = 2;

/// The tissue layer (index into [`LAYERS`]) of each layer of hexahedra, surface inwards, with
/// `hypodermis_layers` hexahedra through the hypodermis.
pub fn element_layers(hypodermis_layers: usize) -> Vec<usize> {
    let mut out = vec![0, 1];
    out.extend(std::iter::repeat_n(2, hypodermis_layers));
    out.push(3);
    out
}

/// Layer thicknesses at one point (mm), surface inwards; they sum to the depth.
pub fn layer_thicknesses(depth: TissueDepth) -> [f64; 4] {
    let total = depth.total;
    let mut others = [SKIN_THICKNESS, DERMIS_THICKNESS, depth.muscle];
    let room = (1.0 - MIN_HYPODERMIS_FRACTION) * total;
    let sum: f64 = others.iter().sum();
    if sum > room {
        for t in &mut others {
            *t *= room / sum;
        }
    }
    let hypodermis = total - others.iter().sum::<f64>();
    [others[0], others[1], hypodermis, others[2]]
}

/// The default material of every layer, with its literature source (MPa, 1/MPa; density t/mm³):
/// the material module's tissue defaults ([`Tissue::default_material`], [`Tissue::density`]),
/// whose module documentation derives each number.
pub fn default_layer_materials() -> BTreeMap<String, LayerMaterial> {
    Tissue::ALL
        .iter()
        .map(|&tissue| {
            (
                tissue.name().to_string(),
                LayerMaterial {
                    model: tissue.default_material(),
                    density: tissue.density(),
                    citation: citation(tissue).to_string(),
                },
            )
        })
        .collect()
}

fn citation(tissue: Tissue) -> &'static str {
    match tissue {
        Tissue::Skin => "Yeoh C10 = 10 kPa (mu = 20 kPa, of the order of in-vivo suction/indentation moduli of facial skin: Barbarino et al. 2011 Skin Res Technol 17:434-444; Flynn et al. 2013 J Mech Behav Biomed Mater 28:484-494), stiffening ratio C20/C10 = 0.47 of Chabanas et al. 2003; K = 500 mu (fem::material::tissue)",
        Tissue::Dermis => "Yeoh C10 = 2.5 kPa, C20 = 1.175 kPa: Chabanas, Luboz & Payan 2003 Med Image Anal 7:131-151; dermis layer of Nazari et al. 2010 Comput Methods Biomech Biomed Eng 13:469-482; K = 500 mu (fem::material::tissue)",
        Tissue::Hypodermis => "fat E = 3.25 kPa (Samani, Zubovits & Plewes 2007 Phys Med Biol 52:1565-1576), C10 = E/6; C20 = 2 C10 from the compression stiffening G = 748.5 C^-1.18 Pa of in-vivo MR elastography (Strain-dependent shear properties of human adipose tissue in vivo, J Mech Behav Biomed Mater 2023); K = 500 mu (fem::material::tissue)",
        Tissue::Muscle => "matrix E = 6 kPa, fibre modulus 6 kPa at rest to 110 kPa active (Duck 1990, Physical Properties of Tissue; Nazari et al. 2010); peak active stress 0.3 MPa (Blemker, Pinsky & Delp 2005 J Biomech 38:657-665) (fem::material::tissue)",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_layer_has_a_material_named_like_its_element_set() {
        let materials = default_layer_materials();
        for layer in LAYERS {
            assert!(materials.contains_key(layer), "{layer}");
        }
    }

    #[test]
    fn the_hypodermis_is_split_and_the_muscle_is_last() {
        assert_eq!(element_layers(1), vec![0, 1, 2, 3]);
        assert_eq!(element_layers(3), vec![0, 1, 2, 2, 2, 3]);
    }

    #[test]
    fn thicknesses_sum_to_depth_and_keep_fat() {
        for (total, muscle) in [(2.5, 0.5), (12.0, 6.0), (24.0, 4.0), (1.0, 1.0)] {
            let t = layer_thicknesses(TissueDepth { total, muscle });
            // Measured 0: bound 10 ulp of 16 mm.
            assert!((t.iter().sum::<f64>() - total).abs() < 4e-14);
            assert!(t.iter().all(|&x| x > 0.0));
            assert!(t[2] >= MIN_HYPODERMIS_FRACTION * total - 1e-12);
        }
    }
}
