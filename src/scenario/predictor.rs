//! The start of each solve of a continuation sweep: an extrapolation of the last states.
//!
//! The polynomial through the last three states (Lagrange form) is exact for a response that
//! is quadratic in the input, but a thread's pull is not: the tissue around the cones stiffens,
//! so the skin moves roughly like `log(1 + F / c)` or `sqrt(F)` near the start of the sweep.
//! The parabola in `F` overshoots there (on the cheek-thread sweep its worst skin node is off by
//! 0.66 mm at 2.4 N and 0.16 mm at 3.2 N; the same parabola in `log(1 + F / 2 N)` by 0.19 and
//! 0.045 mm). Which warp fits is not known beforehand and changes along the sweep, so each
//! prediction first back-tests every candidate warp on the last solved state (predicting it from
//! the ones before) and extrapolates with the one that did best. Units: the input's own; the
//! displacements in mm.

/// A monotone map of the sweep's progress `t >= 0` (the distance from its first value, in
/// steps) in which the response is extrapolated.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Warp {
    /// The input itself.
    Linear,
    /// `sqrt(t)`.
    Sqrt,
    /// `ln(1 + t / c)`, `c` in steps.
    Log(f64),
}

impl Warp {
    /// The candidates, the plain input first (kept on ties).
    const CANDIDATES: [Warp; 5] = [
        Warp::Linear,
        Warp::Sqrt,
        Warp::Log(0.5),
        Warp::Log(2.5),
        Warp::Log(10.0),
    ];

    fn apply(self, t: f64) -> f64 {
        match self {
            Warp::Linear => t,
            Warp::Sqrt => t.sqrt(),
            Warp::Log(c) => (t / c).ln_1p(),
        }
    }
}

/// States the predictor extrapolates from: the parabola through the last three cut the
/// 26-value cheek-thread sweep's Newton iterations from 209 (the secant through two) to 173.
pub const PREDICTOR_STATES: usize = 3;

/// The last solved states of a sweep and where it started.
pub struct History {
    /// The sweep's first value and its step (signed): the warps' origin and unit.
    origin: f64,
    step: f64,
    /// (value, node displacements in mm), oldest first; one more than the predictor uses, for
    /// the back-test.
    states: Vec<(f64, Vec<[f64; 3]>)>,
}

impl History {
    /// A sweep over `values` (in order).
    pub fn new(values: &[f64]) -> Self {
        let origin = values.first().copied().unwrap_or(0.0);
        let step = match values {
            [a, b, ..] if b != a => b - a,
            _ => 1.0,
        };
        History {
            origin,
            step,
            states: Vec::new(),
        }
    }

    pub fn push(&mut self, value: f64, displacement: Vec<[f64; 3]>) {
        if self.states.len() > PREDICTOR_STATES {
            self.states.remove(0);
        }
        self.states.push((value, displacement));
    }

    /// The last state pushed: its input value and node displacements (mm).
    pub fn last(&self) -> Option<(f64, &[[f64; 3]])> {
        self.states.last().map(|(v, u)| (*v, u.as_slice()))
    }

    /// The start of the solve at `value`: the extrapolation in the warp that best predicted
    /// the last state; the last state itself when there is only one; `None` before the first.
    pub fn predict(&self, value: f64) -> Option<Vec<[f64; 3]>> {
        let warp = self.best_warp();
        let from = self.states.len().saturating_sub(PREDICTOR_STATES);
        extrapolate(&self.states[from..], value, |x| self.warped(warp, x))
    }

    /// The warp whose extrapolation of the states before the last came closest to the last
    /// (largest node error); the plain input while fewer than three states are known (two
    /// states cannot tell the warps apart) or when the sweep is not monotone.
    pub fn best_warp(&self) -> Warp {
        let n = self.states.len();
        if n < 3 || !self.monotone() {
            return Warp::Linear;
        }
        let (target_value, target) = &self.states[n - 1];
        let before = &self.states[n.saturating_sub(PREDICTOR_STATES + 1)..n - 1];
        let mut best = (Warp::Linear, f64::INFINITY);
        for warp in Warp::CANDIDATES {
            let Some(guess) = extrapolate(before, *target_value, |x| self.warped(warp, x)) else {
                continue;
            };
            let error = largest_difference(&guess, target);
            if error < best.1 {
                best = (warp, error);
            }
        }
        best.0
    }

    fn warped(&self, warp: Warp, value: f64) -> f64 {
        warp.apply((value - self.origin) / self.step)
    }

    /// Every known value on the sweep's side of its origin, in the sweep's direction.
    fn monotone(&self) -> bool {
        let progress: Vec<f64> = self
            .states
            .iter()
            .map(|(x, _)| (x - self.origin) / self.step)
            .collect();
        progress.iter().all(|&t| t >= 0.0) && progress.windows(2).all(|w| w[1] > w[0])
    }
}

fn largest_difference(a: &[[f64; 3]], b: &[[f64; 3]]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(p, q)| {
            let d = [p[0] - q[0], p[1] - q[1], p[2] - q[2]];
            (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
        })
        .fold(0.0, f64::max)
}

