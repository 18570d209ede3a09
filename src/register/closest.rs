//! Closest points on a triangulated surface (and first ray crossings): exact point-to-triangle distances with a bounding
//! volume hierarchy (a binary tree of axis-aligned boxes over the triangles, split at the median
//! of the longest axis), searched nearer child first and pruned by the distance to each box.
//! The cost per query grows with the logarithm of the triangle count and barely with the
//! query's distance from the surface (a uniform grid searched in growing shells costs the cube
//! of that distance, which made far queries, e.g. the lower face below a CT's last slice, take
//! minutes). Used by ICP, the elastic surface registration and the QA distances. Units: mm.

use crate::mesh::{TriSurface, Vec3};

use super::vec::{add, bounds, cross, dot, norm, scale, sub};

/// The closest point of a query on the surface.
#[derive(Clone, Copy, Debug)]
pub struct Hit {
    /// The closest point (mm).
    pub point: Vec3,
    /// Its distance from the query (mm).
    pub distance: f64,
    /// The triangle it lies on.
    pub triangle: u32,
}

/// Triangles per leaf of the hierarchy.
const LEAF_SIZE: usize = 4;

/// One box of the hierarchy.
#[derive(Clone, Copy, Debug)]
struct Node {
    lo: Vec3,
    hi: Vec3,
    /// Leaf: the range `start..start + count` of `order`; inner: `count == 0` and `start` is the
    /// index of the left child (the right one follows the left subtree, at `right`).
    start: u32,
    count: u32,
    right: u32,
}

/// A surface with a bounding volume hierarchy over its triangles.
pub struct SurfaceIndex {
    positions: Vec<Vec3>,
    triangles: Vec<[u32; 3]>,
    normals: Vec<Vec3>,
    nodes: Vec<Node>,
    /// Triangle indices in leaf order.
    order: Vec<u32>,
}

impl SurfaceIndex {
    /// Builds the hierarchy.
    pub fn new(surface: &TriSurface) -> crate::Result<Self> {
        if surface.triangles.is_empty() {
            return Err(crate::Error::Invalid(
                "the patient surface has no triangles; give a closed skin or bone surface".into(),
            ));
        }
        let positions = surface.positions.clone();
        let triangles = surface.triangles.clone();
        for (t, tri) in triangles.iter().enumerate() {
            if tri.iter().any(|&v| v as usize >= positions.len()) {
                return Err(crate::Error::Invalid(format!(
                    "surface triangle {t} refers to a vertex beyond the {} vertices",
                    positions.len()
                )));
            }
        }
        let normals = triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|v| positions[v as usize]);
                let n = cross(sub(b, a), sub(c, a));
                let l = norm(n);
                if l > 0.0 {
                    scale(n, 1.0 / l)
                } else {
                    [0.0; 3]
                }
            })
            .collect();
        let mut index = SurfaceIndex {
            positions,
            triangles,
            normals,
            nodes: Vec::new(),
            order: Vec::new(),
        };
        index.build();
        Ok(index)
    }

    fn build(&mut self) {
        let centroids: Vec<Vec3> = self
            .triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|v| self.positions[v as usize]);
                [0, 1, 2].map(|k| (a[k] + b[k] + c[k]) / 3.0)
            })
            .collect();
        let mut order: Vec<u32> = (0..self.triangles.len() as u32).collect();
        let mut nodes = Vec::with_capacity(2 * self.triangles.len() / LEAF_SIZE + 1);
        self.build_node(&mut order, 0, &centroids, &mut nodes);
        self.nodes = nodes;
        self.order = order;
    }

    /// Builds the subtree over `order[..]` (which starts at `offset` in the whole order);
    /// returns its node index.
    fn build_node(
        &self,
        order: &mut [u32],
        offset: usize,
        centroids: &[Vec3],
        nodes: &mut Vec<Node>,
    ) -> usize {
        let (lo, hi) = bounds(
            &order
                .iter()
                .flat_map(|&t| self.triangles[t as usize].map(|v| self.positions[v as usize]))
                .collect::<Vec<_>>(),
        );
        let me = nodes.len();
        nodes.push(Node {
            lo,
            hi,
            start: offset as u32,
            count: order.len() as u32,
            right: 0,
        });
        if order.len() <= LEAF_SIZE {
            return me;
        }
        let extent = sub(hi, lo);
        let axis = (0..3)
            .max_by(|&a, &b| extent[a].total_cmp(&extent[b]))
            .unwrap_or(0);
        let mid = order.len() / 2;
        order.select_nth_unstable_by(mid, |&a, &b| {
            centroids[a as usize][axis].total_cmp(&centroids[b as usize][axis])
        });
        let (left, right) = order.split_at_mut(mid);
        let l = self.build_node(left, offset, centroids, nodes);
        let r = self.build_node(right, offset + mid, centroids, nodes);
        nodes[me].start = l as u32;
        nodes[me].count = 0;
        nodes[me].right = r as u32;
        me
    }

    /// The unit normal of a triangle (zero for a degenerate one).
    pub fn normal(&self, triangle: u32) -> Vec3 {
        self.normals[triangle as usize]
    }

    pub fn positions(&self) -> &[Vec3] {
        &self.positions
    }

    pub fn triangles(&self) -> &[[u32; 3]] {
        &self.triangles
    }

    /// The closest point on the surface to `p`.
    pub fn closest(&self, p: Vec3) -> Hit {
        let mut best = Hit {
            point: p,
            distance: f64::INFINITY,
            triangle: 0,
        };
        let mut best_sq = f64::INFINITY;
        let mut stack: Vec<(usize, f64)> = Vec::with_capacity(64);
        stack.push((0, box_distance_sq(&self.nodes[0], p)));
        while let Some((n, d)) = stack.pop() {
            if d >= best_sq {
                continue;
            }
            let node = &self.nodes[n];
            if node.count > 0 {
                let range = node.start as usize..(node.start + node.count) as usize;
                for &t in &self.order[range] {
                    let tri = self.triangles[t as usize].map(|v| self.positions[v as usize]);
                    let q = closest_on_triangle(p, tri);
                    let e = sub(p, q);
                    let dq = dot(e, e);
                    if dq < best_sq {
                        best_sq = dq;
                        best = Hit {
                            point: q,
                            distance: dq.sqrt(),
                            triangle: t,
                        };
                    }
                }
                continue;
            }
            let (a, b) = (node.start as usize, node.right as usize);
            let (da, db) = (
                box_distance_sq(&self.nodes[a], p),
                box_distance_sq(&self.nodes[b], p),
            );
            // Push the farther child first so that the nearer one is searched first.
            if da <= db {
                stack.push((b, db));
                stack.push((a, da));
            } else {
                stack.push((a, da));
                stack.push((b, db));
            }
        }
        best
    }

    /// The first crossing of the surface by the ray `origin + t * direction` with `t` in
    /// `t_min..=t_max` (`direction` need not be unit; `t` is in its lengths): the smallest such
    /// `t` and the triangle, or `None`. Boxes are tested by slabs, triangles by Moller-Trumbore.
    pub fn first_hit(
        &self,
        origin: Vec3,
        direction: Vec3,
        t_min: f64,
        t_max: f64,
    ) -> Option<(f64, u32)> {
        let inverse = direction.map(|d| if d == 0.0 { f64::INFINITY } else { 1.0 / d });
        let mut best: Option<(f64, u32)> = None;
        let mut limit = t_max;
        let mut stack: Vec<usize> = Vec::with_capacity(64);
        stack.push(0);
        while let Some(n) = stack.pop() {
            let node = &self.nodes[n];
            if !ray_meets_box(node, origin, inverse, t_min, limit) {
                continue;
            }
            if node.count == 0 {
                stack.push(node.right as usize);
                stack.push(node.start as usize);
                continue;
            }
            let range = node.start as usize..(node.start + node.count) as usize;
            for &t in &self.order[range] {
                let tri = self.triangles[t as usize].map(|v| self.positions[v as usize]);
                if let Some(at) = ray_triangle(origin, direction, tri) {
                    if at >= t_min && at <= limit {
                        limit = at;
                        best = Some((at, t));
                    }
                }
            }
        }
        best
    }
}

