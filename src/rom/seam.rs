//! The ROM's skin UVs from a textured scan, with the scan's texture seams kept.
//!
//! A scan's texture atlas is cut into charts (islands of the image, here the two halves of the
//! face meeting down the midline); along a seam the same surface point has one UV in each chart.
//! Each skin vertex takes the UV of its closest scan point, which lies in one chart. A ROM
//! triangle whose corners land in different charts would interpolate between UVs of different
//! islands, i.e. across whatever lies between them in the image (a dark zig-zag on the face).
//! Such a triangle gets all three corner UVs from one chart instead: the chart of its centroid's
//! closest scan point (the side most of the triangle lies on), the corners on the other side
//! continuing that chart's linear map from its scan triangle nearest to them. The corners then
//! span the texture of one piece of skin, as the scan's own triangles do, and the vertex on the
//! other side keeps its own chart's UV in its other triangles: the vertex is split (corner UVs,
//! `CornerUvs`), its displacement is not.

use std::collections::HashMap;

use crate::mesh::vec3::{dist, dot, sub};
use crate::mesh::{vec3, TriSurface, Vec3};
use crate::register::closest::{closest_on_triangle, SurfaceIndex};
use crate::rom::CornerUvs;

/// The skin's texture coordinates, ROM convention (v runs down from the image's top row).
#[derive(Clone, Debug)]
pub struct SkinTexture {
    /// One per vertex: its closest scan point's UV.
    pub uvs: Vec<[f32; 2]>,
    /// Per triangle corner, when some triangle straddles a seam (`None`: every triangle lies in
    /// one chart and the per-vertex UVs are exact).
    pub corner_uvs: Option<CornerUvs>,
    /// Each vertex's distance to the scan, mm.
    pub distances: Vec<f64>,
    pub seams: SeamReport,
}

/// What the seams did, for the report.
#[derive(Clone, Debug, serde::Serialize)]
pub struct SeamReport {
    /// Charts of the scan's texture atlas (edge-connected triangles with shared corner UVs).
    pub charts: usize,
    /// ROM triangles whose corners' closest points lie in different charts.
    pub seam_triangles: usize,
    /// Corner UVs that differ from their vertex's (the render vertices a seam adds).
    pub split_corners: usize,
    /// Largest distance between two corner UVs of one triangle (atlas widths), with one UV per
    /// vertex (what the file had before the corner UVs).
    pub max_span_per_vertex: f64,
    /// The same with the corner UVs.
    pub max_span_per_corner: f64,
}

/// The skin's UVs from the scan. `points` are the skin vertices in the scan's frame,
/// `triangles` the ROM's. `None` when the scan has no texture coordinates.
pub fn skin_texture(
    scan: &TriSurface,
    index: &SurfaceIndex,
    points: &[Vec3],
    triangles: &[[u32; 3]],
) -> Option<SkinTexture> {
    let (chart_of, charts) = scan_charts(scan)?;
    let mut distances = Vec::with_capacity(points.len());
    let mut uvs = Vec::with_capacity(points.len());
    let mut vertex_chart = Vec::with_capacity(points.len());
    for p in points {
        let hit = index.closest(*p);
        distances.push(hit.distance);
        uvs.push(uv_at(scan, hit.triangle, hit.point)?);
        vertex_chart.push(chart_of[hit.triangle as usize]);
    }
    let mut corners = CornerSplitter {
        scan,
        index,
        points,
        chart_of: &chart_of,
        vertex_chart,
        chart_triangles: triangles_by_chart(&chart_of, charts),
        table: uvs.clone(),
        copies: HashMap::new(),
    };
    let mut indices = Vec::with_capacity(triangles.len());
    let mut seam_triangles = 0;
    for &triangle in triangles {
        indices.push(match corners.across_a_seam(triangle) {
            Some(split) => {
                seam_triangles += 1;
                split
            }
            None => triangle,
        });
    }
    let split_corners = corners.table.len() - uvs.len();
    let table = corners.table;
    let seams = SeamReport {
        charts,
        seam_triangles,
        split_corners,
        max_span_per_vertex: max_span(triangles, &uvs),
        max_span_per_corner: max_span(&indices, &table),
    };
    let corner_uvs = (seam_triangles > 0).then_some(CornerUvs { indices, table });
    Some(SkinTexture {
        uvs,
        corner_uvs,
        distances,
        seams,
    })
}

/// The corner UV table under construction: the vertices' own UVs first, then one UV per
/// (vertex, chart) a seam triangle asked for, shared by every triangle that asks again.
struct CornerSplitter<'a> {
    scan: &'a TriSurface,
    index: &'a SurfaceIndex,
    points: &'a [Vec3],
    chart_of: &'a [u32],
    /// The chart of each skin vertex's closest scan point.
    vertex_chart: Vec<u32>,
    chart_triangles: Vec<Vec<u32>>,
    table: Vec<[f32; 2]>,
    copies: HashMap<(u32, u32), u32>,
}

