//! The reference volume: the generic model voxelised into CT-like values (HU) per layer, so
//! that the model can be registered to a patient's CT as an image (Mattes mutual information,
//! `register image`). Voxels inside an element take its layer's value; voxels outside every
//! element are bone if they lie nearer the model's bone-attached surface than its skin (within
//! `bone_depth` mm of it), else air.

use rayon::prelude::*;

use crate::mesh::{ElementKind, TriSurface, Vec3, VolumeMesh};

use super::bspline::Image;
use super::closest::SurfaceIndex;
use super::surface::boundary_surface;

/// Typical CT values of the tissues (HU): air -1000, fat -100, skin and dermis +40, muscle
/// +50, cortical/cancellous bone mix +700.
pub const AIR_HU: f32 = -1000.0;
pub const BONE_HU: f32 = 700.0;

/// The HU value of a layer by its name (skin, dermis, hypodermis/fat, muscle, SMAS...).
pub fn layer_hu(name: &str) -> f32 {
    let n = name.to_ascii_lowercase();
    if n.contains("fat") || n.contains("hypodermis") || n.contains("subcutaneous") {
        -100.0
    } else if n.contains("muscle") || n.contains("smas") {
        50.0
    } else {
        40.0
    }
}

/// Natural coordinates of `p` in the element with nodes `x` (Newton on the isoparametric map),
/// or `None` when outside.
fn locate(kind: ElementKind, x: &[Vec3], p: Vec3) -> Option<Vec3> {
    let mut xi = crate::fem::element::shape::reference_centre(kind);
    for _ in 0..12 {
        let (n, dn) = super::repair::shape_functions(kind, xi);
        let mut f = [0.0; 3];
        let mut j = [[0.0; 3]; 3];
        for a in 0..n.len() {
            for r in 0..3 {
                f[r] += n[a] * x[a][r];
                for c in 0..3 {
                    j[r][c] += x[a][r] * dn[a][c];
                }
            }
        }
        let residual = [p[0] - f[0], p[1] - f[1], p[2] - f[2]];
        let step = solve3(&j, residual)?;
        for a in 0..3 {
            xi[a] += step[a];
        }
        if step.iter().map(|v| v.abs()).fold(0.0, f64::max) < 1e-9 {
            break;
        }
    }
    let eps = 1e-6;
    let inside = crate::fem::element::shape::inside_reference(kind, xi, eps);
    inside.then_some(xi)
}

fn solve3(m: &[[f64; 3]; 3], b: Vec3) -> Option<Vec3> {
    let det = m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
        - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
    if det.abs() < 1e-300 {
        return None;
    }
    let col = |c: usize| -> f64 {
        let mut a = *m;
        for r in 0..3 {
            a[r][c] = b[r];
        }
        a[0][0] * (a[1][1] * a[2][2] - a[1][2] * a[2][1])
            - a[0][1] * (a[1][0] * a[2][2] - a[1][2] * a[2][0])
            + a[0][2] * (a[1][0] * a[2][1] - a[1][1] * a[2][0])
    };
    Some([col(0) / det, col(1) / det, col(2) / det])
}

