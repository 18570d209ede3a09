//! Resampling the canonical face to a structured quad grid.
//!
//! The face is parametrised by its texture coordinates: MediaPipe's UV map is one-to-one (every
//! triangle has the same orientation in UV), so a grid in UV maps to a grid on the surface without
//! folds. A grid uniform in UV would be stretched at the sides of the face (the UV map is close to
//! a frontal projection), so the grid lines are placed at equal 3D arc length instead: the mean
//! surface stretch `|dP/du|` (and `|dP/dv|`) over the face is integrated along each axis and the
//! grid lines are spaced evenly in that integral.
//!
//! Every grid point is found in its UV triangle and placed by barycentric interpolation, so the
//! skin nodes lie exactly on the MediaPipe surface. A cell is kept when its corners and a 5×5 set
//! of points inside it lie on the face and outside the eye, mouth and nostril openings (the
//! eyelid margins and the inner lip contour of the MediaPipe annotations, and a nostril rim drawn
//! on the canonical face's closed nasal base), so the eyes and the nostrils are holes and the
//! lips are separated by a slit of removed cells that can open. Only the largest edge-connected set of
//! cells is kept.
//!
//! The grid is built for the subject's right half (x < 0) and mirrored, so the model is exactly
//! symmetric; the midline column is snapped to x = 0.

use crate::mesh::{TriSurface, Vec3};
use crate::{Error, Result};

/// Eyelid margin of the subject's right eye (MediaPipe `rightEyeUpper0` then `rightEyeLower0`
/// reversed), a closed polygon in UV.
pub const RIGHT_EYE_OPENING: [u32; 16] = [
    33, 246, 161, 160, 159, 158, 157, 173, 133, 155, 154, 153, 145, 144, 163, 7,
];

/// The rim of the subject's right nostril, a closed polygon in UV. The canonical face has no
/// nostril (its nasal base is closed), so the rim is drawn through its vertices around vertex 79,
/// where the nostril's vault would be: the tip lobule's underside (239, 238), the columella's
/// side (20), the sill (60), the alar base (75) and the alar rim (166); about 12 mm long and 8 mm
/// wide at the canonical face's scale, an adult nostril's size. Open, so that a patient's
/// nostrils are not under the model's skin (the CT's skin inside them lay up to 5.5 mm from a
/// closed nasal base) and the alar base can move apart from the columella.
pub const RIGHT_NOSTRIL_OPENING: [u32; 6] = [239, 238, 20, 60, 75, 166];

/// The inner lip contour (`lipsUpperInner` then `lipsLowerInner` reversed).
pub const MOUTH_OPENING: [u32; 20] = [
    78, 191, 80, 81, 82, 13, 312, 311, 310, 415, 308, 324, 318, 402, 317, 14, 87, 178, 88, 95,
];

/// Fineness of the arc-length lattice used to place the grid lines.
const LATTICE: usize = 240;

/// Smallest scaled Jacobian of a kept skin quad (see `quad_is_shapely`).
pub const MIN_QUAD_SCALED_JACOBIAN: f64 = 0.3;

/// Sub-samples per cell side used to test a cell against the openings and the silhouette.
const CELL_SAMPLES: usize = 5;

/// A point located on the surface: the triangle and barycentric weights.
#[derive(Clone, Copy, Debug)]
pub struct SurfacePoint {
    pub triangle: u32,
    pub weights: [f64; 3],
}

/// Point location in the UV map with a uniform bin grid, and interpolation of positions and
/// (area-weighted vertex) normals.
pub struct SurfaceSampler<'a> {
    surface: &'a TriSurface,
    uvs: Vec<[f64; 2]>,
    normals: Vec<Vec3>,
    bins: Vec<Vec<u32>>,
    bin_count: usize,
    uv_min: [f64; 2],
    uv_size: [f64; 2],
}

