//! The registration objective: the similarity of the fixed image's samples to the warped moving
//! image (with its Parzen-window histogram) plus the bending penalty, and its gradient.

use super::*;

/// One fixed-image sample with its lattice support precomputed.
pub(super) struct Sample {
    pub(super) fixed: f64,
    /// Moving-image index of the sample's point before displacement.
    pub(super) moving_index: Vec3,
    pub(super) base: [usize; 3],
    pub(super) weights: [[f64; 4]; 3],
}

pub(super) struct Problem<'a> {
    pub(super) field: &'a BSplineField,
    pub(super) moving: &'a Image,
    pub(super) samples: Vec<Sample>,
    /// RAS displacement to moving index change.
    pub(super) to_index: [[f64; 3]; 3],
    pub(super) to_index_t: [[f64; 3]; 3],
    pub(super) metric: Metric,
    /// Normalisation of the mean squares (variance of the fixed samples).
    pub(super) scale: f64,
    pub(super) bending_weight: f64,
    pub(super) histogram: Option<Histogram>,
}

/// Parzen histogram settings of Mattes mutual information.
pub(super) struct Histogram {
    pub(super) bins: usize,
    pub(super) fixed_min: f64,
    pub(super) fixed_width: f64,
    pub(super) moving_min: f64,
    pub(super) moving_width: f64,
}

pub(super) fn cubic_kernel(x: f64) -> f64 {
    let a = x.abs();
    if a < 1.0 {
        (4.0 - 6.0 * a * a + 3.0 * a * a * a) / 6.0
    } else if a < 2.0 {
        let b = 2.0 - a;
        b * b * b / 6.0
    } else {
        0.0
    }
}

pub(super) fn cubic_kernel_derivative(x: f64) -> f64 {
    let a = x.abs();
    let s = x.signum();
    if a < 1.0 {
        s * (-12.0 * a + 9.0 * a * a) / 6.0
    } else if a < 2.0 {
        let b = 2.0 - a;
        -s * 0.5 * b * b
    } else {
        0.0
    }
}

