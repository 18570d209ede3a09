use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::Vec3;

/// The kinds of solid element. Node order is Abaqus/CalculiX's: for `Hex8` (C3D8) nodes 1-4 go
/// round one face and 5-8 round the opposite face in the same sense; for `Wedge6` (C3D6) nodes
/// 1-3 are one triangle and 4-6 the opposite one. The quadratic kinds list their corners in the
/// same order, then one mid-side node per edge in CalculiX's order: `Hex20` (C3D20, 27 Gauss
/// points) and `Hex20Reduced` (C3D20R, 8 Gauss points) edges 1-2, 2-3, 3-4, 4-1, 5-6, 6-7, 7-8,
/// 8-5, 1-5, 2-6, 3-7, 4-8; `Wedge15` (C3D15) edges 1-2, 2-3, 3-1, 4-5, 5-6, 6-4, 1-4, 2-5,
/// 3-6; `Tet10` (C3D10) corners 1-4 and edges 1-2, 2-3, 3-1, 1-4, 2-4, 3-4.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum ElementKind {
    Hex8,
    Wedge6,
    Hex20,
    Hex20Reduced,
    Wedge15,
    Tet10,
}

impl ElementKind {
    pub fn node_count(self) -> usize {
        match self {
            ElementKind::Hex8 => 8,
            ElementKind::Wedge6 => 6,
            ElementKind::Hex20 | ElementKind::Hex20Reduced => 20,
            ElementKind::Wedge15 => 15,
            ElementKind::Tet10 => 10,
        }
    }

    /// Whether the element has mid-side nodes.
    pub fn is_quadratic(self) -> bool {
        !matches!(self, ElementKind::Hex8 | ElementKind::Wedge6)
    }
}

/// The most nodes an element has.
pub const MAX_ELEMENT_NODES: usize = 20;

/// One solid element: its kind and its node indices (only the first `kind.node_count()` are used;
/// the others are `u32::MAX`). Serialized as the used nodes only, so files written for 8-node
/// elements read unchanged.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Element {
    pub kind: ElementKind,
    #[serde(with = "element_nodes")]
    pub nodes: [u32; MAX_ELEMENT_NODES],
    /// A quadratic element in its hybrid (mixed displacement-pressure) form, `C3D20H`,
    /// `C3D20RH`, `C3D15H`, `C3D10H`: for nearly incompressible materials. Without it a quadratic
    /// element is the pure displacement element CalculiX defines. Linear elements ignore it
    /// (they always take one dilatation per element).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub hybrid: bool,
}

impl Element {
    pub fn hex8(nodes: [u32; 8]) -> Self {
        Self::new(ElementKind::Hex8, &nodes)
    }

    pub fn wedge6(n: [u32; 6]) -> Self {
        Self::new(ElementKind::Wedge6, &n)
    }

    /// An element of `kind` with `nodes` (at most [`MAX_ELEMENT_NODES`]).
    pub fn new(kind: ElementKind, nodes: &[u32]) -> Self {
        let mut all = [u32::MAX; MAX_ELEMENT_NODES];
        all[..nodes.len()].copy_from_slice(nodes);
        Element {
            kind,
            nodes: all,
            hybrid: false,
        }
    }

    /// The nodes actually used by this element.
    pub fn node_slice(&self) -> &[u32] {
        &self.nodes[..self.kind.node_count()]
    }
}

/// `Element::nodes` as a sequence without its trailing unused (`u32::MAX`) entries.
mod element_nodes {
    use super::MAX_ELEMENT_NODES;
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(
        nodes: &[u32; MAX_ELEMENT_NODES],
        s: S,
    ) -> Result<S::Ok, S::Error> {
        let used = nodes
            .iter()
            .rposition(|&n| n != u32::MAX)
            .map_or(0, |i| i + 1);
        s.collect_seq(&nodes[..used])
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(
        d: D,
    ) -> Result<[u32; MAX_ELEMENT_NODES], D::Error> {
        let list = Vec::<u32>::deserialize(d)?;
        if list.len() > MAX_ELEMENT_NODES {
            return Err(serde::de::Error::custom(format!(
                "an element has at most {MAX_ELEMENT_NODES} nodes, found {}",
                list.len()
            )));
        }
        let mut nodes = [u32::MAX; MAX_ELEMENT_NODES];
        nodes[..list.len()].copy_from_slice(&list);
        Ok(nodes)
    }
}

/// A volume mesh with named node and element sets.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct VolumeMesh {
    /// Node positions (mm).
    pub positions: Vec<Vec3>,
    /// External node numbers, one per position (1-based by convention, as in `.inp` files).
    pub node_ids: Vec<u64>,
    pub elements: Vec<Element>,
    /// External element numbers, one per element.
    pub element_ids: Vec<u64>,
    /// Named node sets (indices into `positions`), sorted and without duplicates.
    pub node_sets: BTreeMap<String, Vec<u32>>,
    /// Named element sets (indices into `elements`), sorted and without duplicates.
    pub element_sets: BTreeMap<String, Vec<u32>>,
}