impl CornerSplitter<'_> {
    /// The corner UV indices of a skin triangle whose corners lie in different charts, all in
    /// the chart of its centroid's closest scan point; `None` for a triangle in one chart (its
    /// vertices' own UVs are right).
    fn across_a_seam(&mut self, triangle: [u32; 3]) -> Option<[u32; 3]> {
        let charts = triangle.map(|v| self.vertex_chart[v as usize]);
        if charts.iter().all(|&c| c == charts[0]) {
            return None;
        }
        let centroid = vec3::centroid(&triangle.map(|v| self.points[v as usize]));
        let chart = self.chart_of[self.index.closest(centroid).triangle as usize];
        Some(triangle.map(|v| {
            if self.vertex_chart[v as usize] == chart {
                v
            } else {
                self.uv_in_chart(v, chart)
            }
        }))
    }

    fn uv_in_chart(&mut self, vertex: u32, chart: u32) -> u32 {
        if let Some(&i) = self.copies.get(&(vertex, chart)) {
            return i;
        }
        let p = self.points[vertex as usize];
        let uv = extrapolated_uv(self.scan, &self.chart_triangles[chart as usize], p)
            // A chart always has a triangle with UVs (it was built from them).
            .unwrap_or(self.table[vertex as usize]);
        let i = self.table.len() as u32;
        self.table.push(uv);
        self.copies.insert((vertex, chart), i);
        i
    }
}

/// The first triangle seen on an edge, and the UVs it gives the edge's ends (lower end first).
type EdgeSide = (u32, [[f32; 2]; 2]);

/// The chart of each scan triangle and the number of charts. Two triangles sharing an edge are
/// in one chart when both ends of the edge have the same UVs in both (bit for bit: an OBJ
/// reuses its `vt` line there, or repeats the same text); otherwise the edge is a seam.
pub fn scan_charts(scan: &TriSurface) -> Option<(Vec<u32>, usize)> {
    let mut parent: Vec<u32> = (0..scan.triangles.len() as u32).collect();
    let mut first_side: HashMap<(u32, u32), EdgeSide> = HashMap::new();
    for (t, triangle) in scan.triangles.iter().enumerate() {
        let uvs = corner_uvs(scan, t)?;
        for c in 0..3 {
            let (a, b) = (triangle[c], triangle[(c + 1) % 3]);
            // The edge keyed by its ends in order, the UVs in the same order.
            let (key, ends) = if a < b {
                ((a, b), [uvs[c], uvs[(c + 1) % 3]])
            } else {
                ((b, a), [uvs[(c + 1) % 3], uvs[c]])
            };
            match first_side.get(&key) {
                None => {
                    first_side.insert(key, (t as u32, ends));
                }
                Some(&(other, other_ends)) if same_uvs(other_ends, ends) => {
                    union(&mut parent, other, t as u32);
                }
                Some(_) => {}
            }
        }
    }
    let mut label: HashMap<u32, u32> = HashMap::new();
    let chart_of = (0..parent.len() as u32)
        .map(|t| {
            let root = find(&mut parent, t);
            let next = label.len() as u32;
            *label.entry(root).or_insert(next)
        })
        .collect();
    Some((chart_of, label.len()))
}

fn same_uvs(a: [[f32; 2]; 2], b: [[f32; 2]; 2]) -> bool {
    let bits = |e: [[f32; 2]; 2]| e.map(|uv| uv.map(f32::to_bits));
    bits(a) == bits(b)
}

fn find(parent: &mut [u32], mut t: u32) -> u32 {
    while parent[t as usize] != t {
        // Path halving keeps the trees flat.
        parent[t as usize] = parent[parent[t as usize] as usize];
        t = parent[t as usize];
    }
    t
}

fn union(parent: &mut [u32], a: u32, b: u32) {
    let (ra, rb) = (find(parent, a), find(parent, b));
    if ra != rb {
        parent[ra.max(rb) as usize] = ra.min(rb);
    }
}

fn triangles_by_chart(chart_of: &[u32], charts: usize) -> Vec<Vec<u32>> {
    let mut out = vec![Vec::new(); charts];
    for (t, &c) in chart_of.iter().enumerate() {
        out[c as usize].push(t as u32);
    }
    out
}

