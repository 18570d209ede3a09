//! Solid elements (8-node hexahedron, 6-node wedge) and the two-node truss, total Lagrangian.
//!
//! The solid element energy is
//! `Pi_e(u) = sum_gp W_iso(F) w_gp + V_e U(theta_e)`, `theta_e = (1/V_e) int J dV` (mean
//! dilatation, Q1P0): one volume change per element, which keeps nearly incompressible tissue
//! from locking. It is a pure displacement energy, so the tangent is symmetric:
//!
//! * `f = sum B^T P_iso w + U'(theta) g`, `g = int dJ/du dV`, `dJ/dF = J F^-T`;
//! * `K = sum B^T A_iso B w + U'(theta) int d2J/du2 dV + U''(theta)/V_e g g^T`, with
//!   `d2J/du_ai du_bj = J (n_ai n_bj - n_aj n_bi)`, `n_a = F^-T dN_a/dX` (spatial gradients).
//!
//! The quadratic elements are CalculiX's pure displacement elements (`U(J)` at every Gauss point
//! of C3D20's 27, C3D20R's 8, C3D15's 9, C3D10's 4): compressible solids do not lock with
//! them, and they reproduce CalculiX's answers. Their hybrid forms (`Element::hybrid`: C3D20H,
//! C3D20RH, C3D15H) generalise the one dilatation to its `L2`
//! projection onto the linear functions of the element, `theta = q^T M^-1 int q J dV` with
//! `q = (1, X - X_c, Y - Y_c, Z - Z_c) / h`, `M = int q q^T dV` (Q2/P1, the mixed u/p element with a
//! discontinuous linear pressure condensed out): a constant pressure (Q2/P0) would drop the
//! dilatation that varies linearly through a bent beam and soften compressible solids well
//! beyond discretisation error, while a linear pressure keeps it and still does not lock. The
//! energy is `sum_gp w U(theta_gp)`; with `p_gp = q_gp^T s`, `s = M^-1 sum_gp w U'(theta_gp) q_gp`,
//! the force is `sum_gp w p_gp dJ/du` and the tangent adds `G^T M^-1 H M^-1 G`
//! (`G_k = int q_k dJ/du dV`, `H = sum_gp w U''(theta_gp) q q^T`) and `sum_gp w p_gp d2J/du2`. The
//! hybrid 10-node tetrahedron (C3D10H) keeps one dilatation (P2/P0): its 4-point rule would make a
//! linear projection the identity, hence lock. With `q = 1` this is the mean dilatation above.
//!
//! `VolumetricTreatment::FullIntegration` evaluates `U(J)` at every Gauss point instead (it locks;
//! kept to show it). Small strain (no NLGEOM) uses the same structure with `F - I` replaced by the
//! infinitesimal strain, `W_iso = mu |dev eps|^2`, `theta = 1 + (1/V) int div u` (B-bar).

pub mod definite;
pub mod face;
pub mod kinematics;
pub mod quadrature;
pub mod shape;
pub mod truss;

use nalgebra::Matrix3;
use serde::{Deserialize, Serialize};

use super::material::{Hyperelastic, MaterialPoint, Tangent};
use crate::mesh::{Element, ElementKind};

/// The most nodes a solid element has.
pub const MAX_NODES: usize = crate::mesh::MAX_ELEMENT_NODES;
/// The most terms of a pressure basis (constant and linear).
pub const MAX_PRESSURE_TERMS: usize = 4;
use quadrature::MAX_POINTS;
/// The most element degrees of freedom.
pub const MAX_DOFS: usize = 3 * MAX_NODES;

/// How the volumetric energy `U(J)` is integrated.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum VolumetricTreatment {
    /// One dilatation per element (Q1P0, B-bar in small strain): does not lock.
    #[default]
    MeanDilatation,
    /// `U(J)` at every Gauss point: locks for nearly incompressible materials.
    FullIntegration,
}