impl Problem<'_> {
    pub(super) fn sample_state(&self, s: &Sample, coef: &[f64]) -> (f64, Vec3) {
        let u = self.field.evaluate(s.base, &s.weights, |c| {
            [coef[3 * c], coef[3 * c + 1], coef[3 * c + 2]]
        });
        let du = mat_vec(&self.to_index, u);
        let q = [0, 1, 2].map(|a| s.moving_index[a] + du[a]);
        let (m, g) = self.moving.sample(q);
        (m, mat_vec(&self.to_index_t, g))
    }

    pub(super) fn scatter(&self, s: &Sample, dm: Vec3, grad: &mut [f64]) {
        let f = self.field;
        for c in 0..4 {
            for b in 0..4 {
                let wbc = s.weights[1][b] * s.weights[2][c];
                let row = f.flat(s.base[0], s.base[1] + b, s.base[2] + c);
                for a in 0..4 {
                    let wt = s.weights[0][a] * wbc;
                    let i = 3 * (row + a);
                    grad[i] += wt * dm[0];
                    grad[i + 1] += wt * dm[1];
                    grad[i + 2] += wt * dm[2];
                }
            }
        }
    }

    /// The metric alone (no regularisation), in the image's units.
    pub(super) fn similarity(&self, coef: &[f64]) -> f64 {
        match self.metric {
            Metric::MeanSquares => {
                let parts: Vec<f64> = self
                    .samples
                    .par_chunks(CHUNK)
                    .map(|chunk| {
                        chunk
                            .iter()
                            .map(|s| {
                                let (m, _) = self.sample_state(s, coef);
                                (m - s.fixed) * (m - s.fixed)
                            })
                            .sum::<f64>()
                    })
                    .collect();
                parts.iter().sum::<f64>() / self.samples.len() as f64
            }
            Metric::MattesMutualInformation => self.mutual_information(coef, None),
        }
    }

    /// The objective (normalised metric + bending) and its gradient.
    pub(super) fn objective(&self, coef: &[f64]) -> (f64, Vec<f64>) {
        let n = coef.len();
        let (value, mut grad) = match self.metric {
            Metric::MeanSquares => {
                let parts: Vec<(f64, Vec<f64>)> = self
                    .samples
                    .par_chunks(CHUNK)
                    .map(|chunk| {
                        let (mut sum, mut grad) = (0.0, vec![0.0; n]);
                        for s in chunk {
                            let (m, g) = self.sample_state(s, coef);
                            let r = m - s.fixed;
                            sum += r * r;
                            self.scatter(
                                s,
                                [2.0 * r * g[0], 2.0 * r * g[1], 2.0 * r * g[2]],
                                &mut grad,
                            );
                        }
                        (sum, grad)
                    })
                    .collect();
                let (sum, grad) = in_order(parts, add_pair).unwrap_or((0.0, vec![0.0; n]));
                let k = 1.0 / (self.samples.len() as f64 * self.scale);
                (sum * k, grad.into_iter().map(|g| g * k).collect::<Vec<_>>())
            }
            Metric::MattesMutualInformation => {
                let mut grad = vec![0.0; n];
                let v = self.mutual_information(coef, Some(&mut grad));
                (v, grad)
            }
        };
        let bend = self.field.bending(coef, self.bending_weight, &mut grad);
        (value + bend, grad)
    }

    /// Negated Mattes mutual information (nats) and, when asked, its gradient: the fixed image
    /// binned with a zero-order kernel, the moving one with a cubic B-spline Parzen window.
    pub(super) fn mutual_information(&self, coef: &[f64], grad: Option<&mut Vec<f64>>) -> f64 {
        let h = self
            .histogram
            .as_ref()
            .expect("histogram set for mutual information");
        let nb = h.bins;
        let states: Vec<(usize, f64, Vec3)> = self
            .samples
            .par_iter()
            .map(|s| {
                let (m, g) = self.sample_state(s, coef);
                let fb = (((s.fixed - h.fixed_min) / h.fixed_width).floor() as i64)
                    .clamp(0, nb as i64 - 1) as usize;
                let mb = ((m - h.moving_min) / h.moving_width).clamp(2.0, nb as f64 - 3.0);
                (fb, mb, g)
            })
            .collect();
        let mut joint = vec![0.0; nb * nb];
        for &(fb, mb, _) in &states {
            let c = mb.floor() as i64;
            for kb in (c - 1)..=(c + 2) {
                if kb >= 0 && (kb as usize) < nb {
                    joint[fb * nb + kb as usize] += cubic_kernel(kb as f64 - mb);
                }
            }
        }
        let total: f64 = joint.iter().sum();
        for v in &mut joint {
            *v /= total;
        }
        let mut pf = vec![0.0; nb];
        let mut pm = vec![0.0; nb];
        for i in 0..nb {
            for k in 0..nb {
                pf[i] += joint[i * nb + k];
                pm[k] += joint[i * nb + k];
            }
        }
        let mut mi = 0.0;
        for i in 0..nb {
            for k in 0..nb {
                let p = joint[i * nb + k];
                if p > 1e-16 {
                    mi += p * (p / (pf[i] * pm[k])).ln();
                }
            }
        }
        if let Some(grad) = grad {
            // dMI/dm(x) = sum_k dp(f_x, k)/dm(x) (ln p(f_x, k) - ln pm(k)).
            let log_ratio: Vec<f64> = (0..nb * nb)
                .map(|ik| {
                    let p = joint[ik];
                    if p > 1e-16 {
                        (p / pm[ik % nb]).ln()
                    } else {
                        0.0
                    }
                })
                .collect();
            let n = grad.len();
            let scale = -1.0 / (total * h.moving_width);
            let parts: Vec<Vec<f64>> = self
                .samples
                .par_chunks(CHUNK)
                .zip(states.par_chunks(CHUNK))
                .map(|(chunk, st)| {
                    let mut acc = vec![0.0; n];
                    {
                        for (s, &(fb, mb, g)) in chunk.iter().zip(st) {
                            let c = mb.floor() as i64;
                            let mut d = 0.0;
                            for kb in (c - 1)..=(c + 2) {
                                if kb >= 0 && (kb as usize) < nb {
                                    d += -cubic_kernel_derivative(kb as f64 - mb)
                                        * log_ratio[fb * nb + kb as usize];
                                }
                            }
                            // d(-MI)/dm(x) = scale * d, with d = -sum_k B3'(k - m) ln(p/pm).
                            let k = scale * d;
                            self.scatter(s, [k * g[0], k * g[1], k * g[2]], &mut acc);
                        }
                    }
                    acc
                })
                .collect();
            let g = in_order(parts, add_vec).unwrap_or_else(|| vec![0.0; n]);
            for (a, b) in grad.iter_mut().zip(g) {
                *a += b;
            }
        }
        -mi
    }
}

/// Samples per parallel chunk of the metric's sums.
const CHUNK: usize = 2048;

/// The chunks' partial results added in chunk order, so that a registration gives the same bits
/// on every run: a rayon fold/reduce groups the chunks as the threads stole the work, and the
/// last digits of the field (and of the fit's figures) varied from run to run.
fn in_order<T>(parts: Vec<T>, add: impl Fn(T, T) -> T) -> Option<T> {
    parts.into_iter().reduce(add)
}

pub(super) fn add_pair(a: (f64, Vec<f64>), b: (f64, Vec<f64>)) -> (f64, Vec<f64>) {
    (a.0 + b.0, add_vec(a.1, b.1))
}

pub(super) fn add_vec(mut a: Vec<f64>, b: Vec<f64>) -> Vec<f64> {
    for (x, y) in a.iter_mut().zip(b) {
        *x += y;
    }
    a
}
