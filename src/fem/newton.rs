//! Newton-Raphson with a line search and adaptive load stepping on the reduced system.
//!
//! Each increment moves the load fraction `lambda` (forces and prescribed displacements scale
//! with it) and iterates `K du = -r` until the residual `r = T^T (f_int - lambda f_ext)` is small.
//! The line search minimises the energy along `du` by finding the root of `du . r(u + s du)`
//! (the problem is conservative). An increment that diverges, inverts an element or runs out of
//! iterations is undone and cut; easy increments let the next one grow.

use std::time::Instant;

use super::assembly::{Inversion, Model};
use super::element::{TangentTreatment, Want};
use super::linear::{self, Cholesky, Precision};
use super::{LinearStrategy, Progress, SolveStats, SolverOptions};

/// Why an increment failed.
#[derive(Clone, Debug)]
pub enum IncrementFailure {
    Inverted(Inversion),
    Diverged(String),
    ZeroPivot(usize),
}

/// The Newton state and workspace kept across increments and solves.
pub struct Newton {
    pub values: Vec<f64>,
    pub cholesky: Cholesky,
    residual: Vec<f64>,
    full: Vec<[f64; 3]>,
    /// Whether the factorization in `cholesky` is of an older tangent (PCG preconditioner).
    factor_age: usize,
    /// BFGS corrections on top of the reused factorization (quasi-Newton strategy).
    bfgs: BfgsMemory,
    /// Set when a fresh single-precision factor solved its own tangent too inaccurately (a
    /// tangent too ill-conditioned for f32): every later factorization is in double precision.
    single_precision_failed: bool,
    /// Whether the next tangent is assembled exact although the model asks for a projected one
    /// (near convergence, see [`EXACT_BELOW`]).
    exact_now: bool,
    /// Set when an exact tangent of this increment came out indefinite: projected from then on.
    exact_failed: bool,
    /// Whether the factorization held is of a projected tangent.
    factor_projected: bool,
    /// The relative residual below which a projected-tangent solve switches to the exact
    /// tangent ([`EXACT_BELOW`], or [`EXACT_BELOW_FROM_PREDICTION`] from a predicted start).
    pub(crate) exact_below: f64,
}

/// With a projected tangent, the relative residual below which the exact tangent is used: near
/// a stable equilibrium the exact tangent is positive definite and converges quadratically,
/// where the projected one, missing the clamped curvature, converges only linearly.
pub(crate) const EXACT_BELOW: f64 = 1e-3;

/// The same threshold for a solve that starts from a predicted state (a continuation sweep's
/// extrapolation of its last states): that start is already near the equilibrium, where the exact
/// tangent is positive definite, so Newton may begin with it and skip the projected
/// factorization: most states of a sweep then need one factorization, with the same answer.
/// Much larger, the exact tangent is tried where it is still indefinite (at the low forces of a
/// thread sweep) and the factorization is wasted. An exact tangent that comes out indefinite
/// still falls back to the projected one.
pub(crate) const EXACT_BELOW_FROM_PREDICTION: f64 = 0.05;

/// The pairs `s = u_{k+1} - u_k`, `y = r_{k+1} - r_k` of the BFGS inverse update, oldest first.
#[derive(Default)]
struct BfgsMemory {
    s: Vec<Vec<f64>>,
    y: Vec<Vec<f64>>,
    rho: Vec<f64>,
}

impl BfgsMemory {
    fn clear(&mut self) {
        self.s.clear();
        self.y.clear();
        self.rho.clear();
    }

    fn len(&self) -> usize {
        self.rho.len()
    }

    /// Adds a pair unless the curvature `s . y` is not safely positive (the update would lose
    /// positive definiteness); returns whether it was added.
    fn push(&mut self, s: Vec<f64>, y: Vec<f64>) -> bool {
        let sy = linear::dot(&s, &y);
        let safe = sy > 1e-12 * linear::norm(&s) * linear::norm(&y);
        if !safe {
            return false;
        }
        self.rho.push(1.0 / sy);
        self.s.push(s);
        self.y.push(y);
        true
    }