/// Voxelises the model on `grid` (its dims and affine; its values are ignored).
/// `element_hu[e]` is the value of element e; `skin_nodes` and `bone_nodes` name the outer and
/// inner boundaries; bone fills up to `bone_depth` mm behind the bone-attached surface.
pub fn reference_volume(
    mesh: &VolumeMesh,
    element_hu: &[f32],
    skin_nodes: &[u32],
    bone_nodes: &[u32],
    grid: &Image,
    bone_depth: f64,
) -> crate::Result<Image> {
    if element_hu.len() != mesh.element_count() {
        return Err(crate::Error::Invalid(format!(
            "reference volume: {} element values for {} elements",
            element_hu.len(),
            mesh.element_count()
        )));
    }
    let [nx, ny, nz] = grid.dims;
    let mut owner = vec![f32::NAN; nx * ny * nz];
    // Rasterise each element over its index-space bounding box.
    let hits: Vec<(usize, f32)> = mesh
        .elements
        .par_iter()
        .enumerate()
        .flat_map_iter(|(e, el)| {
            let x: Vec<Vec3> = el
                .node_slice()
                .iter()
                .map(|&n| mesh.positions[n as usize])
                .collect();
            let q: Vec<Vec3> = x.iter().map(|p| grid.ras_to_index(*p)).collect();
            let lo = [0, 1, 2].map(|a| {
                q.iter()
                    .map(|v| v[a])
                    .fold(f64::INFINITY, f64::min)
                    .ceil()
                    .max(0.0) as usize
            });
            let hi = [0, 1, 2].map(|a| {
                (q.iter()
                    .map(|v| v[a])
                    .fold(f64::NEG_INFINITY, f64::max)
                    .floor())
                .min(grid.dims[a] as f64 - 1.0)
                .max(-1.0)
            });
            let mut out = Vec::new();
            if hi.iter().all(|&h| h >= 0.0) {
                let hi = hi.map(|h| h as usize);
                for k in lo[2]..=hi[2] {
                    for j in lo[1]..=hi[1] {
                        for i in lo[0]..=hi[0] {
                            let p = grid.index_to_ras([i as f64, j as f64, k as f64]);
                            if locate(el.kind, &x, p).is_some() {
                                out.push((i + nx * (j + ny * k), element_hu[e]));
                            }
                        }
                    }
                }
            }
            out.into_iter()
        })
        .collect();
    for (v, hu) in hits {
        owner[v] = hu;
    }
    let skin_flag = flags(mesh.node_count(), skin_nodes);
    let bone_flag = flags(mesh.node_count(), bone_nodes);
    let (skin, _) = boundary(mesh, &skin_flag)?;
    let (bone, _) = boundary(mesh, &bone_flag)?;
    let data: Vec<f32> = owner
        .par_iter()
        .enumerate()
        .map(|(v, &hu)| {
            if !hu.is_nan() {
                return hu;
            }
            let p = grid.index_to_ras([
                (v % nx) as f64,
                ((v / nx) % ny) as f64,
                (v / (nx * ny)) as f64,
            ]);
            let db = bone.closest(p).distance;
            if db <= bone_depth && db < skin.closest(p).distance {
                BONE_HU
            } else {
                AIR_HU
            }
        })
        .collect();
    Image::new(grid.dims, grid.affine, data)
}

/// Per node, whether it is one of `nodes` (indices beyond `n` ignored).
pub(super) fn flags(n: usize, nodes: &[u32]) -> Vec<bool> {
    let mut f = vec![false; n];
    for &v in nodes {
        if let Some(s) = f.get_mut(v as usize) {
            *s = true;
        }
    }
    f
}

/// The boundary faces of the mesh on the flagged nodes, indexed, and as triangles.
pub(super) fn boundary(
    mesh: &VolumeMesh,
    on: &[bool],
) -> crate::Result<(SurfaceIndex, Vec<[u32; 3]>)> {
    let triangles = boundary_surface(mesh, on);
    let index = SurfaceIndex::new(&TriSurface {
        positions: mesh.positions.clone(),
        triangles: triangles.clone(),
        ..Default::default()
    })?;
    Ok((index, triangles))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn voxelises_a_two_layer_block() {
        // 20 x 20 x 10 mm block, bottom layer muscle (z < 5), top layer fat; bone below z = 0.
        let mesh = VolumeMesh::block([20.0, 20.0, 10.0], [4, 4, 2]);
        let hu: Vec<f32> = (0..mesh.element_count())
            .map(|e| if e < 16 { 50.0 } else { -100.0 })
            .collect();
        let skin: Vec<u32> = (0..mesh.node_count() as u32)
            .filter(|&n| mesh.positions[n as usize][2] == 10.0)
            .collect();
        let bone: Vec<u32> = (0..mesh.node_count() as u32)
            .filter(|&n| mesh.positions[n as usize][2] == 0.0)
            .collect();
        let grid = Image::new(
            [13, 13, 10],
            [
                [2.0, 0.0, 0.0, -2.0],
                [0.0, 2.0, 0.0, -2.0],
                [0.0, 0.0, 2.0, -5.0],
            ],
            vec![0.0; 13 * 13 * 10],
        )
        .unwrap();
        let v = reference_volume(&mesh, &hu, &skin, &bone, &grid, 6.0).unwrap();
        let at = |x: f64, y: f64, z: f64| {
            let q = grid.ras_to_index([x, y, z]);
            v.value(
                q[0].round() as usize,
                q[1].round() as usize,
                q[2].round() as usize,
            )
        };
        assert_eq!(at(10.0, 10.0, 3.0), 50.0);
        assert_eq!(at(10.0, 10.0, 7.0), -100.0);
        assert_eq!(at(10.0, 10.0, -3.0), BONE_HU);
        assert_eq!(at(10.0, 10.0, 13.0), AIR_HU);
    }
}