/// Whether the ray meets the node's box for some `t` in `t_min..=t_max` (slab test).
fn ray_meets_box(node: &Node, origin: Vec3, inverse: Vec3, t_min: f64, t_max: f64) -> bool {
    let (mut lo, mut hi) = (t_min, t_max);
    for a in 0..3 {
        if inverse[a].is_infinite() {
            // Parallel to this slab: inside it or never (0 * inf would be NaN on its planes,
            // and a ray along a box face, e.g. in the plane of a mesh's vertices, missed).
            if origin[a] < node.lo[a] || origin[a] > node.hi[a] {
                return false;
            }
            continue;
        }
        let t0 = (node.lo[a] - origin[a]) * inverse[a];
        let t1 = (node.hi[a] - origin[a]) * inverse[a];
        let (near, far) = if t0 <= t1 { (t0, t1) } else { (t1, t0) };
        if near > lo {
            lo = near;
        }
        if far < hi {
            hi = far;
        }
        if lo > hi {
            return false;
        }
    }
    true
}

/// The ray parameter where `origin + t * direction` crosses the triangle, either side
/// (Moller and Trumbore 1997), or `None` when it misses or runs parallel.
fn ray_triangle(origin: Vec3, direction: Vec3, t: [Vec3; 3]) -> Option<f64> {
    let [a, b, c] = t;
    let e1 = sub(b, a);
    let e2 = sub(c, a);
    let p = cross(direction, e2);
    let det = dot(e1, p);
    if det.abs() < 1e-14 * (norm(e1) * norm(e2) * norm(direction)).max(1e-300) {
        return None;
    }
    let inv = 1.0 / det;
    let s = sub(origin, a);
    let u = dot(s, p) * inv;
    // A hair of tolerance on the barycentric bounds: a ray through a shared edge or vertex
    // would otherwise miss both triangles by rounding.
    const EDGE: f64 = 1e-9;
    if !(-EDGE..=1.0 + EDGE).contains(&u) {
        return None;
    }
    let q = cross(s, e1);
    let v = dot(direction, q) * inv;
    if v < -EDGE || u + v > 1.0 + EDGE {
        return None;
    }
    Some(dot(e2, q) * inv)
}