/// The reference geometry of one solid element, computed once: reference shape gradients and
/// weights (`w_gp det J0`) at every quadrature point.
#[derive(Clone, Debug)]
pub struct ElementGeometry {
    pub node_count: usize,
    pub point_count: usize,
    /// `dN_a/dX` for point `p`, node `a` at `p * node_count + a`.
    pub grad: Vec<[f64; 3]>,
    /// `N_a` at `p * node_count + a`.
    pub shape: Vec<f64>,
    /// `w_gp det J0` per point (mm^3).
    pub weight: Vec<f64>,
    /// The reference volume (mm^3).
    pub volume: f64,
    /// The number of pressure basis terms `q` (1: mean dilatation, 4: linear).
    pub pressure_terms: usize,
    /// `q_k` at point `p` at `p * MAX_PRESSURE_TERMS + k`.
    pub pressure_basis: Vec<f64>,
    /// `M^-1`, `M = int q q^T dV` (1/mm^3), row-major `MAX_PRESSURE_TERMS` square.
    pub projection: [f64; MAX_PRESSURE_TERMS * MAX_PRESSURE_TERMS],
}

/// The pressure basis of an element: linear for the hybrid quadratic hexahedra and wedges,
/// constant for the hybrid tetrahedron and the linear elements, none (`U(J)` at every point, as
/// CalculiX's C3D20, C3D20R, C3D15 and C3D10) for the other quadratic elements.
fn pressure_terms(element: &Element) -> usize {
    match element.kind {
        _ if element.kind.is_quadratic() && !element.hybrid => 0,
        ElementKind::Hex20 | ElementKind::Hex20Reduced | ElementKind::Wedge15 => 4,
        ElementKind::Hex8 | ElementKind::Wedge6 | ElementKind::Tet10 => 1,
    }
}

impl ElementGeometry {
    /// Precomputes the geometry; `Err(point)` if the reference Jacobian is not positive there
    /// (wrong node order or a degenerate element).
    pub fn new(element: &Element, positions: &[[f64; 3]]) -> Result<Self, usize> {
        let nodes: Vec<[f64; 3]> = element
            .node_slice()
            .iter()
            .map(|&n| positions[n as usize])
            .collect();
        let rule = quadrature::rule(element.kind);
        let n = nodes.len();
        let mut geometry = ElementGeometry {
            node_count: n,
            point_count: rule.len(),
            grad: vec![[0.0; 3]; n * rule.len()],
            shape: Vec::with_capacity(n * rule.len()),
            weight: Vec::with_capacity(rule.len()),
            volume: 0.0,
            pressure_terms: pressure_terms(element),
            pressure_basis: vec![0.0; MAX_PRESSURE_TERMS * rule.len()],
            projection: [0.0; MAX_PRESSURE_TERMS * MAX_PRESSURE_TERMS],
        };
        for (p, point) in rule.iter().enumerate() {
            let out = &mut geometry.grad[p * n..(p + 1) * n];
            let det = kinematics::reference_gradients(&nodes, &point.gradient, out)
                .filter(|d| *d > 0.0)
                .ok_or(p)?;
            geometry.shape.extend_from_slice(&point.shape);
            geometry.weight.push(point.weight * det);
            geometry.volume += point.weight * det;
        }
        geometry.set_pressure_basis(&nodes).map_err(|_| 0usize)?;
        Ok(geometry)
    }

