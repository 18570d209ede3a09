//! The fixed plan of a multi-input ROM training: which inputs are solved, in which order.
//!
//! The box's corners and centre first (the axis ends for more than three inputs), then points on
//! and just above its faces, then the Halton sequence. A thread force's Halton coordinates are
//! drawn from an even mixture of the uniform density in `u` and the uniform density in
//! `ln(1 + u / c)` ([`FORCE_PLAN_WARP`]), so that the points crowd towards 0 N, where a thread
//! takes up its pull, without leaving the high forces bare. The plan depends on the inputs' names
//! and ranges only, so shards on several machines ([`super::train::Shard`]) agree on it, and a work
//! directory keyed by input values is reused by any later, larger budget. Inputs are in their
//! own units (N, mm, degrees, 0..1); the points are built in the unit box and scaled.

use super::format::InputSpec;

fn scale(inputs: &[InputSpec], unit: &[f64]) -> Vec<f64> {
    unit.iter()
        .zip(inputs)
        .map(|(u, s)| s.min + u * (s.max - s.min))
        .collect()
}

/// The initial training points (input units).
pub fn initial_points(inputs: &[InputSpec]) -> Vec<Vec<f64>> {
    let d = inputs.len();
    let mut unit: Vec<Vec<f64>> = Vec::new();
    if d == 1 {
        unit.extend([vec![0.0], vec![1.0], vec![0.5]]);
    } else if d <= 3 {
        for corner in 0..(1usize << d) {
            unit.push((0..d).map(|k| ((corner >> k) & 1) as f64).collect());
        }
        unit.push(vec![0.5; d]);
    } else {
        unit.push(vec![0.5; d]);
        for k in 0..d {
            for end in [0.0, 1.0] {
                let mut p = vec![0.5; d];
                p[k] = end;
                unit.push(p);
            }
        }
    }
    unit.iter().map(|u| scale(inputs, u)).collect()
}

fn radical_inverse(mut index: usize, base: usize) -> f64 {
    let mut result = 0.0;
    let mut fraction = 1.0 / base as f64;
    while index > 0 {
        result += (index % base) as f64 * fraction;
        index /= base;
        fraction /= base as f64;
    }
    result
}

const PRIMES: [usize; 16] = [2, 3, 5, 7, 11, 13, 17, 19, 23, 29, 31, 37, 41, 43, 47, 53];

/// Points on each face of the box and near each lower face, for two or three inputs (see
/// `face_points`).
pub const FACE_POINTS_PER_FACE: usize = 3;

/// The scale `c` (in the unit range) of the log warp `w(u) = ln(1 + u / c) / ln(1 + 1 / c)`: a
/// thread force's Halton coordinates (two or more inputs) are drawn from the even mixture of
/// the uniform densities in `u` and in `w`, whose distribution is `(u + w(u)) / 2`
/// (`mixture_quantile`). Why: a thread's response is steepest at small forces (its slope falls
/// like `1 / (1 + F / F0)` with `F0` about a tenth of the range), so points uniform in `u` leave
/// the low forces bare, and points uniform in `w` alone leave the high forces bare (0.38 times
/// the uniform density at the top). The mixture keeps 2.6 times the uniform density at 0 and
/// 0.69 times at the top. The trainer's log-warped RBFs work in coordinates like `w`.
pub const FORCE_PLAN_WARP: f64 = 0.1;

/// The log warp `w(u)` of [`FORCE_PLAN_WARP`].
fn log_warp(u: f64, c: f64) -> f64 {
    (u / c).ln_1p() / (1.0 / c).ln_1p()
}

/// The `q`-quantile (0..1) of the mixture of [`FORCE_PLAN_WARP`]: the `u` where
/// `(u + w(u)) / 2 = q`, by bisection (the distribution increases strictly).
fn mixture_quantile(q: f64, c: f64) -> f64 {
    let (mut low, mut high) = (0.0f64, 1.0f64);
    for _ in 0..60 {
        let mid = 0.5 * (low + high);
        if 0.5 * (mid + log_warp(mid, c)) < q {
            low = mid;
        } else {
            high = mid;
        }
    }
    0.5 * (low + high)
}

