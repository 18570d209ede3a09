//! Bone pairing along the columns: each column of the layered model (skin node down to its
//! bone-attached node) is a ray from the fitted skin inward, in the column's own direction; its
//! bone node goes to the first crossing of the patient's bone surface along that ray.
//!
//! Why along the column and not to the closest bone point: a CT's bone surface at +300 HU also
//! holds the inner table of the skull, the sinus walls and the orbits' floors, and closest
//! points (or a surface registration with a reach of 15 mm) land on whichever wall is nearest,
//! often the wrong one, folding the column. The first crossing inward from the skin is the outer
//! surface of the bone under that piece of skin, and moving the bone node along its own column
//! keeps the column straight, so its elements stay valid. Units: mm.

use rayon::prelude::*;

use crate::mesh::Vec3;

use super::closest::SurfaceIndex;
use super::vec::{add, norm, scale, sub};

/// Settings of the pairing.
#[derive(Clone, Debug)]
pub struct BonePairingParams {
    /// How far beyond the model's own tissue depth a column looks for bone (mm).
    pub reach_beyond_model_mm: f64,
    /// The thinnest soft tissue left between skin and bone (mm): the skin and dermis layers
    /// (1.3 mm in the generic model) must fit. Bone found shallower is placed at this depth.
    pub min_tissue_mm: f64,
}

impl Default for BonePairingParams {
    fn default() -> Self {
        BonePairingParams {
            reach_beyond_model_mm: 12.0,
            min_tissue_mm: 1.5,
        }
    }
}

/// One column's bone: where its bone node goes.
#[derive(Clone, Copy, Debug)]
pub struct BoneTarget {
    /// The column's deepest (bone-attached) node.
    pub node: u32,
    pub position: Vec3,
}

/// What the pairing found, for the report.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct BonePairingReport {
    /// Columns ending on a bone-attached node inside the scanned region.
    pub columns: usize,
    /// Columns that met the bone within reach.
    pub paired: usize,
    /// Columns whose ray left the scanned region before meeting bone: the CT does not show the
    /// bone under them (e.g. just above its last slice). Not covered.
    pub ray_left_scan: usize,
    /// Columns with no bone within reach inside the scan (over the orbits' openings, the nasal
    /// aperture and the cartilage of the nose, bone thinner than the threshold shows): they
    /// keep the model's tissue depth below the fitted skin.
    pub no_bone_within_reach: usize,
    /// Columns whose bone lay shallower than `min_tissue_mm` (placed at that depth).
    pub clamped_to_min_tissue: usize,
    /// Patient tissue depth over the model's, over the paired columns: 5th, 50th, 95th percentile.
    pub depth_ratio_p05_p50_p95: [f64; 3],
}

/// How one column was paired.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Pairing {
    /// First crossing along the column, at this depth over the model's.
    AlongColumn {
        ratio: f64,
        clamped: bool,
    },
    /// The ray left the scanned region first.
    LeftScan,
    NoBone,
}

/// Pairs every column whose bone node is `covered` with the bone; see the module documentation.
/// `start` holds the positions after the global start (the columns' directions), `fitted` those
/// after the skin registration (the rays' origins are the fitted skin nodes). Returns the
/// targets, each column's pairing (by bone node) and the summary.
pub fn pair_columns_with_bone(
    columns: &[Vec<u32>],
    start: &[Vec3],
    fitted: &[Vec3],
    covered: &[bool],
    bone: &SurfaceIndex,
    region: Option<(Vec3, Vec3)>,
    params: &BonePairingParams,
) -> (Vec<BoneTarget>, Vec<(u32, Pairing)>, BonePairingReport) {
    let candidates: Vec<(u32, u32)> = columns
        .iter()
        .filter(|c| c.len() > 1)
        .filter_map(|c| Some((c[0], *c.last()?)))
        .filter(|&(_, bottom)| covered[bottom as usize])
        .collect();
    let found: Vec<(u32, Option<Vec3>, Pairing)> = candidates
        .par_iter()
        .map(|&(top, bottom)| pair_one(top, bottom, start, fitted, bone, region, params))
        .collect();
    let mut report = BonePairingReport {
        columns: candidates.len(),
        ..BonePairingReport::default()
    };
    let mut ratios = Vec::new();
    let mut targets = Vec::new();
    let mut pairings = Vec::with_capacity(found.len());
    for (node, target, pairing) in found {
        match pairing {
            Pairing::AlongColumn { ratio, clamped } => {
                report.clamped_to_min_tissue += usize::from(clamped);
                ratios.push(ratio);
            }
            Pairing::LeftScan => report.ray_left_scan += 1,
            Pairing::NoBone => report.no_bone_within_reach += 1,
        }
        if let Some(position) = target {
            report.paired += 1;
            targets.push(BoneTarget { node, position });
        }
        pairings.push((node, pairing));
    }
    ratios.sort_by(f64::total_cmp);
    if !ratios.is_empty() {
        let at = |q: f64| ratios[((q * (ratios.len() - 1) as f64).round()) as usize];
        report.depth_ratio_p05_p50_p95 = [at(0.05), at(0.5), at(0.95)];
    }
    (targets, pairings, report)
}