impl<'a> SurfaceSampler<'a> {
    pub fn new(surface: &'a TriSurface) -> Result<Self> {
        let uvs: Vec<[f64; 2]> = surface
            .uvs
            .as_ref()
            .ok_or_else(|| {
                Error::Invalid(
                    "the face surface has no texture coordinates; the grid is built in UV".into(),
                )
            })?
            .iter()
            .map(|t| [t[0] as f64, t[1] as f64])
            .collect();
        let mut uv_min = [f64::INFINITY; 2];
        let mut uv_max = [f64::NEG_INFINITY; 2];
        for t in &uvs {
            for k in 0..2 {
                uv_min[k] = uv_min[k].min(t[k]);
                uv_max[k] = uv_max[k].max(t[k]);
            }
        }
        let uv_size = [uv_max[0] - uv_min[0], uv_max[1] - uv_min[1]];
        let bin_count = 48;
        let mut bins = vec![Vec::new(); bin_count * bin_count];
        for (index, tri) in surface.triangles.iter().enumerate() {
            let corners = tri.map(|v| uvs[v as usize]);
            let lo = [0, 1].map(|k| corners.iter().map(|c| c[k]).fold(f64::INFINITY, f64::min));
            let hi = [0, 1].map(|k| {
                corners
                    .iter()
                    .map(|c| c[k])
                    .fold(f64::NEG_INFINITY, f64::max)
            });
            let (b0, b1) = (
                bin_of(lo, uv_min, uv_size, bin_count),
                bin_of(hi, uv_min, uv_size, bin_count),
            );
            for by in b0[1]..=b1[1] {
                for bx in b0[0]..=b1[0] {
                    bins[by * bin_count + bx].push(index as u32);
                }
            }
        }
        Ok(SurfaceSampler {
            surface,
            uvs,
            normals: vertex_normals(surface),
            bins,
            bin_count,
            uv_min,
            uv_size,
        })
    }

    /// The UV of vertex `v`.
    pub fn uv(&self, v: u32) -> [f64; 2] {
        self.uvs[v as usize]
    }

    /// The surface point at `uv`, if `uv` lies on the face.
    pub fn locate(&self, uv: [f64; 2]) -> Option<SurfacePoint> {
        let inside_box =
            (0..2).all(|k| uv[k] >= self.uv_min[k] && uv[k] <= self.uv_min[k] + self.uv_size[k]);
        if !inside_box {
            return None;
        }
        let bin = bin_of(uv, self.uv_min, self.uv_size, self.bin_count);
        let tolerance = 1e-12;
        for &t in &self.bins[bin[1] * self.bin_count + bin[0]] {
            let tri = self.surface.triangles[t as usize];
            let w = barycentric(uv, tri.map(|v| self.uvs[v as usize]));
            if w.iter().all(|&x| x >= -tolerance) {
                return Some(SurfacePoint {
                    triangle: t,
                    weights: w,
                });
            }
        }
        None
    }

    pub fn position(&self, p: SurfacePoint) -> Vec3 {
        self.interpolate(p, &self.surface.positions)
    }

    /// The interpolated unit normal (outward: +z on the front of the face).
    pub fn normal(&self, p: SurfacePoint) -> Vec3 {
        normalize(self.interpolate(p, &self.normals))
    }

    fn interpolate(&self, p: SurfacePoint, values: &[Vec3]) -> Vec3 {
        let tri = self.surface.triangles[p.triangle as usize];
        let mut out = [0.0; 3];
        for (v, w) in tri.iter().zip(p.weights) {
            for k in 0..3 {
                out[k] += w * values[*v as usize][k];
            }
        }
        out
    }
}

/// The structured skin grid: node columns `i` (0 at the subject's right ear, `columns - 1` at the
/// left) and rows `j` (0 at the chin, `rows - 1` at the top of the forehead).
#[derive(Clone, Debug)]
pub struct FaceGrid {
    pub columns: usize,
    pub rows: usize,
    /// The column of the midline (x = 0).
    pub midline: usize,
    /// Skin node positions (mm), on the MediaPipe surface.
    pub positions: Vec<Vec3>,
    /// Unit outward normals of the surface at the nodes (not yet smoothed).
    pub normals: Vec<Vec3>,
    /// Grid coordinates `(i, j)` of each node.
    pub node_ij: Vec<(usize, usize)>,
    /// Quad cells as node indices, counter-clockwise seen from outside the face.
    pub cells: Vec<[u32; 4]>,
    /// Grid coordinates of each cell's first corner.
    pub cell_ij: Vec<(usize, usize)>,
    /// Target spacing (mm).
    pub spacing: f64,
}

