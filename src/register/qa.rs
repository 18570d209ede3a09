//! The fit's quality report: distances from the model's skin nodes to the patient's skin (exact
//! point-to-triangle distances) and back (the patient's skin over the face to the model's skin
//! triangles), the bone-attached nodes' to the bone by pairing kind, element validity before and after repair, which start was used
//! and warnings; and a VTU of the fitted mesh with the per-node distance for ParaView. Units: mm.

use std::path::Path;

use rayon::prelude::*;

use crate::mesh::{ElementKind, Vec3, VolumeMesh};

use super::closest::SurfaceIndex;
use super::repair::{JacobianStats, RepairReport};

/// Summary of a set of distances (mm).
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct DistanceStats {
    pub mean: f64,
    pub p95: f64,
    /// The largest (the one-sided Hausdorff distance from the model to the patient).
    pub max: f64,
    pub count: usize,
}

/// Mean, 95th percentile and maximum of distances.
pub fn summarize(distances: &[f64]) -> DistanceStats {
    if distances.is_empty() {
        return DistanceStats::default();
    }
    let mut d = distances.to_vec();
    d.sort_by(f64::total_cmp);
    let p95_index = ((0.95 * d.len() as f64).ceil() as usize).clamp(1, d.len()) - 1;
    DistanceStats {
        mean: d.iter().sum::<f64>() / d.len() as f64,
        p95: d[p95_index],
        max: d[d.len() - 1],
        count: d.len(),
    }
}

/// The `q`-quantile of ascending `sorted` values, at the rank nearest `q (n - 1)`; NaN when
/// there are none.
pub fn sorted_quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((q * (sorted.len() - 1) as f64).round()) as usize]
}

/// The distance of each point to the surface.
pub fn distances(points: &[Vec3], surface: &SurfaceIndex) -> Vec<f64> {
    points
        .par_iter()
        .map(|p| surface.closest(*p).distance)
        .collect()
}

