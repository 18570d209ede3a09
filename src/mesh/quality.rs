//! Element quality: Jacobian determinants at the corners and the Gauss points of every element and
//! the scaled Jacobian, per element and summarised over a mesh.
//!
//! * The Jacobian `J(ξ) = Σ_a x_a ⊗ ∇N_a(ξ)` of the isoparametric map is evaluated at every corner
//!   node (natural coordinates ±1) and at the Gauss points of the full integration rule (2×2×2 for
//!   `Hex8`, 3×2 for `Wedge6`). A non-positive determinant anywhere means the element is inverted
//!   or degenerate and the FE solver must not be given it.
//! * The scaled Jacobian at a corner is the triple product of the three edges leaving the corner
//!   (for a hexahedron these are the columns of the corner Jacobian), normalised by their lengths,
//!   in [-1, 1]; 1 for a cube corner.
//!   For a wedge the triangle corners of an ideal (equilateral) wedge give sin 60° ≈ 0.866.
//!   The element's scaled Jacobian is its minimum over the corners (the Verdict library's
//!   definition, as in Cubit and ParaView's Mesh Quality filter).
//!
//! Determinants are in mm³ per unit natural volume (the mesh's length unit cubed).

use serde::{Deserialize, Serialize};

use super::vec3::{cross, dot, sub};
use super::{Element, ElementKind, Vec3, VolumeMesh};

/// The quality figures of one element.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ElementQuality {
    /// Smallest Jacobian determinant over the corner nodes (mm³).
    pub min_corner_jacobian: f64,
    /// Smallest Jacobian determinant over the Gauss points (mm³).
    pub min_gauss_jacobian: f64,
    /// Smallest scaled Jacobian over the corners, in [-1, 1].
    pub min_scaled_jacobian: f64,
}

impl ElementQuality {
    /// Positive at every corner and Gauss point: usable by the solver.
    pub fn is_valid(&self) -> bool {
        self.min_corner_jacobian > 0.0 && self.min_gauss_jacobian > 0.0
    }
}

/// The quality of a whole mesh.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct QualityReport {
    pub elements: usize,
    /// Smallest corner determinant over all elements (mm³).
    pub min_corner_jacobian: f64,
    /// Smallest Gauss-point determinant over all elements (mm³).
    pub min_gauss_jacobian: f64,
    /// Elements with a non-positive determinant at some corner or Gauss point.
    pub inverted: usize,
    pub min_scaled_jacobian: f64,
    pub mean_scaled_jacobian: f64,
    /// The threshold used for `below_threshold`.
    pub threshold: f64,
    /// Elements whose scaled Jacobian is below `threshold`.
    pub below_threshold: usize,
    /// Index of the element with the smallest scaled Jacobian (none for an empty mesh).
    pub worst_element: Option<u32>,
}

/// Per-element quality of every element of the mesh, in element order.
pub fn element_qualities(mesh: &VolumeMesh) -> Vec<ElementQuality> {
    mesh.elements
        .iter()
        .map(|element| element_quality(&mesh.positions, element))
        .collect()
}

/// The quality report of a mesh, counting elements with a scaled Jacobian below `threshold`.
pub fn quality_report(mesh: &VolumeMesh, threshold: f64) -> QualityReport {
    summarise(&element_qualities(mesh), threshold)
}

