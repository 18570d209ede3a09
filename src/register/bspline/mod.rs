//! Deformable image registration with a cubic B-spline free-form deformation (Rueckert et al.
//! 1999; the transform elastix calls `BSplineTransform`).
//!
//! The displacement `u(x) = sum_c B3(t(x) - c) d_c` lives on a control lattice of spacing `s` mm
//! laid along the fixed image's axes; `x + u(x)` is the point of the moving image that matches the
//! fixed image's point `x` (elastix's fixed -> moving convention). The coefficients `d_c` are in mm
//! in the RAS frame. Minimised: a similarity metric over samples of the fixed image plus
//! `bending_weight` times a discrete bending energy of the lattice, by L-BFGS, over an image
//! pyramid (factors 2^(L-1) .. 1) with the lattice refined by exact cubic B-spline subdivision
//! between levels (spacing s 2^(L-1) .. s). Samples and gradients run in parallel (rayon).

use rayon::prelude::*;

use crate::mesh::Vec3;

use super::vec::{mat_vec, Rng};

mod field;
mod image;
mod lbfgs;
mod metric;

pub use field::BSplineField;
pub use image::Image;
use image::*;
pub use lbfgs::lbfgs;
use metric::*;

/// The similarity metric.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum Metric {
    /// Mean of squared differences, for images of the same modality and calibration (CT vs CT).
    MeanSquares,
    /// Mattes mutual information (Parzen histograms), for differing intensities (model vs CT).
    MattesMutualInformation,
}

/// Registration settings.
#[derive(Clone, Debug)]
pub struct Params {
    /// Final control point spacing (mm).
    pub grid_spacing: f64,
    /// Pyramid levels (image factors 2^(levels-1) .. 1, lattice spacings likewise).
    pub levels: usize,
    pub metric: Metric,
    /// L-BFGS iterations per level.
    pub max_iterations: usize,
    /// Largest number of fixed-image samples per level (a fixed random subset above it).
    pub max_samples: usize,
    /// Weight of the bending energy (dimensionless; the metric is normalised to about 1).
    /// Default 0.03: much less leaves a few control points free to overfit the fixed sample set
    /// (a large error tail where the image has little structure); much more over-smooths large
    /// warps. It was chosen on the known synthetic warps of `facetwin bench register`, so that
    /// benchmark is not a held-out test of it.
    pub bending_weight: f64,
    /// Histogram bins of the mutual information.
    pub histogram_bins: usize,
    pub seed: u64,
}

impl Default for Params {
    fn default() -> Self {
        Params {
            grid_spacing: 16.0,
            levels: 3,
            metric: Metric::MeanSquares,
            max_iterations: 120,
            max_samples: 120_000,
            bending_weight: 0.03,
            histogram_bins: 32,
            seed: 1,
        }
    }
}

/// What a registration did.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Outcome {
    pub metric: Metric,
    /// Metric value at the start and end of the finest level (mean squares: HU^2 or the image's
    /// units squared; mutual information: negated, in nats).
    pub initial_similarity: f64,
    pub final_similarity: f64,
    pub iterations: Vec<usize>,
    pub grid_spacing_mm: f64,
    pub control_points: usize,
}

/// Registers `moving` to `fixed`: the returned field maps fixed points to moving points.
pub fn register(
    fixed: &Image,
    moving: &Image,
    params: &Params,
    mut progress: impl FnMut(usize, usize),
) -> crate::Result<(BSplineField, Outcome)> {
    if params.grid_spacing.is_nan() || params.grid_spacing <= 0.0 || params.levels == 0 {
        return Err(crate::Error::Invalid(
            "B-spline registration needs a positive grid spacing (mm) and at least one level"
                .into(),
        ));
    }
    let levels = params.levels;
    let mut fixed_pyramid = vec![fixed.clone()];
    let mut moving_pyramid = vec![moving.clone()];
    for _ in 1..levels {
        let f = fixed_pyramid.last().expect("non-empty").downsample2();
        let m = moving_pyramid.last().expect("non-empty").downsample2();
        fixed_pyramid.push(f);
        moving_pyramid.push(m);
    }
    let coarse_spacing = params.grid_spacing * (1u64 << (levels - 1)) as f64;
    let mut field = BSplineField::new(fixed, coarse_spacing);
    let mut iterations = Vec::new();
    let mut initial_similarity = 0.0;
    let mut final_similarity = 0.0;
    let histogram_range = intensity_range(fixed, moving);
    for level in 0..levels {
        if level > 0 {
            field = field.refined();
        }
        let f = &fixed_pyramid[levels - 1 - level];
        let m = &moving_pyramid[levels - 1 - level];
        let problem = build_problem(&field, f, m, params, histogram_range, level as u64)?;
        let mut coef: Vec<f64> = field.coefficients.iter().flatten().copied().collect();
        initial_similarity = problem.similarity(&coef);
        let step = 0.1 * field.spacing;
        let done = lbfgs(
            &mut coef,
            |c| problem.objective(c),
            params.max_iterations,
            step,
        );
        final_similarity = problem.similarity(&coef);
        iterations.push(done);
        for (c, d) in field.coefficients.iter_mut().zip(coef.chunks(3)) {
            *c = [d[0], d[1], d[2]];
        }
        progress(level + 1, levels);
    }
    let outcome = Outcome {
        metric: params.metric,
        initial_similarity,
        final_similarity,
        iterations,
        grid_spacing_mm: field.spacing,
        control_points: field.coefficients.len(),
    };
    Ok((field, outcome))
}

