//! Decimation. [`quadric_decimate`]: quadric error edge collapse, manifold-preserving (the one to
//! use). [`decimate_to`]: vertex clustering, much faster but rougher: the surface's bounding box is cut into cubic cells, the
//! vertices of a cell merge into their mean, and triangles that collapse are dropped. The cell size
//! is found by bisection to get close to a target vertex count. Fast and robust on the dense,
//! evenly sampled surfaces of marching cubes; it does not preserve sharp features and can create
//! a few non-manifold edges where a thin sheet is thinner than a cell (reported by
//! `surface_io::check_surface`).

use std::collections::HashMap;

use crate::mesh::TriSurface;

/// Clusters vertices in cells of edge `cell` mm.
pub fn cluster_vertices(surface: &TriSurface, cell: f64) -> TriSurface {
    let (lo, _) = crate::mesh::vec3::bounds(&surface.positions);
    let mut cell_of: HashMap<[i64; 3], u32> = HashMap::new();
    let mut sums: Vec<([f64; 3], usize)> = Vec::new();
    let remap: Vec<u32> = surface
        .positions
        .iter()
        .map(|p| {
            let key = std::array::from_fn(|a| ((p[a] - lo[a]) / cell).floor() as i64);
            let id = *cell_of.entry(key).or_insert_with(|| {
                sums.push(([0.0; 3], 0));
                (sums.len() - 1) as u32
            });
            let s = &mut sums[id as usize];
            for (acc, x) in s.0.iter_mut().zip(p) {
                *acc += x;
            }
            s.1 += 1;
            id
        })
        .collect();
    let positions = sums.iter().map(|(s, n)| s.map(|x| x / *n as f64)).collect();
    let mut seen = std::collections::HashSet::new();
    let mut triangles = Vec::new();
    for t in &surface.triangles {
        let m = t.map(|v| remap[v as usize]);
        if m[0] == m[1] || m[1] == m[2] || m[0] == m[2] {
            continue;
        }
        let mut key = m;
        key.sort_unstable();
        if seen.insert(key) {
            triangles.push(m);
        }
    }
    // Drop the clusters no triangle uses any more.
    let merged = TriSurface {
        positions,
        triangles,
        ..Default::default()
    };
    super::components::subset(&merged, |_| true)
}

/// Decimates to about `target_vertices` (within about 5 %) by bisection on the cell size; returns
/// the surface and the cell size used (mm). A target at or above the current count returns a copy.
pub fn decimate_to(surface: &TriSurface, target_vertices: usize) -> (TriSurface, f64) {
    if target_vertices >= surface.positions.len() || surface.positions.is_empty() {
        return (surface.clone(), 0.0);
    }
    let (lo, hi) = crate::mesh::vec3::bounds(&surface.positions);
    let diag = (0..3).map(|a| (hi[a] - lo[a]).powi(2)).sum::<f64>().sqrt();
    // Vertex count falls with the cell size; bracket [small, large] then bisect in log scale.
    let (mut small, mut large) = (diag * 1e-5, diag);
    let mut best = cluster_vertices(surface, large);
    let mut best_cell = large;
    for _ in 0..40 {
        let cell = (small * large).sqrt();
        let out = cluster_vertices(surface, cell);
        let n = out.positions.len();
        if n.abs_diff(target_vertices) < best.positions.len().abs_diff(target_vertices) {
            best = out;
            best_cell = cell;
        }
        if n > target_vertices {
            small = cell;
        } else {
            large = cell;
        }
        if best.positions.len().abs_diff(target_vertices) * 20 < target_vertices
            || large / small < 1.0001
        {
            break;
        }
    }
    (best, best_cell)
}

/// Quadric error metric edge collapse (Garland & Heckbert) to about `target_vertices`: the edge
/// whose collapse adds the least squared distance to the planes of the original triangles goes
/// first; a collapse is refused when it would make the surface non-manifold (the link
/// condition), flip a triangle, or touch a boundary vertex (open rims keep their shape).
/// Manifold input stays manifold and keeps its orientation.
pub fn quadric_decimate(surface: &TriSurface, target_vertices: usize) -> TriSurface {
    let mut d = Collapser::new(surface);
    d.run(target_vertices);
    d.finish()
}

type Quadric = [f64; 10];

fn plane_quadric(n: [f64; 3], d: f64, w: f64) -> Quadric {
    let [a, b, c] = n;
    [
        a * a,
        a * b,
        a * c,
        a * d,
        b * b,
        b * c,
        b * d,
        c * c,
        c * d,
        d * d,
    ]
    .map(|x| x * w)
}

