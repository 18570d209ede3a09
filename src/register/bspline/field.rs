//! The cubic B-spline displacement field on its control lattice: evaluation, Jacobian,
//! bending energy and refinement by subdivision.

use super::*;

/// Cubic B-spline weights of the 4 control points `floor(u) - 1 ..= floor(u) + 2` at `u`.
pub(super) fn cubic_weights(frac: f64) -> [f64; 4] {
    let f = frac;
    let g = 1.0 - f;
    [
        g * g * g / 6.0,
        (3.0 * f * f * f - 6.0 * f * f + 4.0) / 6.0,
        (-3.0 * f * f * f + 3.0 * f * f + 3.0 * f + 1.0) / 6.0,
        f * f * f / 6.0,
    ]
}

/// A cubic B-spline displacement field on a lattice along the fixed image's axes.
#[derive(Clone, Debug)]
pub struct BSplineField {
    pub spacing: f64,
    /// Axis coordinate of lattice point 0 (mm from the fixed image's first voxel along its axes).
    pub origin: f64,
    pub counts: [usize; 3],
    /// Displacement coefficients (mm, RAS), x fastest.
    pub coefficients: Vec<Vec3>,
    /// The fixed image's grid: index to RAS, and voxel sizes.
    pub(super) fixed_affine: [[f64; 4]; 3],
    pub(super) fixed_spacing: Vec3,
}

impl BSplineField {
    /// A zero field covering the fixed image with lattice spacing `spacing` mm.
    pub fn new(fixed: &Image, spacing: f64) -> Self {
        let sp = fixed.spacing();
        let counts = [0, 1, 2].map(|a| {
            let extent = (fixed.dims[a] - 1) as f64 * sp[a];
            (extent / spacing).floor() as usize + 4
        });
        BSplineField {
            spacing,
            origin: -spacing,
            counts,
            coefficients: vec![[0.0; 3]; counts[0] * counts[1] * counts[2]],
            fixed_affine: fixed.affine,
            fixed_spacing: sp,
        }
    }

    /// Axis coordinates (mm along the fixed image's axes) of a RAS point.
    pub(super) fn axis_coordinates(&self, x: Vec3) -> Vec3 {
        let l = [0, 1, 2].map(|r| {
            [
                self.fixed_affine[r][0],
                self.fixed_affine[r][1],
                self.fixed_affine[r][2],
            ]
        });
        let inv = invert3(&l).expect("fixed image checked at construction");
        let q = mat_vec(&inv, [0, 1, 2].map(|r| x[r] - self.fixed_affine[r][3]));
        [0, 1, 2].map(|a| q[a] * self.fixed_spacing[a])
    }

    /// Lattice base index and weights along each axis at axis coordinates `t`.
    pub(super) fn support(&self, t: Vec3) -> ([usize; 3], [[f64; 4]; 3]) {
        let mut base = [0usize; 3];
        let mut w = [[0.0; 4]; 3];
        for a in 0..3 {
            let u = (t[a] - self.origin) / self.spacing;
            let fl = u.floor();
            let b = (fl as i64 - 1).clamp(0, self.counts[a] as i64 - 4) as usize;
            // Clamping moves only points outside the lattice's support; recompute the fraction.
            let frac = (u - (b as f64 + 1.0)).clamp(0.0, 1.0);
            base[a] = b;
            w[a] = cubic_weights(frac);
        }
        (base, w)
    }

    pub(super) fn flat(&self, i: usize, j: usize, k: usize) -> usize {
        i + self.counts[0] * (j + self.counts[1] * k)
    }

    /// The displacement at a RAS point (mm).
    pub fn displacement(&self, x: Vec3) -> Vec3 {
        let (base, w) = self.support(self.axis_coordinates(x));
        self.evaluate(base, &w, |c| self.coefficients[c])
    }

    pub(super) fn evaluate(
        &self,
        base: [usize; 3],
        w: &[[f64; 4]; 3],
        coef: impl Fn(usize) -> Vec3,
    ) -> Vec3 {
        let mut u = [0.0; 3];
        for c in 0..4 {
            for b in 0..4 {
                let wbc = w[1][b] * w[2][c];
                let row = self.flat(base[0], base[1] + b, base[2] + c);
                for (a, wa) in w[0].iter().enumerate() {
                    let wt = wa * wbc;
                    let d = coef(row + a);
                    u[0] += wt * d[0];
                    u[1] += wt * d[1];
                    u[2] += wt * d[2];
                }
            }
        }
        u
    }