    /// `q <- H q` with `H` the BFGS-updated inverse of the factorized tangent `K0`
    /// (two-loop recursion: one solve with `K0` and a few dot products per stored pair).
    fn apply(&self, k0: &mut Cholesky, q: &mut [f64]) {
        let mut alpha = vec![0.0; self.len()];
        for i in (0..self.len()).rev() {
            alpha[i] = self.rho[i] * linear::dot(&self.s[i], q);
            axpy(-alpha[i], &self.y[i], q);
        }
        k0.solve_in_place(q);
        for (i, &a) in alpha.iter().enumerate() {
            let beta = self.rho[i] * linear::dot(&self.y[i], q);
            axpy(a - beta, &self.s[i], q);
        }
    }
}

fn axpy(a: f64, x: &[f64], y: &mut [f64]) {
    for (yi, xi) in y.iter_mut().zip(x) {
        *yi += a * xi;
    }
}

/// What a converged increment reports.
pub struct IncrementReport {
    pub iterations: usize,
    pub residuals: Vec<f64>,
}

impl Newton {
    pub fn new(model: &Model, cholesky: Cholesky) -> Self {
        Newton {
            values: vec![0.0; model.pattern.nnz()],
            cholesky,
            residual: vec![0.0; model.unknowns()],
            full: vec![[0.0; 3]; model.map.node_count],
            factor_age: usize::MAX,
            bfgs: BfgsMemory::default(),
            single_precision_failed: false,
            exact_now: false,
            exact_failed: false,
            factor_projected: false,
            exact_below: EXACT_BELOW,
        }
    }

    /// The element tangent the next assembly uses.
    fn treatment(&self, model: &Model) -> TangentTreatment {
        if self.exact_now {
            TangentTreatment::Exact
        } else {
            model.tangent
        }
    }

    /// Residual (and tangent) at `u`, `lambda`; returns the energy `Pi_int - lambda f_ext . u`.
    fn evaluate(
        &mut self,
        model: &Model,
        u: &[f64],
        lambda: f64,
        tangent: bool,
        stats: &mut SolveStats,
    ) -> Result<f64, Inversion> {
        let start = Instant::now();
        model.map.expand(u, lambda, &mut self.full);
        let want = if tangent {
            Want::ForceTangent
        } else {
            Want::Force
        };
        let treatment = self.treatment(model);
        let values = if tangent {
            Some(&mut self.values[..])
        } else {
            None
        };
        let energy = model.assemble(&self.full, want, treatment, &mut self.residual, values);
        stats.seconds.assemble += start.elapsed().as_secs_f64();
        if tangent {
            stats.tangent_assemblies += 1;
        } else {
            stats.residual_assemblies += 1;
        }
        let energy = energy?;
        for (r, f) in self.residual.iter_mut().zip(&model.external) {
            *r -= lambda * f;
        }
        Ok(energy)
    }