/// Summarises per-element figures (as returned by [`element_qualities`]).
pub fn summarise(qualities: &[ElementQuality], threshold: f64) -> QualityReport {
    let mut report = QualityReport {
        elements: qualities.len(),
        min_corner_jacobian: f64::INFINITY,
        min_gauss_jacobian: f64::INFINITY,
        inverted: 0,
        min_scaled_jacobian: f64::INFINITY,
        mean_scaled_jacobian: 0.0,
        threshold,
        below_threshold: 0,
        worst_element: None,
    };
    for (index, q) in qualities.iter().enumerate() {
        report.min_corner_jacobian = report.min_corner_jacobian.min(q.min_corner_jacobian);
        report.min_gauss_jacobian = report.min_gauss_jacobian.min(q.min_gauss_jacobian);
        if !q.is_valid() {
            report.inverted += 1;
        }
        if q.min_scaled_jacobian < report.min_scaled_jacobian {
            report.min_scaled_jacobian = q.min_scaled_jacobian;
            report.worst_element = Some(index as u32);
        }
        if q.min_scaled_jacobian < threshold {
            report.below_threshold += 1;
        }
        report.mean_scaled_jacobian += q.min_scaled_jacobian;
    }
    if !qualities.is_empty() {
        report.mean_scaled_jacobian /= qualities.len() as f64;
    }
    report
}

/// The quality of one element whose nodes index `positions`.
pub fn element_quality(positions: &[Vec3], element: &Element) -> ElementQuality {
    let x: Vec<Vec3> = element
        .node_slice()
        .iter()
        .map(|&n| positions[n as usize])
        .collect();
    // Quadratic elements are judged by their corners (their first nodes).
    let kind = corner_kind(element.kind);
    let (corners, gauss) = match kind {
        ElementKind::Wedge6 => (WEDGE_CORNERS.to_vec(), wedge_gauss_points()),
        ElementKind::Tet10 => (TET_CORNERS.to_vec(), vec![[0.25; 3]]),
        _ => (HEX_CORNERS.to_vec(), hex_gauss_points()),
    };
    let mut quality = ElementQuality {
        min_corner_jacobian: f64::INFINITY,
        min_gauss_jacobian: f64::INFINITY,
        min_scaled_jacobian: f64::INFINITY,
    };
    for xi in &corners {
        let det = det3(&jacobian(kind, &x, *xi));
        quality.min_corner_jacobian = quality.min_corner_jacobian.min(det);
    }
    let neighbours: &[[usize; 4]] = match kind {
        ElementKind::Wedge6 => &WEDGE_CORNER_EDGES,
        ElementKind::Tet10 => &[[0, 1, 2, 3], [1, 2, 0, 3], [2, 0, 1, 3], [3, 0, 2, 1]],
        _ => &HEX_CORNER_EDGES,
    };
    for &[corner, a, b, c] in neighbours {
        let edges = [
            sub(x[a], x[corner]),
            sub(x[b], x[corner]),
            sub(x[c], x[corner]),
        ];
        let lengths = edges.map(|e| dot(e, e).sqrt());
        let scaled = if lengths.iter().all(|&l| l > 0.0) {
            (dot(cross(edges[0], edges[1]), edges[2]) / (lengths[0] * lengths[1] * lengths[2]))
                .clamp(-1.0, 1.0)
        } else {
            -1.0
        };
        quality.min_scaled_jacobian = quality.min_scaled_jacobian.min(scaled);
    }
    for xi in &gauss {
        quality.min_gauss_jacobian = quality
            .min_gauss_jacobian
            .min(det3(&jacobian(kind, &x, *xi)));
    }
    quality
}

/// The kind whose corner geometry is judged: the linear hexahedron or wedge for the quadratic
/// ones; the tetrahedron by its four corners.
fn corner_kind(kind: ElementKind) -> ElementKind {
    match kind {
        ElementKind::Hex20 | ElementKind::Hex20Reduced => ElementKind::Hex8,
        ElementKind::Wedge15 => ElementKind::Wedge6,
        other => other,
    }
}

/// Natural coordinates of the tetrahedron's corners in C3D10 order.
const TET_CORNERS: [Vec3; 4] = [
    [0.0, 0.0, 0.0],
    [1.0, 0.0, 0.0],
    [0.0, 1.0, 0.0],
    [0.0, 0.0, 1.0],
];