/// The polynomial through `states` (in the coordinate `coordinate` of their values) at
/// `value`; the last state alone for repeated coordinates; `None` without states.
fn extrapolate(
    states: &[(f64, Vec<[f64; 3]>)],
    value: f64,
    coordinate: impl Fn(f64) -> f64,
) -> Option<Vec<[f64; 3]>> {
    let (_, last) = states.last()?;
    let usable: Vec<&(f64, Vec<[f64; 3]>)> = states
        .iter()
        .filter(|(_, u)| u.len() == last.len())
        .collect();
    let nodes: Vec<f64> = usable.iter().map(|(x, _)| coordinate(*x)).collect();
    // Repeated values (a sweep that stays put): the last state alone.
    let weights = lagrange_weights(&nodes, coordinate(value)).unwrap_or_else(|| {
        let mut last_only = vec![0.0; nodes.len()];
        last_only[nodes.len() - 1] = 1.0;
        last_only
    });
    let mut start = vec![[0.0; 3]; last.len()];
    for ((_, state), w) in usable.iter().zip(&weights) {
        for (u, s) in start.iter_mut().zip(state) {
            for k in 0..3 {
                u[k] += w * s[k];
            }
        }
    }
    Some(start)
}

/// The Lagrange basis at `x` for the nodes `xs`; `None` for repeated (or non-finite) nodes.
fn lagrange_weights(xs: &[f64], x: f64) -> Option<Vec<f64>> {
    let mut weights = Vec::with_capacity(xs.len());
    for (i, &xi) in xs.iter().enumerate() {
        let mut w = 1.0;
        for (j, &xj) in xs.iter().enumerate() {
            if i != j {
                let span = xi - xj;
                if span == 0.0 || !span.is_finite() {
                    return None;
                }
                w *= (x - xj) / span;
            }
        }
        weights.push(w);
    }
    Some(weights)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn history(values: &[f64], field: impl Fn(f64) -> Vec<[f64; 3]>) -> History {
        let mut h = History::new(values);
        for &v in values {
            h.push(v, field(v));
        }
        h
    }

    #[test]
    fn a_quadratic_response_is_extrapolated_exactly_in_the_input() {
        // One node whose displacement is a parabola in the input, 0.8 N apart as in a sweep.
        let field = |f: f64| vec![[1.0 + 2.0 * f - 0.3 * f * f, -f, 0.5]];
        let one = history(&[0.8], field);
        assert_eq!(one.predict(1.6).unwrap(), field(0.8), "one state: itself");
        let two = history(&[0.8, 1.6], field);
        let secant = 2.0 * field(1.6)[0][0] - field(0.8)[0][0];
        // Measured 8.9e-16: bound 10 ulp of 4.
        assert!((two.predict(2.4).unwrap()[0][0] - secant).abs() < 1e-14);
        let four = history(&[0.8, 1.6, 2.4, 3.2], field);
        assert_eq!(four.best_warp(), Warp::Linear);
        let next = four.predict(4.0).unwrap();
        for k in 0..3 {
            assert!((next[0][k] - field(4.0)[0][k]).abs() < 1e-14, "{next:?}");
        }
        assert!(History::new(&[]).predict(1.0).is_none());
    }

    #[test]
    fn a_stiffening_response_is_extrapolated_in_the_warp_that_fits_it() {
        // The skin near a thread: displacement ~ log(1 + F / 2 N), steps of 0.8 N from 0.
        let field = |f: f64| vec![[5.0 * (1.0 + f / 2.0).ln(), 0.0, 0.0]];
        let h = history(&[0.0, 0.8, 1.6, 2.4], field);
        assert_eq!(h.best_warp(), Warp::Log(2.5));
        let warped = h.predict(3.2).unwrap()[0][0];
        let plain = extrapolate(&h.states[1..], 3.2, |x| x).unwrap()[0][0];
        let exact = field(3.2)[0][0];
        // The warp fits the log exactly: measured 2.7e-15 off, bound 10 ulp of 4.8 (libm's ln may
        // differ by an ulp). Extrapolated in the input instead: measured 0.085 off.
        assert!(
            (warped - exact).abs() < 1e-14,
            "warped {warped}, plain {plain}, exact {exact}"
        );
        assert!(
            (plain - exact).abs() > 0.05,
            "warped {warped}, plain {plain}, exact {exact}"
        );
    }

    #[test]
    fn a_sweep_that_turns_back_extrapolates_in_the_input() {
        let field = |f: f64| vec![[f.sqrt(), 0.0, 0.0]];
        let mut h = History::new(&[0.0, 1.0, 2.0, 1.5]);
        for v in [0.0, 1.0, 2.0, 1.5] {
            h.push(v, field(v));
        }
        assert_eq!(h.best_warp(), Warp::Linear);
        // Repeated values: the last state.
        let stay = history(&[1.0, 1.0, 1.0], field);
        assert_eq!(stay.predict(1.0).unwrap(), field(1.0));
    }
}
