//! Which deep nodes are held, by bone or like bone, and which are free.
//!
//! The rules, applied to the deepest node layer (the bone surface) and decided at the skin point
//! of the node's column (positions mm; bilateral rules on the subject's right, mirrored):
//!
//! * `free`: under the lips and the cheeks, where the deep surface is the oral vestibule and the
//!   tissue slides over the teeth: inside the orbicularis oris ring (see [`super::muscles::Ring`],
//!   widened by [`LIP_MARGIN`]), or inside the cheek ellipse centred midway between the occlusal
//!   line point (MediaPipe 192) and the modiolus (57), reaching [`CHEEK_MARGIN`] beyond both
//!   horizontally and [`CHEEK_HALF_HEIGHT`] up and down.
//! * `orbit_held` (held like bone, but not on bone): the periorbital region, the eyelids and the
//!   skin around the eye openings inside the orbital rim, where the deep surface is the orbital
//!   septum over the eye and the orbital fat. The rim is the polygon through the MediaPipe
//!   vertices [`ORBIT_RIM`]: the infraorbital margin along the lower eye contour 2 (226, 31, 228,
//!   229, 230, 231, 232, 233; 230 the suborbital point), the medial rim at the inner canthus
//!   (243) and the medial end of the upper eye contour 1 (190, 56), and the upper lid sulcus
//!   under the supraorbital margin along the upper eye contour 2 (221, 222, 223, 224, 225, 113;
//!   the brow above it lies on the rim, so the columns under the brow reach bone).
//! * `nasal_cartilage_held` (held like bone, but not on bone): the external nose below the nasal
//!   bones, over the nasal aperture, where the deep surface is the septal and alar cartilage and
//!   the nasal cavity: the polygon through the MediaPipe vertices [`NASAL_CARTILAGE`] (rhinion
//!   level 195, 3, 236; the nose's sidewall at the piriform rim 198, 209, 129; the alar base 64,
//!   98 and the nostril sill 97) and its mirror. Subnasale stays on the maxilla's side: with it
//!   in the polygon the column under it, between the held nose and the free upper lip, folds.
//! * `fascia_held` (held like bone, but not on bone): over the muscles of mastication, where the
//!   face's soft tissue ends on the deep fascia and the bone lies under a muscle 10 to 25 mm
//!   thick that the model does not contain. Two regions (see [`FasciaRules`]): the temporal
//!   fossa (deep temporal fascia over the temporalis: lateral to the lateral orbital rim and the
//!   frontal bone's zygomatic process, the polyline [`TEMPORAL_FRONT`], above the zygomatic
//!   arch, the line [`ZYGOMATIC_ARCH`] + [`ARCH_HALF_HEIGHT`]) and the masseteric region
//!   (masseteric fascia over the masseter and the buccal fat pad: below the zygomatic arch and
//!   the lower edge of the zygoma's body, the line from the inferior malar point (50) to the
//!   arch's front, lateral
//!   to the line [`MASSETER_FRONT`] from the inferior malar point to the occlusal line point
//!   (192), above the mandible's set). Anatomy: Standring (ed.), Gray's Anatomy, 42nd ed. 2020,
//!   the temporal and infratemporal fossae and the muscles of mastication; the SMAS and the
//!   facial fat over the deep temporal and parotideomasseteric fascia: Mitz & Peyronie, Plast
//!   Reconstr Surg 1976;58:80-88. Why: there the bone lies beyond the temporalis and the
//!   masseter, out of a column's reach or only through the muscle; a column-wise mesh cannot
//!   follow the bone into the fossa under the arch, and the masticatory muscles are not part of
//!   a facial soft-tissue model, so their fascia is the deep boundary.
//! * `bone_attached`: every other deep node (fixed to the skull).
//! * `mandible_attached` (subset of `bone_attached`): below the mouth line, the horizontal through
//!   the commissures (61/291) out to the commissure and from there rising linearly to the level of
//!   the mid-ramus (132/361) at the lateral edge of the face: chin, jaw body, angle and ramus.
//! * `maxilla_attached` (subset of `bone_attached`, disjoint from the mandible): above the mouth
//!   line, below the infraorbital margin (suborbital point, 230/450), medial to the zygomatic body
//!   (inferior malar point, 50/280) and outside the nose (the nasal region |x| < ala (48/278) above
//!   subnasale (2)): between the nose and the upper lip and the upper cheek.
//!
//! The three held-but-not-bone sets are taken from what would otherwise be the skull's (never from
//! the mandible's, the maxilla's or the free nodes), so `bone_attached` of a model built before
//! them equals `bone_attached` + `orbit_held` + `nasal_cartilage_held` now: the scenarios hold all
//! three alike ([`crate::mesh::face_model::HELD_NOT_BONE_SETS`]), and only the CT fit tells them
//! apart (only `bone_attached` is paired with the CT's bone).