/// Natural coordinates of the `Hex8` nodes in C3D8 (CalculiX) order: the reference
/// hexahedron's corner signs, shared by the solver's shape functions.
pub const HEX_CORNERS: [Vec3; 8] = [
    [-1.0, -1.0, -1.0],
    [1.0, -1.0, -1.0],
    [1.0, 1.0, -1.0],
    [-1.0, 1.0, -1.0],
    [-1.0, -1.0, 1.0],
    [1.0, -1.0, 1.0],
    [1.0, 1.0, 1.0],
    [-1.0, 1.0, 1.0],
];

/// For each corner: the corner and its three edge neighbours, ordered so that the triple product
/// of the edges is positive for a valid element (Verdict's convention).
const HEX_CORNER_EDGES: [[usize; 4]; 8] = [
    [0, 1, 3, 4],
    [1, 2, 0, 5],
    [2, 3, 1, 6],
    [3, 0, 2, 7],
    [4, 7, 5, 0],
    [5, 4, 6, 1],
    [6, 5, 7, 2],
    [7, 6, 4, 3],
];

const WEDGE_CORNER_EDGES: [[usize; 4]; 6] = [
    [0, 1, 2, 3],
    [1, 2, 0, 4],
    [2, 0, 1, 5],
    [3, 5, 4, 0],
    [4, 3, 5, 1],
    [5, 4, 3, 2],
];

/// Natural coordinates `(r, s, ζ)` of the `Wedge6` nodes in C3D6 order.
pub(crate) const WEDGE_CORNERS: [Vec3; 6] = [
    [0.0, 0.0, -1.0],
    [1.0, 0.0, -1.0],
    [0.0, 1.0, -1.0],
    [0.0, 0.0, 1.0],
    [1.0, 0.0, 1.0],
    [0.0, 1.0, 1.0],
];

fn hex_gauss_points() -> Vec<Vec3> {
    let g = 1.0 / 3f64.sqrt();
    HEX_CORNERS
        .iter()
        .map(|c| [c[0] * g, c[1] * g, c[2] * g])
        .collect()
}

fn wedge_gauss_points() -> Vec<Vec3> {
    let g = 1.0 / 3f64.sqrt();
    let triangle = [
        [1.0 / 6.0, 1.0 / 6.0],
        [2.0 / 3.0, 1.0 / 6.0],
        [1.0 / 6.0, 2.0 / 3.0],
    ];
    let mut points = Vec::with_capacity(6);
    for zeta in [-g, g] {
        for [r, s] in triangle {
            points.push([r, s, zeta]);
        }
    }
    points
}

/// Shape function gradients with respect to the natural coordinates.
fn shape_gradients(kind: ElementKind, xi: Vec3) -> Vec<Vec3> {
    match corner_kind(kind) {
        ElementKind::Tet10 => vec![
            [-1.0, -1.0, -1.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, 0.0, 1.0],
        ],
        ElementKind::Hex8 | ElementKind::Hex20 | ElementKind::Hex20Reduced => HEX_CORNERS
            .iter()
            .map(|c| {
                let (a, b, d) = (1.0 + c[0] * xi[0], 1.0 + c[1] * xi[1], 1.0 + c[2] * xi[2]);
                [
                    0.125 * c[0] * b * d,
                    0.125 * c[1] * a * d,
                    0.125 * c[2] * a * b,
                ]
            })
            .collect(),
        ElementKind::Wedge6 | ElementKind::Wedge15 => {
            let [r, s, z] = xi;
            let t = 1.0 - r - s;
            let (lo, hi) = (0.5 * (1.0 - z), 0.5 * (1.0 + z));
            vec![
                [-lo, -lo, -0.5 * t],
                [lo, 0.0, -0.5 * r],
                [0.0, lo, -0.5 * s],
                [-hi, -hi, 0.5 * t],
                [hi, 0.0, 0.5 * r],
                [0.0, hi, 0.5 * s],
            ]
        }
    }
}