/// The warp scale of an input's random validation coordinates (`train::RandomValidation`): a
/// thread force gets [`FORCE_PLAN_WARP`] whatever the number of inputs (its response is
/// steepest near 0 N, so the largest errors are there), other inputs none.
pub(crate) fn validation_warp(input: &InputSpec) -> Option<f64> {
    input.name.ends_with(".force").then_some(FORCE_PLAN_WARP)
}

/// The warp scale of each input's Halton coordinates: thread forces of a plan of two or more
/// inputs get [`FORCE_PLAN_WARP`], other inputs none.
fn warp_for(inputs: &[InputSpec]) -> Vec<Option<f64>> {
    inputs
        .iter()
        .map(|s| (inputs.len() >= 2 && s.name.ends_with(".force")).then_some(FORCE_PLAN_WARP))
        .collect()
}

/// A coordinate `h` (uniform in 0..1) placed by `warp`.
pub(crate) fn warped(h: f64, warp: Option<f64>) -> f64 {
    warp.map_or(h, |c| mixture_quantile(h, c))
}

/// The whole plan: the initial points, the face points, then the Halton sequence (van der
/// Corput for one input) without points already in the plan, `count` points in all.
pub fn plan(inputs: &[InputSpec], count: usize) -> Vec<Vec<f64>> {
    let d = inputs.len();
    let warp = warp_for(inputs);
    let mut unit: Vec<Vec<f64>> = initial_points(inputs)
        .iter()
        .map(|p| {
            p.iter()
                .zip(inputs)
                .map(|(x, s)| (x - s.min) / (s.max - s.min))
                .collect()
        })
        .collect();
    for candidate in face_points(&warp) {
        push_new(&mut unit, candidate);
    }
    let mut index = 1;
    while unit.len() < count {
        let candidate: Vec<f64> = (0..d)
            .map(|k| warped(radical_inverse(index, PRIMES[k % 16]), warp[k]))
            .collect();
        index += 1;
        push_new(&mut unit, candidate);
    }
    unit.truncate(count);
    unit.iter().map(|u| scale(inputs, u)).collect()
}

/// A plane just above each lower face (unit box), planned like a face: a thread's response is
/// steepest in its first newton, where the tissue takes up the pull, which the faces alone leave
/// bare.
const NEAR_LOWER_FACE: f64 = 0.025;

/// Points on the faces of the unit box (one input at its minimum or maximum, the others from
/// the Halton sequence of one dimension less, warped by `warp` as in [`plan`]), and on the planes
/// [`NEAR_LOWER_FACE`] above the lower faces, [`FACE_POINTS_PER_FACE`] each, taken in turn; none
/// for one input or more than three. Why: a thread's response is steepest near 0 N, and the
/// interior Halton points leave the faces bare, where the interpolant is then worst.
fn face_points(warp: &[Option<f64>]) -> Vec<Vec<f64>> {
    let d = warp.len();
    if !(2..=3).contains(&d) {
        return Vec::new();
    }
    let mut faces: Vec<(usize, f64)> = (0..d).flat_map(|k| [(k, 0.0), (k, 1.0)]).collect();
    faces.extend((0..d).map(|k| (k, NEAR_LOWER_FACE)));
    let mut points = Vec::new();
    for j in 0..FACE_POINTS_PER_FACE {
        for (f, &(fixed, end)) in faces.iter().enumerate() {
            let index = 1 + f * FACE_POINTS_PER_FACE + j;
            let mut others = (0..d - 1).map(|k| radical_inverse(index, PRIMES[k]));
            points.push(
                (0..d)
                    .map(|k| {
                        if k == fixed {
                            end
                        } else {
                            warped(others.next().unwrap_or(0.5), warp[k])
                        }
                    })
                    .collect(),
            );
        }
    }
    points
}

