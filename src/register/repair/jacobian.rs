//! The element validity the repair works on: the Jacobian determinant and the scaled Jacobian
//! (determinant over the product of the Jacobian's column norms, in [-1, 1]) at every corner and
//! Gauss point of an element, with the FE stage's shape functions, so that the repair judges
//! elements as the solver integrates them. At the corners the scaled Jacobian is
//! [`crate::mesh::quality`]'s (the Verdict definition the model's report uses); the Gauss points
//! are added here because an element can fold inside while its corners stay positive. The shape
//! derivatives at the sample points are tabulated once and positions are kept on the stack: a
//! repair evaluates these millions of times, and its untangling energy differentiates them
//! ([`super::local_energy`]). Units: mm.

use std::sync::OnceLock;

use rayon::prelude::*;

use crate::fem::element::quadrature::{hex8_shape, wedge6_shape};
use crate::mesh::quality::{HEX_CORNERS, WEDGE_CORNERS};
use crate::mesh::{Element, ElementKind, Vec3, VolumeMesh};

use super::super::vec::{cross, dot, norm};

/// Natural coordinates of the sample points: corners, then Gauss points.
fn sample_points(kind: ElementKind) -> Vec<Vec3> {
    let g = 1.0 / 3f64.sqrt();
    match kind {
        ElementKind::Hex8 => {
            let mut p: Vec<Vec3> = HEX_CORNERS.to_vec();
            p.extend(HEX_CORNERS.iter().map(|c| c.map(|v| v * g)));
            p
        }
        ElementKind::Wedge6 => {
            let mut p: Vec<Vec3> = WEDGE_CORNERS.to_vec();
            for z in [-g, g] {
                for (r, s) in [
                    (1.0 / 6.0, 1.0 / 6.0),
                    (2.0 / 3.0, 1.0 / 6.0),
                    (1.0 / 6.0, 2.0 / 3.0),
                ] {
                    p.push([r, s, z]);
                }
            }
            p
        }
        // Quadratic elements (read from decks, never built by the face model): their nodes.
        quadratic => crate::fem::element::shape::node_coordinates(quadratic),
    }
}

/// Shape function values and natural derivatives at `p`: the FE stage's, so that repair judges
/// elements exactly as the solver integrates them.
pub(crate) fn shape_functions(kind: ElementKind, p: Vec3) -> (Vec<f64>, Vec<Vec3>) {
    match kind {
        ElementKind::Hex8 => hex8_shape(p),
        ElementKind::Wedge6 => wedge6_shape(p),
        quadratic => crate::fem::element::shape::shape(quadratic, p),
    }
}

/// Largest node count of an element kind.
const MAX_NODES: usize = crate::mesh::MAX_ELEMENT_NODES;

/// Shape function derivatives at every sample point of a kind, `[sample][node]`, computed once:
/// the quality checks run millions of times during a repair.
pub(super) fn derivative_table(kind: ElementKind) -> &'static [Vec<Vec3>] {
    static HEX: OnceLock<Vec<Vec<Vec3>>> = OnceLock::new();
    static WEDGE: OnceLock<Vec<Vec<Vec3>>> = OnceLock::new();
    static QUADRATIC: [OnceLock<Vec<Vec<Vec3>>>; 4] = [const { OnceLock::new() }; 4];
    let cell = match kind {
        ElementKind::Hex8 => &HEX,
        ElementKind::Wedge6 => &WEDGE,
        ElementKind::Hex20 => &QUADRATIC[0],
        ElementKind::Hex20Reduced => &QUADRATIC[1],
        ElementKind::Wedge15 => &QUADRATIC[2],
        ElementKind::Tet10 => &QUADRATIC[3],
    };
    cell.get_or_init(|| {
        sample_points(kind)
            .into_iter()
            .map(|p| shape_functions(kind, p).1)
            .collect()
    })
}

/// The Jacobian's columns `d x / d xi_c` at one sample point.
pub(super) fn jacobian_columns(x: &[Vec3], dn: &[Vec3]) -> [Vec3; 3] {
    let mut cols = [[0.0; 3]; 3];
    for (xa, d) in x.iter().zip(dn) {
        for (c, col) in cols.iter_mut().enumerate() {
            for r in 0..3 {
                col[r] += xa[r] * d[c];
            }
        }
    }
    cols
}

/// The Jacobian determinant and the scaled Jacobian (determinant over the product of the column
/// norms, in [-1, 1]; -1 for a degenerate column) at one sample point.
fn jacobian_at(x: &[Vec3], dn: &[Vec3]) -> (f64, f64) {
    let [a, b, c] = jacobian_columns(x, dn);
    let det = dot(a, cross(b, c));
    let scale = norm(a) * norm(b) * norm(c);
    let scaled = if scale > 0.0 { det / scale } else { -1.0 };
    (det, scaled)
}

/// Smallest Jacobian determinant (mm^3 per unit natural volume) and smallest scaled Jacobian of
/// an element over its corners and Gauss points.
pub fn element_quality(mesh: &VolumeMesh, element: &Element) -> (f64, f64) {
    let x = element_positions(mesh, element);
    quality_of(element.kind, &x[..element.kind.node_count()])
}

pub(super) fn element_positions(mesh: &VolumeMesh, element: &Element) -> [Vec3; MAX_NODES] {
    let mut x = [[0.0; 3]; MAX_NODES];
    for (slot, &n) in x.iter_mut().zip(element.node_slice()) {
        *slot = mesh.positions[n as usize];
    }
    x
}

fn quality_of(kind: ElementKind, x: &[Vec3]) -> (f64, f64) {
    derivative_table(kind)
        .iter()
        .map(|dn| jacobian_at(x, dn))
        .fold((f64::INFINITY, f64::INFINITY), |(d, s), (dp, sp)| {
            (d.min(dp), s.min(sp))
        })
}

/// Statistics of element validity over a mesh.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct JacobianStats {
    pub elements: usize,
    /// Elements with a non-positive Jacobian determinant at a corner or Gauss point.
    pub non_positive: usize,
    pub below_threshold: usize,
    pub threshold: f64,
    pub min_scaled_jacobian: f64,
    pub mean_min_scaled_jacobian: f64,
}

/// Jacobian statistics of every element.
pub fn jacobian_stats(mesh: &VolumeMesh, threshold: f64) -> JacobianStats {
    let q: Vec<(f64, f64)> = mesh
        .elements
        .par_iter()
        .map(|e| element_quality(mesh, e))
        .collect();
    let n = q.len();
    JacobianStats {
        elements: n,
        non_positive: q.iter().filter(|(d, _)| *d <= 0.0).count(),
        below_threshold: q
            .iter()
            .filter(|(d, s)| *d <= 0.0 || *s < threshold)
            .count(),
        threshold,
        min_scaled_jacobian: q.iter().map(|x| x.1).fold(f64::INFINITY, f64::min),
        mean_min_scaled_jacobian: q.iter().map(|x| x.1).sum::<f64>() / n.max(1) as f64,
    }
}

pub(super) fn is_bad(mesh: &VolumeMesh, e: &Element, threshold: f64) -> bool {
    let (d, s) = element_quality(mesh, e);
    d <= 0.0 || s < threshold
}

/// Indices of the elements below the threshold (or inverted), in parallel.
pub(super) fn bad_elements(mesh: &VolumeMesh, threshold: f64) -> Vec<usize> {
    (0..mesh.element_count())
        .into_par_iter()
        .filter(|&e| is_bad(mesh, &mesh.elements[e], threshold))
        .collect()
}