    /// Solves `K du = -r` with the chosen strategy; `du` holds the result.
    fn linear_solve(
        &mut self,
        model: &Model,
        du: &mut [f64],
        cg_tolerance: f64,
        options: &SolverOptions,
        stats: &mut SolveStats,
    ) -> Result<(), IncrementFailure> {
        let rhs: Vec<f64> = self.residual.iter().map(|r| -r).collect();
        match options.linear {
            LinearStrategy::Direct => {
                self.factorize(model, Precision::Double, stats)?;
                du.copy_from_slice(&rhs);
                let start = Instant::now();
                self.cholesky.solve_in_place(du);
                stats.seconds.solve += start.elapsed().as_secs_f64();
                Ok(())
            }
            LinearStrategy::Pcg {
                precision,
                max_iterations,
                refactor_after,
            } => {
                if self.factor_age == usize::MAX {
                    self.factorize(model, precision, stats)?;
                }
                let mut attempt = 0;
                loop {
                    let start = Instant::now();
                    du.fill(0.0);
                    let outcome = linear::pcg(
                        &model.pattern,
                        &self.values,
                        &mut self.cholesky,
                        &rhs,
                        du,
                        cg_tolerance,
                        max_iterations,
                    );
                    stats.seconds.solve += start.elapsed().as_secs_f64();
                    stats.cg_iterations += outcome.iterations;
                    let fresh = self.factor_age == 0;
                    self.factor_age += 1;
                    if outcome.converged {
                        if outcome.iterations > refactor_after {
                            // The preconditioner has aged: refresh it at the next solve.
                            self.factor_age = usize::MAX;
                        }
                        return Ok(());
                    }
                    if fresh || attempt == 1 {
                        // CG fails even with a fresh factorization (an indefinite tangent):
                        // solve directly with a double-precision factorization.
                        if precision != Precision::Double || !fresh {
                            self.factorize(model, Precision::Double, stats)?;
                        }
                        du.copy_from_slice(&rhs);
                        let start = Instant::now();
                        self.cholesky.solve_in_place(du);
                        stats.seconds.solve += start.elapsed().as_secs_f64();
                        if precision != Precision::Double {
                            self.factor_age = usize::MAX;
                        }
                        return Ok(());
                    }
                    self.factorize(model, precision, stats)?;
                    attempt += 1;
                }
            }
            LinearStrategy::QuasiNewton { precision, .. } => {
                let fresh = self.factor_age == usize::MAX;
                if fresh {
                    // The caller has evaluated the tangent at the current state.
                    self.factorize(model, self.effective(precision), stats)?;
                    self.bfgs.clear();
                }
                du.copy_from_slice(&rhs);
                let start = Instant::now();
                self.bfgs.apply(&mut self.cholesky, du);
                stats.seconds.solve += start.elapsed().as_secs_f64();
                if fresh && self.effective(precision) == Precision::Single {
                    self.check_single_precision(model, du, &rhs, stats)?;
                }
                self.factor_age += 1;
                Ok(())
            }
        }
    }

    fn effective(&self, precision: Precision) -> Precision {
        if self.single_precision_failed {
            Precision::Double
        } else {
            precision
        }
    }

    /// A fresh single-precision factor must solve its own tangent to 1e-2 (one product with the
    /// tangent): BFGS only needs a good approximate inverse, the residual stays in double
    /// precision. Worse than that, the tangent is too ill-conditioned for f32: refactorize in
    /// double precision, solve again, and stay in double precision.
    fn check_single_precision(
        &mut self,
        model: &Model,
        du: &mut [f64],
        rhs: &[f64],
        stats: &mut SolveStats,
    ) -> Result<(), IncrementFailure> {
        let mut product = vec![0.0; du.len()];
        model.pattern.multiply(&self.values, du, &mut product);
        let error: f64 = product
            .iter()
            .zip(rhs)
            .map(|(a, b)| (a - b) * (a - b))
            .sum::<f64>()
            .sqrt();
        let relative = error / linear::norm(rhs).max(f64::MIN_POSITIVE);
        if relative <= 1e-2 {
            return Ok(());
        }
        self.single_precision_failed = true;
        stats.warnings.push(format!(
            "the single-precision factorization solved its tangent only to {relative:.1e}; factorizing in double precision from now on"
        ));
        self.factorize(model, Precision::Double, stats)?;
        du.copy_from_slice(rhs);
        let start = Instant::now();
        self.cholesky.solve_in_place(du);
        stats.seconds.solve += start.elapsed().as_secs_f64();
        Ok(())
    }

