//! Elastic surface registration and the volumetric follow-up.
//!
//! Surface: iterative closest points with a smooth displacement field. Each iteration takes the
//! closest-point displacement of every model surface node, keeps only pairs that are consistent
//! (nearer than `max_distance`, surface normals within `max_normal_angle_deg`: this keeps the
//! match on the face and off hair, neck and the scan's ragged edges), and moves all nodes by the
//! Gaussian-weighted mean of the kept displacements (splatted on a lattice, blurred, read back),
//! with the Gaussian's width decreasing over levels (stiff to soft).
//!
//! Volume: the inner nodes follow their column (the through-thickness edges below each skin node,
//! see [`column_extension`]), blended by depth to the bone when the bone was registered, which
//! keeps the thin layers' thickness; nodes on no column take a harmonic extension (graph
//! Laplacian with the placed nodes as Dirichlet values, conjugate gradients). Units: mm.

use std::collections::BTreeMap;

use rayon::prelude::*;

use crate::mesh::{ElementKind, TriSurface, Vec3, VolumeMesh};

use super::closest::{vertex_normals, SurfaceIndex};
use super::vec::bounds;
use super::vec::{add, dot, sub};

/// Settings of the elastic surface registration.
#[derive(Clone, Debug)]
pub struct ElasticParams {
    /// Gaussian widths of the displacement smoothing, one per level (mm), decreasing.
    pub sigmas: Vec<f64>,
    pub iterations_per_level: usize,
    /// Pairs farther apart than this are not used (mm).
    pub max_distance: f64,
    pub max_normal_angle_deg: f64,
    /// The same at the last (finest) level, wider: a node over an opening the model lacks (the
    /// nostrils) has its nearest skin on the opening's rim, whose normal turns away.
    pub final_max_normal_angle_deg: f64,
}

impl Default for ElasticParams {
    fn default() -> Self {
        ElasticParams {
            sigmas: vec![32.0, 16.0, 8.0, 4.0, 2.0, 1.0],
            iterations_per_level: 8,
            max_distance: 15.0,
            max_normal_angle_deg: 60.0,
            final_max_normal_angle_deg: 85.0,
        }
    }
}

/// What the elastic registration did.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ElasticOutcome {
    /// Share of the surface nodes inside the data with a consistent closest point at the last
    /// iteration (%).
    pub matched_percent: f64,
    pub iterations: usize,
}

/// An undirected edge as a key: its two nodes, smaller first.
pub fn edge_key(a: u32, b: u32) -> (u32, u32) {
    (a.min(b), a.max(b))
}

/// How many triangles use each edge (by [`edge_key`]): 1 on the surface's border.
pub fn edge_uses(triangles: &[[u32; 3]]) -> std::collections::HashMap<(u32, u32), u32> {
    let mut uses = std::collections::HashMap::new();
    for t in triangles {
        for k in 0..3 {
            *uses.entry(edge_key(t[k], t[(k + 1) % 3])).or_default() += 1;
        }
    }
    uses
}

/// The boundary faces of a volume mesh whose nodes all lie in `on_surface`, as triangles oriented
/// outwards (quads split in two).
pub fn boundary_surface(mesh: &VolumeMesh, on_surface: &[bool]) -> Vec<[u32; 3]> {
    let mut faces: BTreeMap<Vec<u32>, (Vec<u32>, usize)> = BTreeMap::new();
    for el in &mesh.elements {
        let n = el.node_slice();
        let local: &[&[usize]] = match el.kind {
            ElementKind::Tet10 => &[&[0, 2, 1], &[0, 1, 3], &[1, 2, 3], &[2, 0, 3]],
            ElementKind::Wedge15 => &[
                &[0, 2, 1],
                &[3, 4, 5],
                &[0, 1, 4, 3],
                &[1, 2, 5, 4],
                &[2, 0, 3, 5],
            ],
            ElementKind::Hex8 | ElementKind::Hex20 | ElementKind::Hex20Reduced => &[
                &[0, 3, 2, 1],
                &[4, 5, 6, 7],
                &[0, 1, 5, 4],
                &[1, 2, 6, 5],
                &[2, 3, 7, 6],
                &[3, 0, 4, 7],
            ],
            ElementKind::Wedge6 => &[
                &[0, 2, 1],
                &[3, 4, 5],
                &[0, 1, 4, 3],
                &[1, 2, 5, 4],
                &[2, 0, 3, 5],
            ],
        };
        for f in local {
            let face: Vec<u32> = f.iter().map(|&i| n[i]).collect();
            let mut key = face.clone();
            key.sort_unstable();
            faces.entry(key).or_insert((face, 0)).1 += 1;
        }
    }
    let mut triangles = Vec::new();
    for (face, count) in faces.into_values() {
        if count != 1 || !face.iter().all(|&v| on_surface[v as usize]) {
            continue;
        }
        triangles.push([face[0], face[1], face[2]]);
        if face.len() == 4 {
            triangles.push([face[0], face[2], face[3]]);
        }
    }
    triangles
}