/// The whole report, as `--report qa.json` writes it.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct QaReport {
    /// `ok`, `doubtful` (look at the fit before using it) or `failed` (a gross misplacement or an
    /// invalid mesh: do not use it), from the figures the fit did not optimise
    /// ([`super::fit::checks::assess`]).
    pub status: super::fit::checks::FitStatus,
    /// Why the status is not `ok`: each figure against its limit.
    pub status_reasons: Vec<String>,
    /// The patient's anatomy where the fit put the face: its mirror symmetry about the fitted
    /// face's mid-plane and the nose at the fitted nose tip.
    pub anatomy_checks: super::fit::checks::AnatomyChecks,
    /// Facial landmarks found on the patient's skin without landmarks given (the patient's input
    /// frame, mm; each with a confidence), the start's when they are confident; `None` when
    /// landmarks were given or the model has none.
    pub automatic_landmarks: Option<super::landmarks::AutoLandmarks>,
    /// The automatic landmarks against the fitted model's (see
    /// [`super::fit::checks::LandmarkAgreement`]); `None` without automatic landmarks.
    pub automatic_landmarks_to_model: Option<super::fit::checks::LandmarkAgreement>,
    /// "landmarks_tps", "anatomical_axes_icp" (a volume's data, in its patient frame) or
    /// "orientation_search_icp" (a surface in an unknown frame).
    pub start: String,
    /// "surface" (elastic skin registration and bone pairing) or "image" (the model's
    /// reference volume registered to the CT).
    pub method: super::fit::FitMethod,
    /// What the image registration did (the image-based fit only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub image_registration: Option<super::image_fit::ImageFitOutcome>,
    pub skin_distance_mm: DistanceStats,
    /// Share of the measured skin nodes within 2 mm of the patient's skin (%).
    pub within_2mm_percent: f64,
    /// Bone-attached nodes to the bone surface, when a CT gave one: every covered one, on the
    /// bone, short of it below a step or over an opening (the held-but-not-bone nodes are
    /// apart, in `bone_distance_held_not_bone_mm`).
    pub bone_distance_mm: Option<DistanceStats>,
    /// The same over the nodes put on the bone (the next four groups together, the steps short
    /// of the bone left out; see `bone_pairing`).
    pub bone_distance_paired_mm: Option<DistanceStats>,
    /// The same over the nodes whose column met the bone within the model's depth + reach
    /// (first crossing along the column).
    pub bone_distance_along_column_mm: Option<DistanceStats>,
    /// The same over the nodes whose column missed it there but found bone near the depth
    /// their paired neighbours predict (along the column farther, or the closest bone point).
    pub bone_distance_near_predicted_depth_mm: Option<DistanceStats>,
    /// The same over the nodes whose column met no bone surface but a bony wall too thin for it
    /// in front of a cavity (see `bone_pairing.on_thin_wall`), measured to that wall as the CT
    /// shows it along the node's final column where it is nearer than the bone surface; absent
    /// when there are none.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub bone_distance_on_thin_wall_mm: Option<DistanceStats>,
    /// The same over the nodes put on the bone along their column below a step of the skull,
    /// deeper than their neighbours predict, and those stopped short of it where the columns
    /// would cross (see `bone_pairing.below_step` and `below_step_capped`); a node on the front
    /// of bone too thin for the bone surface (`below_step_on_thin_bone`) against that front as
    /// the CT shows it along its final column, where it is nearer; absent when there are none.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub bone_distance_below_step_mm: Option<DistanceStats>,
    /// The same over the nodes over an opening of the bone (no bone near their neighbours'
    /// depth): they are not on the bone, and this says how far they are from it.
    pub bone_distance_over_openings_mm: Option<DistanceStats>,
    /// The same over the nodes over a defect of the skull (the brain's soft tissue under the
    /// scalp, no bone: see `bone_pairing.over_skull_defect`); absent when there are none.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub bone_distance_over_skull_defect_mm: Option<DistanceStats>,
    /// The same over the nodes over an air cavity with no bone in front of it (see
    /// `bone_pairing.over_air_cavity`); absent when there are none.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub bone_distance_over_air_cavity_mm: Option<DistanceStats>,
    /// The same over the nodes over soft tissue with no bone beneath, in too small a patch to
    /// be a defect (see `bone_pairing.over_soft_tissue`); absent when there are none.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub bone_distance_over_soft_tissue_mm: Option<DistanceStats>,
    /// Share of the covered bone-attached nodes (on the bone, short of it below a step or over an
    /// opening; not those where the CT shows no bone: over a defect of the skull, an air cavity
    /// or soft tissue) within 2 mm of the bone surface (%), the target; when a CT gave a
    /// bone surface. The image fit pairs no columns, so there it counts every bone-attached node
    /// inside the scanned region.
    pub bone_within_2mm_percent: Option<f64>,
    /// The same counting every bone-attached node inside the scanned region, those where the CT
    /// shows no bone too (%).
    pub bone_within_2mm_percent_counting_no_bone_shown: Option<f64>,
    /// The same over the nodes put on the bone (%).
    pub bone_paired_within_2mm_percent: Option<f64>,
    /// The nodes held like bone but not on bone (over the orbits, over the nasal cartilage; not
    /// in the figures above), per node set: their distance to the nearest bone, for information
    /// (they are not meant to be on it).
    pub bone_distance_held_not_bone_mm: Vec<HeldDistance>,
    /// The patient's skin to the model's skin over the face (the reverse of `skin_distance_mm`).
    pub patient_skin_to_model: Option<ReverseSkinDistance>,
    /// The larger of the two directions' maxima: the symmetric Hausdorff distance over the face
    /// (mm).
    pub skin_hausdorff_both_ways_mm: f64,
    /// How the bone-attached nodes were paired with the bone along their columns.
    pub bone_pairing: Option<super::bone::BonePairingReport>,
    /// Bone-attached nodes whose bone match was dropped as implausible (see the warnings).
    pub bone_matches_dropped: usize,
    /// The similarity of a start without landmarks (rotation rows, scale, translation in mm)
    /// and its ICP residual.
    pub start_transform: Option<super::align::IcpOutcome>,
    /// After the global start (TPS or ICP), before the elastic registration.
    pub jacobian_after_start: JacobianStats,
    /// After the elastic registration and the harmonic extension.
    pub jacobian_before_repair: JacobianStats,
    pub jacobian_after_repair: JacobianStats,
    pub repair: RepairReport,
    pub repaired_elements: usize,
    pub min_scaled_jacobian: f64,
    /// Skin nodes measured (the face region inside the patient data) and left out.
    pub skin_nodes_measured: usize,
    pub skin_nodes_excluded: usize,
    pub warnings: Vec<String>,
    /// Wall time of each stage of the fit.
    pub stage_seconds: super::fit::StageSeconds,
    pub seconds: f64,
}

