//! The scalar image on a regular grid that the registration samples, with its voxel-to-RAS
//! affine and its interpolation.

use super::*;

/// A scalar image on a regular grid (x index fastest).
#[derive(Clone, Debug)]
pub struct Image {
    pub dims: [usize; 3],
    /// Voxel index (i, j, k) to RAS mm: rows x, y, z; columns i, j, k and the translation.
    pub affine: [[f64; 4]; 3],
    pub data: Vec<f32>,
}

impl Image {
    /// A scalar volume as a registration image (its values as f32, its own affine); an error
    /// for a vector image (a displacement field).
    pub fn from_volume(volume: &crate::mesh::ImageVolume) -> crate::Result<Self> {
        if volume.components != 1 {
            return Err(crate::Error::Invalid(format!(
                "has {} components per voxel; registration needs a scalar image",
                volume.components
            )));
        }
        let data: Vec<f32> = (0..volume.voxel_count())
            .map(|i| volume.data.get(i))
            .collect();
        let affine = [volume.affine[0], volume.affine[1], volume.affine[2]];
        Image::new(volume.dims, affine, data)
    }

    /// An image, checked for a consistent size and an invertible affine.
    pub fn new(dims: [usize; 3], affine: [[f64; 4]; 3], data: Vec<f32>) -> crate::Result<Self> {
        if dims.iter().any(|&d| d < 2) || data.len() != dims[0] * dims[1] * dims[2] {
            return Err(crate::Error::Invalid(format!(
                "image of {dims:?} voxels needs at least 2 voxels per axis and {} values, has {}",
                dims.iter().product::<usize>(),
                data.len()
            )));
        }
        let image = Image { dims, affine, data };
        if image.linear_inverse().is_none() {
            return Err(crate::Error::Invalid(
                "image orientation matrix is singular; check the header's sform/qform".into(),
            ));
        }
        Ok(image)
    }

    /// Voxel sizes (mm): the column norms of the affine.
    pub fn spacing(&self) -> Vec3 {
        [0, 1, 2].map(|c| {
            (0..3)
                .map(|r| self.affine[r][c] * self.affine[r][c])
                .sum::<f64>()
                .sqrt()
        })
    }

    pub(super) fn linear(&self) -> [[f64; 3]; 3] {
        [0, 1, 2].map(|r| [self.affine[r][0], self.affine[r][1], self.affine[r][2]])
    }

    pub(super) fn linear_inverse(&self) -> Option<[[f64; 3]; 3]> {
        invert3(&self.linear())
    }

    /// RAS position of a (fractional) voxel index.
    pub fn index_to_ras(&self, q: Vec3) -> Vec3 {
        let l = self.linear();
        let v = mat_vec(&l, q);
        [0, 1, 2].map(|r| v[r] + self.affine[r][3])
    }

    /// Fractional voxel index of a RAS position.
    pub fn ras_to_index(&self, x: Vec3) -> Vec3 {
        let inv = self.linear_inverse().expect("checked at construction");
        mat_vec(&inv, [0, 1, 2].map(|r| x[r] - self.affine[r][3]))
    }

    pub fn value(&self, i: usize, j: usize, k: usize) -> f32 {
        self.data[i + self.dims[0] * (j + self.dims[1] * k)]
    }

    /// Trilinear value and gradient (per unit index) at a fractional index; outside the grid the
    /// nearest boundary value (gradient zero across the boundary).
    pub fn sample(&self, q: Vec3) -> (f64, Vec3) {
        let mut base = [0usize; 3];
        let mut frac = [0.0; 3];
        let mut inside = [true; 3];
        for a in 0..3 {
            let max = (self.dims[a] - 1) as f64;
            let c = q[a].clamp(0.0, max);
            inside[a] = q[a] >= 0.0 && q[a] <= max;
            let b = (c.floor() as usize).min(self.dims[a] - 2);
            base[a] = b;
            frac[a] = c - b as f64;
        }
        let [nx, ny, _] = self.dims;
        let at = |i: usize, j: usize, k: usize| {
            self.data[base[0] + i + nx * (base[1] + j + ny * (base[2] + k))] as f64
        };
        let (c000, c100, c010, c110) = (at(0, 0, 0), at(1, 0, 0), at(0, 1, 0), at(1, 1, 0));
        let (c001, c101, c011, c111) = (at(0, 0, 1), at(1, 0, 1), at(0, 1, 1), at(1, 1, 1));
        let [fx, fy, fz] = frac;
        let x00 = c000 + fx * (c100 - c000);
        let x10 = c010 + fx * (c110 - c010);
        let x01 = c001 + fx * (c101 - c001);
        let x11 = c011 + fx * (c111 - c011);
        let y0 = x00 + fy * (x10 - x00);
        let y1 = x01 + fy * (x11 - x01);
        let value = y0 + fz * (y1 - y0);
        let dx0 = (c100 - c000) + fy * ((c110 - c010) - (c100 - c000));
        let dx1 = (c101 - c001) + fy * ((c111 - c011) - (c101 - c001));
        let gx = dx0 + fz * (dx1 - dx0);
        let gy = (x10 - x00) + fz * ((x11 - x01) - (x10 - x00));
        let gz = y1 - y0;
        let mut g = [gx, gy, gz];
        for a in 0..3 {
            if !inside[a] {
                g[a] = 0.0;
            }
        }
        (value, g)
    }