/// Moves `nodes` of `positions` onto `target` elastically; `triangles` (indices into
/// `positions`) give the model surface's normals. Only nodes where `in_data` holds are paired
/// (e.g. inside a CT's scanned region: below its last slice the nearest skin is the cut, and
/// pairing with it would flatten the lower face); the others are carried by the smoothed field.
pub fn elastic_fit(
    positions: &mut [Vec3],
    nodes: &[u32],
    triangles: &[[u32; 3]],
    target: &SurfaceIndex,
    params: &ElasticParams,
    in_data: &(dyn Fn(Vec3) -> bool + Sync),
) -> ElasticOutcome {
    let levels = params.sigmas.len();
    let mut matched = 0usize;
    let mut usable = nodes.len();
    let mut iterations = 0;
    // Patient surfaces may be wound either way: orient them by the majority.
    let orientation = target_orientation(positions, nodes, triangles, target);
    for (level, &sigma) in params.sigmas.iter().enumerate() {
        let angle = if level + 1 == levels {
            params.final_max_normal_angle_deg
        } else {
            params.max_normal_angle_deg
        };
        let cos_limit = angle.to_radians().cos();
        for _ in 0..params.iterations_per_level {
            let normals = vertex_normals(positions, triangles);
            let pairs: Vec<Option<Vec3>> = nodes
                .par_iter()
                .map(|&n| {
                    let p = positions[n as usize];
                    if !in_data(p) {
                        return None;
                    }
                    let hit = target.closest(p);
                    let tn = target.normal(hit.triangle);
                    let consistent = orientation * dot(tn, normals[n as usize]) >= cos_limit;
                    (hit.distance <= params.max_distance && consistent).then(|| sub(hit.point, p))
                })
                .collect();
            matched = pairs.iter().filter(|p| p.is_some()).count();
            usable = nodes
                .iter()
                .filter(|&&n| in_data(positions[n as usize]))
                .count();
            let points: Vec<Vec3> = nodes.iter().map(|&n| positions[n as usize]).collect();
            let smooth = gaussian_smooth(&points, &pairs, sigma);
            for (&n, d) in nodes.iter().zip(smooth) {
                positions[n as usize] = add(positions[n as usize], d);
            }
            iterations += 1;
        }
    }
    ElasticOutcome {
        matched_percent: 100.0 * matched as f64 / usable.max(1) as f64,
        iterations,
    }
}

fn target_orientation(
    positions: &[Vec3],
    nodes: &[u32],
    triangles: &[[u32; 3]],
    target: &SurfaceIndex,
) -> f64 {
    let normals = vertex_normals(positions, triangles);
    let votes: f64 = nodes
        .par_iter()
        .map(|&n| {
            dot(
                target.normal(target.closest(positions[n as usize]).triangle),
                normals[n as usize],
            )
            .signum()
        })
        .sum();
    if votes < 0.0 {
        -1.0
    } else {
        1.0
    }
}