/// One held-but-not-bone node set's distances to the bone.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct HeldDistance {
    /// The node set, e.g. `orbit_held`.
    pub set: String,
    /// E.g. "held over the orbit: not bone".
    pub description: String,
    pub distance_mm: DistanceStats,
    /// For `fascia_held` fitted to a CT: how its nodes on the fascia sit on the CT's
    /// fat-to-muscle interface after the repair.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fascia: Option<FasciaCheck>,
}

/// The nodes placed on the deep fascia, read back from the CT after the repair.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct FasciaCheck {
    /// Nodes placed on the fascia (the set's others took their neighbours' depth).
    pub nodes: usize,
    /// The CT's median value 1 to 3 mm above each node along its column (toward the skin):
    /// 5th, 50th and 95th percentile over the nodes (HU; fat is about -100).
    pub hu_above_p05_p50_p95: [f64; 3],
    /// The same 1 to 3 mm below (HU; muscle is about +50).
    pub hu_below_p05_p50_p95: [f64; 3],
    /// Nodes with fat above and denser tissue below: above < the interface's threshold <= below
    /// (%).
    pub fat_above_muscle_below_percent: f64,
}

impl FasciaCheck {
    /// From each node's `[above, below]` values (see [`super::fascia::contrast`]).
    pub fn of(contrasts: &[[f64; 2]], threshold_hu: f64) -> Self {
        let percentiles = |side: usize| -> [f64; 3] {
            let mut v: Vec<f64> = contrasts.iter().map(|c| c[side]).collect();
            v.sort_by(f64::total_cmp);
            [0.05, 0.5, 0.95].map(|q| sorted_quantile(&v, q))
        };
        let on = contrasts
            .iter()
            .filter(|[above, below]| *above < threshold_hu && *below >= threshold_hu)
            .count();
        FasciaCheck {
            nodes: contrasts.len(),
            hu_above_p05_p50_p95: percentiles(0),
            hu_below_p05_p50_p95: percentiles(1),
            fat_above_muscle_below_percent: 100.0 * on as f64 / contrasts.len().max(1) as f64,
        }
    }
}

/// The patient's skin to the fitted model's skin, and which patient points were left out.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct ReverseSkinDistance {
    /// Over the measured patient skin vertices (mm).
    pub distance_mm: DistanceStats,
    /// Patient skin vertices inside the scanned region.
    pub vertices_in_region: usize,
    /// Of those, nearest to a border triangle of the model's skin (beyond the face the model
    /// covers: scalp, ears, neck; or in its eye and nostril openings and mouth slit).
    pub beyond_model_border: usize,
    /// Of those, deeper below the model's skin than the model's bone there (the other side of
    /// the head, the airway behind the face).
    pub behind_model_bone: usize,
    /// Of those, in a cavity (a ray outward along the model's normal meets the patient's skin
    /// again, or 3 of 4 rays tilted 45 degrees from it: nostrils, airway, sinuses open to them).
    pub in_cavities: usize,
    /// Of those, on a piece of skin that does not face outward with the model's skin (its normal
    /// more than 70 degrees from the model's outward direction there): the walls of a cavity
    /// whose opening the outward ray escapes through (the nostrils' vestibules), deep folds.
    pub facing_away: usize,
    /// The measured vertices farther than 2 mm from the model's skin.
    pub beyond_2mm: usize,
    /// The farthest measured vertices, farthest first (at most 10): where the maximum lies.
    pub farthest: Vec<FarPoint>,
}

