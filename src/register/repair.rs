//! Repair of a warped mesh: every element whose Jacobian determinant is non-positive, or whose
//! scaled Jacobian is below a threshold, at a corner or a Gauss point, is made valid by moving
//! free nodes. Each free node of the bad elements' neighbourhood minimises a local untangling
//! energy (in the spirit of Knupp's untangling functional, on scaled Jacobians so it is free of
//! scale): `sum over its elements' sample points of max(0, target - J_s)^2`, plus a pull
//! `w |x - x0|^2` to where the warp put it, by gradient steps with the analytic gradient.
//!
//! Only the bad elements and a few element rings around them are touched, so the cost follows the
//! number of bad elements, not the mesh size. Nodes of the neighbourhood are coloured so that no
//! two nodes of one colour share an element; the nodes of one colour are then independent and
//! relax in parallel (Gauss-Seidel over colours). Neighbourhoods grow by one ring when a round
//! cannot fix them. Units: mm.

use std::collections::BTreeSet;
use std::sync::OnceLock;

use rayon::prelude::*;

use crate::fem::element::quadrature::{hex8_shape, wedge6_shape};
use crate::mesh::quality::{HEX_CORNERS, WEDGE_CORNERS};
use crate::mesh::{Element, ElementKind, Vec3, VolumeMesh};

use super::vec::{cross, dist, dot, norm};

/// Repair settings.
#[derive(Clone, Debug)]
pub struct RepairParams {
    /// Elements with a scaled Jacobian below this (anywhere sampled) are repaired.
    pub min_scaled_jacobian: f64,
    /// Nodes that must not move (e.g. skin and bone-attached nodes).
    pub fixed: Vec<bool>,
    /// Sweeps over a neighbourhood per round.
    pub sweeps: usize,
    /// Largest number of element rings around the bad elements that may move.
    pub max_rings: usize,
    /// When elements stay bad with the fixed nodes held, free the fixed nodes of those elements
    /// and try again (their move then shows in the QA distances).
    pub release_fixed: bool,
    /// The fixed nodes placed by a guess rather than on the patient's data (a fit's bone nodes
    /// over an opening, at the depth their neighbours predict), released before the others:
    /// moving a guess loses nothing the patient showed. Empty: none.
    pub guessed: Vec<bool>,
    /// Per node, the normal of the patient surface a fixed node lies on (unit; a fit's skin
    /// and bone nodes): released next, such a node slides in its tangent plane, so that it stays
    /// on the surface it was put on where that is flat over the move. Only what is still bad
    /// then frees them outright. Empty: none.
    pub surface_normals: Vec<Option<Vec3>>,
}

/// What the repair did.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct RepairReport {
    pub bad_elements_before: usize,
    pub repaired_elements: usize,
    pub bad_elements_after: usize,
    pub moved_nodes: usize,
    pub largest_move_mm: f64,
    /// Where the node moved the most lies after the repair (model frame, mm), and its id.
    pub largest_move_at_mm: Option<Vec3>,
    pub largest_move_node_id: Option<u64>,
    /// Rounds of neighbourhood relaxation used.
    pub rounds: usize,
    /// Fixed nodes (skin, bone) freed as a last resort.
    pub released_fixed_nodes: usize,
    /// Ids (external numbers) of elements still below the threshold.
    pub unrepaired_element_ids: Vec<u64>,
}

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
    }
}

/// Shape function values and natural derivatives at `p`: the FE stage's, so that repair judges
/// elements exactly as the solver integrates them.
pub(crate) fn shape_functions(kind: ElementKind, p: Vec3) -> (Vec<f64>, Vec<Vec3>) {
    match kind {
        ElementKind::Hex8 => hex8_shape(p),
        ElementKind::Wedge6 => wedge6_shape(p),
    }
}

/// Largest node count of an element kind.
const MAX_NODES: usize = 8;

/// Shape function derivatives at every sample point of a kind, `[sample][node]`, computed once:
/// the quality checks run millions of times during a repair.
fn derivative_table(kind: ElementKind) -> &'static [Vec<Vec3>] {
    static HEX: OnceLock<Vec<Vec<Vec3>>> = OnceLock::new();
    static WEDGE: OnceLock<Vec<Vec<Vec3>>> = OnceLock::new();
    let cell = match kind {
        ElementKind::Hex8 => &HEX,
        ElementKind::Wedge6 => &WEDGE,
    };
    cell.get_or_init(|| {
        sample_points(kind)
            .into_iter()
            .map(|p| shape_functions(kind, p).1)
            .collect()
    })
}