/// Gaussian-weighted means of the given displacements at every point: splat onto a lattice of
/// spacing sigma/2 (trilinear), blur separably, divide by the blurred weights, read back.
pub fn gaussian_smooth(points: &[Vec3], values: &[Option<Vec3>], sigma: f64) -> Vec<Vec3> {
    let (lo, hi) = bounds(points);
    let margin = 3.0 * sigma;
    // Lattice spacing sigma/2, coarser when that would exceed about 120 cells along an axis
    // (the trilinear splat and read-back then add a little smoothing of their own).
    let widest = (0..3)
        .map(|a| hi[a] - lo[a] + 2.0 * margin)
        .fold(0.0, f64::max);
    let h = (sigma / 2.0).max(widest / 120.0);
    let origin = lo.map(|v| v - margin);
    let dims =
        [0, 1, 2].map(|a| (((hi[a] - lo[a] + 2.0 * margin) / h).ceil() as usize + 2).min(400));
    let cells = dims[0] * dims[1] * dims[2];
    let mut grid = vec![[0.0f64; 4]; cells];
    let flat = |c: [usize; 3]| c[0] + dims[0] * (c[1] + dims[1] * c[2]);
    let corners = |p: Vec3| {
        let q = [0, 1, 2].map(|a| ((p[a] - origin[a]) / h).clamp(0.0, (dims[a] - 2) as f64));
        let b = q.map(|v| v.floor() as usize);
        let f = [0, 1, 2].map(|a| q[a] - b[a] as f64);
        let mut out = [([0usize; 3], 0.0); 8];
        for (c, slot) in out.iter_mut().enumerate() {
            let o = [c & 1, (c >> 1) & 1, (c >> 2) & 1];
            let w: f64 = (0..3)
                .map(|a| if o[a] == 1 { f[a] } else { 1.0 - f[a] })
                .product();
            *slot = ([b[0] + o[0], b[1] + o[1], b[2] + o[2]], w);
        }
        out
    };
    for (p, v) in points.iter().zip(values) {
        if let Some(d) = v {
            for (c, w) in corners(*p) {
                let g = &mut grid[flat(c)];
                g[0] += w * d[0];
                g[1] += w * d[1];
                g[2] += w * d[2];
                g[3] += w;
            }
        }
    }
    let radius = ((3.0 * sigma / h).ceil() as usize).max(1);
    let kernel: Vec<f64> = (0..=radius)
        .map(|i| (-(i as f64 * h).powi(2) / (2.0 * sigma * sigma)).exp())
        .collect();
    for axis in 0..3 {
        grid = blur_axis(&grid, dims, axis, &kernel);
    }
    points
        .iter()
        .map(|p| {
            let mut acc = [0.0; 4];
            for (c, w) in corners(*p) {
                let g = grid[flat(c)];
                for k in 0..4 {
                    acc[k] += w * g[k];
                }
            }
            if acc[3] > 1e-6 {
                [acc[0] / acc[3], acc[1] / acc[3], acc[2] / acc[3]]
            } else {
                [0.0; 3]
            }
        })
        .collect()
}

fn blur_axis(grid: &[[f64; 4]], dims: [usize; 3], axis: usize, kernel: &[f64]) -> Vec<[f64; 4]> {
    let stride = [1, dims[0], dims[0] * dims[1]][axis];
    let n = dims[axis];
    let r = kernel.len() - 1;
    (0..grid.len())
        .into_par_iter()
        .map(|idx| {
            let pos = (idx / stride) % n;
            let mut acc = [0.0; 4];
            let lo = pos.saturating_sub(r);
            let hi = (pos + r).min(n - 1);
            for q in lo..=hi {
                let w = kernel[q.abs_diff(pos)];
                let g = grid[idx - pos * stride + q * stride];
                for k in 0..4 {
                    acc[k] += w * g[k];
                }
            }
            acc
        })
        .collect()
}

#[allow(clippy::needless_range_loop)] // one solve per coordinate component
/// Harmonic extension: the nodes flagged `known` keep their displacement, every other node gets
/// the displacement that makes the mesh-graph Laplacian vanish there (conjugate gradients,
/// started from `displacement`). Returns the iterations used.
pub fn harmonic_extension(mesh: &VolumeMesh, known: &[bool], displacement: &mut [Vec3]) -> usize {
    let adjacency = edge_graph(mesh);
    let free: Vec<usize> = (0..mesh.node_count()).filter(|&n| !known[n]).collect();
    if free.is_empty() {
        return 0;
    }
    let mut slot = vec![usize::MAX; mesh.node_count()];
    for (i, &n) in free.iter().enumerate() {
        slot[n] = i;
    }
    let mut iterations = 0;
    for comp in 0..3 {
        // L_ff x_f = -L_fk x_k with L = D - A.
        let b: Vec<f64> = free
            .iter()
            .map(|&n| {
                adjacency[n]
                    .iter()
                    .filter(|&&m| known[m as usize])
                    .map(|&m| displacement[m as usize][comp])
                    .sum()
            })
            .collect();
        let apply = |x: &[f64]| -> Vec<f64> {
            free.par_iter()
                .map(|&n| {
                    let mut v = adjacency[n].len() as f64 * x[slot[n]];
                    for &m in &adjacency[n] {
                        if !known[m as usize] {
                            v -= x[slot[m as usize]];
                        }
                    }
                    v
                })
                .collect()
        };
        let mut x: Vec<f64> = free.iter().map(|&n| displacement[n][comp]).collect();
        iterations = iterations.max(conjugate_gradient(&apply, &b, &mut x, 2000, 1e-8));
        for (i, &n) in free.iter().enumerate() {
            displacement[n][comp] = x[i];
        }
    }
    iterations
}