impl FaceGrid {
    /// Neighbours of each node along cell edges (sorted, no duplicates).
    pub fn node_neighbours(&self) -> Vec<Vec<u32>> {
        let mut neighbours = vec![Vec::new(); self.positions.len()];
        for cell in &self.cells {
            for k in 0..4 {
                let (a, b) = (cell[k], cell[(k + 1) % 4]);
                neighbours[a as usize].push(b);
                neighbours[b as usize].push(a);
            }
        }
        for list in &mut neighbours {
            list.sort_unstable();
            list.dedup();
        }
        neighbours
    }

    /// Whether node `n` lies on the midline.
    pub fn on_midline(&self, n: u32) -> bool {
        self.node_ij[n as usize].0 == self.midline
    }
}

/// Builds the grid with a target spacing `spacing` (mm) between grid lines.
pub fn build_grid(surface: &TriSurface, spacing: f64) -> Result<FaceGrid> {
    if !(spacing.is_finite() && spacing > 0.1) {
        return Err(Error::Invalid(format!(
            "grid spacing {spacing} mm: must be above 0.1 mm"
        )));
    }
    let sampler = SurfaceSampler::new(surface)?;
    let eye: Vec<[f64; 2]> = RIGHT_EYE_OPENING.iter().map(|&v| sampler.uv(v)).collect();
    let mouth: Vec<[f64; 2]> = MOUTH_OPENING.iter().map(|&v| sampler.uv(v)).collect();
    let nostril: Vec<[f64; 2]> = RIGHT_NOSTRIL_OPENING
        .iter()
        .map(|&v| sampler.uv(v))
        .collect();
    let (u_lines, v_lines) = grid_lines(&sampler, spacing)?;
    let half_columns = u_lines.len() - 1; // columns 0..=half_columns, midline at half_columns
    let columns = 2 * half_columns + 1;
    let rows = v_lines.len();

    // Sample the right half (and the midline) and mirror.
    let mut samples: Vec<Option<(Vec3, Vec3)>> = vec![None; columns * rows];
    for j in 0..rows {
        for i in 0..=half_columns {
            let hit = sampler.locate([u_lines[i], v_lines[j]]);
            if let Some(hit) = hit {
                let mut p = sampler.position(hit);
                let mut n = sampler.normal(hit);
                if i == half_columns {
                    p[0] = 0.0;
                    n[0] = 0.0;
                    n = normalize(n);
                }
                samples[j * columns + i] = Some((p, n));
                let mirror = columns - 1 - i;
                samples[j * columns + mirror] = Some(([-p[0], p[1], p[2]], [-n[0], n[1], n[2]]));
            }
        }
    }

    let mut keep = vec![false; (columns - 1) * (rows - 1)];
    for j in 0..rows - 1 {
        for i in 0..half_columns {
            let corners_on_face = [(i, j), (i + 1, j), (i + 1, j + 1), (i, j + 1)]
                .iter()
                .all(|&(a, b)| samples[b * columns + a].is_some());
            let ok = corners_on_face
                && cell_is_clear(
                    &sampler,
                    [u_lines[i], u_lines[i + 1]],
                    [v_lines[j], v_lines[j + 1]],
                    &[&eye, &mouth, &nostril],
                );
            let ok = ok && quad_is_shapely(&samples, columns, i, j);
            keep[j * (columns - 1) + i] = ok;
            keep[j * (columns - 1) + (columns - 2 - i)] = ok;
        }
    }
    keep_largest_component(&mut keep, columns - 1, rows - 1);
    Ok(assemble(
        &samples,
        &keep,
        columns,
        rows,
        half_columns,
        spacing,
    ))
}

