//! Quadratic elements for a deck: the mid-side nodes of the 8-node hexahedra and 6-node wedges,
//! so that a mesh of [`ElementKind::Hex8`] / [`ElementKind::Wedge6`] is written as CalculiX's
//! 20-node hexahedra (`C3D20`, `C3D20R`) and 15-node wedges (`C3D15`).
//!
//! Each edge gets one node at its midpoint (the edges stay straight, so the geometry is the
//! linear mesh's), shared by every element around the edge (deduplicated by the edge's two
//! corner nodes). What the problem says of the corners is carried to the mid-side nodes where it
//! is a property of the edge, never invented elsewhere:
//!
//! * a degree of freedom prescribed at both ends of an edge is prescribed at its middle to the
//!   mean of the two values (exact for a rigid move of the ends, which is affine);
//! * a degree of freedom tied by a linear constraint at both ends (each end the first, eliminated
//!   term of one), or at one end whose constraint holds the other end, is tied at the middle to
//!   the mean of the two ends (so a rigid plate tied over a face stays rigid along its edges);
//! * a node set holds the middle of every edge whose two ends it holds.
//!
//! Constraints that tie a node outside the elements to element corners (a thread's cone) keep
//! their terms: the cone follows the same weighted mean of the same corner nodes.

use std::collections::{BTreeMap, HashMap};

use crate::fem::problem::{Boundary, DofTerm, LinearConstraint, Problem};
use crate::mesh::{Element, ElementKind, VolumeMesh};

pub use crate::fem::element::shape::{HEX20_EDGES, WEDGE15_EDGES};

/// The edges of an element's kind, in the order of the quadratic element's mid-side nodes.
pub fn element_edges(kind: ElementKind) -> &'static [[usize; 2]] {
    match kind {
        ElementKind::Hex8 | ElementKind::Hex20 | ElementKind::Hex20Reduced => &HEX20_EDGES,
        ElementKind::Wedge6 | ElementKind::Wedge15 => &WEDGE15_EDGES,
        ElementKind::Tet10 => &crate::fem::element::shape::TET10_EDGES,
    }
}

/// An edge by its two corner node indices, the lower first.
fn edge_key(a: u32, b: u32) -> [u32; 2] {
    [a.min(b), a.max(b)]
}

/// A term of a written equation: node number, dof (1 to 3), coefficient.
pub type NumberedTerm = (u64, u8, f64);

/// An equation as written: its terms, the eliminated one first, and its right-hand side.
pub type NumberedEquation = (Vec<NumberedTerm>, f64);

/// The mid-side nodes of a mesh: one per distinct element edge.
#[derive(Clone, Debug)]
pub struct MidSideNodes {
    /// Each mid-side node's edge (corner node indices, the lower first), in numbering order.
    pub edges: Vec<[u32; 2]>,
    /// The node number of `edges[0]`; the others follow one by one.
    pub first_id: u64,
    index: HashMap<[u32; 2], usize>,
}

impl MidSideNodes {
    /// The mid-side nodes of every element edge, numbered from `first_id` in the order the
    /// elements first use them.
    pub fn new(mesh: &VolumeMesh, first_id: u64) -> MidSideNodes {
        let mut edges = Vec::new();
        let mut index = HashMap::new();
        // Elements that are quadratic already have their mid-side nodes.
        for element in mesh.elements.iter().filter(|e| !e.kind.is_quadratic()) {
            for &[i, j] in element_edges(element.kind) {
                let key = edge_key(element.nodes[i], element.nodes[j]);
                index.entry(key).or_insert_with(|| {
                    edges.push(key);
                    edges.len() - 1
                });
            }
        }
        MidSideNodes {
            edges,
            first_id,
            index,
        }
    }

    /// The node number of the middle of edge `a`-`b` (node indices), if it is an element edge.
    pub fn id(&self, a: u32, b: u32) -> Option<u64> {
        self.index
            .get(&edge_key(a, b))
            .map(|&i| self.first_id + i as u64)
    }

    /// The midpoint of mid-side node `i` (mm).
    pub fn position(&self, mesh: &VolumeMesh, i: usize) -> [f64; 3] {
        let [a, b] = self.edges[i].map(|n| mesh.positions[n as usize]);
        [0, 1, 2].map(|k| 0.5 * (a[k] + b[k]))
    }

    /// The node numbers of the quadratic `element`: its corners, then its mid-side nodes in the
    /// order of [`element_edges`].
    pub fn element_nodes(&self, mesh: &VolumeMesh, element: &Element) -> Vec<u64> {
        let corners = element.node_slice();
        let mut nodes: Vec<u64> = corners.iter().map(|&n| mesh.node_ids[n as usize]).collect();
        for &[i, j] in element_edges(element.kind) {
            nodes.push(
                self.id(corners[i], corners[j])
                    .expect("every element edge has a mid-side node"),
            );
        }
        nodes
    }