    /// `q` at every point and `M^-1`; `Err` if `M` is singular (a degenerate element).
    fn set_pressure_basis(&mut self, nodes: &[[f64; 3]]) -> Result<(), ()> {
        let nq = self.pressure_terms;
        if nq == 0 {
            return Ok(());
        }
        let mut centre = [0.0; 3];
        let mut points = Vec::with_capacity(self.point_count);
        for p in 0..self.point_count {
            let mut x = [0.0; 3];
            for (na, xa) in self.point_shape(p).iter().zip(nodes) {
                for k in 0..3 {
                    x[k] += na * xa[k];
                }
            }
            for k in 0..3 {
                centre[k] += self.weight[p] * x[k] / self.volume;
            }
            points.push(x);
        }
        let size = self.volume.cbrt();
        let mut m = nalgebra::DMatrix::<f64>::zeros(nq, nq);
        for (p, x) in points.iter().enumerate() {
            let q = &mut self.pressure_basis[p * MAX_PRESSURE_TERMS..(p + 1) * MAX_PRESSURE_TERMS];
            q[0] = 1.0;
            for k in 1..nq {
                q[k] = (x[k - 1] - centre[k - 1]) / size;
            }
            for a in 0..nq {
                for b in 0..nq {
                    m[(a, b)] += self.weight[p] * q[a] * q[b];
                }
            }
        }
        let inverse = m.try_inverse().ok_or(())?;
        for a in 0..nq {
            for b in 0..nq {
                self.projection[a * MAX_PRESSURE_TERMS + b] = inverse[(a, b)];
            }
        }
        Ok(())
    }

    /// `q` at point `p` (the first `pressure_terms` entries are used).
    pub fn point_basis(&self, p: usize) -> &[f64] {
        &self.pressure_basis[p * MAX_PRESSURE_TERMS..p * MAX_PRESSURE_TERMS + self.pressure_terms]
    }

    /// `M^-1 v` for a vector of `pressure_terms` entries.
    fn project(&self, v: &[f64; MAX_PRESSURE_TERMS]) -> [f64; MAX_PRESSURE_TERMS] {
        let nq = self.pressure_terms;
        let mut out = [0.0; MAX_PRESSURE_TERMS];
        for (a, o) in out.iter_mut().enumerate().take(nq) {
            let row = &self.projection[a * MAX_PRESSURE_TERMS..a * MAX_PRESSURE_TERMS + nq];
            *o = row.iter().zip(v).map(|(m, x)| m * x).sum();
        }
        out
    }

    pub fn point_grad(&self, p: usize) -> &[[f64; 3]] {
        &self.grad[p * self.node_count..(p + 1) * self.node_count]
    }

    pub fn point_shape(&self, p: usize) -> &[f64] {
        &self.shape[p * self.node_count..(p + 1) * self.node_count]
    }
}

/// The number of nodes of a kind.
pub fn node_count(kind: ElementKind) -> usize {
    kind.node_count()
}

/// The constitutive law an element is evaluated with.
#[derive(Clone, Copy, Debug)]
pub enum Constitutive<'a> {
    /// Finite strain with a hyperelastic material.
    Finite {
        material: &'a dyn Hyperelastic,
        point: MaterialPoint,
    },
    /// Small strain with shear and bulk moduli (MPa).
    SmallStrain { shear: f64, bulk: f64 },
}

impl Constitutive<'_> {
    /// `(W_iso, P_iso, A_iso)` at displacement gradient `h` (energy only when asked).
    fn iso(&self, h: &Matrix3<f64>, want: Want) -> (f64, Matrix3<f64>, Tangent) {
        match *self {
            Constitutive::Finite { material, point } => {
                let f = Matrix3::identity() + h;
                let (p, a) = if want == Want::ForceTangent {
                    material.iso_stress_tangent(&f, &point)
                } else {
                    (material.iso_stress(&f, &point), Tangent::zeros())
                };
                let w = if want == Want::Energy {
                    material.iso_energy(&f, &point)
                } else {
                    0.0
                };
                (w, p, a)
            }
            Constitutive::SmallStrain { shear, .. } => {
                let eps = (h + h.transpose()) * 0.5;
                let dev = eps - Matrix3::identity() * (eps.trace() / 3.0);
                let p = dev * (2.0 * shear);
                let w = shear * dev.norm_squared();
                (w, p, small_strain_deviatoric_tangent(shear))
            }
        }
    }

    /// `[U, U', U'']` at dilatation `j`.
    fn volumetric(&self, j: f64) -> [f64; 3] {
        match *self {
            Constitutive::Finite { material, .. } => material.volumetric(j),
            Constitutive::SmallStrain { bulk, .. } => {
                [0.5 * bulk * (j - 1.0).powi(2), bulk * (j - 1.0), bulk]
            }
        }
    }

    fn is_finite(&self) -> bool {
        matches!(self, Constitutive::Finite { .. })
    }
}