    fn factorize(
        &mut self,
        model: &Model,
        precision: Precision,
        stats: &mut SolveStats,
    ) -> Result<(), IncrementFailure> {
        let start = Instant::now();
        let result = self
            .cholesky
            .factorize(&model.pattern, &self.values, precision);
        stats.seconds.factor += start.elapsed().as_secs_f64();
        stats.factorizations += 1;
        self.factor_age = 0;
        self.factor_projected = self.treatment(model) == TangentTreatment::Projected;
        if self.cholesky.indefinite {
            stats.indefinite_factorizations += 1;
            if self.exact_now {
                self.exact_failed = true;
            }
        }
        result.map_err(|z| {
            self.factor_age = usize::MAX;
            IncrementFailure::ZeroPivot(z.unknown)
        })
    }

    /// One load increment to `lambda` from the state `u` (updated in place on success).
    pub fn increment(
        &mut self,
        model: &Model,
        u: &mut Vec<f64>,
        lambda: f64,
        options: &SolverOptions,
        stats: &mut SolveStats,
    ) -> Result<IncrementReport, IncrementFailure> {
        let outcome = self.iterate(model, u, lambda, options, stats);
        if outcome.is_err() {
            // The factor may be of a diverged or inverted state: never carry it on.
            self.factor_age = usize::MAX;
        }
        outcome
    }

    /// Whether this increment may start on the factorization left by the previous one.
    fn reuses_factor(&self, options: &SolverOptions) -> bool {
        matches!(
            options.linear,
            LinearStrategy::QuasiNewton {
                reuse_across_increments: true,
                ..
            }
        ) && self.factor_age != usize::MAX
            && self.cholesky.is_factored()
    }