/// The through-thickness ("column") edges of the layered mesh: for a hexahedron the edges from
/// its bottom face (nodes 0-3) to its top face (4-7), for a wedge from 0-2 to 3-5, as the
/// generic model extrudes its layers.
fn column_edges(mesh: &VolumeMesh) -> Vec<Vec<u32>> {
    let mut adj = vec![Vec::new(); mesh.node_count()];
    for el in &mesh.elements {
        let n = el.node_slice();
        let half = n.len() / 2;
        for k in 0..half {
            adj[n[k] as usize].push(n[k + half]);
            adj[n[k + half] as usize].push(n[k]);
        }
    }
    for a in &mut adj {
        a.sort_unstable();
        a.dedup();
    }
    adj
}

/// The columns of a layered mesh: from each skin node down its through-thickness edges to the
/// deepest node (skin node first). A node belongs to one column at most.
pub fn skin_columns(mesh: &VolumeMesh, skin: &[u32]) -> Vec<Vec<u32>> {
    let adj = column_edges(mesh);
    let mut visited = vec![false; mesh.node_count()];
    let mut columns: Vec<Vec<u32>> = Vec::with_capacity(skin.len());
    for &s in skin {
        if std::mem::replace(&mut visited[s as usize], true) {
            continue;
        }
        let mut column = vec![s];
        let mut current = s;
        // Walk down: the unvisited column neighbour (one per node in a layered mesh).
        while let Some(&next) = adj[current as usize]
            .iter()
            .find(|&&m| !visited[m as usize])
        {
            visited[next as usize] = true;
            column.push(next);
            current = next;
        }
        columns.push(column);
    }
    columns
}

/// Columns extension: every node reached from a skin node along the through-thickness edges
/// takes the displacement of its column, blended linearly (by arc length along the column in
/// `positions`) from the skin node's to the column's deepest known node's when the column
/// ends on a known node (bone-attached nodes registered to a CT's bone), else the skin node's
/// alone (the tissue depths of the model are kept). A graph-Laplacian blur cannot do this on
/// thin layers: the generic model's skin layer is 0.3 mm thick under 3 mm wide elements, so a
/// blurred displacement of the nodes below the skin inverts it. Nodes on no column fall back
/// to the harmonic extension.
pub fn column_extension(
    mesh: &VolumeMesh,
    positions: &[Vec3],
    skin: &[u32],
    known: &[bool],
    displacement: &mut [Vec3],
    min_depth_fraction: f64,
) -> ColumnOutcome {
    let n = mesh.node_count();
    let columns = skin_columns(mesh, skin);
    let mut placed = vec![false; n];
    let mut rejected = Vec::new();
    for column in &columns {
        let top = displacement[column[0] as usize];
        let arc: Vec<f64> = std::iter::once(0.0)
            .chain(column.windows(2).scan(0.0, |acc, w| {
                *acc += super::vec::dist(positions[w[0] as usize], positions[w[1] as usize]);
                Some(*acc)
            }))
            .collect();
        let last = *column.last().unwrap_or(&column[0]) as usize;
        let length = arc.last().copied().unwrap_or(0.0);
        let mut bottom =
            (known[last] && column.len() > 1 && length > 0.0).then_some(displacement[last]);
        let mut dropped = false;
        if let Some(b) = bottom {
            // The column's skin-to-bone vector before and after: a bone match that brings the
            // bone within `min_depth_fraction` of the model's tissue depth of the skin, or
            // through it, is not plausible (another bone structure, or a thin-bone gap): drop it.
            let top_node = column[0] as usize;
            let before = sub(positions[top_node], positions[last]);
            let after = sub(add(positions[top_node], top), add(positions[last], b));
            if dot(after, before) < min_depth_fraction * dot(before, before) {
                bottom = None;
                dropped = true;
                rejected.push(last as u32);
            }
        }
        for (&v, &a) in column.iter().zip(&arc) {
            let is_dropped = dropped && v as usize == last;
            if known[v as usize] && !is_dropped {
                placed[v as usize] = true;
                continue;
            }
            displacement[v as usize] = match bottom {
                Some(b) => {
                    let t = a / length;
                    [0, 1, 2].map(|k| top[k] * (1.0 - t) + b[k] * t)
                }
                None => top,
            };
            placed[v as usize] = true;
        }
    }
    let count = placed.iter().filter(|&&p| p).count();
    if count < n {
        let fixed: Vec<bool> = (0..n).map(|v| placed[v] || known[v]).collect();
        harmonic_extension(mesh, &fixed, displacement);
    }
    ColumnOutcome {
        placed: count,
        rejected_bottoms: rejected,
    }
}