    /// The same field on a lattice of half the spacing (exact cubic B-spline subdivision:
    /// vertex points (c_{i-1} + 6 c_i + c_{i+1}) / 8, edge points (c_i + c_{i+1}) / 2).
    pub fn refined(&self) -> BSplineField {
        let mut current = self.coefficients.clone();
        let mut counts = self.counts;
        for axis in 0..3 {
            let n = counts[axis];
            let mut nc = counts;
            nc[axis] = 2 * n - 1;
            let mut next = vec![[0.0; 3]; nc[0] * nc[1] * nc[2]];
            for k in 0..nc[2] {
                for j in 0..nc[1] {
                    for i in 0..nc[0] {
                        let fine = [i, j, k];
                        let m = fine[axis];
                        let coarse_at = |c: i64| {
                            let mut idx = fine;
                            idx[axis] = c.clamp(0, n as i64 - 1) as usize;
                            for a in 0..3 {
                                if a != axis {
                                    idx[a] = fine[a];
                                }
                            }
                            current[idx[0] + counts[0] * (idx[1] + counts[1] * idx[2])]
                        };
                        let value = if m % 2 == 0 {
                            let c = (m / 2) as i64;
                            let (a, b, d) = (coarse_at(c - 1), coarse_at(c), coarse_at(c + 1));
                            [0, 1, 2].map(|r| (a[r] + 6.0 * b[r] + d[r]) / 8.0)
                        } else {
                            let c = (m / 2) as i64;
                            let (a, b) = (coarse_at(c), coarse_at(c + 1));
                            [0, 1, 2].map(|r| 0.5 * (a[r] + b[r]))
                        };
                        next[i + nc[0] * (j + nc[1] * k)] = value;
                    }
                }
            }
            current = next;
            counts = nc;
        }
        BSplineField {
            spacing: self.spacing / 2.0,
            origin: self.origin,
            counts,
            coefficients: current,
            fixed_affine: self.fixed_affine,
            fixed_spacing: self.fixed_spacing,
        }
    }

    /// The displacement at every voxel of the fixed image (mm, RAS), x fastest.
    pub fn dense(&self, fixed: &Image) -> Vec<[f32; 3]> {
        let [nx, ny, _] = fixed.dims;
        let mut out = vec![[0f32; 3]; fixed.data.len()];
        out.par_chunks_mut(nx * ny)
            .enumerate()
            .for_each(|(k, slab)| {
                for j in 0..ny {
                    for i in 0..nx {
                        let x = fixed.index_to_ras([i as f64, j as f64, k as f64]);
                        let u = self.displacement(x);
                        slab[i + nx * j] = u.map(|v| v as f32);
                    }
                }
            });
        out
    }

    /// Discrete bending energy of the lattice and its gradient (added into `grad` scaled by
    /// `weight`): mean over interior lattice points of the squared second differences
    /// (xx, yy, zz, and twice xy, xz, yz) divided by the spacing squared (dimensionless).
    pub(super) fn bending(&self, coef: &[f64], weight: f64, grad: &mut [f64]) -> f64 {
        let [nx, ny, nz] = self.counts;
        if nx < 3 || ny < 3 || nz < 3 || weight == 0.0 {
            return 0.0;
        }
        let stride = [1i64, nx as i64, (nx * ny) as i64];
        let interior = ((nx - 2) * (ny - 2) * (nz - 2)) as f64;
        let norm = weight / (interior * self.spacing * self.spacing);
        let mut energy = 0.0;
        for k in 1..nz - 1 {
            for j in 1..ny - 1 {
                for i in 1..nx - 1 {
                    let c = self.flat(i, j, k) as i64;
                    for a in 0..3 {
                        for b in a..3 {
                            let (offsets, weights, mult): (Vec<i64>, Vec<f64>, f64) = if a == b {
                                (
                                    vec![c - stride[a], c, c + stride[a]],
                                    vec![1.0, -2.0, 1.0],
                                    1.0,
                                )
                            } else {
                                let (sa, sb) = (stride[a], stride[b]);
                                (
                                    vec![c + sa + sb, c + sa - sb, c - sa + sb, c - sa - sb],
                                    vec![0.25, -0.25, -0.25, 0.25],
                                    2.0,
                                )
                            };
                            for comp in 0..3 {
                                let d: f64 = offsets
                                    .iter()
                                    .zip(&weights)
                                    .map(|(&o, &w)| w * coef[3 * o as usize + comp])
                                    .sum();
                                energy += mult * d * d;
                                for (&o, &w) in offsets.iter().zip(&weights) {
                                    grad[3 * o as usize + comp] += norm * 2.0 * mult * d * w;
                                }
                            }
                        }
                    }
                }
            }
        }
        energy * norm
    }
}
