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

use rayon::prelude::*;

use crate::mesh::{Vec3, VolumeMesh};

use super::vec::{cross, dist, dot, norm};

mod jacobian;
pub(crate) use jacobian::shape_functions;
use jacobian::{bad_elements, derivative_table, element_positions, is_bad, jacobian_columns};
pub use jacobian::{element_quality, jacobian_stats, JacobianStats};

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
mod tests;