/// `2 mu (I_sym - I (x) I / 3)` over `vec(H)`, column-major (index `i + 3 k`).
fn small_strain_deviatoric_tangent(shear: f64) -> Tangent {
    let mut a = Tangent::zeros();
    for i in 0..3 {
        for k in 0..3 {
            for j in 0..3 {
                for l in 0..3 {
                    let d = |x: usize, y: usize| if x == y { 1.0 } else { 0.0 };
                    a[(i + 3 * k, j + 3 * l)] = shear * (d(i, j) * d(k, l) + d(i, l) * d(k, j))
                        - 2.0 * shear / 3.0 * d(i, k) * d(j, l);
                }
            }
        }
    }
    a
}

/// Which element tangent the solver assembles.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TangentTreatment {
    /// The exact tangent (quadratic Newton convergence near the answer; indefinite where
    /// elements are compressed, and then Newton steps may overshoot). The default for decks.
    #[default]
    Exact,
    /// Each element's tangent projected onto the positive semi-definite matrices
    /// ([`definite::project_semidefinite`]) where it is indefinite, exact elsewhere: descent
    /// directions on soft tissue under concentrated loads; the residual, hence the answer, is
    /// unchanged. The default for scenarios: a thread's pull on the face then converges in one
    /// load step where the exact tangent needs load cutbacks. Not for nearly
    /// incompressible decks (bulk / shear of 1e5): there the clamp removes the pressure's
    /// curvature, which the quasi-Newton updates do not recover (`tests/fem_solver.rs`).
    Projected,
}

/// What an element evaluation computes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Want {
    Energy,
    Force,
    ForceTangent,
}

/// The result of one element evaluation, in local dof order `3 a + i`.
pub struct ElementOutput {
    pub energy: f64,
    pub force: [f64; MAX_DOFS],
    /// Row-major `MAX_DOFS x MAX_DOFS`; only the leading `3 n x 3 n` block is used.
    pub stiffness: Box<[f64; MAX_DOFS * MAX_DOFS]>,
}

impl Default for ElementOutput {
    fn default() -> Self {
        ElementOutput {
            energy: 0.0,
            force: [0.0; MAX_DOFS],
            stiffness: Box::new([0.0; MAX_DOFS * MAX_DOFS]),
        }
    }
}

/// A quadrature point where the element turned inside out (`J <= 0`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Inverted {
    pub point: usize,
    pub jacobian: f64,
}

