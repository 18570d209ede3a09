//! Interpolation of the reduced coordinates over the inputs.
//!
//! * One input: a cubic spline with **not-a-knot** ends. FE responses to a load or a thread
//!   tension are smooth but not linear (stiffening, contact), so a C² cubic is the natural choice;
//!   not-a-knot keeps fourth-order accuracy up to the ends of the range (it reproduces any cubic
//!   exactly) where a natural spline forces zero curvature at the ends, which a stiffening
//!   response does not have; a monotone (PCHIP) cubic is only third order and its monotonicity
//!   is not a property of the reduced coordinates. 3 samples give the parabola, 2 the line.
//! * Several inputs: polyharmonic cubic radial basis functions `phi(r) = r^3` with a linear
//!   polynomial tail, on inputs scaled to [0, 1] per input. It needs no grid (the greedy trainer
//!   places samples where the error is), has no shape parameter to tune, reproduces linear
//!   responses exactly and is the minimal-energy (smoothest) interpolant of its class. The same
//!   over each input log-warped (as the one-input spline can be) follows responses that stiffen
//!   in every input, the thread forces.
//!
//! * One input with slopes: piecewise cubic **Hermite** through the values and the derivatives
//!   at the samples (from the full model's load sensitivities), optionally over the same log
//!   warp. A value-only cubic through 7 samples of the stiffening thread response misses the
//!   tolerance whatever the warp; with the slopes each piece is fixed by its own two ends.
//!
//! * Several inputs with slopes: the same cubic RBF, **Hermite-Birkhoff** (gradient-enhanced):
//!   besides the values, the interpolant matches the gradient at every sample (one load
//!   sensitivity per input and sample from the full model), with one more basis function per
//!   sample and input, the kernel's derivative towards that input, `-3 r (x_k - c_k)`. With the
//!   `d + 1` data per sample a sample does the work of several in the far corners of the box
//!   where few samples lie.
//!
//! All are built once (a small dense solve, `samples + inputs + 1` unknowns at most) by
//! [`Interpolant::new`] and evaluated in `O(samples * outputs)` without allocation.

use nalgebra::DMatrix;

mod cubic;
mod rbf;

use cubic::{cubic_max_abs, hermite, spline};
use rbf::{hermite_rbf, hermite_rbf_evaluate, rbf, rbf_evaluate};

use super::format::{InputSpec, InterpolationData, InterpolationKind};
use super::RomError;

/// A prepared interpolant of `outputs` values over the inputs.
#[derive(Clone, Debug)]
pub struct Interpolant {
    outputs: usize,
    lows: Vec<f64>,
    spans: Vec<f64>,
    /// The change of variable of every scaled input, if any.
    warp: Option<LogWarp>,
    method: Method,
}

/// `w(s) = ln(1 + s / c) / ln(1 + 1 / c)`: maps [0, 1] onto [0, 1], monotone, steep near 0 for
/// a small `c` and the identity as `c` grows.
#[derive(Clone, Copy, Debug)]
struct LogWarp {
    inverse_scale: f64,
    normalisation: f64,
}

impl LogWarp {
    fn new(scale: f64) -> Result<Self, RomError> {
        if !(scale.is_finite() && scale > 0.0) {
            return Err(RomError::Usage(format!(
                "log warp scale {scale}: it must be positive"
            )));
        }
        Ok(LogWarp {
            inverse_scale: 1.0 / scale,
            normalisation: 1.0 / (1.0 / scale).ln_1p(),
        })
    }

    /// `dw/ds` at `s` (for carrying slopes through the warp).
    fn derivative(&self, s: f64) -> f64 {
        self.normalisation * self.inverse_scale / (1.0 + s * self.inverse_scale)
    }

    fn apply(&self, s: f64) -> f64 {
        // Below 0 (an input clamped by the caller never is) the logarithm is kept finite.
        (s.max(-0.5 / self.inverse_scale) * self.inverse_scale).ln_1p() * self.normalisation
    }

    /// The `s` that [`LogWarp::apply`] maps to `w`.
    fn invert(&self, w: f64) -> f64 {
        (w / self.normalisation).exp_m1() / self.inverse_scale
    }
}

fn warp_of(warp: Option<LogWarp>, s: f64) -> f64 {
    warp.map_or(s, |w| w.apply(s))
}