/// Cells whose skin quad is badly skewed or folded (at the tips of the openings, where the grid
/// lines meet the slit at a grazing angle) are dropped: no depth can make their hexahedra good.
/// The test is the scaled Jacobian of the quad at each corner, about the mean corner normal.
fn quad_is_shapely(samples: &[Option<(Vec3, Vec3)>], columns: usize, i: usize, j: usize) -> bool {
    let corner = |a: usize, b: usize| samples[b * columns + a].expect("corners are on the face");
    let c = [
        corner(i, j),
        corner(i + 1, j),
        corner(i + 1, j + 1),
        corner(i, j + 1),
    ];
    let normal = normalize(c.iter().fold([0.0; 3], |acc, (_, n)| add(acc, *n)));
    (0..4).all(|k| {
        let p = c[k].0;
        let (e1, e2) = (sub(c[(k + 1) % 4].0, p), sub(c[(k + 3) % 4].0, p));
        let lengths = norm(e1) * norm(e2);
        lengths > 0.0 && dot(cross(e1, e2), normal) / lengths >= MIN_QUAD_SCALED_JACOBIAN
    })
}

fn assemble(
    samples: &[Option<(Vec3, Vec3)>],
    keep: &[bool],
    columns: usize,
    rows: usize,
    midline: usize,
    spacing: f64,
) -> FaceGrid {
    let cell_columns = columns - 1;
    let mut used = vec![false; columns * rows];
    for j in 0..rows - 1 {
        for i in 0..cell_columns {
            if keep[j * cell_columns + i] {
                for (a, b) in [(i, j), (i + 1, j), (i + 1, j + 1), (i, j + 1)] {
                    used[b * columns + a] = true;
                }
            }
        }
    }
    let mut index = vec![u32::MAX; columns * rows];
    let mut grid = FaceGrid {
        columns,
        rows,
        midline,
        positions: Vec::new(),
        normals: Vec::new(),
        node_ij: Vec::new(),
        cells: Vec::new(),
        cell_ij: Vec::new(),
        spacing,
    };
    for j in 0..rows {
        for i in 0..columns {
            if used[j * columns + i] {
                let (p, n) = samples[j * columns + i].expect("used nodes are sampled");
                index[j * columns + i] = grid.positions.len() as u32;
                grid.positions.push(p);
                grid.normals.push(n);
                grid.node_ij.push((i, j));
            }
        }
    }
    for j in 0..rows - 1 {
        for i in 0..cell_columns {
            if keep[j * cell_columns + i] {
                grid.cells.push(
                    [(i, j), (i + 1, j), (i + 1, j + 1), (i, j + 1)]
                        .map(|(a, b)| index[b * columns + a]),
                );
                grid.cell_ij.push((i, j));
            }
        }
    }
    grid
}

/// Grid lines in u for the right half (ending at u = 0.5, the midline) and in v (from the chin
/// up), spaced at equal 3D arc length of about `spacing` mm.
fn grid_lines(sampler: &SurfaceSampler, spacing: f64) -> Result<(Vec<f64>, Vec<f64>)> {
    let half_width = (0.5 - sampler.uv_min[0]).max(sampler.uv_min[0] + sampler.uv_size[0] - 0.5);
    let u_range = [0.5 - half_width, 0.5 + half_width];
    let v_range = [sampler.uv_min[1], sampler.uv_min[1] + sampler.uv_size[1]];
    let n = LATTICE;
    let at = |a: usize, b: usize| -> Option<Vec3> {
        let u = u_range[0] + (u_range[1] - u_range[0]) * a as f64 / n as f64;
        let v = v_range[0] + (v_range[1] - v_range[0]) * b as f64 / n as f64;
        sampler.locate([u, v]).map(|p| sampler.position(p))
    };
    let lattice: Vec<Option<Vec3>> = (0..=n)
        .flat_map(|b| (0..=n).map(move |a| (a, b)))
        .map(|(a, b)| at(a, b))
        .collect();
    let point = |a: usize, b: usize| lattice[b * (n + 1) + a];
    // Mean stretch per lattice interval along u (over rows) and along v (over columns).
    let mut stretch_u = vec![0.0; n];
    let mut stretch_v = vec![0.0; n];
    for k in 0..n {
        stretch_u[k] = mean_step((0..=n).filter_map(|b| Some((point(k, b)?, point(k + 1, b)?))));
        stretch_v[k] = mean_step((0..=n).filter_map(|a| Some((point(a, k)?, point(a, k + 1)?))));
    }
    for k in 0..n / 2 {
        let mean = 0.5 * (stretch_u[k] + stretch_u[n - 1 - k]);
        stretch_u[k] = mean;
        stretch_u[n - 1 - k] = mean;
    }
    let half_length: f64 = stretch_u[..n / 2].iter().sum();
    let height: f64 = stretch_v.iter().sum();
    if half_length <= 0.0 || height <= 0.0 {
        return Err(Error::Invalid(
            "the face surface has no area in UV; is this the MediaPipe canonical face?".into(),
        ));
    }
    let half_cells = ((half_length / spacing).round() as usize).max(2);
    let row_cells = ((height / spacing).round() as usize).max(2);
    let u_lines = invert_cumulative(&stretch_u[..n / 2], half_cells)
        .into_iter()
        .map(|s| u_range[0] + (u_range[1] - u_range[0]) * s / n as f64)
        .collect();
    // Rows from the chin (largest v) upwards.
    let v_lines = invert_cumulative(&stretch_v, row_cells)
        .into_iter()
        .rev()
        .map(|s| v_range[0] + (v_range[1] - v_range[0]) * s / n as f64)
        .collect();
    Ok((u_lines, v_lines))
}

