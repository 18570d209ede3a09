//! Reference shape functions and Gauss rules of the solid elements, in CalculiX's node order.
//!
//! `Hex8` (C3D8): the reference cube `[-1, 1]^3`, 2x2x2 Gauss points. `Wedge6` (C3D6): the
//! reference triangle `{xi, eta >= 0, xi + eta <= 1}` times `zeta in [-1, 1]`, 3 triangle points
//! (exact for quadratics) times 2 Gauss points through the thickness.

use crate::mesh::ElementKind;

/// One quadrature point: reference coordinates, weight, shape values and reference gradients.
#[derive(Clone, Debug)]
pub struct QuadraturePoint {
    pub weight: f64,
    /// `N_a` at the point, one per node.
    pub shape: Vec<f64>,
    /// `dN_a / d(xi, eta, zeta)`, one row per node.
    pub gradient: Vec<[f64; 3]>,
}

/// The corner signs of the reference hexahedron, CalculiX order.
pub const HEX_CORNERS: [[f64; 3]; 8] = [
    [-1.0, -1.0, -1.0],
    [1.0, -1.0, -1.0],
    [1.0, 1.0, -1.0],
    [-1.0, 1.0, -1.0],
    [-1.0, -1.0, 1.0],
    [1.0, -1.0, 1.0],
    [1.0, 1.0, 1.0],
    [-1.0, 1.0, 1.0],
];

/// Trilinear shape functions of the hexahedron and their reference gradients at `xi`.
pub fn hex8_shape(xi: [f64; 3]) -> (Vec<f64>, Vec<[f64; 3]>) {
    let mut shape = Vec::with_capacity(8);
    let mut gradient = Vec::with_capacity(8);
    for c in HEX_CORNERS {
        let f = [1.0 + c[0] * xi[0], 1.0 + c[1] * xi[1], 1.0 + c[2] * xi[2]];
        shape.push(0.125 * f[0] * f[1] * f[2]);
        gradient.push([
            0.125 * c[0] * f[1] * f[2],
            0.125 * f[0] * c[1] * f[2],
            0.125 * f[0] * f[1] * c[2],
        ]);
    }
    (shape, gradient)
}

/// Linear-triangle times linear-line shape functions of the wedge at `(xi, eta, zeta)`.
pub fn wedge6_shape(p: [f64; 3]) -> (Vec<f64>, Vec<[f64; 3]>) {
    let [xi, eta, zeta] = p;
    let tri = [1.0 - xi - eta, xi, eta];
    let dtri = [[-1.0, -1.0], [1.0, 0.0], [0.0, 1.0]];
    let mut shape = Vec::with_capacity(6);
    let mut gradient = Vec::with_capacity(6);
    for (s, line) in [(-1.0, 0.5 * (1.0 - zeta)), (1.0, 0.5 * (1.0 + zeta))] {
        for a in 0..3 {
            shape.push(tri[a] * line);
            gradient.push([dtri[a][0] * line, dtri[a][1] * line, tri[a] * 0.5 * s]);
        }
    }
    (shape, gradient)
}

/// The quadrature rule of an element kind (full integration of the trilinear element).
pub fn rule(kind: ElementKind) -> Vec<QuadraturePoint> {
    let g = 1.0 / 3f64.sqrt();
    match kind {
        ElementKind::Hex8 => {
            let mut points = Vec::with_capacity(8);
            for c in HEX_CORNERS {
                let (shape, gradient) = hex8_shape([c[0] * g, c[1] * g, c[2] * g]);
                points.push(QuadraturePoint {
                    weight: 1.0,
                    shape,
                    gradient,
                });
            }
            points
        }
        ElementKind::Wedge6 => {
            let triangle = [
                [1.0 / 6.0, 1.0 / 6.0],
                [2.0 / 3.0, 1.0 / 6.0],
                [1.0 / 6.0, 2.0 / 3.0],
            ];
            let mut points = Vec::with_capacity(6);
            for zeta in [-g, g] {
                for t in triangle {
                    let (shape, gradient) = wedge6_shape([t[0], t[1], zeta]);
                    points.push(QuadraturePoint {
                        // Triangle area 1/2 shared by 3 points, line weights 1.
                        weight: 1.0 / 6.0,
                        shape,
                        gradient,
                    });
                }
            }
            points
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weights_sum_to_reference_volume_and_shapes_to_one() {
        for (kind, volume) in [(ElementKind::Hex8, 8.0), (ElementKind::Wedge6, 1.0)] {
            let points = rule(kind);
            let total: f64 = points.iter().map(|p| p.weight).sum();
            assert!((total - volume).abs() < 1e-14);
            for p in &points {
                let sum: f64 = p.shape.iter().sum();
                // Measured 1.1e-16 (sums) and 5.6e-17 (gradients): bound 10 ulp of 1.
                assert!((sum - 1.0).abs() < 2e-15);
                for k in 0..3 {
                    let g: f64 = p.gradient.iter().map(|d| d[k]).sum();
                    assert!(g.abs() < 2e-15);
                }
            }
        }
    }
}
