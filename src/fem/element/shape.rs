//! Shape functions of the quadratic solid elements and their reference gradients, in
//! CalculiX's node order (corners, then one mid-side node per edge; see
//! [`crate::mesh::ElementKind`]).
//!
//! * 20-node hexahedron (serendipity) on `[-1, 1]^3`: corner `a` with signs `c`:
//!   `N = (1 + c.xi)(1 + c.eta)(1 + c.zeta)(c.xi + c.eta + c.zeta - 2) / 8`; mid-side node with
//!   zero coordinate along axis `k`: `N = (1 - xi_k^2) prod_{m != k} (1 + c_m xi_m) / 4`.
//! * 15-node wedge on triangle `{xi, eta >= 0, xi + eta <= 1}` times `zeta in [-1, 1]`, with
//!   `L = (1 - xi - eta, xi, eta)`: corner `N = L_i ((2 L_i - 1)(1 + zeta_i zeta) - (1 - zeta^2)) / 2`,
//!   triangle mid-side `N = 2 L_i L_j (1 + zeta_k zeta)`, vertical mid-side `N = L_i (1 - zeta^2)`.
//! * 10-node tetrahedron with `L = (1 - xi - eta - zeta, xi, eta, zeta)`: corner
//!   `N = L_i (2 L_i - 1)`, mid-side `N = 4 L_i L_j`.

pub use crate::mesh::quality::HEX_CORNERS;

/// The edges of a hexahedron as corner pairs, in the order of CalculiX's C3D20 nodes 9 to 20.
pub const HEX20_EDGES: [[usize; 2]; 12] = [
    [0, 1],
    [1, 2],
    [2, 3],
    [3, 0],
    [4, 5],
    [5, 6],
    [6, 7],
    [7, 4],
    [0, 4],
    [1, 5],
    [2, 6],
    [3, 7],
];

/// The edges of a wedge as corner pairs, in the order of CalculiX's C3D15 nodes 7 to 15.
pub const WEDGE15_EDGES: [[usize; 2]; 9] = [
    [0, 1],
    [1, 2],
    [2, 0],
    [3, 4],
    [4, 5],
    [5, 3],
    [0, 3],
    [1, 4],
    [2, 5],
];

/// The edges of the tetrahedron as corner pairs, in the order of CalculiX's C3D10 nodes 5 to 10.
pub const TET10_EDGES: [[usize; 2]; 6] = [[0, 1], [1, 2], [2, 0], [0, 3], [1, 3], [2, 3]];

/// Shape values and reference gradients of the 20-node hexahedron at `xi`.
pub fn hex20_shape(xi: [f64; 3]) -> (Vec<f64>, Vec<[f64; 3]>) {
    let mut shape = Vec::with_capacity(20);
    let mut gradient = Vec::with_capacity(20);
    for c in HEX_CORNERS {
        let f = [0, 1, 2].map(|k| 1.0 + c[k] * xi[k]);
        let s = c[0] * xi[0] + c[1] * xi[1] + c[2] * xi[2] - 2.0;
        shape.push(0.125 * f[0] * f[1] * f[2] * s);
        gradient.push([0, 1, 2].map(|k| {
            let others = f[(k + 1) % 3] * f[(k + 2) % 3];
            0.125 * c[k] * others * (s + f[k])
        }));
    }
    for [a, b] in HEX20_EDGES {
        let c = [0, 1, 2].map(|k| 0.5 * (HEX_CORNERS[a][k] + HEX_CORNERS[b][k]));
        let k = (0..3)
            .find(|&k| c[k] == 0.0)
            .expect("a hexahedron edge runs along one axis");
        let (m1, m2) = ((k + 1) % 3, (k + 2) % 3);
        let q = 1.0 - xi[k] * xi[k];
        let (f1, f2) = (1.0 + c[m1] * xi[m1], 1.0 + c[m2] * xi[m2]);
        shape.push(0.25 * q * f1 * f2);
        let mut g = [0.0; 3];
        g[k] = -0.5 * xi[k] * f1 * f2;
        g[m1] = 0.25 * q * c[m1] * f2;
        g[m2] = 0.25 * q * f1 * c[m2];
        gradient.push(g);
    }
    (shape, gradient)
}