/// Evaluates a solid element at nodal displacements `u` into `out` (cleared first).
pub fn evaluate_solid(
    geometry: &ElementGeometry,
    law: &Constitutive,
    treatment: VolumetricTreatment,
    u: &[[f64; 3]],
    want: Want,
    out: &mut ElementOutput,
) -> Result<(), Inverted> {
    let n = geometry.node_count;
    let nd = 3 * n;
    out.energy = 0.0;
    out.force[..nd].fill(0.0);
    let tangent = want == Want::ForceTangent;
    if tangent {
        for r in 0..nd {
            out.stiffness[r * MAX_DOFS..r * MAX_DOFS + nd].fill(0.0);
        }
    }
    let finite = law.is_finite();
    let mean = treatment == VolumetricTreatment::MeanDilatation && geometry.pressure_terms > 0;
    // The projected dilatation's data: b = int q J dV, G_k = int q_k dJ/du dV, and per point
    // J and F^-1 (to recompute the spatial gradients of the d2J term).
    let nq = if mean { geometry.pressure_terms } else { 0 };
    let mut b = [0.0; MAX_PRESSURE_TERMS];
    let mut g = [[0.0; MAX_DOFS]; MAX_PRESSURE_TERMS];
    let mut point_j = [0.0; MAX_POINTS];
    let mut point_f_inv = [Matrix3::zeros(); MAX_POINTS];
    for p in 0..geometry.point_count {
        let grad = geometry.point_grad(p);
        let w = geometry.weight[p];
        let h = kinematics::displacement_gradient(u, grad);
        let mut nabla = [[0.0; 3]; MAX_NODES];
        let j = dilatation(finite, &h, grad, p, &mut nabla[..n], &mut point_f_inv[p])?;
        point_j[p] = j;
        let dj_scale = if finite { j } else { 1.0 };
        let (w_iso, p_iso, a_iso) = law.iso(&h, want);
        out.energy += w * w_iso;
        add_iso_force(&p_iso, grad, w, &mut out.force);
        if tangent {
            add_iso_stiffness(&a_iso, grad, w, nd, &mut out.stiffness);
        }
        if mean {
            let q = geometry.point_basis(p);
            for k in 0..nq {
                b[k] += w * q[k] * j;
                let scale = w * q[k] * dj_scale;
                for (gi, ni) in g[k][..nd].chunks_exact_mut(3).zip(&nabla[..n]) {
                    for (x, y) in gi.iter_mut().zip(ni) {
                        *x += scale * y;
                    }
                }
            }
        } else {
            let [uu, u1, u2] = law.volumetric(j);
            out.energy += w * uu;
            for (f, na) in out.force[..nd].chunks_exact_mut(3).zip(&nabla[..n]) {
                for (fi, ni) in f.iter_mut().zip(na) {
                    *fi += w * u1 * dj_scale * ni;
                }
            }
            if tangent {
                let s = w * u2 * dj_scale * dj_scale;
                add_outer(&nabla[..n], &nabla[..n], s, nd, &mut out.stiffness);
                if finite {
                    add_d2j(&nabla[..n], w * u1 * j, nd, &mut out.stiffness);
                }
            }
        }
    }
    if mean {
        add_projected_volumetric(geometry, law, &b, &g, &point_j, &point_f_inv, want, out);
    }
    Ok(())
}

/// `J` at one point and `dJ/du_a / dj_scale` into `nabla`: `n_a = F^-T dN_a/dX` (finite, with
/// `F^-1` into `f_inv`) or `dN_a/dX` (small strain, `J = 1 + tr H`).
fn dilatation(
    finite: bool,
    h: &Matrix3<f64>,
    grad: &[[f64; 3]],
    point: usize,
    nabla: &mut [[f64; 3]],
    f_inv: &mut Matrix3<f64>,
) -> Result<f64, Inverted> {
    if !finite {
        nabla.copy_from_slice(grad);
        return Ok(1.0 + h.trace());
    }
    let f = Matrix3::identity() + h;
    let j = f.determinant();
    let inverted = Inverted { point, jacobian: j };
    if j.is_nan() || j <= 0.0 {
        return Err(inverted);
    }
    *f_inv = f.try_inverse().ok_or(inverted)?;
    kinematics::spatial_gradients(f_inv, grad, nabla);
    Ok(j)
}