fn quadric_error(q: &Quadric, p: [f64; 3]) -> f64 {
    let [x, y, z] = p;
    q[0] * x * x
        + 2.0 * q[1] * x * y
        + 2.0 * q[2] * x * z
        + 2.0 * q[3] * x
        + q[4] * y * y
        + 2.0 * q[5] * y * z
        + 2.0 * q[6] * y
        + q[7] * z * z
        + 2.0 * q[8] * z
        + q[9]
}

struct Collapser {
    positions: Vec<[f64; 3]>,
    triangles: Vec<[u32; 3]>,
    alive: Vec<bool>,
    vertex_triangles: Vec<Vec<u32>>,
    quadrics: Vec<Quadric>,
    boundary: Vec<bool>,
    version: Vec<u32>,
    removed_vertex: Vec<bool>,
    live_vertices: usize,
}

#[derive(PartialEq)]
struct Candidate {
    cost: f64,
    u: u32,
    v: u32,
    stamp: (u32, u32),
    target: [f64; 3],
}

impl Eq for Candidate {}
impl PartialOrd for Candidate {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Candidate {
    // Reversed: BinaryHeap is a max-heap, the cheapest collapse must come out first.
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        other.cost.total_cmp(&self.cost)
    }
}

impl Collapser {
    fn new(s: &TriSurface) -> Self {
        let n = s.positions.len();
        let mut vertex_triangles = vec![Vec::new(); n];
        let mut quadrics = vec![[0.0; 10]; n];
        let mut edge_count: HashMap<(u32, u32), u32> = HashMap::new();
        for (t, tri) in s.triangles.iter().enumerate() {
            let [a, b, c] = tri.map(|i| s.positions[i as usize]);
            let nrm = crate::mesh::vec3::cross(
                crate::mesh::vec3::sub(b, a),
                crate::mesh::vec3::sub(c, a),
            );
            let len = (nrm[0] * nrm[0] + nrm[1] * nrm[1] + nrm[2] * nrm[2]).sqrt();
            if len > 0.0 {
                let unit = nrm.map(|x| x / len);
                let d = -(unit[0] * a[0] + unit[1] * a[1] + unit[2] * a[2]);
                let q = plane_quadric(unit, d, 0.5 * len);
                for &v in tri {
                    for (acc, x) in quadrics[v as usize].iter_mut().zip(q) {
                        *acc += x;
                    }
                }
            }
            for k in 0..3 {
                vertex_triangles[tri[k] as usize].push(t as u32);
                let (p, q) = (tri[k].min(tri[(k + 1) % 3]), tri[k].max(tri[(k + 1) % 3]));
                *edge_count.entry((p, q)).or_insert(0) += 1;
            }
        }
        let mut boundary = vec![false; n];
        for (&(p, q), &c) in &edge_count {
            if c != 2 {
                boundary[p as usize] = true;
                boundary[q as usize] = true;
            }
        }
        let live_vertices = vertex_triangles.iter().filter(|t| !t.is_empty()).count();
        Collapser {
            positions: s.positions.clone(),
            triangles: s.triangles.clone(),
            alive: vec![true; s.triangles.len()],
            vertex_triangles,
            quadrics,
            boundary,
            version: vec![0; n],
            removed_vertex: vec![false; n],
            live_vertices,
        }
    }

    fn neighbours(&self, v: u32) -> Vec<u32> {
        let mut out: Vec<u32> = self.vertex_triangles[v as usize]
            .iter()
            .filter(|&&t| self.alive[t as usize])
            .flat_map(|&t| self.triangles[t as usize])
            .filter(|&w| w != v)
            .collect();
        out.sort_unstable();
        out.dedup();
        out
    }

    fn candidate(&self, u: u32, v: u32) -> Option<Candidate> {
        if self.boundary[u as usize] || self.boundary[v as usize] {
            return None;
        }
        let q: Quadric =
            std::array::from_fn(|i| self.quadrics[u as usize][i] + self.quadrics[v as usize][i]);
        let (pu, pv) = (self.positions[u as usize], self.positions[v as usize]);
        let mid = std::array::from_fn(|a| 0.5 * (pu[a] + pv[a]));
        // The optimal point solves the 3x3 system of the quadric; fall back to the best of the
        // ends and the midpoint when it is ill-conditioned or far away.
        let m = nalgebra::Matrix3::new(q[0], q[1], q[2], q[1], q[4], q[5], q[2], q[5], q[7]);
        let rhs = nalgebra::Vector3::new(-q[3], -q[6], -q[8]);
        let edge = (0..3).map(|a| (pu[a] - pv[a]).powi(2)).sum::<f64>().sqrt();
        let mut best = [pu, pv, mid]
            .into_iter()
            .map(|p| (quadric_error(&q, p), p))
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .unwrap();
        if let Some(x) = m.try_inverse().map(|inv| inv * rhs) {
            let p = [x[0], x[1], x[2]];
            let far = (0..3).map(|a| (p[a] - mid[a]).powi(2)).sum::<f64>().sqrt();
            if far < edge {
                let e = quadric_error(&q, p);
                if e < best.0 {
                    best = (e, p);
                }
            }
        }
        Some(Candidate {
            cost: best.0.max(0.0),
            u,
            v,
            stamp: (self.version[u as usize], self.version[v as usize]),
            target: best.1,
        })
    }