/// What the column extension did.
#[derive(Clone, Debug)]
pub struct ColumnOutcome {
    /// Nodes placed along columns (the others by the harmonic extension).
    pub placed: usize,
    /// Known deepest nodes whose displacement was dropped as implausible (they now follow
    /// their column's skin node).
    pub rejected_bottoms: Vec<u32>,
}

fn edge_graph(mesh: &VolumeMesh) -> Vec<Vec<u32>> {
    let mut adj = vec![Vec::new(); mesh.node_count()];
    for el in &mesh.elements {
        let n = el.node_slice();
        let edges: &[(usize, usize)] = match el.kind {
            ElementKind::Tet10 => &[(0, 1), (1, 2), (2, 0), (0, 3), (1, 3), (2, 3)],
            ElementKind::Wedge15 => &[
                (0, 1),
                (1, 2),
                (2, 0),
                (3, 4),
                (4, 5),
                (5, 3),
                (0, 3),
                (1, 4),
                (2, 5),
            ],
            ElementKind::Hex8 | ElementKind::Hex20 | ElementKind::Hex20Reduced => &[
                (0, 1),
                (1, 2),
                (2, 3),
                (3, 0),
                (4, 5),
                (5, 6),
                (6, 7),
                (7, 4),
                (0, 4),
                (1, 5),
                (2, 6),
                (3, 7),
            ],
            ElementKind::Wedge6 => &[
                (0, 1),
                (1, 2),
                (2, 0),
                (3, 4),
                (4, 5),
                (5, 3),
                (0, 3),
                (1, 4),
                (2, 5),
            ],
        };
        for &(a, b) in edges {
            adj[n[a] as usize].push(n[b]);
            adj[n[b] as usize].push(n[a]);
        }
    }
    for a in &mut adj {
        a.sort_unstable();
        a.dedup();
    }
    adj
}

fn conjugate_gradient(
    apply: &dyn Fn(&[f64]) -> Vec<f64>,
    b: &[f64],
    x: &mut [f64],
    max: usize,
    tol: f64,
) -> usize {
    let ax = apply(x);
    let mut r: Vec<f64> = b.iter().zip(&ax).map(|(b, a)| b - a).collect();
    let mut p = r.clone();
    let mut rr: f64 = r.iter().map(|v| v * v).sum();
    let bnorm = b.iter().map(|v| v * v).sum::<f64>().sqrt().max(1e-30);
    for it in 0..max {
        if rr.sqrt() <= tol * bnorm {
            return it;
        }
        let ap = apply(&p);
        let pap: f64 = p.iter().zip(&ap).map(|(a, b)| a * b).sum();
        if pap <= 0.0 {
            return it;
        }
        let alpha = rr / pap;
        for i in 0..x.len() {
            x[i] += alpha * p[i];
            r[i] -= alpha * ap[i];
        }
        let rr_new: f64 = r.iter().map(|v| v * v).sum();
        let beta = rr_new / rr;
        rr = rr_new;
        for i in 0..p.len() {
            p[i] = r[i] + beta * p[i];
        }
    }
    max
}