/// Robust intensity range (0.5 and 99.5 percentiles) of each image, for the histograms.
fn intensity_range(fixed: &Image, moving: &Image) -> [(f64, f64); 2] {
    let range = |im: &Image| {
        let mut v: Vec<f32> = im
            .data
            .iter()
            .step_by(7)
            .copied()
            .filter(|v| !v.is_nan())
            .collect();
        if v.is_empty() {
            return (0.0, 1.0);
        }
        v.sort_by(f32::total_cmp);
        let lo = v[v.len() / 200] as f64;
        let hi = v[v.len() - 1 - v.len() / 200] as f64;
        (lo, if hi > lo { hi } else { lo + 1.0 })
    };
    [range(fixed), range(moving)]
}

fn build_problem<'a>(
    field: &'a BSplineField,
    fixed: &Image,
    moving: &'a Image,
    params: &Params,
    range: [(f64, f64); 2],
    level: u64,
) -> crate::Result<Problem<'a>> {
    // NaN voxels of the fixed image are not sampled (outside what it knows: see
    // `register::image_fit`).
    let known: Vec<usize> = (0..fixed.data.len())
        .filter(|&f| !fixed.data[f].is_nan())
        .collect();
    let mut rng = Rng::new(params.seed.wrapping_add(level * 7919));
    let indices: Vec<usize> = if known.len() <= params.max_samples {
        known
    } else {
        (0..params.max_samples)
            .map(|_| known[rng.below(known.len())])
            .collect()
    };
    if indices.is_empty() {
        return Err(crate::Error::Invalid(
            "the fixed image has no known voxel (all NaN): nothing to register".into(),
        ));
    }
    let [nx, ny, _] = fixed.dims;
    let samples: Vec<Sample> = indices
        .par_iter()
        .map(|&flat| {
            let (i, j, k) = (flat % nx, (flat / nx) % ny, flat / (nx * ny));
            let x = fixed.index_to_ras([i as f64, j as f64, k as f64]);
            let (base, weights) = field.support(field.axis_coordinates(x));
            Sample {
                fixed: fixed.data[flat] as f64,
                moving_index: moving.ras_to_index(x),
                base,
                weights,
            }
        })
        .collect();
    let mean = samples.iter().map(|s| s.fixed).sum::<f64>() / samples.len() as f64;
    let var = samples
        .iter()
        .map(|s| (s.fixed - mean) * (s.fixed - mean))
        .sum::<f64>()
        / samples.len() as f64;
    if var.is_nan() || var <= 0.0 {
        return Err(crate::Error::Invalid(
            "the fixed image is constant: nothing to register".into(),
        ));
    }
    let to_index = moving.linear_inverse().expect("checked at construction");
    let histogram = (params.metric == Metric::MattesMutualInformation).then(|| {
        let bins = params.histogram_bins.max(8);
        // Moving bins keep two bins of margin on each side for the cubic window.
        Histogram {
            bins,
            fixed_min: range[0].0,
            fixed_width: (range[0].1 - range[0].0) / bins as f64,
            moving_min: range[1].0 - 2.0 * (range[1].1 - range[1].0) / (bins as f64 - 4.0),
            moving_width: (range[1].1 - range[1].0) / (bins as f64 - 4.0),
        }
    });
    Ok(Problem {
        field,
        moving,
        samples,
        to_index,
        to_index_t: transpose3(&to_index),
        metric: params.metric,
        scale: var,
        bending_weight: params.bending_weight,
        histogram,
    })
}

