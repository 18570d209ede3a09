//! A regular 3D image (CT, MR, a displacement field): voxels on a grid placed in the patient's
//! RAS frame (+x towards the patient's Right, +y Anterior, +z Superior; mm) by a 4x4 affine from
//! voxel indices to millimetres, as NIfTI's sform.

use serde::{Deserialize, Serialize};

use super::Vec3;

/// The voxel values, stored as read (no copy to f32 for the common int16 CT).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum VoxelData {
    /// Signed 16-bit values (CT in Hounsfield units, most MR).
    I16(Vec<i16>),
    /// 32-bit floats (scaled values, displacement fields).
    F32(Vec<f32>),
}

impl VoxelData {
    pub fn len(&self) -> usize {
        match self {
            VoxelData::I16(v) => v.len(),
            VoxelData::F32(v) => v.len(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The value at a flat index as f32.
    #[inline]
    pub fn get(&self, index: usize) -> f32 {
        match self {
            VoxelData::I16(v) => v[index] as f32,
            VoxelData::F32(v) => v[index],
        }
    }
}

/// A 3D image with `components` values per voxel (1 for a scalar image, 3 for a vector field).
///
/// Layout: x (i) fastest, then y (j), then z (k), then the component (as NIfTI stores it):
/// flat index = `i + nx * (j + ny * (k + nz * c))`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ImageVolume {
    /// Voxels along i, j, k.
    pub dims: [usize; 3],
    /// Voxel size along i, j, k in mm (the column norms of the affine's 3x3 part).
    pub spacing: [f64; 3],
    /// Voxel indices (i, j, k, 1) -> RAS mm (x, y, z, 1); row-major, last row (0, 0, 0, 1).
    pub affine: [[f64; 4]; 4],
    /// Values per voxel: 1 (scalar) or 3 (vector field).
    #[serde(default = "one")]
    pub components: usize,
    pub data: VoxelData,
}

fn one() -> usize {
    1
}

impl ImageVolume {
    /// A scalar image; `data.len()` must equal the voxel count.
    pub fn new(dims: [usize; 3], affine: [[f64; 4]; 4], data: VoxelData) -> crate::Result<Self> {
        Self::with_components(dims, affine, 1, data)
    }

    /// An image with `components` values per voxel.
    pub fn with_components(
        dims: [usize; 3],
        affine: [[f64; 4]; 4],
        components: usize,
        data: VoxelData,
    ) -> crate::Result<Self> {
        let expected = dims[0] * dims[1] * dims[2] * components;
        if data.len() != expected {
            return Err(crate::Error::Invalid(format!(
                "image of {} x {} x {} voxels with {components} component(s) needs {expected} values, got {}",
                dims[0],
                dims[1],
                dims[2],
                data.len()
            )));
        }
        let spacing = column_norms(&affine);
        Ok(ImageVolume {
            dims,
            spacing,
            affine,
            components,
            data,
        })
    }

    /// The same image with every length (voxel sizes and origin) multiplied by `mm_per_unit`:
    /// for a volume whose header states no length unit, or a wrong one.
    pub fn with_length_unit(mut self, mm_per_unit: f64) -> Self {
        for row in self.affine.iter_mut().take(3) {
            for value in row.iter_mut() {
                *value *= mm_per_unit;
            }
        }
        self.spacing = column_norms(&self.affine);
        self
    }

    /// An axis-aligned affine: voxel (0,0,0) at `origin`, steps `spacing` along +x, +y, +z.
    pub fn axis_aligned_affine(spacing: [f64; 3], origin: Vec3) -> [[f64; 4]; 4] {
        [
            [spacing[0], 0.0, 0.0, origin[0]],
            [0.0, spacing[1], 0.0, origin[1]],
            [0.0, 0.0, spacing[2], origin[2]],
            [0.0, 0.0, 0.0, 1.0],
        ]
    }

    pub fn voxel_count(&self) -> usize {
        self.dims[0] * self.dims[1] * self.dims[2]
    }

    /// Flat index of voxel (i, j, k), component 0.
    #[inline]
    pub fn index(&self, i: usize, j: usize, k: usize) -> usize {
        i + self.dims[0] * (j + self.dims[1] * k)
    }

    /// The value of voxel (i, j, k), component `c`.
    #[inline]
    pub fn value(&self, i: usize, j: usize, k: usize, c: usize) -> f32 {
        self.data.get(self.index(i, j, k) + c * self.voxel_count())
    }

    /// The smallest and largest value (over all components).
    pub fn value_range(&self) -> (f32, f32) {
        let mut lo = f32::INFINITY;
        let mut hi = f32::NEG_INFINITY;
        for n in 0..self.data.len() {
            let v = self.data.get(n);
            lo = lo.min(v);
            hi = hi.max(v);
        }
        (lo, hi)
    }

    /// Voxel indices (continuous) -> RAS mm.
    pub fn voxel_to_world(&self, ijk: Vec3) -> Vec3 {
        let a = &self.affine;
        std::array::from_fn(|r| a[r][0] * ijk[0] + a[r][1] * ijk[1] + a[r][2] * ijk[2] + a[r][3])
    }

    /// RAS mm -> continuous voxel indices (the inverse of the affine).
    pub fn world_to_voxel(&self, xyz: Vec3) -> Vec3 {
        let inv = self.inverse_linear();
        let d = [
            xyz[0] - self.affine[0][3],
            xyz[1] - self.affine[1][3],
            xyz[2] - self.affine[2][3],
        ];
        std::array::from_fn(|r| inv[r][0] * d[0] + inv[r][1] * d[1] + inv[r][2] * d[2])
    }

    fn inverse_linear(&self) -> [[f64; 3]; 3] {
        let m = nalgebra::Matrix3::from_fn(|r, c| self.affine[r][c]);
        let inv = m.try_inverse().unwrap_or_else(nalgebra::Matrix3::zeros);
        std::array::from_fn(|r| std::array::from_fn(|c| inv[(r, c)]))
    }

    /// Trilinear interpolation of component `c` at a RAS point (mm); `None` outside the grid
    /// (voxel centres span `[0, n-1]` along each axis).
    pub fn sample_world(&self, xyz: Vec3, c: usize) -> Option<f64> {
        self.sample_voxel(self.world_to_voxel(xyz), c)
    }

    /// Trilinear interpolation of component `c` at continuous voxel indices; `None` outside.
    pub fn sample_voxel(&self, ijk: Vec3, c: usize) -> Option<f64> {
        let mut base = [0usize; 3];
        let mut frac = [0.0f64; 3];
        for a in 0..3 {
            let n = self.dims[a];
            let x = ijk[a];
            if !(x >= 0.0 && x <= (n - 1) as f64) || n == 0 {
                return None;
            }
            // On the last plane, interpolate within the last cell with weight 1 on its far side.
            let b = (x.floor() as usize).min(n.saturating_sub(2));
            base[a] = b;
            frac[a] = x - b as f64;
        }
        let step = |a: usize| usize::from(self.dims[a] > 1);
        let mut sum = 0.0;
        for corner in 0..8 {
            let o = [corner & 1, (corner >> 1) & 1, (corner >> 2) & 1];
            let mut w = 1.0;
            let mut ijk_c = [0usize; 3];
            for a in 0..3 {
                w *= if o[a] == 1 { frac[a] } else { 1.0 - frac[a] };
                ijk_c[a] = base[a] + o[a] * step(a);
            }
            if w != 0.0 {
                sum += w * self.value(ijk_c[0], ijk_c[1], ijk_c[2], c) as f64;
            }
        }
        Some(sum)
    }

    /// The 3-vector at a RAS point of a 3-component image (a displacement field, say).
    pub fn sample_vector_world(&self, xyz: Vec3) -> Option<Vec3> {
        let ijk = self.world_to_voxel(xyz);
        Some([
            self.sample_voxel(ijk, 0)?,
            self.sample_voxel(ijk, 1)?,
            self.sample_voxel(ijk, 2)?,
        ])
    }
}

fn column_norms(affine: &[[f64; 4]; 4]) -> [f64; 3] {
    std::array::from_fn(|c| (0..3).map(|r| affine[r][c].powi(2)).sum::<f64>().sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ramp() -> ImageVolume {
        let dims = [4, 3, 2];
        let affine = [
            [0.0, -2.0, 0.0, 10.0],
            [1.5, 0.0, 0.0, -5.0],
            [0.0, 0.0, 3.0, 1.0],
            [0.0, 0.0, 0.0, 1.0],
        ];
        let mut data = Vec::new();
        for k in 0..2 {
            for j in 0..3 {
                for i in 0..4 {
                    data.push((i + 10 * j + 100 * k) as f32);
                }
            }
        }
        ImageVolume::new(dims, affine, VoxelData::F32(data)).unwrap()
    }

    #[test]
    fn world_voxel_round_trip_and_spacing() {
        let img = ramp();
        assert_eq!(img.spacing, [1.5, 2.0, 3.0]);
        let p = img.voxel_to_world([1.25, 0.5, 1.0]);
        let back = img.world_to_voxel(p);
        for a in 0..3 {
            // Measured 0: bound 10 ulp of 1.25.
            assert!((back[a] - [1.25, 0.5, 1.0][a]).abs() < 3e-15);
        }
    }

    #[test]
    fn trilinear_reproduces_a_linear_field() {
        let img = ramp();
        let v = img.sample_voxel([2.5, 1.25, 0.5], 0).unwrap();
        // Measured 0: bound 10 ulp of 128.
        assert!((v - (2.5 + 12.5 + 50.0)).abs() < 2e-13);
        let last = img.sample_voxel([3.0, 2.0, 1.0], 0).unwrap();
        assert!((last - 123.0).abs() < 2e-13);
        assert!(img.sample_voxel([3.01, 0.0, 0.0], 0).is_none());
        let w = img.voxel_to_world([0.5, 0.5, 0.5]);
        assert!((img.sample_world(w, 0).unwrap() - 55.5).abs() < 2e-13);
    }

    #[test]
    fn wrong_length_is_an_error() {
        let r = ImageVolume::new(
            [2, 2, 2],
            ImageVolume::axis_aligned_affine([1.0; 3], [0.0; 3]),
            VoxelData::I16(vec![0; 7]),
        );
        assert!(r.is_err());
    }
}
