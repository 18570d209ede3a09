//! Reference shape functions and Gauss rules of the solid elements, in CalculiX's node order.
//!
//! `Hex8` (C3D8): the reference cube `[-1, 1]^3`, 2x2x2 Gauss points. `Wedge6` (C3D6): the
//! reference triangle `{xi, eta >= 0, xi + eta <= 1}` times `zeta in [-1, 1]`, 3 triangle points
//! (exact for quadratics) times 2 Gauss points through the thickness. The quadratic kinds take
//! CalculiX's rules: `Hex20` (C3D20) 3x3x3 Gauss points, `Hex20Reduced` (C3D20R) 2x2x2,
//! `Wedge15` (C3D15) the 3 triangle points times 3 Gauss points, `Tet10` (C3D10) the 4-point
//! rule (exact for quadratics).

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

pub use super::shape::{hex8_shape, wedge6_shape, HEX_CORNERS};

/// A tensor rule of 1D Gauss points on `[-1, 1]`: `(abscissa, weight)`.
fn gauss_line(points: usize) -> Vec<(f64, f64)> {
    match points {
        2 => {
            let g = 1.0 / 3f64.sqrt();
            vec![(-g, 1.0), (g, 1.0)]
        }
        _ => {
            let g = (0.6f64).sqrt();
            vec![(-g, 5.0 / 9.0), (0.0, 8.0 / 9.0), (g, 5.0 / 9.0)]
        }
    }
}

type ShapeFn = fn([f64; 3]) -> (Vec<f64>, Vec<[f64; 3]>);

fn point(shape_fn: ShapeFn, xi: [f64; 3], weight: f64) -> QuadraturePoint {
    let (shape, gradient) = shape_fn(xi);
    QuadraturePoint {
        weight,
        shape,
        gradient,
    }
}

/// `n x n x n` Gauss points on the reference cube.
fn hex_rule(shape_fn: ShapeFn, n: usize) -> Vec<QuadraturePoint> {
    let line = gauss_line(n);
    let mut points = Vec::with_capacity(n * n * n);
    for &(z, wz) in &line {
        for &(y, wy) in &line {
            for &(x, wx) in &line {
                points.push(point(shape_fn, [x, y, z], wx * wy * wz));
            }
        }
    }
    points
}

/// The 3-point triangle rule times `n` Gauss points through the thickness.
fn wedge_rule(shape_fn: ShapeFn, n: usize) -> Vec<QuadraturePoint> {
    let triangle = [
        [1.0 / 6.0, 1.0 / 6.0],
        [2.0 / 3.0, 1.0 / 6.0],
        [1.0 / 6.0, 2.0 / 3.0],
    ];
    let mut points = Vec::with_capacity(3 * n);
    for (zeta, wz) in gauss_line(n) {
        for t in triangle {
            // Triangle area 1/2 shared by 3 points.
            points.push(point(shape_fn, [t[0], t[1], zeta], wz / 6.0));
        }
    }
    points
}

/// The 4-point rule of the tetrahedron (volume 1/6), exact for quadratics.
fn tet_rule(shape_fn: ShapeFn) -> Vec<QuadraturePoint> {
    let a = 0.585_410_196_624_968_5;
    let b = 0.138_196_601_125_010_5;
    [[b, b, b], [a, b, b], [b, a, b], [b, b, a]]
        .into_iter()
        .map(|xi| point(shape_fn, xi, 1.0 / 24.0))
        .collect()
}

/// The quadrature rule of an element kind.
pub fn rule(kind: ElementKind) -> Vec<QuadraturePoint> {
    use super::shape::{hex20_shape, tet10_shape, wedge15_shape};
    match kind {
        ElementKind::Hex8 => {
            let g = 1.0 / 3f64.sqrt();
            HEX_CORNERS
                .iter()
                .map(|c| point(hex8_shape, [c[0] * g, c[1] * g, c[2] * g], 1.0))
                .collect()
        }
        ElementKind::Wedge6 => wedge_rule(wedge6_shape, 2),
        ElementKind::Hex20 => hex_rule(hex20_shape, 3),
        ElementKind::Hex20Reduced => hex_rule(hex20_shape, 2),
        ElementKind::Wedge15 => wedge_rule(wedge15_shape, 3),
        ElementKind::Tet10 => tet_rule(tet10_shape),
    }
}

/// The most quadrature points of any kind (C3D20's 27).
pub const MAX_POINTS: usize = 27;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weights_sum_to_reference_volume_and_shapes_to_one() {
        for (kind, volume) in [
            (ElementKind::Hex8, 8.0),
            (ElementKind::Wedge6, 1.0),
            (ElementKind::Hex20, 8.0),
            (ElementKind::Hex20Reduced, 8.0),
            (ElementKind::Wedge15, 1.0),
            (ElementKind::Tet10, 1.0 / 6.0),
        ] {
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
