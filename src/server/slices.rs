//! CT slices for the planning page: one plane of a NIfTI volume through a window/level as 8-bit
//! grey values, so that the page draws it on a canvas without decoding NIfTI itself. The last
//! volume read is kept in memory (a head CT is read once, then every slice is a copy of a plane).
//!
//! Planes by voxel axis: `axial` is the plane of constant k (i across, j up), `coronal` constant j
//! (i across, k up), `sagittal` constant i (j across, k up); for the usual RAS/LPS-aligned CT these
//! are the anatomical planes. Rows go top to bottom, so "up" (larger j or k) is drawn at the top.

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use serde::{Deserialize, Serialize};

use crate::imaging::read_volume;
use crate::mesh::ImageVolume;
use crate::{Error, Result};

/// Which plane.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Plane {
    Axial,
    Coronal,
    Sagittal,
}

/// A slice request: the plane, the index along its normal axis, the window (width and centre, in
/// the image's units: HU for CT).
#[derive(Clone, Copy, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SliceQuery {
    pub plane: Plane,
    pub index: usize,
    #[serde(default = "default_window")]
    pub window: f64,
    #[serde(default = "default_level")]
    pub level: f64,
}

/// A soft-tissue window for CT (HU).
fn default_window() -> f64 {
    400.0
}

fn default_level() -> f64 {
    40.0
}

/// An 8-bit grey image, row-major, top row first.
pub struct Slice {
    pub width: usize,
    pub height: usize,
    /// Slices along the plane's normal (the largest index + 1).
    pub count: usize,
    pub grey: Vec<u8>,
}

/// The plane's (across, up, normal) voxel axes.
pub fn axes(plane: Plane) -> [usize; 3] {
    match plane {
        Plane::Axial => [0, 1, 2],
        Plane::Coronal => [0, 2, 1],
        Plane::Sagittal => [1, 2, 0],
    }
}

/// Cuts one plane through the volume and maps it through the window.
pub fn slice(volume: &ImageVolume, query: &SliceQuery) -> Result<Slice> {
    let [across, up, normal] = axes(query.plane);
    let (width, height, count) = (volume.dims[across], volume.dims[up], volume.dims[normal]);
    if query.index >= count {
        return Err(Error::Invalid(format!(
            "slice {} is past the volume's {count} {:?} slices (0..{})",
            query.index,
            query.plane,
            count.saturating_sub(1)
        )));
    }
    if query.window.is_nan() || query.window <= 0.0 {
        return Err(Error::Invalid(format!(
            "window {} must be positive (HU for CT)",
            query.window
        )));
    }
    let low = query.level - query.window / 2.0;
    let mut grey = Vec::with_capacity(width * height);
    for row in 0..height {
        let v = height - 1 - row;
        for u in 0..width {
            let mut ijk = [0usize; 3];
            ijk[across] = u;
            ijk[up] = v;
            ijk[normal] = query.index;
            let value = f64::from(volume.value(ijk[0], ijk[1], ijk[2], 0));
            let t = ((value - low) / query.window).clamp(0.0, 1.0);
            grey.push((t * 255.0).round() as u8);
        }
    }
    Ok(Slice {
        width,
        height,
        count,
        grey,
    })
}

/// The volume last read, by its canonical path.
#[derive(Default)]
pub struct VolumeCache {
    last: Mutex<Option<(PathBuf, Arc<ImageVolume>)>>,
}

impl VolumeCache {
    /// The volume at `path` (NIfTI, or a DICOM zip, folder or file), read unless it is the one already held.
    pub fn get(&self, path: &Path) -> Result<Arc<ImageVolume>> {
        let mut last = self.last.lock().unwrap_or_else(|e| e.into_inner());
        if let Some((held, volume)) = last.as_ref() {
            if held == path {
                return Ok(Arc::clone(volume));
            }
        }
        let volume = Arc::new(read_volume(path)?);
        *last = Some((path.to_path_buf(), Arc::clone(&volume)));
        Ok(volume)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::VoxelData;

    #[test]
    fn planes_are_cut_with_up_at_the_top_and_windowed() {
        let dims = [3, 4, 5];
        // value = 100 i + 10 j + k
        let mut data = Vec::new();
        for k in 0..5i16 {
            for j in 0..4i16 {
                for i in 0..3i16 {
                    data.push(100 * i + 10 * j + k);
                }
            }
        }
        let affine = ImageVolume::axis_aligned_affine([1.0; 3], [0.0; 3]);
        let volume = ImageVolume::new(dims, affine, VoxelData::I16(data)).unwrap();
        let query = |plane, index| SliceQuery {
            plane,
            index,
            window: 510.0,
            level: 255.0,
        };
        let axial = slice(&volume, &query(Plane::Axial, 2)).unwrap();
        assert_eq!((axial.width, axial.height, axial.count), (3, 4, 5));
        // Top-left: i = 0, j = 3 (up), k = 2 -> 32 HU; window 0..510 -> 32/510*255 = 16.
        assert_eq!(axial.grey[0], 16);
        // Bottom-right: i = 2, j = 0 -> 202 -> 101.
        assert_eq!(axial.grey[11], 101);
        let sagittal = slice(&volume, &query(Plane::Sagittal, 1)).unwrap();
        assert_eq!((sagittal.width, sagittal.height, sagittal.count), (4, 5, 3));
        // Top-left: j = 0, k = 4, i = 1 -> 104 -> 52.
        assert_eq!(sagittal.grey[0], 52);
        let narrow = SliceQuery {
            plane: Plane::Coronal,
            index: 0,
            window: 10.0,
            level: 100.0,
        };
        let coronal = slice(&volume, &narrow).unwrap();
        assert!(coronal.grey.iter().all(|&g| g == 0 || g == 255 || g > 100));
        assert!(slice(&volume, &query(Plane::Axial, 5)).is_err());
    }
}
