//! The part of space a volume scanned: its grid of voxel centres as an oriented box, so that an
//! oblique or turned grid's region is that grid's, not the larger axis-aligned box around it.

use super::{ImageVolume, Vec3};

/// An oriented box: the points whose continuous voxel indices lie within `lo..=hi` of a grid
/// (RAS mm in, voxel indices inside). Built from a volume with a margin, or from an
/// axis-aligned box for data that come without a grid.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ScannedRegion {
    /// RAS mm -> continuous voxel index (rows of the inverse affine).
    to_index: [[f64; 4]; 3],
    lo: Vec3,
    hi: Vec3,
}

impl ScannedRegion {
    /// The volume's voxel centres, `margin_mm` inside along each grid axis: the cut planes of an
    /// iso-surface (its caps, half a voxel outside the last slice) then lie outside.
    pub fn of_volume(volume: &ImageVolume, margin_mm: f64) -> Self {
        let m = nalgebra::Matrix3::from_fn(|r, c| volume.affine[r][c]);
        let inv = m.try_inverse().unwrap_or_else(nalgebra::Matrix3::zeros);
        let t = nalgebra::Vector3::from_fn(|r, _| volume.affine[r][3]);
        let shift = inv * t;
        let to_index = std::array::from_fn(|r| [inv[(r, 0)], inv[(r, 1)], inv[(r, 2)], -shift[r]]);
        let margin: Vec3 =
            std::array::from_fn(|a| margin_mm / volume.spacing[a].max(f64::MIN_POSITIVE));
        ScannedRegion {
            to_index,
            lo: margin,
            hi: std::array::from_fn(|a| volume.dims[a].saturating_sub(1) as f64 - margin[a]),
        }
    }

    /// An axis-aligned box `lo..=hi` (RAS mm).
    pub fn from_box(lo: Vec3, hi: Vec3) -> Self {
        ScannedRegion {
            to_index: [
                [1.0, 0.0, 0.0, 0.0],
                [0.0, 1.0, 0.0, 0.0],
                [0.0, 0.0, 1.0, 0.0],
            ],
            lo,
            hi,
        }
    }

    fn index(&self, p: Vec3) -> Vec3 {
        let m = &self.to_index;
        std::array::from_fn(|r| m[r][0] * p[0] + m[r][1] * p[1] + m[r][2] * p[2] + m[r][3])
    }

    fn index_direction(&self, d: Vec3) -> Vec3 {
        let m = &self.to_index;
        std::array::from_fn(|r| m[r][0] * d[0] + m[r][1] * d[1] + m[r][2] * d[2])
    }

    /// Whether `p` (RAS mm) lies inside.
    pub fn contains(&self, p: Vec3) -> bool {
        let q = self.index(p);
        (0..3).all(|a| q[a] >= self.lo[a] && q[a] <= self.hi[a])
    }

    /// How far along `direction` (in its own length unit: mm for a unit vector) the ray from
    /// `origin` leaves the region; 0 when the origin is outside.
    pub fn ray_exit(&self, origin: Vec3, direction: Vec3) -> f64 {
        let (o, d) = (self.index(origin), self.index_direction(direction));
        let mut exit = f64::INFINITY;
        for a in 0..3 {
            if o[a] < self.lo[a] || o[a] > self.hi[a] {
                return 0.0;
            }
            if d[a] > 0.0 {
                exit = exit.min((self.hi[a] - o[a]) / d[a]);
            } else if d[a] < 0.0 {
                exit = exit.min((self.lo[a] - o[a]) / d[a]);
            }
        }
        exit
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::VoxelData;

    /// A 11 x 11 x 11 grid of 1 mm voxels turned 45 degrees about z: a point at the grid's
    /// corner direction beyond its half-width is outside although the axis-aligned box around
    /// the turned grid holds it; rays leave where the turned faces are.
    #[test]
    fn a_turned_grid_is_an_oriented_box() {
        let (c, s) = (
            std::f64::consts::FRAC_1_SQRT_2,
            std::f64::consts::FRAC_1_SQRT_2,
        );
        let affine = [
            [c, -s, 0.0, 0.0],
            [s, c, 0.0, 0.0],
            [0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
        ];
        let volume =
            ImageVolume::new([11, 11, 11], affine, VoxelData::F32(vec![0.0; 1331])).unwrap();
        let region = ScannedRegion::of_volume(&volume, 1.0);
        // Index (5, 5, 5) is world (0, 7.07, 5): inside.
        assert!(region.contains([0.0, 7.07, 5.0]));
        // World (7, 1, 5) is index (5.66, -4.24, 5): outside, though within the turned grid's
        // axis-aligned box (x -7.07..7.07, y 0..14.1).
        assert!(!region.contains([7.0, 1.0, 5.0]));
        // From index (5, 5, 5) along the grid's i axis, the face at i = 9 is 4 mm away.
        let exit = region.ray_exit([0.0, 7.0710678, 5.0], [c, s, 0.0]);
        assert!((exit - 4.0).abs() < 1e-6, "{exit}");
        assert_eq!(region.ray_exit([7.0, 1.0, 5.0], [1.0, 0.0, 0.0]), 0.0);
    }
}