impl VolumeMesh {
    pub fn node_count(&self) -> usize {
        self.positions.len()
    }

    pub fn element_count(&self) -> usize {
        self.elements.len()
    }

    /// Adds a node with the next free external number and returns its index.
    pub fn push_node(&mut self, position: Vec3) -> u32 {
        let id = self.node_ids.iter().copied().max().unwrap_or(0) + 1;
        self.positions.push(position);
        self.node_ids.push(id);
        (self.positions.len() - 1) as u32
    }

    /// Adds an element with the next free external number and returns its index.
    pub fn push_element(&mut self, element: Element) -> u32 {
        let id = self.element_ids.iter().copied().max().unwrap_or(0) + 1;
        self.elements.push(element);
        self.element_ids.push(id);
        (self.elements.len() - 1) as u32
    }

    /// The node set of that name, or an error that lists the sets there are.
    pub fn node_set(&self, name: &str) -> crate::Result<&[u32]> {
        self.node_sets.get(name).map(Vec::as_slice).ok_or_else(|| {
            crate::Error::Invalid(format!(
                "no node set named '{name}'; the model has: {}",
                self.node_sets
                    .keys()
                    .cloned()
                    .collect::<Vec<_>>()
                    .join(", ")
            ))
        })
    }

    /// The element set of that name, or an error that lists the sets there are.
    pub fn element_set(&self, name: &str) -> crate::Result<&[u32]> {
        self.element_sets
            .get(name)
            .map(Vec::as_slice)
            .ok_or_else(|| {
                crate::Error::Invalid(format!(
                    "no element set named '{name}'; the model has: {}",
                    self.element_sets
                        .keys()
                        .cloned()
                        .collect::<Vec<_>>()
                        .join(", ")
                ))
            })
    }

    /// A structured block of `nx * ny * nz` hexahedra spanning `[0, size]`: the workhorse of tests
    /// and benchmarks. Nodes are numbered x fastest, then y, then z; ids start at 1.
    pub fn block(size: Vec3, cells: [usize; 3]) -> Self {
        let [nx, ny, nz] = cells;
        let node_index = |i: usize, j: usize, k: usize| (i + (nx + 1) * (j + (ny + 1) * k)) as u32;
        let mut mesh = VolumeMesh::default();
        for k in 0..=nz {
            for j in 0..=ny {
                for i in 0..=nx {
                    mesh.positions.push([
                        size[0] * i as f64 / nx as f64,
                        size[1] * j as f64 / ny as f64,
                        size[2] * k as f64 / nz as f64,
                    ]);
                }
            }
        }
        mesh.node_ids = (1..=mesh.positions.len() as u64).collect();
        for k in 0..nz {
            for j in 0..ny {
                for i in 0..nx {
                    mesh.elements.push(Element::hex8([
                        node_index(i, j, k),
                        node_index(i + 1, j, k),
                        node_index(i + 1, j + 1, k),
                        node_index(i, j + 1, k),
                        node_index(i, j, k + 1),
                        node_index(i + 1, j, k + 1),
                        node_index(i + 1, j + 1, k + 1),
                        node_index(i, j + 1, k + 1),
                    ]));
                }
            }
        }
        mesh.element_ids = (1..=mesh.elements.len() as u64).collect();
        mesh.element_sets
            .insert("ALL".into(), (0..mesh.elements.len() as u32).collect());
        mesh
    }
}