#[derive(Clone, Debug)]
enum Method {
    /// Knots (scaled) and, per interval and output, `a + b t + c t^2 + d t^3` in `t = x - knot`.
    Spline {
        knots: Vec<f64>,
        coefficients: Vec<[f64; 4]>,
    },
    /// Centres (scaled, sample after sample), weights (sample after sample, `outputs` each) and
    /// the linear tail (`inputs + 1` rows of `outputs`: constant first).
    Rbf {
        centres: Vec<f64>,
        weights: Vec<f64>,
        tail: Vec<f64>,
    },
    /// As [`Method::Rbf`], with per centre `1 + inputs` blocks of `outputs` weights: the
    /// kernel's, then the kernel's derivative towards each input's.
    HermiteRbf {
        centres: Vec<f64>,
        weights: Vec<f64>,
        tail: Vec<f64>,
    },
}

impl Interpolant {
    /// Builds the interpolant through `values` (`samples * outputs`, sample after sample) at
    /// `samples` (`samples * inputs.len()`, input units).
    pub fn new(
        kind: InterpolationKind,
        inputs: &[InputSpec],
        samples: &[f64],
        values: &[f64],
        outputs: usize,
    ) -> Result<Self, RomError> {
        let d = inputs.len();
        if d == 0 || samples.is_empty() || samples.len() % d != 0 {
            return Err(RomError::Usage(format!(
                "{} sample values for {d} inputs",
                samples.len()
            )));
        }
        let count = samples.len() / d;
        if values.len() != count * outputs {
            return Err(RomError::Usage(format!(
                "{} values for {count} samples of {outputs} outputs",
                values.len()
            )));
        }
        let (lows, spans, scaled) = scaled_to_unit(inputs, samples);
        let warp = warp_for(kind)?;
        let method = match kind {
            InterpolationKind::RbfCubicLinear
            | InterpolationKind::RbfCubicLinearLogWarped { .. } => {
                let warped: Vec<f64> = scaled.iter().map(|&s| warp_of(warp, s)).collect();
                rbf(&warped, d, values, outputs)?
            }
            InterpolationKind::RbfCubicHermite
            | InterpolationKind::RbfCubicHermiteLogWarped { .. } => {
                return Err(RomError::Usage(
                    "the Hermite RBF needs the slopes at the samples: use Interpolant::hermite"
                        .into(),
                ))
            }
            _ if d != 1 => {
                return Err(RomError::Usage(format!(
                    "the cubic spline interpolates one input, not {d}"
                )))
            }
            InterpolationKind::CubicHermite | InterpolationKind::CubicHermiteLogWarped { .. } => {
                return Err(RomError::Usage(
                    "the Hermite cubic needs the slopes at the samples: use Interpolant::hermite"
                        .into(),
                ))
            }
            _ => {
                let warped: Vec<f64> = scaled.iter().map(|&s| warp_of(warp, s)).collect();
                spline(&warped, values, outputs)?
            }
        };
        Ok(Interpolant {
            outputs,
            lows,
            spans,
            warp,
            method,
        })
    }

    /// The interpolant a ROM file describes: its kind, samples, values and (Hermite) slopes.
    pub fn from_data(
        kind: InterpolationKind,
        inputs: &[InputSpec],
        data: &InterpolationData,
        outputs: usize,
    ) -> Result<Self, RomError> {
        if kind.has_slopes() {
            Self::hermite(
                kind,
                inputs,
                &data.samples,
                &data.coordinates,
                &data.slopes,
                outputs,
            )
        } else {
            Self::new(kind, inputs, &data.samples, &data.coordinates, outputs)
        }
    }

