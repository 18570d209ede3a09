//! The one-input interpolants: the not-a-knot cubic spline and the piecewise cubic Hermite,
//! both stored as one cubic per interval (`Method::Spline`).

use nalgebra::DMatrix;

use super::{degenerate, solve_checked, Method};
use crate::rom::RomError;

/// `max |a + b t + c t^2 + d t^3|` over `[from, to]`: the ends and the roots of the derivative.
pub(super) fn cubic_max_abs(c: &[f64; 4], from: f64, to: f64) -> f64 {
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
pub(super) fn hermite(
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
pub(super) fn spline(
    knots_unsorted: &[f64],
    values: &[f64],
    outputs: usize,
) -> Result<Method, RomError> {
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