/// `dL_i/d(xi, eta)` of the triangle's area coordinates.
const TRI_DL: [[f64; 2]; 3] = [[-1.0, -1.0], [1.0, 0.0], [0.0, 1.0]];

/// Shape values and reference gradients of the 15-node wedge at `(xi, eta, zeta)`.
pub fn wedge15_shape(p: [f64; 3]) -> (Vec<f64>, Vec<[f64; 3]>) {
    let [xi, eta, zeta] = p;
    let l = [1.0 - xi - eta, xi, eta];
    let q = 1.0 - zeta * zeta;
    let level = |node: usize| if node < 3 { -1.0 } else { 1.0 };
    let mut shape = Vec::with_capacity(15);
    let mut gradient = Vec::with_capacity(15);
    // d/d(xi, eta, zeta) from dN/dL_i (per corner) and dN/dzeta.
    let combine = |dl: [f64; 3], dz: f64| {
        let mut g = [0.0, 0.0, dz];
        for i in 0..3 {
            g[0] += dl[i] * TRI_DL[i][0];
            g[1] += dl[i] * TRI_DL[i][1];
        }
        g
    };
    for node in 0..6 {
        let (i, zi) = (node % 3, level(node));
        let c = 1.0 + zi * zeta;
        shape.push(0.5 * l[i] * ((2.0 * l[i] - 1.0) * c - q));
        let mut dl = [0.0; 3];
        dl[i] = 0.5 * ((4.0 * l[i] - 1.0) * c - q);
        gradient.push(combine(
            dl,
            0.5 * l[i] * ((2.0 * l[i] - 1.0) * zi + 2.0 * zeta),
        ));
    }
    for (e, [a, b]) in WEDGE15_EDGES.iter().copied().enumerate() {
        if e < 6 {
            let (i, j, zk) = (a % 3, b % 3, level(a));
            let c = 1.0 + zk * zeta;
            shape.push(2.0 * l[i] * l[j] * c);
            let mut dl = [0.0; 3];
            dl[i] = 2.0 * l[j] * c;
            dl[j] = 2.0 * l[i] * c;
            gradient.push(combine(dl, 2.0 * l[i] * l[j] * zk));
        } else {
            let i = a % 3;
            shape.push(l[i] * q);
            let mut dl = [0.0; 3];
            dl[i] = q;
            gradient.push(combine(dl, -2.0 * zeta * l[i]));
        }
    }
    (shape, gradient)
}

/// `dL_i/d(xi, eta, zeta)` of the tetrahedron's volume coordinates.
const TET_DL: [[f64; 3]; 4] = [
    [-1.0, -1.0, -1.0],
    [1.0, 0.0, 0.0],
    [0.0, 1.0, 0.0],
    [0.0, 0.0, 1.0],
];

/// Shape values and reference gradients of the 10-node tetrahedron at `(xi, eta, zeta)`.
pub fn tet10_shape(p: [f64; 3]) -> (Vec<f64>, Vec<[f64; 3]>) {
    let l = [1.0 - p[0] - p[1] - p[2], p[0], p[1], p[2]];
    let mut shape = Vec::with_capacity(10);
    let mut gradient = Vec::with_capacity(10);
    for i in 0..4 {
        shape.push(l[i] * (2.0 * l[i] - 1.0));
        gradient.push(TET_DL[i].map(|d| (4.0 * l[i] - 1.0) * d));
    }
    for [i, j] in TET10_EDGES {
        shape.push(4.0 * l[i] * l[j]);
        gradient.push([0, 1, 2].map(|k| 4.0 * (TET_DL[i][k] * l[j] + l[i] * TET_DL[j][k])));
    }
    (shape, gradient)
}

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

/// Shape values and reference gradients of any solid kind at `xi`.
pub fn shape(kind: crate::mesh::ElementKind, xi: [f64; 3]) -> (Vec<f64>, Vec<[f64; 3]>) {
    use crate::mesh::ElementKind;
    match kind {
        ElementKind::Hex8 => hex8_shape(xi),
        ElementKind::Wedge6 => wedge6_shape(xi),
        ElementKind::Hex20 | ElementKind::Hex20Reduced => hex20_shape(xi),
        ElementKind::Wedge15 => wedge15_shape(xi),
        ElementKind::Tet10 => tet10_shape(xi),
    }
}