    /// The Hermite interpolant through `values` (`samples * outputs`) and `slopes` (derivatives
    /// per input unit: per sample, input after input, `outputs` each) at `samples` (`samples *
    /// inputs`, input units): the piecewise cubic for one input (two samples at least), the
    /// Hermite RBF for any number (`inputs + 1` samples at least).
    pub fn hermite(
        kind: InterpolationKind,
        inputs: &[InputSpec],
        samples: &[f64],
        values: &[f64],
        slopes: &[f64],
        outputs: usize,
    ) -> Result<Self, RomError> {
        let d = inputs.len();
        if !kind.has_slopes() || d == 0 || (d != 1 && !kind.is_rbf()) {
            return Err(RomError::Usage(format!(
                "Hermite interpolation of {d} inputs as {kind:?}: a Hermite kind, the cubic for one input"
            )));
        }
        let count = samples.len() / d;
        let least = if kind.is_rbf() { d + 1 } else { 2 };
        if count < least
            || samples.len() != count * d
            || values.len() != count * outputs
            || slopes.len() != count * d * outputs
        {
            return Err(RomError::Usage(format!(
                "{count} samples ({least} at least), {} values and {} slopes for {d} inputs and {outputs} outputs",
                values.len(),
                slopes.len()
            )));
        }
        let (lows, spans, scaled) = scaled_to_unit(inputs, samples);
        let warp = warp_for(kind)?;
        let warped: Vec<f64> = scaled.iter().map(|&s| warp_of(warp, s)).collect();
        // dy/dw = dy/dx * dx/ds / (dw/ds): the slopes in the variables the interpolant is built in.
        let per_w: Vec<f64> = (0..count * d)
            .flat_map(|ik| {
                let dw_ds = warp.map_or(1.0, |w| w.derivative(scaled[ik]));
                let factor = spans[ik % d] / dw_ds;
                slopes[ik * outputs..(ik + 1) * outputs]
                    .iter()
                    .map(move |&m| m * factor)
            })
            .collect();
        let method = if kind.is_rbf() {
            hermite_rbf(&warped, d, values, &per_w, outputs)?
        } else {
            hermite(&warped, values, &per_w, outputs)?
        };
        Ok(Interpolant {
            outputs,
            lows,
            spans,
            warp,
            method,
        })
    }

    pub fn input_count(&self) -> usize {
        self.lows.len()
    }

    pub fn output_count(&self) -> usize {
        self.outputs
    }

    /// The interpolated values at `x` (input units; the caller clamps to the range). `out` must
    /// hold `output_count()` values.
    pub fn evaluate(&self, x: &[f64], out: &mut [f64]) {
        if self.outputs == 0 {
            return;
        }
        let d = self.lows.len();
        match &self.method {
            Method::Spline {
                knots,
                coefficients,
            } => {
                let s = warp_of(self.warp, (x[0] - self.lows[0]) / self.spans[0]);
                let intervals = coefficients.len() / self.outputs;
                let i = knots
                    .partition_point(|&k| k <= s)
                    .saturating_sub(1)
                    .min(intervals - 1);
                let t = s - knots[i];
                let row = &coefficients[i * self.outputs..(i + 1) * self.outputs];
                for (o, c) in out.iter_mut().zip(row) {
                    *o = c[0] + t * (c[1] + t * (c[2] + t * c[3]));
                }
            }
            Method::Rbf { .. } | Method::HermiteRbf { .. } => {
                let mut scaled = [0.0f64; 16];
                let scaled = if d <= 16 {
                    &mut scaled[..d]
                } else {
                    return self.evaluate_many(x, out);
                };
                for (k, s) in scaled.iter_mut().enumerate() {
                    *s = warp_of(self.warp, (x[k] - self.lows[k]) / self.spans[k]);
                }
                self.rbf_at(scaled, out);
            }
        }
    }

    /// Either RBF at the warped scaled inputs `w`.
    fn rbf_at(&self, w: &[f64], out: &mut [f64]) {
        match &self.method {
            Method::Rbf {
                centres,
                weights,
                tail,
            } => rbf_evaluate(w, centres, weights, tail, self.outputs, out),
            Method::HermiteRbf {
                centres,
                weights,
                tail,
            } => hermite_rbf_evaluate(w, centres, weights, tail, self.outputs, out),
            Method::Spline { .. } => {}
        }
    }