fn mean_step(pairs: impl Iterator<Item = (Vec3, Vec3)>) -> f64 {
    let (mut sum, mut count) = (0.0, 0usize);
    for (a, b) in pairs {
        sum += distance(a, b);
        count += 1;
    }
    if count == 0 {
        0.0
    } else {
        sum / count as f64
    }
}

/// Positions (in lattice units) where the cumulative sum of `steps` reaches `k / cells` of its
/// total, k = 0..=cells.
fn invert_cumulative(steps: &[f64], cells: usize) -> Vec<f64> {
    let total: f64 = steps.iter().sum();
    let mut out = Vec::with_capacity(cells + 1);
    let (mut k, mut acc) = (0usize, 0.0);
    for target in (0..=cells).map(|c| total * c as f64 / cells as f64) {
        while k < steps.len() - 1 && acc + steps[k] < target {
            acc += steps[k];
            k += 1;
        }
        let frac = if steps[k] > 0.0 {
            ((target - acc) / steps[k]).clamp(0.0, 1.0)
        } else {
            0.0
        };
        out.push(k as f64 + frac);
    }
    *out.last_mut().expect("cells >= 1") = steps.len() as f64;
    out
}

/// A cell is clear when its sample points all lie on the face and outside every opening, and no
/// opening vertex lies inside it.
fn cell_is_clear(
    sampler: &SurfaceSampler,
    u: [f64; 2],
    v: [f64; 2],
    openings: &[&Vec<[f64; 2]>],
) -> bool {
    let m = CELL_SAMPLES - 1;
    for a in 0..=m {
        for b in 0..=m {
            let p = [
                u[0] + (u[1] - u[0]) * a as f64 / m as f64,
                v[0] + (v[1] - v[0]) * b as f64 / m as f64,
            ];
            if sampler.locate(p).is_none() || openings.iter().any(|o| point_in_polygon(p, o)) {
                return false;
            }
        }
    }
    let (lo_v, hi_v) = (v[0].min(v[1]), v[0].max(v[1]));
    !openings.iter().any(|o| {
        o.iter()
            .any(|q| q[0] > u[0] && q[0] < u[1] && q[1] > lo_v && q[1] < hi_v)
    })
}

fn keep_largest_component(keep: &mut [bool], width: usize, height: usize) {
    let mut label = vec![usize::MAX; keep.len()];
    let mut sizes = Vec::new();
    for start in 0..keep.len() {
        if !keep[start] || label[start] != usize::MAX {
            continue;
        }
        let id = sizes.len();
        let mut stack = vec![start];
        label[start] = id;
        let mut size = 0;
        while let Some(c) = stack.pop() {
            size += 1;
            let (i, j) = (c % width, c / width);
            let mut visit = |n: usize| {
                if keep[n] && label[n] == usize::MAX {
                    label[n] = id;
                    stack.push(n);
                }
            };
            if i > 0 {
                visit(c - 1);
            }
            if i + 1 < width {
                visit(c + 1);
            }
            if j > 0 {
                visit(c - width);
            }
            if j + 1 < height {
                visit(c + width);
            }
        }
        sizes.push(size);
    }
    let largest = (0..sizes.len()).max_by_key(|&k| (sizes[k], usize::MAX - k));
    for (k, flag) in keep.iter_mut().enumerate() {
        *flag = *flag && Some(label[k]) == largest;
    }
}