/// The Jacobian's columns `d x / d xi_c` at one sample point.
fn jacobian_columns(x: &[Vec3], dn: &[Vec3]) -> [Vec3; 3] {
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

fn element_positions(mesh: &VolumeMesh, element: &Element) -> [Vec3; MAX_NODES] {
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

fn is_bad(mesh: &VolumeMesh, e: &Element, threshold: f64) -> bool {
    let (d, s) = element_quality(mesh, e);
    d <= 0.0 || s < threshold
}

/// Indices of the elements below the threshold (or inverted), in parallel.
fn bad_elements(mesh: &VolumeMesh, threshold: f64) -> Vec<usize> {
    (0..mesh.element_count())
        .into_par_iter()
        .filter(|&e| is_bad(mesh, &mesh.elements[e], threshold))
        .collect()
}

/// Repairs the mesh in place; see the module documentation.
pub fn repair(mesh: &mut VolumeMesh, params: &RepairParams) -> crate::Result<RepairReport> {
    if params.fixed.len() != mesh.node_count() {
        return Err(crate::Error::Invalid(format!(
            "repair: {} fixed flags for {} nodes",
            params.fixed.len(),
            mesh.node_count()
        )));
    }
    let threshold = params.min_scaled_jacobian;
    let start = mesh.positions.clone();
    let incident = node_elements(mesh);
    let bad = bad_elements(mesh, threshold);
    let mut report = RepairReport {
        bad_elements_before: bad.len(),
        ..RepairReport::default()
    };
    // Target a little above the threshold so repaired elements do not sit on the edge.
    let target = (threshold + 0.15).min(0.9);
    let reach = local_lengths(mesh, &incident);
    let relax = Relaxation {
        incident: &incident,
        target,
        start: &start,
        reach: &reach,
        slide: &[],
    };
    let mut current = relax.rounds(mesh, bad.clone(), params, &params.fixed, &mut report);
    let mut fixed = params.fixed.clone();
    let guessed = |n: usize| params.guessed.get(n).copied().unwrap_or(false);
    let normal = |n: usize| params.surface_normals.get(n).copied().flatten();
    let mut slide = vec![None; mesh.node_count()];
    // Last resort: an element whose fixed nodes (skin, bone) are themselves folded cannot be
    // repaired below them; let those nodes move too: the guessed ones, then the others along
    // their surface, then outright. The QA measures them after the repair.
    for stage in [Release::Guessed, Release::Sliding, Release::Outright] {
        if current.is_empty() || !params.release_fixed {
            break;
        }
        let mut released = 0;
        for &e in &current {
            for &n in mesh.elements[e].node_slice() {
                let n = n as usize;
                let (free, along) = match stage {
                    Release::Guessed => (fixed[n] && guessed(n), None),
                    Release::Sliding => (fixed[n] && normal(n).is_some(), normal(n)),
                    Release::Outright => (fixed[n] || slide[n].is_some(), None),
                };
                if free {
                    released += usize::from(fixed[n]);
                    fixed[n] = false;
                    slide[n] = along;
                }
            }
        }
        if released > 0 || stage == Release::Outright {
            report.released_fixed_nodes += released;
            let stage_relax = Relaxation {
                slide: &slide,
                ..relax
            };
            current = stage_relax.rounds(mesh, current, params, &fixed, &mut report);
        }
    }
    report.bad_elements_after = current.len();
    let still: BTreeSet<usize> = current.iter().copied().collect();
    report.repaired_elements = bad.iter().filter(|e| !still.contains(e)).count();
    report.unrepaired_element_ids = current.iter().map(|&e| mesh.element_ids[e]).collect();
    for (v, (a, b)) in start.iter().zip(&mesh.positions).enumerate() {
        let d = dist(*a, *b);
        if d > 0.0 {
            report.moved_nodes += 1;
        }
        if d > report.largest_move_mm {
            report.largest_move_mm = d;
            report.largest_move_at_mm = Some(*b);
            report.largest_move_node_id = Some(mesh.node_ids[v]);
        }
    }
    Ok(report)
}

/// The free nodes of the given elements and of `rings` element rings around them.
fn neighbourhood(
    mesh: &VolumeMesh,
    elements: &[usize],
    incident: &[Vec<usize>],
    rings: usize,
    fixed: &[bool],
) -> Vec<u32> {
    let mut region: BTreeSet<usize> = elements.iter().copied().collect();
    for _ in 0..rings {
        let grown: Vec<usize> = region
            .iter()
            .flat_map(|&r| mesh.elements[r].node_slice())
            .flat_map(|&n| incident[n as usize].iter().copied())
            .collect();
        region.extend(grown);
    }
    let nodes: BTreeSet<u32> = region
        .iter()
        .flat_map(|&r| mesh.elements[r].node_slice().iter().copied())
        .filter(|&n| !fixed[n as usize])
        .collect();
    nodes.into_iter().collect()
}

/// Greedy colouring of `nodes` so that no two nodes of a class share an element.
fn colour_classes(mesh: &VolumeMesh, nodes: &[u32], incident: &[Vec<usize>]) -> Vec<Vec<u32>> {
    let mut colour = std::collections::HashMap::with_capacity(nodes.len());
    let mut classes: Vec<Vec<u32>> = Vec::new();
    for &n in nodes {
        let taken: BTreeSet<usize> = incident[n as usize]
            .iter()
            .flat_map(|&e| mesh.elements[e].node_slice())
            .filter_map(|m| colour.get(m).copied())
            .collect();
        let c = (0..).find(|c| !taken.contains(c)).unwrap_or(0);
        colour.insert(n, c);
        if c == classes.len() {
            classes.push(Vec::new());
        }
        classes[c].push(n);
    }
    classes
}

/// Elements touching each node.
pub fn node_elements(mesh: &VolumeMesh) -> Vec<Vec<usize>> {
    let mut out = vec![Vec::new(); mesh.node_count()];
    for (e, el) in mesh.elements.iter().enumerate() {
        for &n in el.node_slice() {
            out[n as usize].push(e);
        }
    }
    out
}

/// The local untangling problem of one node at a time.
struct Relaxation<'a> {
    incident: &'a [Vec<usize>],
    target: f64,
    /// Where the warp put each node (the pull's anchor).
    start: &'a [Vec3],
    /// Per node, the longest distance to a node of its elements before the repair (mm): the
    /// scale of its steps and of how far it may go, so that a node cannot run away.
    reach: &'a [f64],
    /// Per node (or empty), the normal of the plane a released surface node slides in.
    slide: &'a [Option<Vec3>],
}

/// Which fixed nodes of the still-bad elements the repair lets move, in turn.
#[derive(Clone, Copy, PartialEq)]
enum Release {
    /// Those placed by a guess ([`RepairParams::guessed`]).
    Guessed,
    /// Those on a surface, along it ([`RepairParams::surface_normals`]).
    Sliding,
    /// All, sliding ones too, freely.
    Outright,
}

/// Per node, the longest distance to a node sharing an element with it (mm).
fn local_lengths(mesh: &VolumeMesh, incident: &[Vec<usize>]) -> Vec<f64> {
    (0..mesh.node_count())
        .into_par_iter()
        .map(|n| {
            let x = mesh.positions[n];
            incident[n]
                .iter()
                .flat_map(|&e| mesh.elements[e].node_slice())
                .map(|&m| dist(mesh.positions[m as usize], x))
                .fold(0.0, f64::max)
                .max(1e-9)
        })
        .collect()
}

impl Relaxation<'_> {
    /// Rounds of neighbourhood relaxation around the `bad` elements until none is left or the
    /// neighbourhood reached `max_rings` rings without progress; returns what is still bad.
    fn rounds(
        &self,
        mesh: &mut VolumeMesh,
        bad: Vec<usize>,
        params: &RepairParams,
        fixed: &[bool],
        report: &mut RepairReport,
    ) -> Vec<usize> {
        let threshold = params.min_scaled_jacobian;
        let mut current = bad;
        let mut rings = 1;
        let mut best = usize::MAX;
        // Moving a node can push a neighbour below the threshold: repeat over what is still
        // bad, with a wider neighbourhood whenever a round did not reduce the count.
        for _round in 0..(4 * (params.max_rings + 1)) {
            if current.is_empty() || rings > params.max_rings + 1 {
                break;
            }
            let nodes = neighbourhood(mesh, &current, self.incident, rings, fixed);
            if nodes.is_empty() {
                break;
            }
            let classes = colour_classes(mesh, &nodes, self.incident);
            for sweep in 0..params.sweeps {
                for class in &classes {
                    self.sweep_class(mesh, class);
                }
                // Checking costs about one sweep: do it now and then.
                if sweep % 5 == 4
                    && current
                        .iter()
                        .all(|&e| !is_bad(mesh, &mesh.elements[e], threshold))
                {
                    break;
                }
            }
            report.rounds += 1;
            current = bad_elements(mesh, threshold);
            if current.len() >= best {
                rings += 1;
            }
            best = best.min(current.len());
        }
        current
    }

    /// Relaxes the (mutually independent) nodes of one colour class in parallel.
    fn sweep_class(&self, mesh: &mut VolumeMesh, class: &[u32]) {
        let moves: Vec<(u32, Vec3)> = class
            .par_iter()
            .filter_map(|&n| self.relax_node(mesh, n).map(|x| (n, x)))
            .collect();
        for (n, x) in moves {
            mesh.positions[n as usize] = x;
        }
    }

    /// `x` pulled back into the ball of twice the node's reach around its anchor.
    fn within_reach(&self, n: u32, x: Vec3) -> Vec3 {
        let anchor = self.start[n as usize];
        let limit = 2.0 * self.reach[n as usize];
        let d = dist(x, anchor);
        if d <= limit {
            return x;
        }
        [0, 1, 2].map(|a| anchor[a] + (x[a] - anchor[a]) * limit / d)
    }

    /// A few descent steps of node `n`'s local energy; the new position if it moved.
    fn relax_node(&self, mesh: &VolumeMesh, n: u32) -> Option<Vec3> {
        let elements = &self.incident[n as usize];
        let x0 = mesh.positions[n as usize];
        let length = self.reach[n as usize];
        // A weak pull (per mm^2, relative to the element size) keeps nodes near the warp.
        let pull = 1e-3 / (length * length);
        let anchor = self.start[n as usize];
        let slide = self.slide.get(n as usize).copied().flatten();
        let energy = |x: Vec3, gradient: bool| {
            let (e, g) = local_energy(mesh, elements, n, x, self.target, gradient);
            let d = [x[0] - anchor[0], x[1] - anchor[1], x[2] - anchor[2]];
            let g = [0, 1, 2].map(|a| g[a] + 2.0 * pull * d[a]);
            (e + pull * dot(d, d), slide.map_or(g, |m| tangential(g, m)))
        };
        let mut x = x0;
        let (mut e, mut g) = energy(x, true);
        let mut step = 0.25 * length;
        let mut moved = false;
        for _ in 0..4 {
            // Nothing to untangle here: only the pull is left.
            if e <= pull * dist(x, anchor).powi(2) + 1e-15 {
                break;
            }
            let gn = norm(g);
            if gn == 0.0 {
                break;
            }
            let mut accepted = false;
            for _ in 0..20 {
                let trial = self.within_reach(n, [0, 1, 2].map(|a| x[a] - step * g[a] / gn));
                let (et, gt) = energy(trial, true);
                if et < e {
                    (x, e, g) = (trial, et, gt);
                    accepted = true;
                    break;
                }
                step *= 0.5;
            }
            if !accepted {
                break;
            }
            moved = true;
            // Let the step grow again after a success.
            step *= 2.0;
        }
        moved.then_some(x)
    }
}