/// Whether reference coordinates `xi` lie in the reference element of `kind` (within `t`).
pub fn inside_reference(kind: crate::mesh::ElementKind, xi: [f64; 3], t: f64) -> bool {
    use crate::mesh::ElementKind;
    match kind {
        ElementKind::Hex8 | ElementKind::Hex20 | ElementKind::Hex20Reduced => {
            xi.iter().all(|c| c.abs() <= 1.0 + t)
        }
        ElementKind::Wedge6 | ElementKind::Wedge15 => {
            xi[0] >= -t && xi[1] >= -t && xi[0] + xi[1] <= 1.0 + t && xi[2].abs() <= 1.0 + t
        }
        ElementKind::Tet10 => xi.iter().all(|&c| c >= -t) && xi.iter().sum::<f64>() <= 1.0 + t,
    }
}

/// The reference centre of `kind` (a start for inverse maps).
pub fn reference_centre(kind: crate::mesh::ElementKind) -> [f64; 3] {
    use crate::mesh::ElementKind;
    match kind {
        ElementKind::Hex8 | ElementKind::Hex20 | ElementKind::Hex20Reduced => [0.0; 3],
        ElementKind::Wedge6 | ElementKind::Wedge15 => [1.0 / 3.0, 1.0 / 3.0, 0.0],
        ElementKind::Tet10 => [0.25; 3],
    }
}

/// Reference coordinates of the nodes of each quadratic kind (for tests and interpolation).
pub fn node_coordinates(kind: crate::mesh::ElementKind) -> Vec<[f64; 3]> {
    use crate::mesh::ElementKind;
    let mid = |corners: &[[f64; 3]], edges: &[[usize; 2]]| {
        let mut all = corners.to_vec();
        all.extend(
            edges
                .iter()
                .map(|&[a, b]| [0, 1, 2].map(|k| 0.5 * (corners[a][k] + corners[b][k]))),
        );
        all
    };
    let wedge: Vec<[f64; 3]> = (0..6)
        .map(|n| {
            let t = [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]][n % 3];
            [t[0], t[1], if n < 3 { -1.0 } else { 1.0 }]
        })
        .collect();
    let tet = [
        [0.0, 0.0, 0.0],
        [1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0, 0.0, 1.0],
    ];
    match kind {
        ElementKind::Hex8 => HEX_CORNERS.to_vec(),
        ElementKind::Wedge6 => wedge,
        ElementKind::Hex20 | ElementKind::Hex20Reduced => mid(&HEX_CORNERS, &HEX20_EDGES),
        ElementKind::Wedge15 => mid(&wedge, &WEDGE15_EDGES),
        ElementKind::Tet10 => mid(&tet, &TET10_EDGES),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::ElementKind;

    const KINDS: [ElementKind; 5] = [
        ElementKind::Hex8,
        ElementKind::Wedge6,
        ElementKind::Hex20,
        ElementKind::Wedge15,
        ElementKind::Tet10,
    ];

    #[test]
    fn each_shape_function_is_one_at_its_node_and_zero_at_the_others() {
        for kind in KINDS {
            let nodes = node_coordinates(kind);
            assert_eq!(nodes.len(), kind.node_count());
            for (b, xb) in nodes.iter().enumerate() {
                let (n, _) = shape(kind, *xb);
                for (a, na) in n.iter().enumerate() {
                    let expected = if a == b { 1.0 } else { 0.0 };
                    assert!(
                        (na - expected).abs() < 1e-14,
                        "{kind:?} N{a} at node {b}: {na}"
                    );
                }
            }
        }
    }

    #[test]
    fn gradients_match_central_differences() {
        let x = [0.21, 0.17, -0.33];
        for kind in KINDS {
            let (_, grad) = shape(kind, x);
            for k in 0..3 {
                let h = 1e-6;
                let (mut xp, mut xm) = (x, x);
                xp[k] += h;
                xm[k] -= h;
                let (np, nm) = (shape(kind, xp).0, shape(kind, xm).0);
                for a in 0..kind.node_count() {
                    let fd = (np[a] - nm[a]) / (2.0 * h);
                    // Central differences of quadratics are exact up to rounding (~1e-10).
                    assert!((fd - grad[a][k]).abs() < 1e-8, "{kind:?} dN{a}/dxi{k}");
                }
            }
        }
    }
}