    /// Half the resolution: means of 2x2x2 blocks (the last block repeats an odd edge); NaN
    /// voxels (unknown) are left out of the means, and a block of NaN only stays NaN.
    pub fn downsample2(&self) -> Image {
        let nd = self.dims.map(|d| d.div_ceil(2).max(2));
        let mut data = vec![0f32; nd[0] * nd[1] * nd[2]];
        data.par_chunks_mut(nd[0] * nd[1])
            .enumerate()
            .for_each(|(k, slab)| {
                for j in 0..nd[1] {
                    for i in 0..nd[0] {
                        let (mut sum, mut count) = (0.0f64, 0u32);
                        for dk in 0..2 {
                            for dj in 0..2 {
                                for di in 0..2 {
                                    let ii = (2 * i + di).min(self.dims[0] - 1);
                                    let jj = (2 * j + dj).min(self.dims[1] - 1);
                                    let kk = (2 * k + dk).min(self.dims[2] - 1);
                                    let v = self.value(ii, jj, kk);
                                    if !v.is_nan() {
                                        sum += v as f64;
                                        count += 1;
                                    }
                                }
                            }
                        }
                        slab[i + nd[0] * j] = if count > 0 {
                            (sum / count as f64) as f32
                        } else {
                            f32::NAN
                        };
                    }
                }
            });
        // New voxel i covers old voxels 2i and 2i+1: its centre is old index 2i + 0.5.
        let mut affine = self.affine;
        for row in &mut affine {
            row[3] += 0.5 * (row[0] + row[1] + row[2]);
            for v in &mut row[..3] {
                *v *= 2.0;
            }
        }
        Image {
            dims: nd,
            affine,
            data,
        }
    }

    /// This image resampled on `grid`'s voxels at `x + u(x)` (trilinear): the moving image seen
    /// in the fixed frame, or a synthetic warp of it.
    pub fn warped(&self, grid: &Image, u: impl Fn(Vec3) -> Vec3 + Sync) -> Image {
        let [nx, ny, _] = grid.dims;
        let mut data = vec![0f32; grid.data.len()];
        data.par_chunks_mut(nx * ny)
            .enumerate()
            .for_each(|(k, slab)| {
                for j in 0..ny {
                    for i in 0..nx {
                        let x = grid.index_to_ras([i as f64, j as f64, k as f64]);
                        let d = u(x);
                        let q = self.ras_to_index([x[0] + d[0], x[1] + d[1], x[2] + d[2]]);
                        slab[i + nx * j] = self.sample(q).0 as f32;
                    }
                }
            });
        Image {
            dims: grid.dims,
            affine: grid.affine,
            data,
        }
    }
}

pub(super) fn invert3(m: &[[f64; 3]; 3]) -> Option<[[f64; 3]; 3]> {
    let det = m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
        - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
    if det.abs() < 1e-12 || !det.is_finite() {
        return None;
    }
    let inv = 1.0 / det;
    Some([
        [
            (m[1][1] * m[2][2] - m[1][2] * m[2][1]) * inv,
            (m[0][2] * m[2][1] - m[0][1] * m[2][2]) * inv,
            (m[0][1] * m[1][2] - m[0][2] * m[1][1]) * inv,
        ],
        [
            (m[1][2] * m[2][0] - m[1][0] * m[2][2]) * inv,
            (m[0][0] * m[2][2] - m[0][2] * m[2][0]) * inv,
            (m[0][2] * m[1][0] - m[0][0] * m[1][2]) * inv,
        ],
        [
            (m[1][0] * m[2][1] - m[1][1] * m[2][0]) * inv,
            (m[0][1] * m[2][0] - m[0][0] * m[2][1]) * inv,
            (m[0][0] * m[1][1] - m[0][1] * m[1][0]) * inv,
        ],
    ])
}

pub(super) fn transpose3(m: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    [0, 1, 2].map(|r| [m[0][r], m[1][r], m[2][r]])
}