/// `v` without its component along the unit `normal`.
fn tangential(v: Vec3, normal: Vec3) -> Vec3 {
    let along = dot(v, normal);
    [0, 1, 2].map(|a| v[a] - along * normal[a])
}

/// The untangling energy of node `n` placed at `x`, summed over `elements`, and (when asked) its
/// gradient with respect to `x`, analytic: the determinant is linear in each Jacobian column with
/// the cofactor as gradient, and each column is linear in `x` with the shape derivative as factor.
fn local_energy(
    mesh: &VolumeMesh,
    elements: &[usize],
    n: u32,
    x: Vec3,
    target: f64,
    gradient: bool,
) -> (f64, Vec3) {
    let mut energy = 0.0;
    let mut g = [0.0; 3];
    for &e in elements {
        let el = &mesh.elements[e];
        let count = el.kind.node_count();
        let mut pts = element_positions(mesh, el);
        let Some(local) = el.node_slice().iter().position(|&m| m == n) else {
            continue;
        };
        pts[local] = x;
        for dn in derivative_table(el.kind) {
            let cols = jacobian_columns(&pts[..count], dn);
            let cof = [
                cross(cols[1], cols[2]),
                cross(cols[2], cols[0]),
                cross(cols[0], cols[1]),
            ];
            let det = dot(cols[0], cof[0]);
            let lengths = cols.map(norm);
            let scale = lengths[0] * lengths[1] * lengths[2];
            if scale <= 0.0 {
                // A collapsed column: the worst value, with no usable direction.
                energy += (target + 1.0).powi(2);
                continue;
            }
            let s = det / scale;
            let short = target - s;
            if short <= 0.0 {
                continue;
            }
            energy += short * short;
            if gradient {
                let da = dn[local];
                for r in 0..3 {
                    let ddet: f64 = (0..3).map(|c| da[c] * cof[c][r]).sum();
                    let dlog: f64 = (0..3)
                        .map(|c| da[c] * cols[c][r] / (lengths[c] * lengths[c]))
                        .sum();
                    let ds = ddet / scale - s * dlog;
                    g[r] -= 2.0 * short * ds;
                }
            }
        }
    }
    (energy, g)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn interior_fixed(mesh: &VolumeMesh, size: f64) -> Vec<bool> {
        mesh.positions
            .iter()
            .map(|p| p.iter().any(|&v| v.abs() < 1e-9 || (v - size).abs() < 1e-9))
            .collect()
    }

    #[test]
    fn a_unit_cube_has_unit_scaled_jacobian() {
        let mesh = VolumeMesh::block([2.0, 3.0, 4.0], [1, 1, 1]);
        let (det, sj) = element_quality(&mesh, &mesh.elements[0]);
        assert!((det - 3.0).abs() < 1e-12, "det {det}");
        assert!((sj - 1.0).abs() < 1e-12);
    }

    #[test]
    fn a_right_wedge_is_valid_and_a_flipped_one_is_not() {
        let mut mesh = VolumeMesh::default();
        for p in [
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, 0.0, 1.0],
            [1.0, 0.0, 1.0],
            [0.0, 1.0, 1.0],
        ] {
            mesh.push_node(p);
        }
        mesh.push_element(Element::wedge6([0, 1, 2, 3, 4, 5]));
        let (det, sj) = element_quality(&mesh, &mesh.elements[0]);
        assert!(det > 0.0 && sj > 0.99, "det {det} sj {sj}");
        mesh.push_element(Element::wedge6([0, 2, 1, 3, 5, 4]));
        assert!(element_quality(&mesh, &mesh.elements[1]).0 < 0.0);
    }

    #[test]
    fn analytic_gradient_matches_central_differences() {
        let mut mesh = VolumeMesh::block([3.0, 2.0, 4.0], [2, 2, 2]);
        let at = |i: usize, j: usize, k: usize| i + 3 * (j + 3 * k);
        // Distort the centre node so that several samples fall below the target.
        let n = at(1, 1, 1) as u32;
        mesh.positions[n as usize] = [2.6, 1.7, 0.6];
        let incident = node_elements(&mesh);
        let x = mesh.positions[n as usize];
        let (e0, g) = local_energy(&mesh, &incident[n as usize], n, x, 0.6, true);
        assert!(e0 > 0.1, "the distortion must be felt: {e0}");
        let h = 1e-6;
        for a in 0..3 {
            let mut xp = x;
            xp[a] += h;
            let mut xm = x;
            xm[a] -= h;
            let fd = (local_energy(&mesh, &incident[n as usize], n, xp, 0.6, false).0
                - local_energy(&mesh, &incident[n as usize], n, xm, 0.6, false).0)
                / (2.0 * h);
            assert!(
                (fd - g[a]).abs() < 1e-5 * (1.0 + fd.abs()),
                "axis {a}: {fd} vs {}",
                g[a]
            );
        }
    }

    #[test]
    fn untangles_a_deliberately_tangled_block() {
        let size = 10.0;
        let mut mesh = VolumeMesh::block([size; 3], [5, 5, 5]);
        // Push two interior nodes through their neighbours.
        let at = |i: usize, j: usize, k: usize| i + 6 * (j + 6 * k);
        mesh.positions[at(2, 2, 2)] = [7.0, 6.5, 5.0];
        mesh.positions[at(3, 3, 3)] = [3.0, 2.5, 4.0];
        let before = jacobian_stats(&mesh, 0.2);
        assert!(before.non_positive >= 4, "{before:?}");
        let fixed = interior_fixed(&mesh, size);
        let params = RepairParams {
            min_scaled_jacobian: 0.2,
            fixed: fixed.clone(),
            sweeps: 60,
            max_rings: 3,
            release_fixed: false,
            guessed: Vec::new(),
            surface_normals: Vec::new(),
        };
        let report = repair(&mut mesh, &params).unwrap();
        let after = jacobian_stats(&mesh, 0.2);
        assert_eq!(after.non_positive, 0, "{report:?}");
        assert_eq!(after.below_threshold, 0, "{after:?}");
        assert_eq!(report.repaired_elements, report.bad_elements_before);
        assert!(report.largest_move_mm > 1.0);
        let original = VolumeMesh::block([size; 3], [5, 5, 5]);
        for (n, f) in fixed.iter().enumerate() {
            if *f {
                assert_eq!(mesh.positions[n], original.positions[n]);
            }
        }
    }

    /// A block whose every boundary node is fixed, with the bottom face's node at (4, 4, 0) mm
    /// pushed in its plane past its neighbours, folding the elements around it: only moving
    /// that fixed node repairs them.
    fn folded_bottom() -> (VolumeMesh, Vec<bool>, usize) {
        let size = 10.0;
        let mut mesh = VolumeMesh::block([size; 3], [5, 5, 5]);
        let fixed = interior_fixed(&mesh, size);
        let folded = 2 + 6 * 2;
        mesh.positions[folded] = [6.6, 6.4, 0.0];
        (mesh, fixed, folded)
    }

    fn params(fixed: Vec<bool>) -> RepairParams {
        RepairParams {
            min_scaled_jacobian: 0.2,
            fixed,
            sweeps: 60,
            max_rings: 3,
            release_fixed: true,
            guessed: Vec::new(),
            surface_normals: Vec::new(),
        }
    }

    #[test]
    fn released_surface_nodes_slide_in_their_plane_before_moving_freely() {
        let (mut mesh, fixed, _) = folded_bottom();
        let before = mesh.positions.clone();
        assert!(jacobian_stats(&mesh, 0.2).non_positive > 0);
        let mut params = params(fixed.clone());
        params.surface_normals = before
            .iter()
            .map(|p| (p[2] == 0.0).then_some([0.0, 0.0, 1.0]))
            .collect();
        let report = repair(&mut mesh, &params).unwrap();
        let after = jacobian_stats(&mesh, 0.2);
        assert_eq!(after.below_threshold, 0, "{report:?}");
        assert!(report.released_fixed_nodes > 0, "{report:?}");
        for (v, (a, b)) in before.iter().zip(&mesh.positions).enumerate() {
            if a[2] == 0.0 {
                assert_eq!(b[2], 0.0, "bottom node {v} left its plane: {b:?}");
            } else if fixed[v] {
                assert_eq!(a, b, "fixed node {v} off the bottom moved");
            }
        }
    }

    #[test]
    fn guessed_fixed_nodes_are_released_before_the_others() {
        let (mut mesh, fixed, folded) = folded_bottom();
        let before = mesh.positions.clone();
        let mut params = params(fixed.clone());
        params.guessed = (0..mesh.node_count()).map(|v| v == folded).collect();
        let report = repair(&mut mesh, &params).unwrap();
        assert_eq!(jacobian_stats(&mesh, 0.2).below_threshold, 0, "{report:?}");
        assert_eq!(report.released_fixed_nodes, 1, "{report:?}");
        assert!(dist(mesh.positions[folded], before[folded]) > 0.5);
        for (v, (a, b)) in before.iter().zip(&mesh.positions).enumerate() {
            if fixed[v] && v != folded {
                assert_eq!(a, b, "fixed node {v} moved");
            }
        }
    }
}
