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
//! All are built once (a small dense solve, `samples + inputs + 1` unknowns at most) by
//! [`Interpolant::new`] and evaluated in `O(samples * outputs)` without allocation.

use nalgebra::DMatrix;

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
        let lows: Vec<f64> = inputs.iter().map(|i| i.min).collect();
        let spans: Vec<f64> = inputs.iter().map(|i| i.max - i.min).collect();
        let scaled: Vec<f64> = samples
            .iter()
            .enumerate()
            .map(|(i, &x)| (x - lows[i % d]) / spans[i % d])
            .collect();
        let warp = warp_for(kind)?;
        let method = match kind {
            InterpolationKind::RbfCubicLinear
            | InterpolationKind::RbfCubicLinearLogWarped { .. } => {
                let warped: Vec<f64> = scaled.iter().map(|&s| warp_of(warp, s)).collect();
                rbf(&warped, d, values, outputs)?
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

    /// The piecewise cubic Hermite interpolant of one input through `values` and `slopes`
    /// (derivatives per input unit; `samples * outputs` each) at `samples` (input units), two
    /// samples at least (one interval).
    pub fn hermite(
        kind: InterpolationKind,
        inputs: &[InputSpec],
        samples: &[f64],
        values: &[f64],
        slopes: &[f64],
        outputs: usize,
    ) -> Result<Self, RomError> {
        if !kind.has_slopes() || inputs.len() != 1 {
            return Err(RomError::Usage(format!(
                "Hermite interpolation of {} inputs as {kind:?}: one input, a Hermite kind",
                inputs.len()
            )));
        }
        let count = samples.len();
        if count < 2 || values.len() != count * outputs || slopes.len() != count * outputs {
            return Err(RomError::Usage(format!(
                "{count} samples (two at least), {} values and {} slopes for {outputs} outputs",
                values.len(),
                slopes.len()
            )));
        }
        let (low, span) = (inputs[0].min, inputs[0].max - inputs[0].min);
        let warp = warp_for(kind)?;
        let scaled: Vec<f64> = samples.iter().map(|&x| (x - low) / span).collect();
        let warped: Vec<f64> = scaled.iter().map(|&s| warp_of(warp, s)).collect();
        // dy/dw = dy/dx * dx/ds / (dw/ds): the slopes in the variable the cubic is built in.
        let per_w: Vec<f64> = (0..count)
            .flat_map(|i| {
                let dw_ds = warp.map_or(1.0, |w| w.derivative(scaled[i]));
                slopes[i * outputs..(i + 1) * outputs]
                    .iter()
                    .map(move |&m| m * span / dw_ds)
            })
            .collect();
        Ok(Interpolant {
            outputs,
            lows: vec![low],
            spans: vec![span],
            warp,
            method: hermite(&warped, values, &per_w, outputs)?,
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
            Method::Rbf {
                centres,
                weights,
                tail,
            } => {
                let mut scaled = [0.0f64; 16];
                let scaled = if d <= 16 {
                    &mut scaled[..d]
                } else {
                    return self.evaluate_many(x, out);
                };
                for (k, s) in scaled.iter_mut().enumerate() {
                    *s = warp_of(self.warp, (x[k] - self.lows[k]) / self.spans[k]);
                }
                rbf_evaluate(scaled, centres, weights, tail, self.outputs, out);
            }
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
            Method::Rbf { centres, .. } => {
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
        if let Method::Rbf {
            centres,
            weights,
            tail,
        } = &self.method
        {
            let scaled: Vec<f64> = (0..self.lows.len())
                .map(|k| warp_of(self.warp, (x[k] - self.lows[k]) / self.spans[k]))
                .collect();
            rbf_evaluate(&scaled, centres, weights, tail, self.outputs, out);
        }
    }
}

fn rbf_evaluate(
    x: &[f64],
    centres: &[f64],
    weights: &[f64],
    tail: &[f64],
    outputs: usize,
    out: &mut [f64],
) {
    let d = x.len();
    out[..outputs].copy_from_slice(&tail[..outputs]);
    for (k, &xk) in x.iter().enumerate() {
        let row = &tail[(k + 1) * outputs..(k + 2) * outputs];
        for (o, &t) in out.iter_mut().zip(row) {
            *o += t * xk;
        }
    }
    for (centre, w) in centres.chunks_exact(d).zip(weights.chunks_exact(outputs)) {
        let r2: f64 = centre
            .iter()
            .zip(x)
            .map(|(c, xi)| (c - xi) * (c - xi))
            .sum();
        let phi = r2 * r2.sqrt();
        for (o, &wi) in out.iter_mut().zip(w) {
            *o += wi * phi;
        }
    }
}

/// `max |a + b t + c t^2 + d t^3|` over `[from, to]`: the ends and the roots of the derivative.
fn cubic_max_abs(c: &[f64; 4], from: f64, to: f64) -> f64 {
    let value = |t: f64| (c[0] + t * (c[1] + t * (c[2] + t * c[3]))).abs();
    let mut best = value(from).max(value(to));
    // Derivative b + 2c t + 3d t^2.
    let (qa, qb, qc) = (3.0 * c[3], 2.0 * c[2], c[1]);
    let mut roots = [f64::NAN; 2];
    if qa.abs() > 1e-300 {
        let disc = qb * qb - 4.0 * qa * qc;
        if disc >= 0.0 {
            let sq = disc.sqrt();
            roots = [(-qb - sq) / (2.0 * qa), (-qb + sq) / (2.0 * qa)];
        }
    } else if qb.abs() > 1e-300 {
        roots[0] = -qc / qb;
    }
    for t in roots {
        if t > from && t < to {
            best = best.max(value(t));
        }
    }
    best
}

fn degenerate(message: impl Into<String>) -> RomError {
    RomError::Degenerate(message.into())
}

fn warp_for(kind: InterpolationKind) -> Result<Option<LogWarp>, RomError> {
    match kind {
        InterpolationKind::CubicSplineLogWarped { scale }
        | InterpolationKind::CubicHermiteLogWarped { scale }
        | InterpolationKind::RbfCubicLinearLogWarped { scale } => Ok(Some(LogWarp::new(scale)?)),
        _ => Ok(None),
    }
}

/// Knots sorted, checked distinct; the order of the samples they came from.
fn sorted_knots(knots_unsorted: &[f64]) -> Result<(Vec<f64>, Vec<usize>), RomError> {
    let mut order: Vec<usize> = (0..knots_unsorted.len()).collect();
    order.sort_by(|&a, &b| knots_unsorted[a].total_cmp(&knots_unsorted[b]));
    let knots: Vec<f64> = order.iter().map(|&i| knots_unsorted[i]).collect();
    if let Some(w) = knots.windows(2).find(|w| w[1] - w[0] <= 1e-12) {
        return Err(degenerate(format!(
            "two samples at the same input value (scaled {}): a spline needs distinct samples",
            w[0]
        )));
    }
    Ok((knots, order))
}

/// Per interval and output, the cubic in `t = w - w_i` with the given values and slopes (in
/// `w`) at both ends: the same piecewise form as the spline, so evaluation is shared.
fn hermite(
    knots_unsorted: &[f64],
    values: &[f64],
    slopes: &[f64],
    outputs: usize,
) -> Result<Method, RomError> {
    let (knots, order) = sorted_knots(knots_unsorted)?;
    let at = |data: &[f64], i: usize, o: usize| data[order[i] * outputs + o];
    let mut coefficients = Vec::with_capacity((knots.len() - 1) * outputs);
    for i in 0..knots.len() - 1 {
        let h = knots[i + 1] - knots[i];
        for o in 0..outputs {
            let (y0, y1) = (at(values, i, o), at(values, i + 1, o));
            let (m0, m1) = (at(slopes, i, o), at(slopes, i + 1, o));
            let secant = (y1 - y0) / h;
            coefficients.push([
                y0,
                m0,
                (3.0 * secant - 2.0 * m0 - m1) / h,
                (m0 + m1 - 2.0 * secant) / (h * h),
            ]);
        }
    }
    Ok(Method::Spline {
        knots,
        coefficients,
    })
}

/// Second derivatives of the not-a-knot spline at the knots, one column per output.
fn spline(knots_unsorted: &[f64], values: &[f64], outputs: usize) -> Result<Method, RomError> {
    let n = knots_unsorted.len();
    let (knots, order) = sorted_knots(knots_unsorted)?;
    let y = |i: usize, o: usize| values[order[i] * outputs + o];
    if n == 1 {
        let coefficients = (0..outputs).map(|o| [y(0, o), 0.0, 0.0, 0.0]).collect();
        return Ok(Method::Spline {
            knots,
            coefficients,
        });
    }
    let h: Vec<f64> = knots.windows(2).map(|w| w[1] - w[0]).collect();
    let curvature = spline_second_derivatives(&h, n, outputs, &y)?;
    let mut coefficients = Vec::with_capacity((n - 1) * outputs);
    for i in 0..n - 1 {
        for o in 0..outputs {
            let (m0, m1) = (curvature[(i, o)], curvature[(i + 1, o)]);
            let (y0, y1) = (y(i, o), y(i + 1, o));
            coefficients.push([
                y0,
                (y1 - y0) / h[i] - h[i] * (2.0 * m0 + m1) / 6.0,
                m0 / 2.0,
                (m1 - m0) / (6.0 * h[i]),
            ]);
        }
    }
    Ok(Method::Spline {
        knots,
        coefficients,
    })
}

fn spline_second_derivatives(
    h: &[f64],
    n: usize,
    outputs: usize,
    y: &dyn Fn(usize, usize) -> f64,
) -> Result<DMatrix<f64>, RomError> {
    if n == 2 {
        return Ok(DMatrix::zeros(2, outputs));
    }
    let mut a = DMatrix::<f64>::zeros(n, n);
    let mut rhs = DMatrix::<f64>::zeros(n, outputs);
    for i in 1..n - 1 {
        a[(i, i - 1)] = h[i - 1];
        a[(i, i)] = 2.0 * (h[i - 1] + h[i]);
        a[(i, i + 1)] = h[i];
        for o in 0..outputs {
            rhs[(i, o)] =
                6.0 * ((y(i + 1, o) - y(i, o)) / h[i] - (y(i, o) - y(i - 1, o)) / h[i - 1]);
        }
    }
    if n == 3 {
        // One cubic through three points is not unique: take the parabola (constant curvature).
        a[(0, 0)] = 1.0;
        a[(0, 1)] = -1.0;
        a[(2, 1)] = -1.0;
        a[(2, 2)] = 1.0;
    } else {
        // Not-a-knot: the third derivative is continuous at the second and the last-but-one knot.
        a[(0, 0)] = h[1];
        a[(0, 1)] = -(h[0] + h[1]);
        a[(0, 2)] = h[0];
        a[(n - 1, n - 3)] = h[n - 2];
        a[(n - 1, n - 2)] = -(h[n - 3] + h[n - 2]);
        a[(n - 1, n - 1)] = h[n - 3];
    }
    solve_checked(a, rhs, "spline")
}

fn rbf(centres: &[f64], d: usize, values: &[f64], outputs: usize) -> Result<Method, RomError> {
    let s = centres.len() / d;
    if s < d + 1 {
        return Err(degenerate(format!(
            "{s} samples for {d} inputs: radial basis functions with a linear tail need at least {}",
            d + 1
        )));
    }
    let point = |i: usize| &centres[i * d..(i + 1) * d];
    for i in 0..s {
        for j in 0..i {
            let r2: f64 = point(i)
                .iter()
                .zip(point(j))
                .map(|(a, b)| (a - b) * (a - b))
                .sum();
            if r2 <= 1e-24 {
                return Err(degenerate(format!(
                    "samples {j} and {i} are at the same inputs"
                )));
            }
        }
    }
    let size = s + d + 1;
    let mut a = DMatrix::<f64>::zeros(size, size);
    let mut rhs = DMatrix::<f64>::zeros(size, outputs);
    for i in 0..s {
        for j in 0..s {
            let r2: f64 = point(i)
                .iter()
                .zip(point(j))
                .map(|(a, b)| (a - b) * (a - b))
                .sum();
            a[(i, j)] = r2 * r2.sqrt();
        }
        a[(i, s)] = 1.0;
        a[(s, i)] = 1.0;
        for k in 0..d {
            a[(i, s + 1 + k)] = point(i)[k];
            a[(s + 1 + k, i)] = point(i)[k];
        }
        for o in 0..outputs {
            rhs[(i, o)] = values[i * outputs + o];
        }
    }
    let solution = solve_checked(a, rhs, "radial basis function")?;
    let mut weights = Vec::with_capacity(s * outputs);
    for i in 0..s {
        weights.extend((0..outputs).map(|o| solution[(i, o)]));
    }
    let mut tail = Vec::with_capacity((d + 1) * outputs);
    for k in 0..=d {
        tail.extend((0..outputs).map(|o| solution[(s + k, o)]));
    }
    Ok(Method::Rbf {
        centres: centres.to_vec(),
        weights,
        tail,
    })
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