    /// The link condition and the no-flip test for collapsing v into u at `target`.
    fn allowed(&self, u: u32, v: u32, target: [f64; 3]) -> bool {
        let nu = self.neighbours(u);
        let nv = self.neighbours(v);
        let common = nu.iter().filter(|w| nv.binary_search(w).is_ok()).count();
        let shared = self.vertex_triangles[u as usize]
            .iter()
            .filter(|&&t| self.alive[t as usize] && self.triangles[t as usize].contains(&v))
            .count();
        if common != 2 || shared != 2 || nu.len() <= 3 || nv.len() <= 3 {
            return false;
        }
        for &w in [u, v].iter() {
            for &t in &self.vertex_triangles[w as usize] {
                let tri = self.triangles[t as usize];
                if !self.alive[t as usize] || (tri.contains(&u) && tri.contains(&v)) {
                    continue;
                }
                let before = tri.map(|i| self.positions[i as usize]);
                let after = tri.map(|i| {
                    if i == u || i == v {
                        target
                    } else {
                        self.positions[i as usize]
                    }
                });
                let n0 = crate::mesh::vec3::cross(
                    crate::mesh::vec3::sub(before[1], before[0]),
                    crate::mesh::vec3::sub(before[2], before[0]),
                );
                let n1 = crate::mesh::vec3::cross(
                    crate::mesh::vec3::sub(after[1], after[0]),
                    crate::mesh::vec3::sub(after[2], after[0]),
                );
                let dot = n0[0] * n1[0] + n0[1] * n1[1] + n0[2] * n1[2];
                let l0 = (n0[0] * n0[0] + n0[1] * n0[1] + n0[2] * n0[2]).sqrt();
                let l1 = (n1[0] * n1[0] + n1[1] * n1[1] + n1[2] * n1[2]).sqrt();
                // Refuse flips and near-degenerate results (normal turning by more than ~78 deg).
                if l1 <= 1e-12 * l0.max(1e-300) || dot < 0.2 * l0 * l1 {
                    return false;
                }
            }
        }
        true
    }

    fn push_edges(&self, heap: &mut std::collections::BinaryHeap<Candidate>, u: u32) {
        for w in self.neighbours(u) {
            if let Some(c) = self.candidate(u.min(w), u.max(w)) {
                heap.push(c);
            }
        }
    }

    fn run(&mut self, target: usize) {
        let mut heap = std::collections::BinaryHeap::new();
        for v in 0..self.positions.len() as u32 {
            for w in self.neighbours(v) {
                if v < w {
                    if let Some(c) = self.candidate(v, w) {
                        heap.push(c);
                    }
                }
            }
        }
        while self.live_vertices > target {
            let Some(c) = heap.pop() else { break };
            let (u, v) = (c.u, c.v);
            if self.removed_vertex[u as usize]
                || self.removed_vertex[v as usize]
                || c.stamp != (self.version[u as usize], self.version[v as usize])
                || !self.allowed(u, v, c.target)
            {
                continue;
            }
            // Collapse v into u.
            let moved: Vec<u32> = std::mem::take(&mut self.vertex_triangles[v as usize]);
            for &t in &moved {
                if !self.alive[t as usize] {
                    continue;
                }
                let tri = &mut self.triangles[t as usize];
                if tri.contains(&u) {
                    self.alive[t as usize] = false;
                } else {
                    for i in tri.iter_mut() {
                        if *i == v {
                            *i = u;
                        }
                    }
                    self.vertex_triangles[u as usize].push(t);
                }
            }
            let alive = &self.alive;
            self.vertex_triangles[u as usize].retain(|&t| alive[t as usize]);
            self.positions[u as usize] = c.target;
            let qv = self.quadrics[v as usize];
            for (acc, x) in self.quadrics[u as usize].iter_mut().zip(qv) {
                *acc += x;
            }
            self.removed_vertex[v as usize] = true;
            self.version[u as usize] += 1;
            self.live_vertices -= 1;
            // Only the edges at u changed cost (its quadric and position); the others' entries
            // stay valid, and every pop re-checks the link condition and flips anyway.
            self.push_edges(&mut heap, u);
        }
    }

    fn finish(self) -> TriSurface {
        let merged = TriSurface {
            positions: self.positions,
            triangles: self
                .triangles
                .iter()
                .zip(&self.alive)
                .filter(|(_, &a)| a)
                .map(|(t, _)| *t)
                .collect(),
            ..Default::default()
        };
        super::components::subset(&merged, |_| true)
    }
}
