//! Which element of a volume mesh contains a point, and where in it: the thread cones are tied to
//! the tissue through the shape functions of the element that contains them.

use crate::mesh::{ElementKind, Vec3, VolumeMesh};

/// A point found inside an element.
#[derive(Clone, Debug, PartialEq)]
pub struct Location {
    /// Element index.
    pub element: u32,
    /// Reference coordinates in the element.
    pub xi: [f64; 3],
    /// `(node index, shape function value)`: the point moves as `sum N_a u_a`.
    pub weights: Vec<(u32, f64)>,
}

/// A uniform grid of bins over the mesh, each listing the elements whose bounding box meets it.
pub struct ElementLocator<'m> {
    mesh: &'m VolumeMesh,
    origin: Vec3,
    bin_size: f64,
    dims: [usize; 3],
    bins: Vec<Vec<u32>>,
}

/// How far outside the reference element (in reference units) a point may be and still count:
/// points on a shared face must be found in one of the two elements.
const INSIDE_TOLERANCE: f64 = 1e-9;

impl<'m> ElementLocator<'m> {
    pub fn new(mesh: &'m VolumeMesh) -> Self {
        let (lo, hi) = crate::mesh::vec3::bounds(&mesh.positions);
        let volume = (0..3).map(|k| (hi[k] - lo[k]).max(1e-9)).product::<f64>();
        // About two elements per bin on average.
        let bin_size = (2.0 * volume / mesh.elements.len().max(1) as f64).cbrt();
        let dims = [0, 1, 2].map(|k| (((hi[k] - lo[k]) / bin_size).ceil() as usize).max(1));
        let mut locator = ElementLocator {
            mesh,
            origin: lo,
            bin_size,
            dims,
            bins: vec![Vec::new(); dims[0] * dims[1] * dims[2]],
        };
        for (e, element) in mesh.elements.iter().enumerate() {
            let corners: Vec<Vec3> = element
                .node_slice()
                .iter()
                .map(|&n| mesh.positions[n as usize])
                .collect();
            let (elo, ehi) = crate::mesh::vec3::bounds(&corners);
            let (blo, bhi) = (locator.bin_of(elo), locator.bin_of(ehi));
            for i in blo[0]..=bhi[0] {
                for j in blo[1]..=bhi[1] {
                    for k in blo[2]..=bhi[2] {
                        let b = locator.bin_index([i, j, k]);
                        locator.bins[b].push(e as u32);
                    }
                }
            }
        }
        locator
    }

    /// The element containing `p`, or `None` when `p` is outside the mesh.
    pub fn locate(&self, p: Vec3) -> Option<Location> {
        if (0..3).any(|k| p[k] < self.origin[k] - self.bin_size * 1e-6) {
            return None;
        }
        let bin = self.bin_of(p);
        if (0..3)
            .any(|k| p[k] > self.origin[k] + self.bin_size * self.dims[k] as f64 * (1.0 + 1e-9))
        {
            return None;
        }
        self.bins[self.bin_index(bin)]
            .iter()
            .find_map(|&e| self.locate_in(e, p))
    }

    /// `p` in element `e`, if it is inside.
    pub fn locate_in(&self, e: u32, p: Vec3) -> Option<Location> {
        let element = &self.mesh.elements[e as usize];
        let nodes = element.node_slice();
        let xi = inverse_map(element.kind, nodes, &self.mesh.positions, p)?;
        if !inside_reference(element.kind, xi) {
            return None;
        }
        let (shape, _) = shape_functions(element.kind, xi);
        Some(Location {
            element: e,
            xi,
            weights: nodes.iter().copied().zip(shape).collect(),
        })
    }

    fn bin_of(&self, p: Vec3) -> [usize; 3] {
        [0, 1, 2].map(|k| {
            let t = ((p[k] - self.origin[k]) / self.bin_size).floor();
            (t.max(0.0) as usize).min(self.dims[k] - 1)
        })
    }

    fn bin_index(&self, b: [usize; 3]) -> usize {
        b[0] + self.dims[0] * (b[1] + self.dims[1] * b[2])
    }
}

fn shape_functions(kind: ElementKind, xi: [f64; 3]) -> (Vec<f64>, Vec<[f64; 3]>) {
    crate::fem::element::shape::shape(kind, xi)
}

fn inside_reference(kind: ElementKind, xi: [f64; 3]) -> bool {
    let t = INSIDE_TOLERANCE;
    crate::fem::element::shape::inside_reference(kind, xi, t)
}

/// Newton's method on `x(xi) = p`; `None` if it does not converge (far outside, or a degenerate
/// element).
fn inverse_map(kind: ElementKind, nodes: &[u32], positions: &[Vec3], p: Vec3) -> Option<[f64; 3]> {
    let mut xi = crate::fem::element::shape::reference_centre(kind);
    for _ in 0..30 {
        let (shape, grad) = shape_functions(kind, xi);
        let mut x = [0.0; 3];
        let mut jac = nalgebra::Matrix3::<f64>::zeros();
        for (a, &n) in nodes.iter().enumerate() {
            let xa = positions[n as usize];
            for i in 0..3 {
                x[i] += shape[a] * xa[i];
                for j in 0..3 {
                    jac[(i, j)] += xa[i] * grad[a][j];
                }
            }
        }
        let r = nalgebra::Vector3::new(p[0] - x[0], p[1] - x[1], p[2] - x[2]);
        let step = jac.try_inverse()? * r;
        for k in 0..3 {
            xi[k] += step[k];
        }
        if xi.iter().any(|c| c.abs() > 10.0) {
            return None;
        }
        if step.norm() < 1e-12 {
            return Some(xi);
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_points_in_a_sheared_block_and_interpolates_exactly() {
        let mut mesh = VolumeMesh::block([4.0, 3.0, 2.0], [4, 3, 2]);
        for p in &mut mesh.positions {
            p[0] += 0.3 * p[2] + 0.05 * p[1] * p[1];
        }
        let locator = ElementLocator::new(&mesh);
        for q in [[1.3, 0.7, 0.4], [2.9, 2.2, 1.7], [0.2, 0.1, 0.05]] {
            let p = [q[0] + 0.3 * q[2] + 0.05 * q[1] * q[1], q[1], q[2]];
            let found = locator.locate(p).expect("inside");
            let mut x = [0.0; 3];
            for &(n, w) in &found.weights {
                for (xk, pk) in x.iter_mut().zip(mesh.positions[n as usize]) {
                    *xk += w * pk;
                }
            }
            for k in 0..3 {
                // Measured 4.4e-16: bound 10 ulp of 4.
                assert!((x[k] - p[k]).abs() < 1e-14, "{x:?} vs {p:?}");
            }
            let sum: f64 = found.weights.iter().map(|w| w.1).sum();
            // Measured 0: bound 10 ulp.
            assert!((sum - 1.0).abs() < 3e-15);
        }
        assert!(locator.locate([-1.0, 1.0, 1.0]).is_none());
        assert!(locator.locate([2.0, 1.0, 2.5]).is_none());
    }
}