    fn iterate(
        &mut self,
        model: &Model,
        u: &mut Vec<f64>,
        lambda: f64,
        options: &SolverOptions,
        stats: &mut SolveStats,
    ) -> Result<IncrementReport, IncrementFailure> {
        let start_u = u.clone();
        self.exact_now = false;
        self.exact_failed = false;
        let reuse = self.reuses_factor(options);
        // From a predicted start the first iteration may already switch to the exact tangent
        // (the residual decides, and it is not known yet): assemble the residual alone here and
        // let the loop assemble the tangent it picks, instead of a projected one thrown away.
        let may_start_exact =
            model.tangent == TangentTreatment::Projected && self.exact_below > EXACT_BELOW;
        let tangent_first = !reuse && !may_start_exact;
        self.evaluate(model, u, lambda, tangent_first, stats)
            .map_err(IncrementFailure::Inverted)?;
        let external = lambda.abs() * linear::norm(&model.external);
        let r0 = linear::norm(&self.residual);
        let reference = r0.max(external).max(REFERENCE_FORCE_FLOOR);
        let mut residuals = vec![r0];
        let mut du = vec![0.0; u.len()];
        let quasi = match options.linear {
            LinearStrategy::QuasiNewton {
                bfgs_updates,
                refactor_ratio,
                ..
            } => Some((bfgs_updates, refactor_ratio)),
            _ => None,
        };
        // Quasi-Newton iterations are cheap and converge superlinearly, not quadratically.
        let max_iterations = if quasi.is_some() {
            4 * options.max_iterations
        } else {
            options.max_iterations
        };
        if quasi.is_some() && !reuse {
            self.factor_age = usize::MAX;
        }
        let mut tangent_current = tangent_first;
        // Consecutive iterations solved with a tangent factorized at their own state.
        let mut fresh_run = 0;
        for iteration in 0..max_iterations {
            let r_norm = *residuals.last().expect("one residual");
            if let Some(progress) = &options.progress {
                progress(&Progress {
                    load_fraction: lambda,
                    iteration,
                    residual: r_norm / reference,
                });
            }
            if r_norm <= options.residual_tolerance * reference {
                return Ok(IncrementReport {
                    iterations: iteration,
                    residuals,
                });
            }
            if fresh_run >= 2 && stagnated_at_roundoff(&residuals, reference) {
                stats.warnings.push(format!(
                    "load fraction {lambda:.4}: the residual stagnated at {:.2e} of the reference force (round-off of the stress at very small strain); accepted",
                    r_norm / reference
                ));
                return Ok(IncrementReport {
                    iterations: iteration,
                    residuals,
                });
            }
            // Inexact Newton: the linear solve only needs to beat the current nonlinear error.
            let target = options.residual_tolerance * reference / r_norm;
            let cg_tolerance = (0.1 * target).clamp(1e-12, 1e-2);
            let fresh = quasi.is_none() || self.factor_age == usize::MAX;
            let exact = model.tangent == TangentTreatment::Projected
                && !self.exact_failed
                && r_norm <= self.exact_below * reference;
            if fresh && exact != self.exact_now {
                self.exact_now = exact;
                tangent_current = false;
            }
            if fresh && !tangent_current {
                self.evaluate(model, u, lambda, true, stats)
                    .map_err(IncrementFailure::Inverted)?;
            }
            self.linear_solve(model, &mut du, cg_tolerance, options, stats)?;
            stats.newton_iterations += 1;
            fresh_run = if fresh { fresh_run + 1 } else { 0 };
            let r_old = quasi.map(|_| self.residual.clone());
            let step = self.line_search(model, u, &du, lambda, quasi.is_none(), options, stats)?;
            tangent_current = quasi.is_none();
            for (ui, di) in u.iter_mut().zip(&du) {
                *ui += step * di;
            }
            let r_new = linear::norm(&self.residual);
            if trace_enabled() {
                eprintln!(
                    "newton lambda {lambda:.4} it {iteration} r {:.3e} -> {:.3e} (reference {reference:.3e} N) step {step:.3} fresh {fresh} exact {} age {} bfgs {}",
                    r_norm / reference,
                    r_new / reference,
                    self.exact_now,
                    self.factor_age,
                    self.bfgs.len()
                );
            }
            if let (Some((updates, ratio)), Some(r_old)) = (quasi, r_old) {
                let poor = r_new > ratio * r_norm;
                // With a projected tangent, a poor step from a factor built at this very state
                // says the clamped curvature is missing, not that the state moved: factorizing
                // again nearby would not help, the secant pairs will, so only aged factors are
                // refreshed. With the exact tangent a poor fresh step means strong
                // nonlinearity or a single-precision factor too coarse for its tangent: refresh.
                let fresh_factor = self.factor_age == 1 && self.factor_projected;
                let refresh = poor && !fresh_factor;
                if updates > 0 && (!poor || fresh_factor) {
                    let s: Vec<f64> = du.iter().map(|d| step * d).collect();
                    let y: Vec<f64> = self
                        .residual
                        .iter()
                        .zip(&r_old)
                        .map(|(a, b)| a - b)
                        .collect();
                    self.bfgs.push(s, y);
                }
                if refresh || (updates > 0 && self.bfgs.len() >= updates) {
                    self.factor_age = usize::MAX;
                }
            }
            if !r_new.is_finite() || r_new > 1e6 * reference {
                return Err(IncrementFailure::Diverged(format!(
                    "the residual grew to {r_new:.3e} N"
                )));
            }
            residuals.push(r_new);
        }
        let last = *residuals.last().expect("one residual");
        if last <= options.residual_tolerance * reference {
            return Ok(IncrementReport {
                iterations: max_iterations,
                residuals,
            });
        }
        *u = start_u;
        Err(IncrementFailure::Diverged(format!(
            "{} Newton iterations left a relative residual of {:.3e}",
            max_iterations,
            last / reference
        )))
    }