/// `J[i][k] = d x_i / d ξ_k`.
fn jacobian(kind: ElementKind, x: &[Vec3], xi: Vec3) -> [[f64; 3]; 3] {
    let mut j = [[0.0; 3]; 3];
    for (grad, pos) in shape_gradients(kind, xi).iter().zip(x) {
        for (row, p) in j.iter_mut().zip(pos) {
            for (entry, g) in row.iter_mut().zip(grad) {
                *entry += p * g;
            }
        }
    }
    j
}

fn det3(m: &[[f64; 3]; 3]) -> f64 {
    m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
        - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unit_cube_has_scaled_jacobian_one_and_det_one_eighth() {
        let mesh = VolumeMesh::block([1.0, 1.0, 1.0], [1, 1, 1]);
        let q = element_quality(&mesh.positions, &mesh.elements[0]);
        // Measured at most 4.2e-17: bound 10 ulp of 1.
        assert!((q.min_scaled_jacobian - 1.0).abs() < 2e-15);
        // Natural cube [-1, 1]^3 maps to a unit cube: det = (1/2)^3.
        assert!((q.min_corner_jacobian - 0.125).abs() < 2e-15);
        assert!((q.min_gauss_jacobian - 0.125).abs() < 2e-15);
    }

    #[test]
    fn sheared_block_scaled_jacobian_is_cosine_of_shear() {
        let mut mesh = VolumeMesh::block([2.0, 1.0, 1.0], [1, 1, 1]);
        let angle = 0.4f64;
        for p in &mut mesh.positions {
            p[0] += p[1] * angle.tan();
        }
        let q = element_quality(&mesh.positions, &mesh.elements[0]);
        // Measured 0: bound 10 ulp.
        assert!((q.min_scaled_jacobian - angle.cos()).abs() < 2e-15);
        assert!(q.is_valid());
    }

    #[test]
    fn inverted_and_reversed_elements_are_caught() {
        let mut mesh = VolumeMesh::block([1.0, 1.0, 1.0], [1, 1, 1]);
        // Pull one top corner through the bottom face: negative at that corner only.
        mesh.positions[6] = [1.0, 1.0, -0.5];
        let q = element_quality(&mesh.positions, &mesh.elements[0]);
        assert!(q.min_corner_jacobian < 0.0);
        assert!(!q.is_valid());
        let mirrored = VolumeMesh::block([1.0, 1.0, 1.0], [1, 1, 1]);
        let mut e = mirrored.elements[0];
        e.nodes.swap(1, 3);
        e.nodes.swap(5, 7);
        let q = element_quality(&mirrored.positions, &e);
        assert!(q.min_gauss_jacobian < 0.0 && q.min_scaled_jacobian < 0.0);
    }

    #[test]
    fn right_wedge_is_valid_with_unit_scaled_jacobian_at_the_right_angle() {
        let positions = vec![
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, 0.0, 1.0],
            [1.0, 0.0, 1.0],
            [0.0, 1.0, 1.0],
        ];
        let q = element_quality(&positions, &Element::wedge6([0, 1, 2, 3, 4, 5]));
        assert!(q.is_valid());
        // The 45° corners: sin 45°.
        // Measured 1.1e-16 and 0: bound 10 ulp.
        assert!((q.min_scaled_jacobian - std::f64::consts::FRAC_1_SQRT_2).abs() < 2e-15);
        // Volume 1/2 = det * (reference volume 1/2 * 2): det = 1/2.
        assert!((q.min_gauss_jacobian - 0.5).abs() < 2e-15);
    }

    #[test]
    fn report_counts_below_threshold() {
        let mesh = VolumeMesh::block([3.0, 1.0, 1.0], [3, 1, 1]);
        let report = quality_report(&mesh, 0.5);
        assert_eq!(report.elements, 3);
        assert_eq!(report.below_threshold, 0);
        assert_eq!(report.inverted, 0);
        // Measured 0: bound 10 ulp.
        assert!((report.mean_scaled_jacobian - 1.0).abs() < 2e-15);
    }
}