    /// An upper estimate of `max |value|` per output over the whole input box. Exact for the
    /// spline (the extrema of each cubic piece); for the RBF sampled on a grid of about 20,000
    /// points plus the samples, with a 5% margin for the peaks between grid points.
    pub fn max_abs_over_box(&self) -> Vec<f64> {
        let mut best = vec![0.0f64; self.outputs];
        if self.outputs == 0 {
            return best;
        }
        match &self.method {
            Method::Spline {
                knots,
                coefficients,
            } => {
                let intervals = coefficients.len() / self.outputs;
                for i in 0..intervals {
                    let from = if i == 0 {
                        0.0f64.min(knots[0])
                    } else {
                        knots[i]
                    };
                    let to = if i + 1 == intervals {
                        1.0f64.max(knots[knots.len() - 1])
                    } else {
                        knots[i + 1]
                    };
                    let (from, to) = (from - knots[i], to - knots[i]);
                    for (o, c) in coefficients[i * self.outputs..(i + 1) * self.outputs]
                        .iter()
                        .enumerate()
                    {
                        best[o] = best[o].max(cubic_max_abs(c, from, to));
                    }
                }
            }
            Method::Rbf { centres, .. } | Method::HermiteRbf { centres, .. } => {
                let d = self.lows.len();
                let per_axis = ((20_000f64).powf(1.0 / d as f64).floor() as usize).clamp(2, 200);
                let total = per_axis.saturating_pow(d as u32).min(1 << 20);
                let mut out = vec![0.0; self.outputs];
                let mut x = vec![0.0; d];
                let mut visit = |scaled: &[f64], best: &mut [f64]| {
                    for k in 0..d {
                        x[k] = self.lows[k] + scaled[k] * self.spans[k];
                    }
                    self.evaluate(&x, &mut out);
                    for (b, v) in best.iter_mut().zip(&out) {
                        *b = b.max(v.abs());
                    }
                };
                let mut scaled = vec![0.0; d];
                for index in 0..total {
                    let mut rest = index;
                    for s in scaled.iter_mut() {
                        *s = (rest % per_axis) as f64 / (per_axis - 1) as f64;
                        rest /= per_axis;
                    }
                    visit(&scaled, &mut best);
                }
                for centre in centres.chunks_exact(d) {
                    // The centres are stored warped; `visit` takes scaled inputs.
                    let unwarped: Vec<f64> = centre
                        .iter()
                        .map(|&w| self.warp.map_or(w, |warp| warp.invert(w)))
                        .collect();
                    visit(&unwarped, &mut best);
                }
                for b in best.iter_mut() {
                    *b *= 1.05;
                }
            }
        }
        best
    }

    /// The RBF path for more than 16 inputs (allocates).
    fn evaluate_many(&self, x: &[f64], out: &mut [f64]) {
        let scaled: Vec<f64> = (0..self.lows.len())
            .map(|k| warp_of(self.warp, (x[k] - self.lows[k]) / self.spans[k]))
            .collect();
        self.rbf_at(&scaled, out);
    }
}

/// Each input's lower end and span, and the samples (sample after sample) scaled to [0, 1].
fn scaled_to_unit(inputs: &[InputSpec], samples: &[f64]) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let d = inputs.len();
    let lows: Vec<f64> = inputs.iter().map(|i| i.min).collect();
    let spans: Vec<f64> = inputs.iter().map(|i| i.max - i.min).collect();
    let scaled = samples
        .iter()
        .enumerate()
        .map(|(i, &x)| (x - lows[i % d]) / spans[i % d])
        .collect();
    (lows, spans, scaled)
}

fn degenerate(message: impl Into<String>) -> RomError {
    RomError::Degenerate(message.into())
}

fn warp_for(kind: InterpolationKind) -> Result<Option<LogWarp>, RomError> {
    match kind {
        InterpolationKind::CubicSplineLogWarped { scale }
        | InterpolationKind::CubicHermiteLogWarped { scale }
        | InterpolationKind::RbfCubicLinearLogWarped { scale }
        | InterpolationKind::RbfCubicHermiteLogWarped { scale } => Ok(Some(LogWarp::new(scale)?)),
        _ => Ok(None),
    }
}

/// Solves `a x = rhs` and checks the residual, so that a nearly singular system (samples on a
/// plane for the RBF tail, say) is an error instead of a wild interpolant.
fn solve_checked(a: DMatrix<f64>, rhs: DMatrix<f64>, what: &str) -> Result<DMatrix<f64>, RomError> {
    let lu = a.clone().lu();
    let solution = lu.solve(&rhs).ok_or_else(|| {
        degenerate(format!(
            "the {what} system is singular (degenerate samples)"
        ))
    })?;
    let residual = &a * &solution - &rhs;
    let scale = rhs.amax().max(f64::MIN_POSITIVE) * (1.0 + a.amax());
    let finite = solution.iter().all(|v| v.is_finite());
    if !finite || residual.amax() > 1e-8 * scale {
        return Err(degenerate(format!(
            "the {what} system is ill-conditioned (samples nearly on a plane or too close together)"
        )));
    }
    Ok(solution)
}