/// The projected volumetric energy, force and tangent (see the module documentation).
#[allow(clippy::too_many_arguments)]
fn add_projected_volumetric(
    geometry: &ElementGeometry,
    law: &Constitutive,
    b: &[f64; MAX_PRESSURE_TERMS],
    g: &[[f64; MAX_DOFS]; MAX_PRESSURE_TERMS],
    point_j: &[f64],
    point_f_inv: &[Matrix3<f64>],
    want: Want,
    out: &mut ElementOutput,
) {
    let n = geometry.node_count;
    let nd = 3 * n;
    let nq = geometry.pressure_terms;
    let (s, a) = if nq == 1 {
        mean_dilatation_moduli(geometry, law, b[0], out)
    } else {
        projected_moduli(geometry, law, b, out)
    };
    for k in 0..nq {
        for (f, gi) in out.force[..nd].iter_mut().zip(&g[k][..nd]) {
            *f += s[k] * gi;
        }
    }
    if want != Want::ForceTangent {
        return;
    }
    for k in 0..nq {
        for l in 0..nq {
            let akl = a[k][l];
            for r in 0..nd {
                let s = akl * g[k][r];
                let row = &mut out.stiffness[r * MAX_DOFS..r * MAX_DOFS + nd];
                for (kk, gc) in row.iter_mut().zip(&g[l][..nd]) {
                    *kk += s * gc;
                }
            }
        }
    }
    if law.is_finite() {
        let mut nabla = [[0.0; 3]; MAX_NODES];
        for p in 0..geometry.point_count {
            let q = geometry.point_basis(p);
            let pressure: f64 = (0..nq).map(|k| q[k] * s[k]).sum();
            kinematics::spatial_gradients(&point_f_inv[p], geometry.point_grad(p), &mut nabla[..n]);
            let scale = pressure * (geometry.weight[p] * point_j[p]);
            add_d2j(&nabla[..n], scale, nd, &mut out.stiffness);
        }
    }
}

/// The projected pressure's coefficients `s` and `A = M^-1 H M^-1`.
type PressureModuli = (
    [f64; MAX_PRESSURE_TERMS],
    [[f64; MAX_PRESSURE_TERMS]; MAX_PRESSURE_TERMS],
);

/// One dilatation `theta = b / V`: `s = U'(theta)`, `A = U''(theta) / V`; adds `V U(theta)`.
fn mean_dilatation_moduli(
    geometry: &ElementGeometry,
    law: &Constitutive,
    b: f64,
    out: &mut ElementOutput,
) -> PressureModuli {
    let v = geometry.volume;
    let [uu, u1, u2] = law.volumetric(b / v);
    out.energy += v * uu;
    let mut s = [0.0; MAX_PRESSURE_TERMS];
    let mut a = [[0.0; MAX_PRESSURE_TERMS]; MAX_PRESSURE_TERMS];
    s[0] = u1;
    a[0][0] = u2 / v;
    (s, a)
}

/// The linear projection's `s` and `A` (see the module documentation); adds its energy.
fn projected_moduli(
    geometry: &ElementGeometry,
    law: &Constitutive,
    b: &[f64; MAX_PRESSURE_TERMS],
    out: &mut ElementOutput,
) -> PressureModuli {
    let nq = geometry.pressure_terms;
    let c = geometry.project(b);
    let mut sum_u1 = [0.0; MAX_PRESSURE_TERMS];
    let mut h = [[0.0; MAX_PRESSURE_TERMS]; MAX_PRESSURE_TERMS];
    for p in 0..geometry.point_count {
        let q = geometry.point_basis(p);
        let w = geometry.weight[p];
        let theta: f64 = (0..nq).map(|k| q[k] * c[k]).sum();
        let [uu, u1, u2] = law.volumetric(theta);
        out.energy += w * uu;
        for k in 0..nq {
            sum_u1[k] += w * u1 * q[k];
            for l in 0..nq {
                h[k][l] += w * u2 * q[k] * q[l];
            }
        }
    }
    let s = geometry.project(&sum_u1);
    // A = M^-1 H M^-1: M^-1 H column by column, then each row times M^-1 (symmetric).
    let mut a = [[0.0; MAX_PRESSURE_TERMS]; MAX_PRESSURE_TERMS];
    let mut m_inv_h = [[0.0; MAX_PRESSURE_TERMS]; MAX_PRESSURE_TERMS];
    for l in 0..nq {
        let column = geometry.project(&[0, 1, 2, 3].map(|k| h[k][l]));
        for k in 0..nq {
            m_inv_h[k][l] = column[k];
        }
    }
    for k in 0..nq {
        let row = geometry.project(&m_inv_h[k]);
        a[k][..nq].copy_from_slice(&row[..nq]);
    }
    (s, a)
}

