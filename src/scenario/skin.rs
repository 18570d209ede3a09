//! The outer skin of a face model: its nodes and their outward normals, to put things under the
//! skin (threads) and to report on it.

use std::collections::HashSet;

use glam::DVec3;

use crate::mesh::{ElementKind, VolumeMesh};

/// The local corner numbers of each face of a hexahedron (C3D8 order) and a wedge (C3D6 order).
const HEX_FACES: [&[usize]; 6] = [
    &[0, 1, 2, 3],
    &[4, 5, 6, 7],
    &[0, 1, 5, 4],
    &[1, 2, 6, 5],
    &[2, 3, 7, 6],
    &[3, 0, 4, 7],
];
const WEDGE_FACES: [&[usize]; 5] = [
    &[0, 1, 2],
    &[3, 4, 5],
    &[0, 1, 4, 3],
    &[1, 2, 5, 4],
    &[2, 0, 3, 5],
];

/// Skin nodes with outward unit normals.
pub struct SkinNormals {
    pub nodes: Vec<u32>,
    pub positions: Vec<DVec3>,
    pub normals: Vec<DVec3>,
}

impl SkinNormals {
    /// The normals of the faces whose nodes are all skin-surface nodes, averaged at the nodes and
    /// pointing away from the tissue.
    pub fn new(mesh: &VolumeMesh, skin_nodes: &[u32]) -> Self {
        let on_skin: HashSet<u32> = skin_nodes.iter().copied().collect();
        let mut normal_sum = vec![DVec3::ZERO; mesh.node_count()];
        let at = |n: u32| DVec3::from_array(mesh.positions[n as usize]);
        for element in &mesh.elements {
            let nodes = element.node_slice();
            let centroid = nodes.iter().map(|&n| at(n)).sum::<DVec3>() / nodes.len() as f64;
            let faces: &[&[usize]] = match element.kind {
                ElementKind::Hex8 | ElementKind::Hex20 | ElementKind::Hex20Reduced => &HEX_FACES,
                ElementKind::Wedge6 | ElementKind::Wedge15 => &WEDGE_FACES,
                ElementKind::Tet10 => &[&[0, 2, 1], &[0, 1, 3], &[1, 2, 3], &[2, 0, 3]],
            };
            for face in faces {
                let corners: Vec<u32> = face.iter().map(|&k| nodes[k]).collect();
                if !corners.iter().all(|n| on_skin.contains(n)) {
                    continue;
                }
                let p: Vec<DVec3> = corners.iter().map(|&n| at(n)).collect();
                // Twice the area vector of the polygon, valid for the (nearly planar) quads too.
                let mut area = DVec3::ZERO;
                for k in 1..p.len() - 1 {
                    area += (p[k] - p[0]).cross(p[k + 1] - p[0]);
                }
                let face_centre = p.iter().sum::<DVec3>() / p.len() as f64;
                if area.dot(face_centre - centroid) < 0.0 {
                    area = -area;
                }
                for &n in &corners {
                    normal_sum[n as usize] += area;
                }
            }
        }
        let mut skin = SkinNormals {
            nodes: Vec::new(),
            positions: Vec::new(),
            normals: Vec::new(),
        };
        for &n in skin_nodes {
            if let Some(normal) = normal_sum[n as usize].try_normalize() {
                skin.nodes.push(n);
                skin.positions.push(at(n));
                skin.normals.push(normal);
            }
        }
        skin
    }

    /// The point of the skin's tangent plane at the skin node nearest to `p` and the inward
    /// normal there.
    pub fn project(&self, p: DVec3) -> (DVec3, DVec3) {
        let nearest = self.nearest(p);
        let (x, n) = (self.positions[nearest], self.normals[nearest]);
        (p - n * (p - x).dot(n), -n)
    }

    /// Index (into `nodes`) of the skin node nearest to `p`.
    pub fn nearest(&self, p: DVec3) -> usize {
        let mut best = (f64::INFINITY, 0);
        for (i, x) in self.positions.iter().enumerate() {
            let d = x.distance_squared(p);
            if d < best.0 {
                best = (d, i);
            }
        }
        best.1
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normals_of_a_block_top_point_up() {
        let mesh = VolumeMesh::block([4.0, 4.0, 2.0], [4, 4, 2]);
        let top: Vec<u32> = (0..mesh.node_count() as u32)
            .filter(|&n| mesh.positions[n as usize][2] == 2.0)
            .collect();
        let skin = SkinNormals::new(&mesh, &top);
        assert_eq!(skin.nodes.len(), 25);
        for n in &skin.normals {
            // Measured 0: bound 10 ulp.
            assert!((n.z - 1.0).abs() < 2e-15, "{n:?}");
        }
        let (q, inward) = skin.project(DVec3::new(1.2, 2.9, 2.7));
        // Bound 10 ulp of 2 and of 1.
        assert!((q.z - 2.0).abs() < 4e-15 && (inward.z + 1.0).abs() < 2e-15);
    }
}