/// A target surface for tests and benchmarks: `surface` with every vertex moved by `f`.
pub fn deformed(surface: &TriSurface, f: impl Fn(Vec3) -> Vec3) -> TriSurface {
    let mut out = surface.clone();
    for p in &mut out.positions {
        *p = f(*p);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn harmonic_extension_reproduces_a_linear_field() {
        let mesh = VolumeMesh::block([10.0; 3], [5, 5, 5]);
        let known: Vec<bool> = mesh
            .positions
            .iter()
            .map(|p| p.iter().any(|&v| v.abs() < 1e-9 || (v - 10.0).abs() < 1e-9))
            .collect();
        let field = |p: Vec3| [0.1 * p[0] + 0.2 * p[2], -0.3 * p[1], 1.0 + 0.05 * p[0]];
        let mut d: Vec<Vec3> = mesh
            .positions
            .iter()
            .zip(&known)
            .map(|(p, k)| if *k { field(*p) } else { [0.0; 3] })
            .collect();
        harmonic_extension(&mesh, &known, &mut d);
        for (p, v) in mesh.positions.iter().zip(&d) {
            let t = field(*p);
            for a in 0..3 {
                assert!((t[a] - v[a]).abs() < 1e-6, "{p:?}: {v:?} vs {t:?}");
            }
        }
    }

    #[test]
    fn column_extension_blends_between_skin_and_bone() {
        // 2 x 2 x 4 block: skin on top (z = 4), bone at the bottom (z = 0).
        let mesh = VolumeMesh::block([2.0, 2.0, 4.0], [2, 2, 4]);
        let skin: Vec<u32> = (0..mesh.node_count() as u32)
            .filter(|&v| mesh.positions[v as usize][2] > 3.999)
            .collect();
        let bone = |v: usize| mesh.positions[v][2] < 1e-9;
        let mut known = vec![false; mesh.node_count()];
        let mut d = vec![[0.0; 3]; mesh.node_count()];
        for &v in &skin {
            known[v as usize] = true;
            d[v as usize] = [1.0, 0.0, -2.0];
        }
        // Without bone: every column moves with its skin node.
        let mut free = d.clone();
        let outcome = column_extension(&mesh, &mesh.positions, &skin, &known, &mut free, 0.3);
        assert_eq!(outcome.placed, mesh.node_count());
        assert!(outcome.rejected_bottoms.is_empty());
        assert!(free.iter().all(|v| *v == [1.0, 0.0, -2.0]));
        // With the bone known and still: linear in depth.
        for (v, k) in known.iter_mut().enumerate() {
            *k |= bone(v);
        }
        column_extension(&mesh, &mesh.positions, &skin, &known, &mut d, 0.3);
        for (p, v) in mesh.positions.iter().zip(&d) {
            let t = p[2] / 4.0;
            assert!(
                (v[0] - t).abs() < 1e-12 && (v[2] + 2.0 * t).abs() < 1e-12,
                "{p:?} {v:?}"
            );
        }
        // A bone match above the skin is dropped: that column moves with its skin node.
        let (v0, top) = (0usize, skin[0] as usize);
        assert!(bone(v0) && (mesh.positions[top][0] - mesh.positions[v0][0]).abs() < 1e-12);
        d[v0] = [0.0, 0.0, 5.0];
        let outcome = column_extension(&mesh, &mesh.positions, &skin, &known, &mut d, 0.3);
        assert_eq!(outcome.rejected_bottoms, vec![0]);
        assert_eq!(d[v0], [1.0, 0.0, -2.0]);
    }

    #[test]
    fn gaussian_smoothing_keeps_a_constant_field() {
        let pts: Vec<Vec3> = (0..50).map(|i| [i as f64, (i % 7) as f64, 0.0]).collect();
        let vals: Vec<Option<Vec3>> = (0..50)
            .map(|i| (i % 3 != 0).then_some([1.0, -2.0, 0.5]))
            .collect();
        for v in gaussian_smooth(&pts, &vals, 4.0) {
            assert!((v[0] - 1.0).abs() < 1e-9 && (v[1] + 2.0).abs() < 1e-9);
        }
    }
}
