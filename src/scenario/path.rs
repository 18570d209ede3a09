//! From one solved state of a scenario to its next inputs (a step of a sweep, or of the ROM
//! trainer's continuation).
//!
//! The step is first tried in one Newton increment from the predicted start, then from the
//! last converged state itself. When both fail (the predicted increment inverts an element),
//! the inputs move from the converged state
//! towards the target in steps halved until Newton converges, each started from the secant
//! through the last two states, the step growing again after a quick one. Only when the step
//! falls below [`MIN_STEP_FRACTION`] is the whole load ramped from rest, which costs many times
//! the factorizations of a step from a nearby state. Inputs are in their own units (N, mm,
//! degrees, 0..1), node
//! displacements in mm.

use super::{Case, Fallback, SolvedState};
use crate::fem::{SolveStats, SolverOptions};
use crate::Result;

/// The shortest step, as a fraction of the way from the converged state to the target, before
/// the solve gives up stepping and ramps from rest.
pub const MIN_STEP_FRACTION: f64 = 1.0 / 32.0;

/// The first substep after a failed full step, as a fraction of the way.
const FIRST_SUBSTEP: f64 = 0.5;

/// A substep that converged within this many Newton iterations lets the next one grow.
const QUICK_ITERATIONS: usize = 5;

/// A converged state of the case: the values of the stepped inputs there and the node
/// displacements (mm).
pub struct Converged<'a> {
    pub values: &'a [f64],
    pub displacement: &'a [[f64; 3]],
}

impl Case {
    /// Solves with the inputs `names` set to `to`, continuing from `from` (a converged state of
    /// this case that differs from the target in those inputs only), Newton starting from
    /// `start` (a prediction at `to`; `from`'s state when `None`). The returned statistics
    /// count every attempt and substep.
    pub fn solve_continued(
        &mut self,
        names: &[String],
        from: Converged,
        to: &[f64],
        start: Option<&[[f64; 3]]>,
        options: &SolverOptions,
    ) -> Result<SolvedState> {
        self.set_inputs(names, to)?;
        // A prediction from one state is that state: tried once, below.
        if let Some(start) = start.filter(|s| *s != from.displacement) {
            if let Ok(state) = self.solve_state(options, Some(start), Fallback::None) {
                return Ok(state);
            }
        }
        if let Ok(state) = self.solve_state(options, Some(from.displacement), Fallback::None) {
            return Ok(state);
        }
        self.solve_in_substeps(names, from, to, options)
    }

    /// The halving steps of [`Case::solve_continued`] from `from` to `to`.
    fn solve_in_substeps(
        &mut self,
        names: &[String],
        from: Converged,
        to: &[f64],
        options: &SolverOptions,
    ) -> Result<SolvedState> {
        let mut work = SolveStats::default();
        let mut done = 0.0;
        let mut last = from.displacement.to_vec();
        let mut before_last: Option<(f64, Vec<[f64; 3]>)> = None;
        let mut step = FIRST_SUBSTEP;
        loop {
            let t = (done + step).min(1.0);
            self.set_inputs(names, &along(from.values, to, t))?;
            let guess = secant(before_last.as_ref(), (done, &last), t);
            let attempt = match self.solve_state(options, Some(&guess), Fallback::None) {
                Ok(state) => Ok(state),
                Err(_) if before_last.is_some() => {
                    self.solve_state(options, Some(&last), Fallback::None)
                }
                Err(e) => Err(e),
            };
            match attempt {
                Ok(mut state) if t >= 1.0 => {
                    state.solution.stats.absorb(&work);
                    return Ok(state);
                }
                Ok(state) => {
                    let stats = &state.solution.stats;
                    work.absorb(stats);
                    if stats.newton_iterations <= QUICK_ITERATIONS {
                        step *= 1.5;
                    }
                    let reached = state.solution.displacement;
                    before_last = Some((done, std::mem::replace(&mut last, reached)));
                    done = t;
                }
                Err(_) => {
                    step *= 0.5;
                    if step < MIN_STEP_FRACTION {
                        self.set_inputs(names, to)?;
                        let mut state = self.solve(options, None)?;
                        state.solution.stats.absorb(&work);
                        return Ok(state);
                    }
                }
            }
        }
    }

    fn set_inputs(&mut self, names: &[String], values: &[f64]) -> Result<()> {
        for (name, &value) in names.iter().zip(values) {
            self.scenario.set(name, value)?;
        }
        Ok(())
    }
}

/// The point a fraction `t` of the way from `a` to `b` (`b` itself at `t = 1`).
fn along(a: &[f64], b: &[f64], t: f64) -> Vec<f64> {
    if t >= 1.0 {
        return b.to_vec();
    }
    a.iter().zip(b).map(|(x, y)| x + t * (y - x)).collect()
}

/// The start at `t`: the line through the last two converged states (`(t, displacement)`), or
/// the last one alone when it is the first.
fn secant(
    before: Option<&(f64, Vec<[f64; 3]>)>,
    (t1, u1): (f64, &[[f64; 3]]),
    t: f64,
) -> Vec<[f64; 3]> {
    let Some((t0, u0)) = before else {
        return u1.to_vec();
    };
    let factor = (t - t1) / (t1 - t0);
    u1.iter()
        .zip(u0)
        .map(|(a, b)| std::array::from_fn(|k| a[k] + factor * (a[k] - b[k])))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_path_ends_exactly_at_the_target() {
        assert_eq!(along(&[0.0, 4.0], &[2.0, 8.0], 0.25), vec![0.5, 5.0]);
        assert_eq!(along(&[0.1, 4.0], &[0.3, 8.7], 1.0), vec![0.3, 8.7]);
    }

    #[test]
    fn the_secant_extrapolates_a_linear_response_exactly() {
        let state = |t: f64| vec![[2.0 * t, -t, 0.5], [t, 3.0 * t, 1.0]];
        let guess = secant(Some(&(0.25, state(0.25))), (0.5, &state(0.5)), 0.875);
        for (g, e) in guess.iter().zip(state(0.875)) {
            for k in 0..3 {
                // Measured 0: bound 10 ulp of 4.
                assert!((g[k] - e[k]).abs() < 1e-14, "{g:?} vs {e:?}");
            }
        }
        assert_eq!(secant(None, (0.5, &state(0.5)), 1.0), state(0.5));
    }
}
