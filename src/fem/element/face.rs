//! Faces of the hexahedra (CalculiX's face numbers 1 to 6 of C3D8, C3D20, C3D20R) and the
//! consistent nodal forces of a uniform pressure on one of them.
//!
//! Face `k` of a hexahedron is, by corner nodes: 1: 1-2-3-4, 2: 5-8-7-6, 3: 1-5-6-2,
//! 4: 2-6-7-3, 5: 3-7-8-4, 6: 4-8-5-1; a quadratic face adds the mid-side nodes of its edges.
//! A positive pressure pushes on the face, against its outward normal:
//! `f_a = -p int N_a n dA` over the reference face (a dead load), by 2x2 (4-node face) or
//! 3x3 (8-node face) Gauss points.

use super::shape::HEX20_EDGES;
use crate::mesh::ElementKind;

/// The corners (0-based) of hexahedron face `1..=6`, in CalculiX's order.
pub const HEX_FACES: [[usize; 4]; 6] = [
    [0, 1, 2, 3],
    [4, 7, 6, 5],
    [0, 4, 5, 1],
    [1, 5, 6, 2],
    [2, 6, 7, 3],
    [3, 7, 4, 0],
];

/// The local nodes of face `face` (1 to 6) of an element of `kind`: the 4 corners, then for a
/// quadratic element the mid-side nodes of edges corner 1-2, 2-3, 3-4, 4-1. `None` when the
/// kind has no such face (only hexahedra are supported).
pub fn face_nodes(kind: ElementKind, face: usize) -> Option<Vec<usize>> {
    let hex = matches!(
        kind,
        ElementKind::Hex8 | ElementKind::Hex20 | ElementKind::Hex20Reduced
    );
    if !hex || !(1..=6).contains(&face) {
        return None;
    }
    let corners = HEX_FACES[face - 1];
    let mut nodes = corners.to_vec();
    if kind.is_quadratic() {
        for k in 0..4 {
            let (a, b) = (corners[k], corners[(k + 1) % 4]);
            let edge = HEX20_EDGES
                .iter()
                .position(|&[i, j]| (i, j) == (a, b) || (i, j) == (b, a))
                .expect("a face edge is an element edge");
            nodes.push(8 + edge);
        }
    }
    Some(nodes)
}

/// Shape values and `(d/dxi, d/deta)` of the 4- or 8-node quadrilateral at `(xi, eta)`.
fn quad_shape(nodes: usize, xi: f64, eta: f64) -> (Vec<f64>, Vec<[f64; 2]>) {
    let corners = [[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]];
    let mut n = Vec::with_capacity(nodes);
    let mut d = Vec::with_capacity(nodes);
    for c in corners {
        let (a, b) = (1.0 + c[0] * xi, 1.0 + c[1] * eta);
        if nodes == 4 {
            n.push(0.25 * a * b);
            d.push([0.25 * c[0] * b, 0.25 * a * c[1]]);
        } else {
            let s = c[0] * xi + c[1] * eta - 1.0;
            n.push(0.25 * a * b * s);
            d.push([0.25 * c[0] * b * (s + a), 0.25 * c[1] * a * (s + b)]);
        }
    }
    if nodes == 8 {
        // Mid-sides of edges 1-2 (eta = -1), 2-3 (xi = 1), 3-4 (eta = 1), 4-1 (xi = -1).
        for (axis, sign) in [(1, -1.0), (0, 1.0), (1, 1.0), (0, -1.0)] {
            if axis == 1 {
                let b = 1.0 + sign * eta;
                n.push(0.5 * (1.0 - xi * xi) * b);
                d.push([-xi * b, 0.5 * (1.0 - xi * xi) * sign]);
            } else {
                let a = 1.0 + sign * xi;
                n.push(0.5 * (1.0 - eta * eta) * a);
                d.push([0.5 * (1.0 - eta * eta) * sign, -eta * a]);
            }
        }
    }
    (n, d)
}

/// The nodal forces (N) of pressure `p` (MPa) on a face with node positions `x` (mm, in
/// [`face_nodes`] order); `inside` is a point of the element (mm), to orient the normal out.
pub fn pressure_forces(x: &[[f64; 3]], inside: [f64; 3], p: f64) -> Vec<[f64; 3]> {
    let line: Vec<(f64, f64)> = if x.len() == 4 {
        let g = 1.0 / 3f64.sqrt();
        vec![(-g, 1.0), (g, 1.0)]
    } else {
        let g = 0.6f64.sqrt();
        vec![(-g, 5.0 / 9.0), (0.0, 8.0 / 9.0), (g, 5.0 / 9.0)]
    };
    let centre: Vec<f64> = (0..3)
        .map(|k| x.iter().map(|p| p[k]).sum::<f64>() / x.len() as f64)
        .collect();
    let mut forces = vec![[0.0; 3]; x.len()];
    for &(xi, wx) in &line {
        for &(eta, wy) in &line {
            let (n, d) = quad_shape(x.len(), xi, eta);
            let mut t1 = [0.0; 3];
            let mut t2 = [0.0; 3];
            for (xa, da) in x.iter().zip(&d) {
                for k in 0..3 {
                    t1[k] += xa[k] * da[0];
                    t2[k] += xa[k] * da[1];
                }
            }
            let mut area = [
                t1[1] * t2[2] - t1[2] * t2[1],
                t1[2] * t2[0] - t1[0] * t2[2],
                t1[0] * t2[1] - t1[1] * t2[0],
            ];
            let outward: f64 = (0..3).map(|k| area[k] * (centre[k] - inside[k])).sum();
            if outward < 0.0 {
                area = area.map(|a| -a);
            }
            for (f, na) in forces.iter_mut().zip(&n) {
                for k in 0..3 {
                    f[k] -= p * wx * wy * na * area[k];
                }
            }
        }
    }
    forces
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pressure_on_a_face_sums_to_pressure_times_area_along_the_inward_normal() {
        // The face z = 2 of a 3 x 1 element: area 3, outward normal +z.
        let quad = [
            [0.0, 0.0, 2.0],
            [3.0, 0.0, 2.0],
            [3.0, 1.0, 2.0],
            [0.0, 1.0, 2.0],
        ];
        let mut eight = quad.to_vec();
        for k in 0..4 {
            let (a, b) = (quad[k], quad[(k + 1) % 4]);
            eight.push([0, 1, 2].map(|i| 0.5 * (a[i] + b[i])));
        }
        for x in [quad.to_vec(), eight] {
            let f = pressure_forces(&x, [1.5, 0.5, 0.0], 2.0);
            let total: Vec<f64> = (0..3).map(|k| f.iter().map(|v| v[k]).sum()).collect();
            assert!(total[0].abs() < 1e-12 && total[1].abs() < 1e-12);
            assert!((total[2] + 6.0).abs() < 1e-12, "{total:?}");
        }
    }
}