/// One column: the ray from the fitted skin node along the column, then the fallbacks.
fn pair_one(
    top: u32,
    bottom: u32,
    start: &[Vec3],
    fitted: &[Vec3],
    bone: &SurfaceIndex,
    region: Option<(Vec3, Vec3)>,
    params: &BonePairingParams,
) -> (u32, Option<Vec3>, Pairing) {
    let axis = sub(start[bottom as usize], start[top as usize]);
    let depth = norm(axis);
    if depth <= 0.0 {
        return (bottom, None, Pairing::NoBone);
    }
    let direction = scale(axis, 1.0 / depth);
    let origin = fitted[top as usize];
    let reach = depth + params.reach_beyond_model_mm;
    if let Some((t, _)) = bone.first_hit(origin, direction, 0.0, reach) {
        let clamped = t < params.min_tissue_mm;
        let t = t.max(params.min_tissue_mm);
        let ratio = t / depth;
        return (
            bottom,
            Some(add(origin, scale(direction, t))),
            Pairing::AlongColumn { ratio, clamped },
        );
    }
    if let Some(exit) = region.map(|r| ray_exit(origin, direction, r)) {
        if exit < reach {
            return (bottom, None, Pairing::LeftScan);
        }
    }
    // Not the nearest bone point instead: tried on the sample CT (within 4 mm of the model's
    // bone node), it paired 220 more columns but slanted them so much that 80 elements
    // inverted and 2 could not be repaired.
    (bottom, None, Pairing::NoBone)
}

/// Where a ray starting inside the box leaves it (its parameter; 0 when it starts outside).
fn ray_exit(origin: Vec3, direction: Vec3, (lo, hi): (Vec3, Vec3)) -> f64 {
    let mut exit = f64::INFINITY;
    for a in 0..3 {
        if origin[a] < lo[a] || origin[a] > hi[a] {
            return 0.0;
        }
        if direction[a] > 0.0 {
            exit = exit.min((hi[a] - origin[a]) / direction[a]);
        } else if direction[a] < 0.0 {
            exit = exit.min((lo[a] - origin[a]) / direction[a]);
        }
    }
    exit
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::register::test_support::sphere;

    /// A skull-like double wall (outer table r = 40, inner table r = 34): a column whose model
    /// bone node lies between the walls, nearer the inner one, must still pair with the outer.
    #[test]
    fn pairs_with_the_outer_wall_along_the_column() {
        let outer = sphere(40.0, 48);
        let inner = sphere(34.0, 48);
        let mut both = outer.clone();
        let offset = both.positions.len() as u32;
        both.positions.extend(&inner.positions);
        both.triangles
            .extend(inner.triangles.iter().map(|t| t.map(|v| v + offset)));
        let index = SurfaceIndex::new(&both).unwrap();
        // Skin at r = 46, the model's bone at r = 35.5 (closest wall: the inner one), on a
        // radius off the sphere's vertices.
        let radial = |r: f64| [0.8 * r, 0.48 * r, 0.36 * r];
        let start = vec![radial(46.0), radial(35.5)];
        let fitted = start.clone();
        let columns = vec![vec![0, 1]];
        let (targets, _, report) = pair_columns_with_bone(
            &columns,
            &start,
            &fitted,
            &[true, true],
            &index,
            None,
            &BonePairingParams::default(),
        );
        assert_eq!(report.paired, 1, "{report:?}");
        assert!(index.closest(start[1]).distance < 2.0);
        assert!(
            (norm(targets[0].position) - 40.0).abs() < 0.2,
            "{targets:?}"
        );
        assert!((report.depth_ratio_p05_p50_p95[1] - 6.0 / 10.5).abs() < 0.02);
        // No bone within reach (the ray is aimed away from the walls): not paired.
        let away = vec![radial(46.0), radial(60.0)];
        let (targets, _, report) = pair_columns_with_bone(
            &columns,
            &away,
            &away,
            &[true, true],
            &index,
            None,
            &BonePairingParams::default(),
        );
        assert!(targets.is_empty());
        assert_eq!(report.no_bone_within_reach, 1);
        // The same ray inside a scanned box that it leaves within reach: not covered.
        let (_, pairing, report) = pair_columns_with_bone(
            &columns,
            &away,
            &away,
            &[true, true],
            &index,
            Some(([-50.0; 3], [40.0, 50.0, 50.0])),
            &BonePairingParams::default(),
        );
        assert_eq!(pairing, vec![(1, Pairing::LeftScan)]);
        assert_eq!(report.ray_left_scan, 1);
    }
}