    /// Chooses the step length along `du` and leaves the residual and tangent evaluated at
    /// `u + s du` (the tangent only with `tangent`). Without line search `s = 1`, except that an
    /// inverted trial is halved.
    #[allow(clippy::too_many_arguments)]
    fn line_search(
        &mut self,
        model: &Model,
        u: &[f64],
        du: &[f64],
        lambda: f64,
        tangent: bool,
        options: &SolverOptions,
        stats: &mut SolveStats,
    ) -> Result<f64, IncrementFailure> {
        let g0 = linear::dot(du, &self.residual);
        let trial = |s: f64| -> Vec<f64> { u.iter().zip(du).map(|(a, b)| a + s * b).collect() };
        let mut s = 1.0;
        let mut last_inversion = None;
        // Back off from steps that turn an element inside out.
        for _ in 0..8 {
            match self.evaluate(model, &trial(s), lambda, tangent, stats) {
                Ok(_) => {
                    last_inversion = None;
                    break;
                }
                Err(inv) => {
                    last_inversion = Some(inv);
                    s *= 0.5;
                }
            }
        }
        if let Some(inv) = last_inversion {
            return Err(IncrementFailure::Inverted(inv));
        }
        if !options.line_search || g0 >= 0.0 {
            return Ok(s);
        }
        let g1 = linear::dot(du, &self.residual);
        if g1.abs() <= 0.8 * g0.abs() {
            return Ok(s);
        }
        // Illinois-style secant on g(s) = du . r(u + s du) between 0 and s.
        let (mut a, mut ga, mut b, mut gb) = (0.0, g0, s, g1);
        let mut best = s;
        // Whether the residual held now is the one at `best` (then it need not be recomputed).
        let mut holds_best = true;
        for _ in 0..6 {
            let next = if !gb.is_finite() {
                0.5 * (a + b)
            } else if gb > 0.0 && ga < 0.0 {
                (a * gb - b * ga) / (gb - ga)
            } else {
                // Energy still decreasing at b: extend (at most to 4 times the Newton step).
                (b * 2.0).min(4.0)
            };
            let next = next.clamp(0.05, 4.0);
            match self.evaluate(model, &trial(next), lambda, false, stats) {
                Ok(_) => {}
                Err(_) => {
                    b = next;
                    gb = f64::INFINITY;
                    holds_best = false;
                    continue;
                }
            }
            let g = linear::dot(du, &self.residual);
            best = next;
            holds_best = true;
            if g.abs() <= 0.5 * g0.abs() {
                break;
            }
            if g < 0.0 {
                a = next;
                ga = g;
            } else {
                b = next;
                gb = g;
            }
        }
        if tangent || !holds_best {
            self.evaluate(model, &trial(best), lambda, tangent, stats)
                .map_err(IncrementFailure::Inverted)?;
        }
        Ok(best)
    }
}

/// The smallest reference force of the convergence test (N). Without a load (no gravity, every
/// force 0) the residual at rest is round-off (7.5e-30 N on the default face with an unpulled
/// thread) and a tolerance relative to it can never be met; with this floor such a state is
/// converged at once, while any real load (micronewtons and up) still sets the reference.
const REFERENCE_FORCE_FLOOR: f64 = 1e-9;

/// Whether the environment variable `FACETWIN_NEWTON_LOG` is set: then every Newton iteration
/// and every failed load increment is printed to stderr (a diagnostic for non-convergence, read
/// with the element numbers the failure names).
pub(crate) fn trace_enabled() -> bool {
    static ON: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *ON.get_or_init(|| std::env::var_os("FACETWIN_NEWTON_LOG").is_some())
}

/// Two Newton iterations in a row that no longer halve a residual already below 1e-6 of the
/// reference: the remaining residual is floating-point noise, not a lack of convergence.
fn stagnated_at_roundoff(residuals: &[f64], reference: f64) -> bool {
    let n = residuals.len();
    n >= 3
        && residuals[n - 1] <= 1e-6 * reference
        && residuals[n - 1] > 0.5 * residuals[n - 2]
        && residuals[n - 2] > 0.5 * residuals[n - 3]
}