/// `f_ai += w P_iK G_aK`.
fn add_iso_force(p: &Matrix3<f64>, grad: &[[f64; 3]], w: f64, force: &mut [f64; MAX_DOFS]) {
    for (a, g) in grad.iter().enumerate() {
        for i in 0..3 {
            force[3 * a + i] += w * (p[(i, 0)] * g[0] + p[(i, 1)] * g[1] + p[(i, 2)] * g[2]);
        }
    }
}

/// `K_ai,bj += w sum_KL G_aK A[i + 3K, j + 3L] G_bL`, via `M = A B` first.
fn add_iso_stiffness(
    a: &Tangent,
    grad: &[[f64; 3]],
    w: f64,
    nd: usize,
    k: &mut [f64; MAX_DOFS * MAX_DOFS],
) {
    let n = grad.len();
    // m[(row 0..9), col (b, j)] = sum_L A[row, j + 3L] G_bL
    let mut m = [[0.0; MAX_DOFS]; 9];
    for (b, gb) in grad.iter().enumerate() {
        for j in 0..3 {
            let c = 3 * b + j;
            for (row, mrow) in m.iter_mut().enumerate() {
                mrow[c] = a[(row, j)] * gb[0] + a[(row, j + 3)] * gb[1] + a[(row, j + 6)] * gb[2];
            }
        }
    }
    for (aa, ga) in grad.iter().enumerate().take(n) {
        for i in 0..3 {
            let r = 3 * aa + i;
            let (m0, m1, m2) = (&m[i], &m[i + 3], &m[i + 6]);
            let (g0, g1, g2) = (w * ga[0], w * ga[1], w * ga[2]);
            let row = &mut k[r * MAX_DOFS..r * MAX_DOFS + nd];
            for (c, kk) in row.iter_mut().enumerate() {
                *kk += g0 * m0[c] + g1 * m1[c] + g2 * m2[c];
            }
        }
    }
}

/// `K_ai,bj += s x_ai y_bj`.
fn add_outer(
    x: &[[f64; 3]],
    y: &[[f64; 3]],
    s: f64,
    nd: usize,
    k: &mut [f64; MAX_DOFS * MAX_DOFS],
) {
    for (a, xa) in x.iter().enumerate() {
        for (i, xai) in xa.iter().enumerate() {
            let r = 3 * a + i;
            let row = &mut k[r * MAX_DOFS..r * MAX_DOFS + nd];
            for (b, yb) in y.iter().enumerate() {
                for j in 0..3 {
                    row[3 * b + j] += s * xai * yb[j];
                }
            }
        }
    }
}

/// `K_ai,bj += s (n_ai n_bj - n_aj n_bi)`: the second derivative of `J` (times `J` in `s`).
fn add_d2j(nabla: &[[f64; 3]], s: f64, nd: usize, k: &mut [f64; MAX_DOFS * MAX_DOFS]) {
    for (a, na) in nabla.iter().enumerate() {
        for i in 0..3 {
            let r = 3 * a + i;
            let row = &mut k[r * MAX_DOFS..r * MAX_DOFS + nd];
            for (b, nb) in nabla.iter().enumerate() {
                for j in 0..3 {
                    row[3 * b + j] += s * (na[i] * nb[j] - na[j] * nb[i]);
                }
            }
        }
    }
}

/// The smallest Jacobian `det F` over the quadrature points of a solid element.
pub fn min_jacobian(geometry: &ElementGeometry, u: &[[f64; 3]]) -> f64 {
    (0..geometry.point_count)
        .map(|p| {
            let h = kinematics::displacement_gradient(u, geometry.point_grad(p));
            (Matrix3::identity() + h).determinant()
        })
        .fold(f64::INFINITY, f64::min)
}
