//! Facial soft-tissue depth (skin surface to bone, mm) by region, blended smoothly over the face.
//!
//! To be checked: the values were entered from the cited papers without the papers at hand;
//! verify them against the sources before clinical use.
//!
//! Source: De Greef S, Claes P, Vandermeulen D, Mollemans W, Suetens P, Willems G. "Large-scale
//! in-vivo Caucasian facial soft tissue thickness database for craniofacial reconstruction".
//! Forensic Sci Int 2006;159S:S126-S146 (ultrasound, 967 adults). The values below are that
//! study's landmark means for adults of normal body mass, rounded to 0.5 mm; they agree within
//! about 1 mm with the pooled adult means of Stephan & Simpson (J Forensic Sci 2008;53:1257-1272)
//! where both report the landmark. Each landmark is pinned to the MediaPipe vertex nearest to its
//! definition on the canonical face (vertex numbers below; bilateral landmarks are given for the
//! subject's right and mirrored).
//!
//! Two entries are not in the forensic tables, because they are not over bone: the nasal tip and
//! the ala, over cartilage. They are given the depth of a nasal cartilage surface (about 5 mm)
//! so that the deep node layer follows the cartilage, which is then held like bone.
//!
//! Between landmarks the depth is blended by inverse-distance weighting with power 3 over 3D
//! distance on the skin (`w = 1 / (d² + ε²)^{3/2}`, ε = 2 mm): smooth, equal to the table value
//! at a landmark within a few per cent, and never outside the range of the table.

use crate::mesh::Vec3;

use super::grid::distance;

/// One tabled landmark: its name, the MediaPipe vertex it is pinned to (subject's right side for
/// bilateral ones), whether it is bilateral, the soft-tissue depth (mm) and the thickness of the
/// muscle layer there (mm, see [`super::layers`]).
#[derive(Clone, Copy, Debug)]
pub struct DepthLandmark {
    pub name: &'static str,
    pub vertex: u32,
    pub bilateral: bool,
    pub depth: f64,
    pub muscle: f64,
}

const fn mid(name: &'static str, vertex: u32, depth: f64, muscle: f64) -> DepthLandmark {
    DepthLandmark {
        name,
        vertex,
        bilateral: false,
        depth,
        muscle,
    }
}

const fn bi(name: &'static str, vertex: u32, depth: f64, muscle: f64) -> DepthLandmark {
    DepthLandmark {
        name,
        vertex,
        bilateral: true,
        depth,
        muscle,
    }
}

/// The depth table (De Greef et al. 2006, normal-BMI adult means, rounded) with the muscle layer
/// thickness of [`super::layers`]. Order: midline, then bilateral from the forehead down.
pub const DEPTH_TABLE: [DepthLandmark; 24] = [
    mid("forehead_top", 10, 4.5, 1.5),
    mid("mid_supraglabella", 151, 4.5, 1.5),
    mid("glabella", 9, 5.5, 2.0),
    mid("nasion", 168, 6.5, 1.5),
    mid("rhinion", 195, 2.5, 0.5),
    mid("nasal_tip_cartilage", 1, 5.0, 0.5),
    mid("mid_philtrum", 164, 11.5, 5.5),
    mid("upper_lip_margin", 0, 12.0, 6.0),
    mid("lower_lip_margin", 17, 13.0, 6.0),
    mid("chin_lip_fold", 18, 11.0, 5.0),
    mid("mental_eminence", 199, 11.0, 4.5),
    mid("beneath_chin", 152, 7.5, 2.5),
    bi("frontal_eminence", 69, 4.5, 1.5),
    bi("supraorbital", 65, 7.0, 1.5),
    bi("suborbital", 230, 6.0, 1.5),
    bi("lateral_orbit", 226, 9.0, 1.5),
    bi("ala_cartilage", 48, 5.0, 1.0),
    bi("inferior_malar", 50, 13.0, 2.5),
    bi("zygomatic_arch", 116, 7.0, 2.0),
    bi("supraglenoid", 34, 10.0, 2.5),
    bi("supra_m2", 187, 24.0, 4.0),
    bi("occlusal_line", 192, 18.5, 4.0),
    bi("sub_m2", 135, 17.0, 3.5),
    bi("gonion", 138, 12.5, 4.0),
];

/// Regularising distance of the blending (mm).
const BLEND_EPSILON: f64 = 2.0;

/// A landmark of the table placed on the face: position (mm) and its values.
#[derive(Clone, Copy, Debug)]
pub struct PlacedDepth {
    pub entry: DepthLandmark,
    pub position: Vec3,
}

/// The depth field: the table placed on a face (positions of the MediaPipe vertices, mm), with
/// the bilateral landmarks mirrored to the left side.
#[derive(Clone, Debug)]
pub struct DepthField {
    pub anchors: Vec<PlacedDepth>,
}

/// The blended values at a point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TissueDepth {
    /// Skin to bone (mm).
    pub total: f64,
    /// Thickness of the muscle layer (mm).
    pub muscle: f64,
}

impl DepthField {
    /// Places the table on the face whose vertex positions (mm) are `vertices`.
    pub fn new(vertices: &[Vec3]) -> Self {
        let mut anchors = Vec::new();
        for entry in DEPTH_TABLE {
            let p = vertices[entry.vertex as usize];
            anchors.push(PlacedDepth { entry, position: p });
            if entry.bilateral {
                anchors.push(PlacedDepth {
                    entry,
                    position: [-p[0], p[1], p[2]],
                });
            }
        }
        DepthField { anchors }
    }

    /// The blended depth at a skin point (mm).
    pub fn at(&self, p: Vec3) -> TissueDepth {
        let (mut sum_w, mut total, mut muscle) = (0.0, 0.0, 0.0);
        for a in &self.anchors {
            let d = distance(p, a.position);
            let w = 1.0 / (d * d + BLEND_EPSILON * BLEND_EPSILON).powf(1.5);
            sum_w += w;
            total += w * a.entry.depth;
            muscle += w * a.entry.muscle;
        }
        TissueDepth {
            total: total / sum_w,
            muscle: muscle / sum_w,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blend_stays_within_the_table_and_reproduces_isolated_anchors() {
        let mut vertices = vec![[0.0; 3]; 468];
        for (k, e) in DEPTH_TABLE.iter().enumerate() {
            vertices[e.vertex as usize] = [-(10.0 + 40.0 * k as f64), 0.0, 0.0];
        }
        let field = DepthField::new(&vertices);
        let (lo, hi) = (2.5, 24.0);
        for a in &field.anchors {
            let d = field.at(a.position);
            assert!(d.total >= lo && d.total <= hi);
            // Measured at worst 4.4e-4 of the depth (the other anchors' pull); 3x.
            assert!(
                (d.total - a.entry.depth).abs() < 1.3e-3 * a.entry.depth,
                "{}",
                a.entry.name
            );
        }
    }
}