/// A patient skin vertex and its distance to the model's skin (RAS mm).
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct FarPoint {
    pub position_mm: Vec3,
    pub distance_mm: f64,
}

/// See [`ReverseSkinDistance`]: `positions` and `triangles` are the fitted model's skin,
/// `outward` at each skin node the vector from its column's bone node to it (its length the
/// model's tissue depth there).
pub fn patient_skin_to_model(
    positions: &[Vec3],
    triangles: &[[u32; 3]],
    outward: &[Vec3],
    patient: &SurfaceIndex,
    region: Option<crate::mesh::ScannedRegion>,
) -> ReverseSkinDistance {
    let Ok(model) = SurfaceIndex::new(&crate::mesh::TriSurface {
        positions: positions.to_vec(),
        triangles: triangles.to_vec(),
        ..Default::default()
    }) else {
        return ReverseSkinDistance::default();
    };
    let border = border_triangles(triangles);
    let in_region = |p: &Vec3| region.is_none_or(|r| r.contains(*p));
    let normals = super::closest::vertex_normals(patient.positions(), patient.triangles());
    let measured: Vec<Reverse> = (0..patient.positions().len())
        .into_par_iter()
        .filter(|&i| in_region(&patient.positions()[i]))
        .map(|i| {
            let p = patient.positions()[i];
            let hit = model.closest(p);
            if border[hit.triangle as usize] {
                return Reverse::BeyondBorder;
            }
            let t = triangles[hit.triangle as usize];
            let out = t.iter().fold([0.0; 3], |acc, &v| {
                super::vec::add(acc, outward[v as usize])
            });
            let length = super::vec::norm(out);
            if length == 0.0 {
                return Reverse::BeyondBorder;
            }
            let depth = t
                .iter()
                .map(|&v| super::vec::norm(outward[v as usize]))
                .sum::<f64>()
                / 3.0;
            let out = super::vec::scale(out, 1.0 / length);
            if super::vec::dot(super::vec::sub(p, hit.point), out) < -depth {
                return Reverse::BehindBone;
            }
            if enclosed(patient, p, out) {
                return Reverse::InCavity;
            }
            Reverse::Measured(hit.distance, super::vec::dot(normals[i], out), i as u32)
        })
        .collect();
    // The surface's orientation (outward or inward normals) from the majority of the measured.
    let sign = measured
        .iter()
        .map(|m| match m {
            Reverse::Measured(_, facing, _) => facing.signum(),
            _ => 0.0,
        })
        .sum::<f64>()
        .signum();
    let facing_out = 70f64.to_radians().cos();
    let measured: Vec<Reverse> = measured
        .into_iter()
        .map(|m| match m {
            Reverse::Measured(_, facing, _) if sign * facing < facing_out => Reverse::FacingAway,
            m => m,
        })
        .collect();
    let mut kept: Vec<(f64, u32)> = measured
        .iter()
        .filter_map(|m| match m {
            Reverse::Measured(d, _, i) => Some((*d, *i)),
            _ => None,
        })
        .collect();
    let distances: Vec<f64> = kept.iter().map(|k| k.0).collect();
    kept.sort_by(|a, b| b.0.total_cmp(&a.0));
    let farthest = kept
        .iter()
        .take(10)
        .map(|&(distance_mm, i)| FarPoint {
            position_mm: patient.positions()[i as usize],
            distance_mm,
        })
        .collect();
    let count = |kind: Reverse| measured.iter().filter(|m| **m == kind).count();
    ReverseSkinDistance {
        distance_mm: summarize(&distances),
        vertices_in_region: measured.len(),
        beyond_model_border: count(Reverse::BeyondBorder),
        behind_model_bone: count(Reverse::BehindBone),
        in_cavities: count(Reverse::InCavity),
        facing_away: count(Reverse::FacingAway),
        beyond_2mm: distances.iter().filter(|&&d| d > 2.0).count(),
        farthest,
    }
}