use crate::mesh::Vec3;

use super::muscles::Ring;

/// Extra reach of the free lip region beyond the orbicularis oris ring (in ring level units).
pub const LIP_MARGIN: f64 = 0.15;
/// How far the free cheek region reaches beyond its two points horizontally (mm).
pub const CHEEK_MARGIN: f64 = 10.0;
/// Half height of the free cheek region (mm).
pub const CHEEK_HALF_HEIGHT: f64 = 16.0;

const OCCLUSAL: u32 = 192;
const MODIOLUS: u32 = 57;
const COMMISSURE: u32 = 61;
const MID_RAMUS: u32 = 132;
const SUBORBITAL: u32 = 230;
const INFERIOR_MALAR: u32 = 50;
const ALA: u32 = 48;
const SUBNASALE: u32 = 2;
/// The skin over the zygomatic arch, from its front (MediaPipe 116, the tabled `zygomatic_arch`
/// landmark) back to the zygion (234, the arch's most lateral point).
pub const ZYGOMATIC_ARCH: [u32; 2] = [116, 234];
/// Half the height of the zygomatic arch (mm): the columns within it of the arch's line stay on
/// the bone (about 6 mm tall in adults).
pub const ARCH_HALF_HEIGHT: f64 = 3.0;
/// The front of the temporal fossa on the skin (subject's right), from below the lateral canthus
/// up to the brow's tail: the lateral orbital rim's outer side (111, 35, 156) and the frontal
/// bone's zygomatic process up to the temporal line (70, 71, 21), ascending in height.
pub const TEMPORAL_FRONT: [u32; 6] = [111, 35, 156, 70, 71, 21];
/// The front of the masseter and the buccal fat pad on the skin: from the inferior malar point
/// (50) down to the occlusal line point (192).
pub const MASSETER_FRONT: [u32; 2] = [INFERIOR_MALAR, OCCLUSAL];

/// The orbital rim as seen on the skin (subject's right, x < 0), in order around the orbit:
/// the infraorbital margin along MediaPipe's lower eye contour 2 from the lateral orbital rim
/// (226) to the medial one (233; 230 the suborbital point), the inner canthus (243), the medial
/// end of the upper eye contour 1 (190, 56) and the upper eye contour 2 (221 .. 225, 113), the
/// upper lid sulcus under the supraorbital margin, back to the lateral rim.
pub const ORBIT_RIM: [u32; 17] = [
    226, 31, 228, 229, 230, 231, 232, 233, 243, 190, 56, 221, 222, 223, 224, 225, 113,
];
/// The external nose below the nasal bones (subject's right half, from the midline at the
/// rhinion down the sidewall to the nostril sill; mirrored to the left): rhinion (195),
/// the dorsum's side at the lower end of the nasal bones (3, 236), the sidewall along the
/// piriform rim (198, 209) to the alar crease (129), the alar base (64, 98) and the nostril sill
/// (97), closed across the midline at the sill's level.
pub const NASAL_CARTILAGE: [u32; 9] = [195, 3, 236, 198, 209, 129, 64, 98, 97];

/// Where a deep node is held.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Attachment {
    Free,
    Mandible,
    Maxilla,
    /// The rest of the skull (frontal, nasal, zygomatic, temporal).
    Skull,
    /// Held like bone, over the orbit (eyelids, periorbital skin inside the rim): not on bone.
    Orbit,
    /// Held like bone, over the nasal cartilage (external nose below the nasal bones): not on
    /// bone.
    NasalCartilage,
    /// Held like bone, on the deep fascia over the temporalis or the masseter: not on bone.
    Fascia,
}

