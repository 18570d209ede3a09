//! The model's outline over a CT slice, so that the clinician sees whether a fitted mesh matches
//! the anatomy: the model's skin (the outer boundary faces over its `skin_surface` nodes, as the
//! ROM carries it) cut by the slice's plane, as line segments in the slice's pixel coordinates.
//!
//! The model and the CT share the world frame (a fit registers the model to the CT's skin, which
//! marching cubes extracts in world mm through the NIfTI affine), so each skin vertex goes to
//! voxel coordinates through the inverse affine and the plane is `ijk[normal] = index` there.

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::SystemTime;

use super::slices::{axes, Plane};
use crate::mesh::{FaceModel, ImageVolume, TriSurface};
use crate::register::surface::boundary_surface;
use crate::{Error, Result};

/// Segments `[u0, v0, u1, v1]` in slice pixels: `u` across, `v` up (voxel index; the page draws
/// row `height - 1 - v`).
pub type Segment = [f64; 4];

/// The skin of a model, in world mm.
pub fn model_skin(model: &FaceModel) -> Result<TriSurface> {
    let skin = model.mesh.node_set("skin_surface")?;
    let mut on_skin = vec![false; model.mesh.node_count()];
    for &n in skin {
        on_skin[n as usize] = true;
    }
    let triangles = boundary_surface(&model.mesh, &on_skin);
    if triangles.is_empty() {
        return Err(Error::Invalid(
            "the model has no boundary face over its skin_surface nodes: no outline to draw".into(),
        ));
    }
    Ok(TriSurface {
        positions: model.mesh.positions.clone(),
        triangles,
        ..Default::default()
    })
}

/// The skin cut by the slice `index` of `plane` through `volume`.
pub fn outline(
    skin: &TriSurface,
    volume: &ImageVolume,
    plane: Plane,
    index: usize,
) -> Vec<Segment> {
    let [across, up, normal] = axes(plane);
    let level = index as f64;
    let voxel: Vec<[f64; 3]> = skin
        .positions
        .iter()
        .map(|&p| volume.world_to_voxel(p))
        .collect();
    let mut segments = Vec::new();
    for t in &skin.triangles {
        let corners = t.map(|n| voxel[n as usize]);
        let mut cut = Vec::with_capacity(2);
        for (a, b) in [(0, 1), (1, 2), (2, 0)] {
            let (da, db) = (corners[a][normal] - level, corners[b][normal] - level);
            // Half-open on one side: a vertex exactly on the plane is counted by one edge only.
            if (da < 0.0) != (db < 0.0) {
                let s = da / (da - db);
                let at = |axis: usize| corners[a][axis] + s * (corners[b][axis] - corners[a][axis]);
                cut.push([at(across), at(up)]);
            }
        }
        if let [p, q] = cut[..] {
            segments.push([p[0], p[1], q[0], q[1]]);
        }
    }
    segments
}

/// The skin of the model file last asked for, by its canonical path and modification time.
#[derive(Default)]
pub struct SkinCache {
    last: Mutex<Option<CachedSkin>>,
}

/// The file, its modification time when read, its skin.
type CachedSkin = (PathBuf, Option<SystemTime>, Arc<TriSurface>);

impl SkinCache {
    pub fn get(&self, path: &Path) -> Result<Arc<TriSurface>> {
        let modified = std::fs::metadata(path).and_then(|m| m.modified()).ok();
        let mut last = self.last.lock().unwrap_or_else(|e| e.into_inner());
        if let Some((held, when, skin)) = last.as_ref() {
            if held == path && *when == modified {
                return Ok(Arc::clone(skin));
            }
        }
        let skin = Arc::new(model_skin(&FaceModel::load(path)?)?);
        *last = Some((path.to_path_buf(), modified, Arc::clone(&skin)));
        Ok(skin)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::VoxelData;

    #[test]
    fn a_plane_through_a_tilted_triangle_gives_one_segment_in_pixels() {
        // 2 mm voxels, origin at -10 mm: world x = 2 i - 10.
        let affine = ImageVolume::axis_aligned_affine([2.0; 3], [-10.0; 3]);
        let volume = ImageVolume::new([10, 10, 10], affine, VoxelData::I16(vec![0; 1000])).unwrap();
        let skin = TriSurface {
            positions: vec![[0.0, 0.0, -4.0], [4.0, 0.0, 4.0], [0.0, 4.0, 4.0]],
            triangles: vec![[0, 1, 2]],
            ..Default::default()
        };
        // Axial slice k = 5 is world z = 0: halfway up each edge from the first corner.
        let cut = outline(&skin, &volume, Plane::Axial, 5);
        assert_eq!(cut.len(), 1);
        let mut ends = [[cut[0][0], cut[0][1]], [cut[0][2], cut[0][3]]];
        ends.sort_by(|a, b| a[0].total_cmp(&b[0]));
        // World (0, 2) and (2, 0) -> voxel (5, 6) and (6, 5).
        assert_eq!(ends, [[5.0, 6.0], [6.0, 5.0]]);
        assert!(outline(&skin, &volume, Plane::Axial, 8).is_empty());
    }
}