/// Whether the patient's skin point `p` lies in a cavity: the ray along the model's outward
/// direction `out` meets the patient's skin again, or 3 of the 4 rays tilted 45 degrees from
/// it do (the roof of a nostril, seen through its opening; a groove, where only the rays
/// across it meet the skin, is not enclosed).
fn enclosed(patient: &SurfaceIndex, p: Vec3, out: Vec3) -> bool {
    use super::vec::{add, cross, norm, scale};
    if patient.first_hit(p, out, 0.3, f64::INFINITY).is_some() {
        return true;
    }
    let helper = if out[0].abs() < 0.9 {
        [1.0, 0.0, 0.0]
    } else {
        [0.0, 1.0, 0.0]
    };
    let u = cross(out, helper);
    let u = scale(u, 1.0 / norm(u));
    let v = cross(out, u);
    let hits = [u, scale(u, -1.0), v, scale(v, -1.0)]
        .iter()
        .filter(|&&side| {
            patient
                .first_hit(p, add(out, side), 0.3, f64::INFINITY)
                .is_some()
        })
        .count();
    hits >= 3
}

/// What became of one patient skin vertex in [`patient_skin_to_model`].
#[derive(Clone, Copy, PartialEq)]
enum Reverse {
    /// The distance (mm), the cosine between the patient's normal and the model's outward, and
    /// the vertex.
    Measured(f64, f64, u32),
    BeyondBorder,
    BehindBone,
    InCavity,
    FacingAway,
}

/// Triangles with a node on the surface's border (an edge used by one triangle only).
fn border_triangles(triangles: &[[u32; 3]]) -> Vec<bool> {
    let uses = super::surface::edge_uses(triangles);
    let on_border: std::collections::HashSet<u32> = uses
        .iter()
        .filter(|(_, &n)| n == 1)
        .flat_map(|(&(a, b), _)| [a, b])
        .collect();
    triangles
        .iter()
        .map(|t| t.iter().any(|v| on_border.contains(v)))
        .collect()
}

/// Share of distances at or below `limit` (%).
pub fn within_percent(distances: &[f64], limit: f64) -> f64 {
    100.0 * distances.iter().filter(|&&d| d <= limit).count() as f64 / distances.len().max(1) as f64
}

/// The code of a bone pairing in the fit's VTU (point field `bone_pairing`): -1 no column's
/// deepest node or not paired, 0 first crossing along the column, 1 along the column at the
/// neighbours' depth, 2 closest bone point near that depth, 3 over an opening, 4 ray left the
/// scan, 5 held on the deep fascia (the CT's fat-to-muscle rise), 6 over a defect of the skull,
/// 7 over an air cavity with no bone in front of it, 8 on a bony wall too thin for the bone's
/// iso-surface, 9 over soft tissue with no bone beneath (too small a patch for a defect),
/// 10 + k held like bone but not on bone at the neighbours' depth (`HELD_NOT_BONE_SETS[k]`:
/// 10 over the orbit, 11 over the nasal cartilage, 12 `fascia_held` where the CT shows no
/// fascia), 20 on the bone along the column below a step of the skull (deeper than the
/// neighbours predict, past soft tissue), 21 short of such a step's bone, as deep as keeps the
/// columns from crossing.
pub fn pairing_code(pairing: &super::bone::Pairing) -> i64 {
    use super::bone::Pairing;
    match pairing {
        Pairing::AlongColumn { .. } => 0,
        Pairing::AlongColumnAtNeighbourDepth { .. } => 1,
        Pairing::ClosestPoint { .. } => 2,
        Pairing::OverOpening { .. } | Pairing::NoBone => 3,
        Pairing::LeftScan => 4,
        Pairing::OnFascia { .. } => 5,
        Pairing::OverSkullDefect { .. } => 6,
        Pairing::OverAirCavity { .. } => 7,
        Pairing::OnThinWall { .. } => 8,
        Pairing::OverSoftTissue { .. } => 9,
        Pairing::Held { set, .. } => 10 + i64::from(*set),
        Pairing::BelowStep { capped: false, .. } => 20,
        Pairing::BelowStep { capped: true, .. } => 21,
    }
}