    /// For each node set, the mid-side node numbers of the edges whose two ends it holds.
    pub fn node_sets(&self, mesh: &VolumeMesh) -> BTreeMap<String, Vec<u64>> {
        mesh.node_sets
            .iter()
            .map(|(name, members)| {
                let mut member = vec![false; mesh.node_count()];
                for &n in members {
                    member[n as usize] = true;
                }
                let mids = self
                    .edges
                    .iter()
                    .enumerate()
                    .filter(|(_, [a, b])| member[*a as usize] && member[*b as usize])
                    .map(|(i, _)| self.first_id + i as u64)
                    .collect();
                (name.clone(), mids)
            })
            .collect()
    }

    /// The prescribed displacements of the mid-side nodes: `(node number, dof, value mm)` for
    /// each dof prescribed at both ends of its edge, the mean of the two values.
    pub fn boundaries(&self, boundaries: &[Boundary]) -> Vec<(u64, u8, f64)> {
        // A later prescription of the same dof overrides an earlier one, as in the solver.
        let prescribed: HashMap<(u32, u8), f64> = boundaries
            .iter()
            .map(|b| ((b.node, b.dof), b.value))
            .collect();
        let mut out = Vec::new();
        for (i, &[a, b]) in self.edges.iter().enumerate() {
            for dof in 0..3u8 {
                if let (Some(va), Some(vb)) = (prescribed.get(&(a, dof)), prescribed.get(&(b, dof)))
                {
                    out.push((self.first_id + i as u64, dof, 0.5 * (va + vb)));
                }
            }
        }
        out
    }

    /// The linear constraints of the mid-side nodes (see the module documentation), as
    /// `(terms as (node number, dof, coefficient), right-hand side)`, the mid-side node's term
    /// first with coefficient 1. Dofs the boundaries prescribe are left to them.
    pub fn constraints(&self, problem: &Problem) -> Vec<NumberedEquation> {
        let ids = &problem.mesh.node_ids;
        let eliminated: HashMap<(u32, u8), &LinearConstraint> = problem
            .constraints
            .iter()
            .filter_map(|c| c.terms.first().map(|t| ((t.node, t.dof), c)))
            .collect();
        let prescribed: std::collections::HashSet<(u32, u8)> =
            problem.boundaries.iter().map(|b| (b.node, b.dof)).collect();
        let holds = |c: &LinearConstraint, node: u32| c.terms[1..].iter().any(|t| t.node == node);
        let mut out = Vec::new();
        for (i, &[a, b]) in self.edges.iter().enumerate() {
            for dof in 0..3u8 {
                if prescribed.contains(&(a, dof)) && prescribed.contains(&(b, dof)) {
                    continue;
                }
                let (ca, cb) = (eliminated.get(&(a, dof)), eliminated.get(&(b, dof)));
                // u_mid = (u_a + u_b) / 2, each end by its constraint when it has one.
                let ends: [Option<&LinearConstraint>; 2] = match (ca, cb) {
                    (Some(ca), Some(cb)) => [Some(ca), Some(cb)],
                    (Some(ca), None) if holds(ca, b) => [Some(ca), None],
                    (None, Some(cb)) if holds(cb, a) => [None, Some(cb)],
                    _ => continue,
                };
                let mut sum: BTreeMap<(u64, u8), f64> = BTreeMap::new();
                let mut rhs = 0.0;
                for (end, constraint) in [a, b].into_iter().zip(ends) {
                    match constraint {
                        Some(c) => {
                            let pivot = c.terms[0].coefficient;
                            for t in &c.terms[1..] {
                                *sum.entry((ids[t.node as usize], t.dof)).or_insert(0.0) +=
                                    0.5 * t.coefficient / pivot;
                            }
                            rhs += 0.5 * c.rhs / pivot;
                        }
                        None => {
                            *sum.entry((ids[end as usize], dof)).or_insert(0.0) -= 0.5;
                        }
                    }
                }
                let mut terms = vec![(self.first_id + i as u64, dof + 1, 1.0)];
                terms.extend(
                    sum.into_iter()
                        .filter(|(_, c)| *c != 0.0)
                        .map(|((n, d), c)| (n, d + 1, c)),
                );
                out.push((terms, rhs));
            }
        }
        out
    }
}

/// `terms` of a constraint on node indices as `(node number, dof 1-3, coefficient)`.
pub fn numbered_terms(mesh: &VolumeMesh, terms: &[DofTerm]) -> Vec<NumberedTerm> {
    terms
        .iter()
        .map(|t| (mesh.node_ids[t.node as usize], t.dof + 1, t.coefficient))
        .collect()
}