/// The UV a chart's texture map gives `p`: the linear map of the chart's scan triangle nearest
/// to `p`, continued past its edges (unclamped barycentric weights of `p`'s projection on its
/// plane). Continuing the map, rather than clamping `p` onto the chart's edge, keeps the
/// texture's scale and direction over the whole ROM triangle; clamping would squeeze the part
/// of the triangle past the seam onto the seam line. Past the seam the texels are the chart's
/// image beyond its island (in a camera-projected atlas, the same skin seen by that camera).
fn extrapolated_uv(scan: &TriSurface, chart: &[u32], p: Vec3) -> Option<[f32; 2]> {
    let corners_of = |t: u32| scan.triangles[t as usize].map(|v| scan.positions[v as usize]);
    let nearest = chart.iter().copied().min_by(|&a, &b| {
        let da = dist(p, closest_on_triangle(p, corners_of(a)));
        let db = dist(p, closest_on_triangle(p, corners_of(b)));
        da.total_cmp(&db)
    })?;
    let corners = corners_of(nearest);
    let uvs = corner_uvs(scan, nearest as usize)?;
    let w = plane_barycentric(p, corners).unwrap_or_else(|| {
        // A degenerate triangle has no plane: its closest point's clamped weights.
        barycentric(closest_on_triangle(p, corners), corners)
    });
    Some(flip_v(mix(w, uvs)))
}

/// The texture coordinate (ROM convention, v down) at a point of a triangle of the scan.
fn uv_at(scan: &TriSurface, triangle: u32, point: Vec3) -> Option<[f32; 2]> {
    let corners = scan.triangles[triangle as usize].map(|v| scan.positions[v as usize]);
    let uvs = corner_uvs(scan, triangle as usize)?;
    Some(flip_v(mix(barycentric(point, corners), uvs)))
}

/// OBJ's v runs up the image; the ROM's, like WebGPU's and glTF's, runs down from the top row.
fn flip_v(uv: [f32; 2]) -> [f32; 2] {
    [uv[0], 1.0 - uv[1]]
}

fn mix(w: [f64; 3], uvs: [[f32; 2]; 3]) -> [f32; 2] {
    [0, 1].map(|k| {
        (w[0] * f64::from(uvs[0][k]) + w[1] * f64::from(uvs[1][k]) + w[2] * f64::from(uvs[2][k]))
            as f32
    })
}

/// A scan triangle's corner UVs (OBJ convention): per corner when the OBJ has seams, else per
/// position.
pub fn corner_uvs(scan: &TriSurface, t: usize) -> Option<[[f32; 2]; 3]> {
    match (&scan.texture, &scan.uvs) {
        (Some(texture), _) if texture.triangles.len() == scan.triangles.len() => {
            Some(texture.triangles[t].map(|c| texture.coords[c as usize]))
        }
        (_, Some(uvs)) => Some(scan.triangles[t].map(|v| uvs[v as usize])),
        _ => None,
    }
}

/// Barycentric weights of `p`'s projection on the plane of `t`, unclamped (negative outside
/// the triangle); `None` for a degenerate triangle.
fn plane_barycentric(p: Vec3, t: [Vec3; 3]) -> Option<[f64; 3]> {
    let (e0, e1, ep) = (sub(t[1], t[0]), sub(t[2], t[0]), sub(p, t[0]));
    let (d00, d01, d11) = (dot(e0, e0), dot(e0, e1), dot(e1, e1));
    let (d20, d21) = (dot(ep, e0), dot(ep, e1));
    let denominator = d00 * d11 - d01 * d01;
    if denominator.abs() <= f64::EPSILON * d00 * d11 || denominator == 0.0 {
        return None;
    }
    let v = (d11 * d20 - d01 * d21) / denominator;
    let w = (d00 * d21 - d01 * d20) / denominator;
    Some([1.0 - v - w, v, w])
}

/// Barycentric weights of `p` (on the triangle or near it), clamped into the triangle; the
/// centroid's for a degenerate triangle.
fn barycentric(p: Vec3, t: [Vec3; 3]) -> [f64; 3] {
    let Some([_, v, w]) = plane_barycentric(p, t) else {
        return [1.0 / 3.0; 3];
    };
    let v = v.clamp(0.0, 1.0);
    let w = w.clamp(0.0, 1.0 - v);
    [1.0 - v - w, v, w]
}

/// The largest distance between two corner UVs of a triangle (atlas widths).
pub fn max_span(triangles: &[[u32; 3]], uvs: &[[f32; 2]]) -> f64 {
    triangles
        .iter()
        .map(|t| triangle_span(t.map(|i| uvs[i as usize])))
        .fold(0.0, f64::max)
}