/// Writes the mesh as a VTK XML unstructured grid with the point fields `skin_distance_mm` and
/// `bone_distance_mm` (NaN where not measured) and `bone_pairing` (see [`pairing_code`]),
/// atomically.
pub fn write_vtu(
    path: &Path,
    mesh: &VolumeMesh,
    node_distance: &[f64],
    bone_distance: &[f64],
    pairings: &[(u32, super::bone::Pairing)],
) -> crate::Result<()> {
    let mut text = String::new();
    let n = mesh.node_count();
    let e = mesh.element_count();
    text.push_str("<?xml version=\"1.0\"?>\n<VTKFile type=\"UnstructuredGrid\" version=\"0.1\" byte_order=\"LittleEndian\">\n<UnstructuredGrid>\n");
    text.push_str(&format!(
        "<Piece NumberOfPoints=\"{n}\" NumberOfCells=\"{e}\">\n"
    ));
    text.push_str("<PointData Scalars=\"skin_distance_mm\">\n");
    for (name, values) in [
        ("skin_distance_mm", node_distance),
        ("bone_distance_mm", bone_distance),
    ] {
        text.push_str(&format!(
            "<DataArray type=\"Float64\" Name=\"{name}\" format=\"ascii\">\n"
        ));
        for d in values {
            text.push_str(&if d.is_finite() {
                format!("{d:.6} ")
            } else {
                "NaN ".into()
            });
        }
        text.push_str("\n</DataArray>\n");
    }
    text.push_str("<DataArray type=\"Int32\" Name=\"bone_pairing\" format=\"ascii\">\n");
    let mut codes = vec![-1i64; n];
    for (v, p) in pairings {
        codes[*v as usize] = pairing_code(p);
    }
    for c in codes {
        text.push_str(&format!("{c} "));
    }
    text.push_str("\n</DataArray>\n</PointData>\n<Points>\n<DataArray type=\"Float64\" NumberOfComponents=\"3\" format=\"ascii\">\n");
    for p in &mesh.positions {
        text.push_str(&format!("{} {} {}\n", p[0], p[1], p[2]));
    }
    text.push_str("</DataArray>\n</Points>\n<Cells>\n<DataArray type=\"Int64\" Name=\"connectivity\" format=\"ascii\">\n");
    for el in &mesh.elements {
        for v in el.node_slice() {
            text.push_str(&format!("{v} "));
        }
        text.push('\n');
    }
    text.push_str("</DataArray>\n<DataArray type=\"Int64\" Name=\"offsets\" format=\"ascii\">\n");
    let mut offset = 0;
    for el in &mesh.elements {
        offset += el.kind.node_count();
        text.push_str(&format!("{offset} "));
    }
    text.push_str("\n</DataArray>\n<DataArray type=\"UInt8\" Name=\"types\" format=\"ascii\">\n");
    for el in &mesh.elements {
        // VTK_HEXAHEDRON = 12, VTK_WEDGE = 13 (same node order as C3D8 / C3D6).
        text.push_str(match el.kind {
            ElementKind::Hex8 => "12 ",
            ElementKind::Wedge6 => "13 ",
            // Quadratic cells are written by their corners' linear types' quadratic forms.
            ElementKind::Hex20 | ElementKind::Hex20Reduced => "25 ",
            ElementKind::Wedge15 => "26 ",
            ElementKind::Tet10 => "24 ",
        });
    }
    text.push_str("\n</DataArray>\n</Cells>\n</Piece>\n</UnstructuredGrid>\n</VTKFile>\n");
    write_atomic(path, text.as_bytes())
}