/// The mean and largest distance (mm) between two displacement fields over the voxels where
/// `mask` is true.
pub fn field_error(a: &[[f32; 3]], b: &[[f32; 3]], mask: &[bool]) -> (f64, f64, usize) {
    let (sum, max, n) = a
        .par_iter()
        .zip(b)
        .zip(mask)
        .filter(|(_, &m)| m)
        .map(|((u, v), _)| {
            let d = ((u[0] - v[0]).powi(2) + (u[1] - v[1]).powi(2) + (u[2] - v[2]).powi(2)).sqrt()
                as f64;
            (d, d, 1usize)
        })
        .reduce(
            || (0.0, 0.0, 0),
            |x, y| (x.0 + y.0, x.1.max(y.1), x.2 + y.2),
        );
    (sum / n.max(1) as f64, max, n)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A smooth synthetic "head": an ellipsoid with inner structure, 2 mm voxels.
    fn phantom() -> Image {
        let dims = [40, 40, 32];
        let affine = [
            [2.0, 0.0, 0.0, -40.0],
            [0.0, 2.0, 0.0, -40.0],
            [0.0, 0.0, 2.0, -32.0],
        ];
        let mut data = Vec::new();
        for k in 0..dims[2] {
            for j in 0..dims[1] {
                for i in 0..dims[0] {
                    let x = [
                        2.0 * i as f64 - 40.0,
                        2.0 * j as f64 - 40.0,
                        2.0 * k as f64 - 32.0,
                    ];
                    let r = ((x[0] / 30.0).powi(2) + (x[1] / 32.0).powi(2) + (x[2] / 26.0).powi(2))
                        .sqrt();
                    let body = 1000.0 / (1.0 + ((r - 1.0) * 12.0).exp());
                    let texture =
                        300.0 * (x[0] / 7.0).sin() * (x[1] / 9.0).cos() * (x[2] / 8.0).sin();
                    data.push((body + texture * body / 1000.0 - 1000.0) as f32);
                }
            }
        }
        Image::new(dims, affine, data).unwrap()
    }

    fn true_warp(x: Vec3) -> Vec3 {
        let g = (-(x[0] * x[0] + x[1] * x[1] + x[2] * x[2]) / (2.0 * 25.0 * 25.0)).exp();
        [2.5 * g, -1.5 * g * (x[2] / 20.0).cos(), 1.0 * g]
    }

    #[test]
    fn subdivision_keeps_the_field() {
        let image = phantom();
        let mut field = BSplineField::new(&image, 24.0);
        let mut rng = Rng::new(7);
        for c in &mut field.coefficients {
            *c = [0, 1, 2].map(|_| rng.uniform(-3.0, 3.0));
        }
        let fine = field.refined();
        for _ in 0..100 {
            let x =
                image.index_to_ras([0, 1, 2].map(|a| rng.uniform(0.0, (image.dims[a] - 1) as f64)));
            let (a, b) = (field.displacement(x), fine.displacement(x));
            for r in 0..3 {
                assert!((a[r] - b[r]).abs() < 1e-9, "{a:?} vs {b:?}");
            }
        }
    }

    #[test]
    fn gradient_matches_finite_differences() {
        let fixed = phantom();
        let moving = fixed.warped(&fixed, true_warp);
        for metric in [Metric::MeanSquares, Metric::MattesMutualInformation] {
            let field = BSplineField::new(&fixed, 20.0);
            let params = Params {
                metric,
                bending_weight: 0.1,
                ..Params::default()
            };
            let range = intensity_range(&fixed, &moving);
            let problem = build_problem(&field, &fixed, &moving, &params, range, 0).unwrap();
            let mut rng = Rng::new(11);
            let coef: Vec<f64> = (0..3 * field.coefficients.len())
                .map(|_| rng.uniform(-1.0, 1.0))
                .collect();
            let (_, grad) = problem.objective(&coef);
            let worst = (0..grad.len())
                .max_by(|&a, &b| grad[a].abs().total_cmp(&grad[b].abs()))
                .unwrap();
            let h = 1e-4;
            let mut plus = coef.clone();
            plus[worst] += h;
            let mut minus = coef.clone();
            minus[worst] -= h;
            let fd = (problem.objective(&plus).0 - problem.objective(&minus).0) / (2.0 * h);
            assert!(
                (fd - grad[worst]).abs() < 0.05 * grad[worst].abs(),
                "{metric:?}: analytic {} vs finite difference {fd}",
                grad[worst]
            );
        }
    }

    #[test]
    fn recovers_a_known_warp() {
        let fixed0 = phantom();
        let moving = fixed0.clone();
        let fixed = moving.warped(&fixed0, true_warp);
        let params = Params {
            grid_spacing: 12.0,
            levels: 2,
            ..Params::default()
        };
        let (field, outcome) = register(&fixed, &moving, &params, |_, _| {}).unwrap();
        assert!(outcome.final_similarity < outcome.initial_similarity);
        let got = field.dense(&fixed);
        let truth: Vec<[f32; 3]> = (0..fixed.data.len())
            .map(|f| {
                let (i, j, k) = (f % 40, (f / 40) % 40, f / 1600);
                true_warp(fixed.index_to_ras([i as f64, j as f64, k as f64])).map(|v| v as f32)
            })
            .collect();
        let mask: Vec<bool> = fixed.data.iter().map(|&v| v > -500.0).collect();
        let zero = vec![[0f32; 3]; truth.len()];
        let (before, _, _) = field_error(&zero, &truth, &mask);
        let (after, _, _) = field_error(&got, &truth, &mask);
        assert!(
            after < 0.5 && after < 0.3 * before,
            "mean error {after} mm (before {before} mm)"
        );
    }
}