/// The attachment rules placed on the canonical face (vertex positions mm).
#[derive(Clone, Debug)]
pub struct AttachmentRules {
    ring: Ring,
    cheek_centre: [f64; 2],
    cheek_half_width: f64,
    commissure: [f64; 2],
    ramus: [f64; 2],
    suborbital_y: f64,
    malar_x: f64,
    ala_x: f64,
    subnasale_y: f64,
    /// [`ORBIT_RIM`] (x, y; right side).
    orbit: Vec<[f64; 2]>,
    /// [`NASAL_CARTILAGE`] and its mirror (x, y; closed across the midline).
    nose: Vec<[f64; 2]>,
    fascia: FasciaRules,
}

/// The two regions over the muscles of mastication (subject's right; x, y in mm), see the
/// module documentation.
#[derive(Clone, Debug)]
pub struct FasciaRules {
    /// [`TEMPORAL_FRONT`] (x, y), ascending in y.
    temporal_front: Vec<[f64; 2]>,
    /// The top of the arch: [`ZYGOMATIC_ARCH`] raised by [`ARCH_HALF_HEIGHT`], ascending in x.
    arch_top: Vec<[f64; 2]>,
    /// The masseter's top: the zygoma's lower edge from the inferior malar point to the arch's
    /// front, then the arch's lower edge, ascending in x.
    masseter_top: Vec<[f64; 2]>,
    /// [`MASSETER_FRONT`] (x, y), ascending in y.
    masseter_front: Vec<[f64; 2]>,
}

impl FasciaRules {
    fn new(xy: &dyn Fn(u32) -> [f64; 2]) -> Self {
        let shifted = |v: u32, dy: f64| {
            let [x, y] = xy(v);
            [x, y + dy]
        };
        let ascending_x = |mut points: Vec<[f64; 2]>| {
            points.sort_by(|a, b| a[0].total_cmp(&b[0]));
            points
        };
        let [front, zygion] = ZYGOMATIC_ARCH;
        let mut masseter_front: Vec<[f64; 2]> = MASSETER_FRONT.iter().map(|&v| xy(v)).collect();
        masseter_front.sort_by(|a, b| a[1].total_cmp(&b[1]));
        FasciaRules {
            temporal_front: TEMPORAL_FRONT.iter().map(|&v| xy(v)).collect(),
            arch_top: ascending_x(vec![
                shifted(front, ARCH_HALF_HEIGHT),
                shifted(zygion, ARCH_HALF_HEIGHT),
            ]),
            masseter_top: ascending_x(vec![
                xy(INFERIOR_MALAR),
                shifted(front, -ARCH_HALF_HEIGHT),
                shifted(zygion, -ARCH_HALF_HEIGHT),
            ]),
            masseter_front,
        }
    }

    /// Whether the skin point (x, y; right side) lies over the temporalis or the masseter.
    pub fn contains(&self, [x, y]: [f64; 2]) -> bool {
        self.over_temporalis([x, y]) || self.over_masseter([x, y])
    }

    /// Above the arch, below the temporal line at the brow's tail, lateral to the fossa's front.
    fn over_temporalis(&self, [x, y]: [f64; 2]) -> bool {
        let top = self
            .temporal_front
            .last()
            .map_or(f64::NEG_INFINITY, |p| p[1]);
        y > y_on_polyline(&self.arch_top, x)
            && y <= top
            && x < x_on_polyline(&self.temporal_front, y)
    }

    /// Below the arch and the zygoma's lower edge, lateral to the masseter's front.
    fn over_masseter(&self, [x, y]: [f64; 2]) -> bool {
        y < y_on_polyline(&self.masseter_top, x) && x < x_on_polyline(&self.masseter_front, y)
    }
}

/// The x of a polyline (points ascending in y) at height `y`, held constant beyond its ends.
fn x_on_polyline(points: &[[f64; 2]], y: f64) -> f64 {
    interpolate(points, y, |p| p[1], |p| p[0])
}

/// The y of a polyline (points ascending in x) at `x`, held constant beyond its ends.
fn y_on_polyline(points: &[[f64; 2]], x: f64) -> f64 {
    interpolate(points, x, |p| p[0], |p| p[1])
}

/// Piecewise-linear interpolation of `value` over `key` (points ascending in `key`), held
/// constant beyond the ends.
fn interpolate(
    points: &[[f64; 2]],
    at: f64,
    key: impl Fn(&[f64; 2]) -> f64,
    value: impl Fn(&[f64; 2]) -> f64,
) -> f64 {
    let (Some(first), Some(last)) = (points.first(), points.last()) else {
        return f64::NAN;
    };
    if at <= key(first) {
        return value(first);
    }
    for pair in points.windows(2) {
        let (a, b) = (&pair[0], &pair[1]);
        if at <= key(b) {
            let t = (at - key(a)) / (key(b) - key(a));
            return value(a) + t * (value(b) - value(a));
        }
    }
    value(last)
}