/// The largest distance between two of three UVs.
pub fn triangle_span(uvs: [[f32; 2]; 3]) -> f64 {
    let d = |a: [f32; 2], b: [f32; 2]| f64::from(a[0] - b[0]).hypot(f64::from(a[1] - b[1]));
    d(uvs[0], uvs[1])
        .max(d(uvs[1], uvs[2]))
        .max(d(uvs[2], uvs[0]))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::Texture;

    /// Two triangles of a 10 mm square, UVs per corner (a seam: corner 0 of the second triangle
    /// takes another UV than the same position in the first, so the diagonal 0-2 is a seam).
    fn square() -> TriSurface {
        TriSurface {
            positions: vec![
                [0.0, 0.0, 0.0],
                [10.0, 0.0, 0.0],
                [10.0, 10.0, 0.0],
                [0.0, 10.0, 0.0],
            ],
            triangles: vec![[0, 1, 2], [0, 2, 3]],
            uvs: None,
            texture: Some(Texture {
                coords: vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [0.5, 0.5]],
                triangles: vec![[0, 1, 2], [4, 2, 3]],
                image: None,
            }),
        }
    }

    fn close(a: [f32; 2], b: [f32; 2]) -> bool {
        (a[0] - b[0]).abs() < 1e-6 && (a[1] - b[1]).abs() < 1e-6
    }

    #[test]
    fn uv_is_the_barycentric_mix_of_the_corner_uvs_with_v_down() {
        let scan = square();
        let uv = uv_at(&scan, 0, [7.5, 2.5, 0.0]).unwrap();
        assert!(close(uv, [0.75, 0.75]), "{uv:?}");
        // In the second triangle corner 0 carries the seam's UV (0.5, 0.5).
        let uv = uv_at(&scan, 1, [0.0, 0.0, 0.0]).unwrap();
        assert!(close(uv, [0.5, 0.5]), "{uv:?}");
    }

    #[test]
    fn a_scan_without_uvs_gives_none() {
        let mut scan = square();
        scan.texture = None;
        assert!(uv_at(&scan, 0, [1.0, 0.5, 0.0]).is_none());
        assert!(scan_charts(&scan).is_none());
    }

    #[test]
    fn the_seam_splits_the_square_into_two_charts() {
        let mut scan = square();
        assert_eq!(scan_charts(&scan).unwrap(), (vec![0, 1], 2));
        // The same UV on both sides of the diagonal: one chart.
        scan.texture.as_mut().unwrap().triangles[1][0] = 0;
        assert_eq!(scan_charts(&scan).unwrap(), (vec![0, 0], 1));
    }

    /// A ROM skin over the square: triangle 0 straddles the seam (two corners below the
    /// diagonal, in chart 0, one above), triangle 1 lies above it (chart 1).
    #[test]
    fn a_triangle_across_the_seam_takes_its_centroids_chart() {
        let scan = square();
        let index = SurfaceIndex::new(&scan).unwrap();
        let points = [
            [9.0, 1.0, 0.0],
            [9.0, 3.0, 0.0],
            [2.0, 8.0, 0.0],
            [1.0, 9.0, 0.0],
        ];
        let triangles = [[0, 1, 2], [2, 1, 3]];
        let texture = skin_texture(&scan, &index, &points, &triangles).unwrap();
        // Chart 0 maps (x, y) to (x / 10, y / 10) (OBJ), (x / 10, 1 - y / 10) in the ROM.
        assert!(close(texture.uvs[0], [0.9, 0.9]), "{:?}", texture.uvs);
        let corners = texture.corner_uvs.as_ref().expect("a seam was crossed");
        assert_eq!(texture.seams.charts, 2);
        // Triangle 1's centroid (4, 6.67) is above the diagonal: chart 1, where vertex 1 is
        // not; triangle 0's centroid (6.67, 4) is below it: chart 0, where vertex 2 is not.
        assert_eq!(texture.seams.seam_triangles, 2);
        assert_eq!(texture.seams.split_corners, 2);
        let [a, b, c] = corners.indices[0];
        assert_eq!([a, b], [0, 1]);
        assert!(c >= 4, "vertex 2 takes chart 0's UV in triangle 0");
        // Chart 0's linear map continued past the diagonal to (2, 8).
        assert!(close(corners.table[c as usize], [0.2, 0.2]));
        assert_eq!(corners.indices[1][0], 2);
        assert_eq!(corners.indices[1][2], 3);
        // Triangle 0's corners span chart 0's texture of its own piece of skin: 0.1 per mm.
        let own = |t: [u32; 3]| triangle_span(t.map(|i| corners.table[i as usize]));
        let ratio_to_size = own(corners.indices[0]) / 0.1 / vec3::dist(points[0], points[2]);
        assert!((ratio_to_size - 1.0).abs() < 1e-5, "{ratio_to_size}");
    }

    #[test]
    fn a_skin_in_one_chart_has_no_corner_uvs() {
        let scan = square();
        let index = SurfaceIndex::new(&scan).unwrap();
        let points = [[9.0, 1.0, 0.0], [9.0, 3.0, 0.0], [6.0, 2.0, 0.0]];
        let texture = skin_texture(&scan, &index, &points, &[[0, 1, 2]]).unwrap();
        assert!(texture.corner_uvs.is_none());
        assert_eq!(texture.seams.seam_triangles, 0);
    }
}