/// Adds `candidate` (unit box) unless the plan already has it.
fn push_new(unit: &mut Vec<Vec<f64>>, candidate: Vec<f64>) {
    let taken = unit.iter().any(|p| {
        p.iter()
            .zip(&candidate)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max)
            < 1e-9
    });
    if !taken {
        unit.push(candidate);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn forces(ranges: &[f64]) -> Vec<InputSpec> {
        ranges
            .iter()
            .enumerate()
            .map(|(k, &max)| InputSpec {
                name: format!("thread{}.force", k + 1),
                unit: "N".into(),
                min: 0.0,
                max,
                default: 0.0,
            })
            .collect()
    }

    #[test]
    fn three_inputs_plan_points_on_and_near_every_face_after_the_corners() {
        let inputs = forces(&[20.0, 20.0, 5.0]);
        let points = plan(&inputs, 40);
        let initial = initial_points(&inputs).len();
        assert_eq!(&points[..initial], &initial_points(&inputs)[..]);
        let faces = 9 * FACE_POINTS_PER_FACE;
        let near = |k: usize| inputs[k].min + NEAR_LOWER_FACE * (inputs[k].max - inputs[k].min);
        let on_bound =
            |p: &[f64], k: usize| p[k] == inputs[k].min || p[k] == inputs[k].max || p[k] == near(k);
        for k in 0..3 {
            for end in [inputs[k].min, inputs[k].max, near(k)] {
                let on_face = points[initial..initial + faces]
                    .iter()
                    .filter(|p| p[k] == end && (0..3).all(|j| j == k || !on_bound(p, j)))
                    .count();
                assert_eq!(on_face, FACE_POINTS_PER_FACE, "input {k} at {end}");
            }
        }
        for p in &points[initial + faces..] {
            assert!((0..3).all(|k| !on_bound(p, k)), "{p:?} is not interior");
        }
        for (i, p) in points.iter().enumerate() {
            assert!(!points[..i].contains(p), "{p:?} twice");
        }
    }

    #[test]
    fn force_coordinates_follow_the_mixture_and_others_are_uniform_in_their_range() {
        let mut inputs = forces(&[20.0, 5.0]);
        inputs.push(InputSpec {
            name: "mandible.advance".into(),
            unit: "mm".into(),
            min: -5.0,
            max: 5.0,
            default: 0.0,
        });
        let points = plan(&inputs, 400);
        let interior = &points[initial_points(&inputs).len() + 9 * FACE_POINTS_PER_FACE..];
        let below = |k: usize, unit: f64| {
            let cut = inputs[k].min + unit * (inputs[k].max - inputs[k].min);
            interior.iter().filter(|p| p[k] < cut).count() as f64 / interior.len() as f64
        };
        let c = FORCE_PLAN_WARP;
        for k in 0..2 {
            for u in [0.02, 0.1, 0.3, 0.6, 0.9] {
                let expected = 0.5 * (u + log_warp(u, c));
                let fraction = below(k, u);
                assert!(
                    (fraction - expected).abs() < 0.03,
                    "force {k} below {u}: {fraction} (mixture {expected})"
                );
            }
        }
        // 2.6 times the uniform density near 0 N, 0.69 times at the top (per unit of range).
        assert!(
            (below(0, 0.02) / 0.02 - 2.5).abs() < 0.4,
            "{}",
            below(0, 0.02)
        );
        assert!(
            ((1.0 - below(0, 0.9)) / 0.1 - 0.7).abs() < 0.15,
            "{}",
            below(0, 0.9)
        );
        for u in [0.1, 0.5, 0.9] {
            let fraction = below(2, u);
            assert!(
                (fraction - u).abs() < 0.03,
                "the bone move below {u}: {fraction}"
            );
        }
        for q in [0.0, 0.25, 0.5, 1.0] {
            let u = mixture_quantile(q, c);
            assert!(
                (0.5 * (u + log_warp(u, c)) - q).abs() < 1e-12,
                "quantile {q}: {u}"
            );
        }
    }

    #[test]
    fn one_input_plans_its_ends_its_middle_then_van_der_corput() {
        let points = plan(&forces(&[20.0]), 6);
        let values: Vec<f64> = points.iter().map(|p| p[0]).collect();
        assert_eq!(values, vec![0.0, 20.0, 10.0, 5.0, 15.0, 2.5]);
    }
}