/// Squared distance from `p` to a node's box (0 inside).
fn box_distance_sq(node: &Node, p: Vec3) -> f64 {
    (0..3)
        .map(|a| {
            let d = (node.lo[a] - p[a]).max(p[a] - node.hi[a]).max(0.0);
            d * d
        })
        .sum()
}

/// The closest point to `p` on the triangle `t` (Ericson, Real-Time Collision Detection, 5.1.5).
pub fn closest_on_triangle(p: Vec3, t: [Vec3; 3]) -> Vec3 {
    let [a, b, c] = t;
    let ab = sub(b, a);
    let ac = sub(c, a);
    let ap = sub(p, a);
    let d1 = dot(ab, ap);
    let d2 = dot(ac, ap);
    if d1 <= 0.0 && d2 <= 0.0 {
        return a;
    }
    let bp = sub(p, b);
    let d3 = dot(ab, bp);
    let d4 = dot(ac, bp);
    if d3 >= 0.0 && d4 <= d3 {
        return b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let v = d1 / (d1 - d3);
        return add(a, scale(ab, v));
    }
    let cp = sub(p, c);
    let d5 = dot(ab, cp);
    let d6 = dot(ac, cp);
    if d6 >= 0.0 && d5 <= d6 {
        return c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let w = d2 / (d2 - d6);
        return add(a, scale(ac, w));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return add(b, scale(sub(c, b), w));
    }
    let denom = 1.0 / (va + vb + vc);
    let v = vb * denom;
    let w = vc * denom;
    add(a, add(scale(ab, v), scale(ac, w)))
}

/// Area-weighted vertex normals of a surface (unit; zero where undefined).
pub fn vertex_normals(positions: &[Vec3], triangles: &[[u32; 3]]) -> Vec<Vec3> {
    let mut n = vec![[0.0; 3]; positions.len()];
    for t in triangles {
        let [a, b, c] = t.map(|v| positions[v as usize]);
        let f = cross(sub(b, a), sub(c, a));
        for &v in t {
            n[v as usize] = add(n[v as usize], f);
        }
    }
    for v in &mut n {
        let l = norm(*v);
        if l > 0.0 {
            *v = scale(*v, 1.0 / l);
        }
    }
    n
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::register::vec::dist;

    fn brute(surface: &TriSurface, p: Vec3) -> f64 {
        surface
            .triangles
            .iter()
            .map(|t| {
                norm(sub(
                    p,
                    closest_on_triangle(p, t.map(|v| surface.positions[v as usize])),
                ))
            })
            .fold(f64::INFINITY, f64::min)
    }

    #[test]
    fn grid_search_matches_brute_force() {
        let surface = super::super::test_support::sphere(20.0, 24);
        let index = SurfaceIndex::new(&surface).unwrap();
        let mut rng = super::super::vec::Rng::new(3);
        for _ in 0..300 {
            let p = [0, 1, 2].map(|_| rng.uniform(-45.0, 45.0));
            let hit = index.closest(p);
            assert!((hit.distance - brute(&surface, p)).abs() < 1e-9);
        }
    }

    #[test]
    fn first_hit_finds_the_nearer_wall_of_a_sphere() {
        let surface = super::super::test_support::sphere(20.0, 24);
        let index = SurfaceIndex::new(&surface).unwrap();
        let mut rng = super::super::vec::Rng::new(5);
        for _ in 0..100 {
            // From outside, aimed through the centre: enters near t = 40 - 20, leaves near 60.
            let d = [0, 1, 2].map(|_| rng.uniform(-1.0, 1.0));
            let l = norm(d);
            let dir = scale(d, -1.0 / l);
            let origin = scale(d, 40.0 / l);
            let (t, _) = index.first_hit(origin, dir, 0.0, 100.0).unwrap();
            assert!((t - 20.0).abs() < 0.25, "{t}");
            // Starting past the first wall finds the far one; a short ray finds none.
            let (far, _) = index.first_hit(origin, dir, 25.0, 100.0).unwrap();
            assert!((far - 60.0).abs() < 0.25, "{far}");
            assert!(index.first_hit(origin, dir, 0.0, 15.0).is_none());
        }
    }

    #[test]
    fn triangle_regions() {
        let t = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
        let q = closest_on_triangle([0.2, 0.2, 5.0], t);
        assert!(dist(q, [0.2, 0.2, 0.0]) < 1e-12);
        assert_eq!(closest_on_triangle([-1.0, -1.0, 0.0], t), [0.0, 0.0, 0.0]);
        let q = closest_on_triangle([1.0, 1.0, 0.0], t);
        assert!((q[0] - 0.5).abs() < 1e-12 && (q[1] - 0.5).abs() < 1e-12);
    }
}
