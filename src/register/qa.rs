//! The fit's quality report: distances from the model's skin nodes to the patient's skin (exact
//! point-to-triangle distances), element validity before and after repair, which start was used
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
    /// "landmarks_tps", "anatomical_axes_icp" (a volume's data, in its patient frame) or
    /// "principal_axes_icp".
    pub start: String,
    pub skin_distance_mm: DistanceStats,
    /// Share of the measured skin nodes within 2 mm of the patient's skin (%).
    pub within_2mm_percent: f64,
    /// Bone-attached nodes to the bone surface, when a CT gave one.
    pub bone_distance_mm: Option<DistanceStats>,
    /// The same over the nodes whose column met the bone (see `bone_pairing`).
    pub bone_distance_paired_mm: Option<DistanceStats>,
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

/// Share of distances at or below `limit` (%).
pub fn within_percent(distances: &[f64], limit: f64) -> f64 {
    100.0 * distances.iter().filter(|&&d| d <= limit).count() as f64 / distances.len().max(1) as f64
}

/// Writes the mesh as a VTK XML unstructured grid with the point field `skin_distance_mm`
/// (NaN where not measured), atomically.
pub fn write_vtu(path: &Path, mesh: &VolumeMesh, node_distance: &[f64]) -> crate::Result<()> {
    let mut text = String::new();
    let n = mesh.node_count();
    let e = mesh.element_count();
    text.push_str("<?xml version=\"1.0\"?>\n<VTKFile type=\"UnstructuredGrid\" version=\"0.1\" byte_order=\"LittleEndian\">\n<UnstructuredGrid>\n");
    text.push_str(&format!(
        "<Piece NumberOfPoints=\"{n}\" NumberOfCells=\"{e}\">\n"
    ));
    text.push_str("<PointData Scalars=\"skin_distance_mm\">\n<DataArray type=\"Float64\" Name=\"skin_distance_mm\" format=\"ascii\">\n");
    for d in node_distance {
        text.push_str(&if d.is_finite() {
            format!("{d:.6} ")
        } else {
            "NaN ".into()
        });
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
}