pub use crate::files::write_atomically as write_atomic;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_and_hausdorff() {
        let d: Vec<f64> = (1..=100).map(|i| i as f64 / 10.0).collect();
        let s = summarize(&d);
        assert!((s.mean - 5.05).abs() < 1e-12);
        assert!((s.p95 - 9.5).abs() < 1e-12);
        assert_eq!(s.max, 10.0);
        assert!((within_percent(&d, 2.0) - 20.0).abs() < 1e-12);
    }

    #[test]
    fn distances_to_a_sphere() {
        let sphere = crate::register::test_support::sphere(10.0, 40);
        let index = SurfaceIndex::new(&sphere).unwrap();
        let d = distances(
            &[[0.0, 0.0, 13.0], [0.0, 20.0, 0.0], [0.0, 0.0, 0.0]],
            &index,
        );
        assert!((d[0] - 3.0).abs() < 1e-9);
        assert!((d[1] - 10.0).abs() < 0.05);
        assert!((d[2] - 10.0).abs() < 0.05);
    }

    /// A grid of `n` x `n` unit squares at height `z`, from `lo` (x and y), two triangles each.
    fn grid(lo: f64, n: usize, z: f64) -> crate::mesh::TriSurface {
        let mut positions = Vec::new();
        for j in 0..=n {
            for i in 0..=n {
                positions.push([lo + i as f64, lo + j as f64, z]);
            }
        }
        let at = |i: usize, j: usize| (j * (n + 1) + i) as u32;
        let mut triangles = Vec::new();
        for j in 0..n {
            for i in 0..n {
                triangles.push([at(i, j), at(i + 1, j), at(i + 1, j + 1)]);
                triangles.push([at(i, j), at(i + 1, j + 1), at(i, j + 1)]);
            }
        }
        crate::mesh::TriSurface {
            positions,
            triangles,
            ..Default::default()
        }
    }

    /// The model's skin: a 10 x 10 mm patch at z = 0 facing +z. The patient's: a 20 x 20 mm
    /// sheet 0.5 mm above it (the outer skin, wider than the model) and two 2 x 2 mm pockets
    /// below the patch's centre, 3 mm (a cavity wall: a ray up meets the sheet) and 8 mm (beyond
    /// the model's 5 mm tissue depth), and a nostril (an opening in the sheet with a wall in
    /// it). Measured: the sheet's vertices over the patch's inner triangles (0.5 mm); left out:
    /// those nearest its border triangles (the wider sheet and the patch's outermost ring), the
    /// pockets' and the nostril wall's.
    #[test]
    fn patient_skin_to_model_leaves_out_the_border_and_the_cavities() {
        let model = grid(0.0, 10, 0.0);
        let outward = vec![[0.0, 0.0, 5.0]; model.positions.len()];
        let mut patient = grid(-5.0, 20, 0.5);
        // A nostril: the square 7..8 x 7..8 of the sheet open, a wall hanging in the opening at
        // x = 7.5 (y 7.25..7.75) down to z = -1.5 (its normals sideways, its outward ray out of
        // the opening).
        let sheet = patient.positions.clone();
        patient.triangles.retain(|t| {
            let c = t.iter().fold([0.0; 3], |acc, &v| {
                crate::register::vec::add(acc, sheet[v as usize])
            });
            !((7.0..8.0).contains(&(c[0] / 3.0)) && (7.0..8.0).contains(&(c[1] / 3.0)))
        });
        let wall = crate::mesh::TriSurface {
            positions: (0..6)
                .map(|k| [7.5, 7.25 + 0.5 * (k % 2) as f64, 0.5 - (k / 2) as f64])
                .collect(),
            triangles: vec![[0, 1, 3], [0, 3, 2], [2, 3, 5], [2, 5, 4]],
            ..Default::default()
        };
        for pocket in [grid(2.3, 2, -3.0), grid(2.3, 2, -8.0), wall] {
            let offset = patient.positions.len() as u32;
            patient.positions.extend(&pocket.positions);
            patient
                .triangles
                .extend(pocket.triangles.iter().map(|t| t.map(|v| v + offset)));
        }
        let index = SurfaceIndex::new(&patient).unwrap();
        let r = patient_skin_to_model(&model.positions, &model.triangles, &outward, &index, None);
        assert_eq!(r.vertices_in_region, 21 * 21 + 18 + 6, "{r:?}");
        // The shallow pocket's 9 (the straight ray), the wall's 4 below the sheet (the tilted
        // rays meet the sheet around the 1 mm opening).
        assert_eq!(r.in_cavities, 9 + 4, "{r:?}");
        assert_eq!(r.behind_model_bone, 9, "{r:?}");
        // The wall's 2 at the opening's level (sideways normals).
        assert_eq!(r.facing_away, 2, "{r:?}");
        // Inner triangles: those with no node on the patch's outline, x and y in 1..=9; the
        // sheet's vertices at x, y in 2..=8 are nearest them only (7 x 7); those at x or y = 1
        // or 9 lie on the shared edges with the border ring and may go either way.
        let measured = r.distance_mm.count;
        assert!((49..=81).contains(&measured), "{r:?}");
        assert_eq!(
            measured + r.beyond_model_border + r.behind_model_bone + r.in_cavities + r.facing_away,
            r.vertices_in_region
        );
        assert!((r.distance_mm.max - 0.5).abs() < 1e-12, "{r:?}");
        assert!((r.distance_mm.mean - 0.5).abs() < 1e-12, "{r:?}");
        // A scanned box over the left half keeps only its vertices.
        let half = patient_skin_to_model(
            &model.positions,
            &model.triangles,
            &outward,
            &index,
            Some(crate::mesh::ScannedRegion::from_box(
                [-10.0; 3],
                [5.0, 20.0, 10.0],
            )),
        );
        assert!(
            half.vertices_in_region < r.vertices_in_region / 2 + 21 + 18,
            "{half:?}"
        );
        assert!(half.distance_mm.count < measured, "{half:?}");
    }

    /// The QA VTU holds, per node, the skin and bone distances (NaN where not measured) and the
    /// pairing code (-1 where there is none), in node order, read back from the file.
    #[test]
    fn the_vtu_carries_the_skin_and_bone_distances_and_the_pairing() {
        use crate::mesh::Element;
        use crate::register::bone::Pairing;
        let mut mesh = VolumeMesh::default();
        for k in 0..8u32 {
            let bit = |b: u32| f64::from((k >> b) & 1);
            mesh.push_node([bit(0), bit(1), bit(2)]);
        }
        mesh.push_element(Element::hex8([0, 1, 3, 2, 4, 5, 7, 6]));
        let nan = f64::NAN;
        let skin = [nan, nan, nan, nan, 0.25, 0.5, 0.75, 1.0];
        let bone = [0.125, 3.5, 1.25, nan, nan, nan, nan, nan];
        let pairings = [
            (
                0,
                Pairing::AlongColumn {
                    ratio: 1.0,
                    clamped: false,
                },
            ),
            (
                1,
                Pairing::BelowStep {
                    ratio: 2.0,
                    thin: false,
                    capped: false,
                },
            ),
            (
                2,
                Pairing::BelowStep {
                    ratio: 1.5,
                    thin: true,
                    capped: true,
                },
            ),
        ];
        let path = std::env::temp_dir().join(format!("facetwin-qa-{}.vtu", std::process::id()));
        write_vtu(&path, &mesh, &skin, &bone, &pairings).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        std::fs::remove_file(&path).unwrap();
        let field = |name: &str| -> Vec<String> {
            let start = text.find(&format!("Name=\"{name}\"")).expect(name);
            let body = &text[start..];
            let body = &body[body.find('>').unwrap() + 1..body.find("</DataArray>").unwrap()];
            body.split_whitespace().map(str::to_string).collect()
        };
        let read =
            |name: &str| -> Vec<f64> { field(name).iter().map(|v| v.parse().unwrap()).collect() };
        let same = |got: Vec<f64>, want: &[f64]| {
            got.len() == want.len()
                && got
                    .iter()
                    .zip(want)
                    .all(|(a, b)| a == b || (a.is_nan() && b.is_nan()))
        };
        assert!(same(read("skin_distance_mm"), &skin), "{text}");
        assert!(same(read("bone_distance_mm"), &bone), "{text}");
        assert_eq!(
            field("bone_pairing"),
            ["0", "20", "21", "-1", "-1", "-1", "-1", "-1"]
        );
    }
}