fn bin_of(uv: [f64; 2], min: [f64; 2], size: [f64; 2], count: usize) -> [usize; 2] {
    [0, 1].map(|k| (((uv[k] - min[k]) / size[k] * count as f64) as usize).min(count - 1))
}

fn barycentric(p: [f64; 2], t: [[f64; 2]; 3]) -> [f64; 3] {
    let d = (t[1][1] - t[2][1]) * (t[0][0] - t[2][0]) + (t[2][0] - t[1][0]) * (t[0][1] - t[2][1]);
    if d == 0.0 {
        return [-1.0; 3];
    }
    let a = ((t[1][1] - t[2][1]) * (p[0] - t[2][0]) + (t[2][0] - t[1][0]) * (p[1] - t[2][1])) / d;
    let b = ((t[2][1] - t[0][1]) * (p[0] - t[2][0]) + (t[0][0] - t[2][0]) * (p[1] - t[2][1])) / d;
    [a, b, 1.0 - a - b]
}

/// Even-odd test of a point against a closed polygon.
pub fn point_in_polygon(p: [f64; 2], polygon: &[[f64; 2]]) -> bool {
    let mut inside = false;
    let mut j = polygon.len() - 1;
    for i in 0..polygon.len() {
        let (a, b) = (polygon[i], polygon[j]);
        if (a[1] > p[1]) != (b[1] > p[1])
            && p[0] < (b[0] - a[0]) * (p[1] - a[1]) / (b[1] - a[1]) + a[0]
        {
            inside = !inside;
        }
        j = i;
    }
    inside
}

/// Area-weighted vertex normals of a surface (triangles counter-clockwise from outside).
pub fn vertex_normals(surface: &TriSurface) -> Vec<Vec3> {
    let mut normals = vec![[0.0; 3]; surface.positions.len()];
    for tri in &surface.triangles {
        let [a, b, c] = tri.map(|v| surface.positions[v as usize]);
        let n = cross(sub(b, a), sub(c, a));
        for v in tri {
            for k in 0..3 {
                normals[*v as usize][k] += n[k];
            }
        }
    }
    normals.into_iter().map(normalize).collect()
}

pub(crate) fn sub(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

pub(crate) fn add(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

pub(crate) fn scale(a: Vec3, s: f64) -> Vec3 {
    [a[0] * s, a[1] * s, a[2] * s]
}

pub(crate) fn dot(a: Vec3, b: Vec3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

pub(crate) fn cross(a: Vec3, b: Vec3) -> Vec3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

pub(crate) fn norm(a: Vec3) -> f64 {
    dot(a, a).sqrt()
}

pub(crate) fn distance(a: Vec3, b: Vec3) -> f64 {
    norm(sub(a, b))
}

pub(crate) fn normalize(a: Vec3) -> Vec3 {
    let n = norm(a);
    if n > 0.0 {
        scale(a, 1.0 / n)
    } else {
        a
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cumulative_inversion_spaces_evenly() {
        let steps = [1.0, 3.0, 1.0, 3.0];
        let lines = invert_cumulative(&steps, 4);
        assert_eq!(lines.len(), 5);
        // Measured 0: bound 10 ulp of 4.
        assert!((lines[0] - 0.0).abs() < 1e-14);
        assert!((lines[1] - (1.0 + 1.0 / 3.0)).abs() < 1e-14);
        assert!((lines[2] - 2.0).abs() < 1e-14);
        assert!((lines[4] - 4.0).abs() < 1e-14);
    }

    #[test]
    fn polygon_test() {
        let square = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]];
        assert!(point_in_polygon([0.5, 0.5], &square));
        assert!(!point_in_polygon([1.5, 0.5], &square));
    }
}