impl AttachmentRules {
    pub fn new(vertices: &[Vec3]) -> Self {
        let xy = |v: u32| [vertices[v as usize][0], vertices[v as usize][1]];
        let (o, m) = (xy(OCCLUSAL), xy(MODIOLUS));
        AttachmentRules {
            ring: Ring::new(vertices),
            cheek_centre: [0.5 * (o[0] + m[0]), 0.5 * (o[1] + m[1])],
            cheek_half_width: 0.5 * (o[0] - m[0]).abs() + CHEEK_MARGIN,
            commissure: xy(COMMISSURE),
            ramus: xy(MID_RAMUS),
            suborbital_y: xy(SUBORBITAL)[1],
            malar_x: xy(INFERIOR_MALAR)[0],
            ala_x: xy(ALA)[0],
            subnasale_y: xy(SUBNASALE)[1],
            orbit: ORBIT_RIM.iter().map(|&v| xy(v)).collect(),
            nose: {
                let right: Vec<[f64; 2]> = NASAL_CARTILAGE.iter().map(|&v| xy(v)).collect();
                let mut both = right.clone();
                both.extend(right.iter().rev().map(|&[x, y]| [-x, y]));
                both
            },
            fascia: FasciaRules::new(&xy),
        }
    }

    /// The attachment of the deep node under the skin point `p`.
    pub fn classify(&self, p: Vec3) -> Attachment {
        let p = [-p[0].abs(), p[1], p[2]];
        if self.ring.level(p) <= 1.0 + LIP_MARGIN {
            return Attachment::Free;
        }
        let (dx, dy) = (p[0] - self.cheek_centre[0], p[1] - self.cheek_centre[1]);
        if (dx / self.cheek_half_width).powi(2) + (dy / CHEEK_HALF_HEIGHT).powi(2) <= 1.0 {
            return Attachment::Free;
        }
        if p[1] < self.mouth_line(p[0]) {
            return Attachment::Mandible;
        }
        let nasal = p[0] > self.ala_x && p[1] > self.subnasale_y;
        if p[1] < self.suborbital_y && p[0] > self.malar_x && !nasal {
            return Attachment::Maxilla;
        }
        if inside_polygon([p[0], p[1]], &self.orbit) {
            return Attachment::Orbit;
        }
        if inside_polygon([p[0], p[1]], &self.nose) {
            return Attachment::NasalCartilage;
        }
        if self.fascia.contains([p[0], p[1]]) {
            return Attachment::Fascia;
        }
        Attachment::Skull
    }

    /// The height (y, mm) of the mandible's upper boundary at `x` (right side, x < 0).
    fn mouth_line(&self, x: f64) -> f64 {
        let [cx, cy] = self.commissure;
        let [rx, ry] = self.ramus;
        if x >= cx {
            cy
        } else {
            let t = ((x - cx) / (rx - cx)).clamp(0.0, 1.0);
            cy + t * (ry - cy)
        }
    }
}

/// Whether `p` lies inside the closed polygon (even-odd rule; x, y).
fn inside_polygon(p: [f64; 2], polygon: &[[f64; 2]]) -> bool {
    let mut inside = false;
    let n = polygon.len();
    for i in 0..n {
        let (a, b) = (polygon[i], polygon[(i + 1) % n]);
        if (a[1] > p[1]) != (b[1] > p[1]) {
            let x = a[0] + (p[1] - a[1]) / (b[1] - a[1]) * (b[0] - a[0]);
            if p[0] < x {
                inside = !inside;
            }
        }
    }
    inside
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn polygon_test_counts_crossings() {
        let square = [[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]];
        assert!(inside_polygon([1.0, 1.0], &square));
        assert!(!inside_polygon([3.0, 1.0], &square));
        assert!(!inside_polygon([1.0, -0.5], &square));
        // A concave one (an L).
        let l = [
            [0.0, 0.0],
            [2.0, 0.0],
            [2.0, 1.0],
            [1.0, 1.0],
            [1.0, 2.0],
            [0.0, 2.0],
        ];
        assert!(inside_polygon([0.5, 1.5], &l));
        assert!(!inside_polygon([1.5, 1.5], &l));
    }
}
