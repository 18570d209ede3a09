//! The nonlinear finite element solver for soft tissue.
//!
//! * [`problem`]: what is solved (mesh, materials, constraints, loads), independent of any file.
//! * [`material`]: hyperelastic materials behind one trait (energy, stress, tangent).
//! * [`element`] (hexahedra, wedges, trusses; mean dilatation), [`assembly`], [`constraints`]
//!   (Dirichlet and linear MPCs by a DOF map), [`linear`] (faer sparse Cholesky, PCG),
//!   [`newton`] (Newton-Raphson, line search, load stepping), [`post`] (stresses for output),
//!   `stats` (what a solve did: [`SolveStats`]).
//! * `inp`: Abaqus/CalculiX `.inp` reading and writing; `vtu`: results for ParaView.
//!
//! The entry is [`solve`]; [`Solver`] keeps the DOF map, sparsity pattern and symbolic
//! factorization for repeated solves (continuation sweeps). Units: mm, N, MPa (N/mm²), t/mm³, s.

pub mod assembly;
pub mod constraints;
pub mod element;
pub mod inp;
pub mod linear;
pub mod material;
pub mod newton;
pub mod ordering;
pub mod post;
pub mod problem;
pub mod sensitivity;
mod stats;
pub mod vtu;

pub use element::{TangentTreatment, VolumetricTreatment};
pub use linear::{OrderingChoice, Precision};
pub use problem::Problem;
pub use sensitivity::LoadSensitivity;
pub use stats::{IncrementRecord, Seconds, SolveStats};

use std::borrow::Cow;
use std::sync::Arc;
use std::time::Instant;

use serde::{Deserialize, Serialize};

use assembly::Model;
use material::Hyperelastic;
use newton::{IncrementFailure, Newton};

/// Why a solve failed. Never a silently wrong answer.
#[derive(Debug, Clone, thiserror::Error, Serialize)]
pub enum SolveError {
    /// The model can move without resistance; lists the free rigid-body modes (e.g. "translation
    /// along x", "rotation about z") and the first unconstrained nodes.
    #[error("the model is not held: free rigid-body modes {modes:?}; fix more nodes (*BOUNDARY) or tie them")]
    Singular { modes: Vec<String> },
    /// An element turned inside out even at the smallest load step.
    #[error("element {element_id} inverted (Jacobian <= 0) at load fraction {fraction:.4}; reduce the load, refine the mesh there or check the boundary conditions")]
    InvertedElement { element_id: u64, fraction: f64 },
    /// Newton did not converge even at the smallest load step.
    #[error(
        "no convergence: the last converged load fraction is {last_converged_fraction:.4}; {hint}"
    )]
    NotConverged {
        last_converged_fraction: f64,
        hint: String,
    },
    /// The problem is inconsistent (names the node, element, set or material at fault).
    #[error("{0}")]
    Input(String),
}

/// How the linear systems of Newton are solved.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum LinearStrategy {
    /// A fresh sparse Cholesky of the tangent at every Newton iteration.
    Direct,
    /// Conjugate gradients on the current tangent, preconditioned by the Cholesky factorization
    /// of an earlier tangent; refactorizes when CG needs more than `refactor_after` iterations.
    Pcg {
        precision: Precision,
        max_iterations: usize,
        refactor_after: usize,
    },
    /// Quasi-Newton on a reused factorization (no CG): the tangent is factorized at the start of
    /// an increment and each iteration applies that factor, corrected by up to `bfgs_updates`
    /// BFGS rank-two updates (Matthies-Strang, as L-BFGS two-loop recursion on top of the
    /// factor; `0` = modified Newton), needing only a residual assembly and two triangular
    /// solves. Refactorizes at the current state when an iteration reduces the residual by less
    /// than `refactor_ratio` (new/old) or the updates run out. An increment may take four times
    /// [`SolverOptions::max_iterations`] of these cheaper iterations before it is cut.
    QuasiNewton {
        bfgs_updates: usize,
        refactor_ratio: f64,
        /// Precision of the reused factorization. Single precision halves the factor's memory
        /// traffic; the BFGS updates and the double-precision residual keep the answer exact.
        precision: Precision,
        /// Keep the factorization (and its BFGS updates) from one load increment to the next
        /// while it still converges well, rather than factorizing at the start of each one.
        reuse_across_increments: bool,
    },
}

impl Default for LinearStrategy {
    /// BFGS on a reused single-precision factorization: a factorization costs far more than a
    /// quasi-Newton iteration (two triangular solves), and on the benchmark slab BFGS needs half
    /// the factorizations of full Newton with the same answer, the f32 factor the same
    /// iterations as the f64 one at half the memory traffic.
    fn default() -> Self {
        LinearStrategy::bfgs()
    }
}

impl LinearStrategy {
    /// PCG preconditioned by an older factorization: at most 300 iterations per solve,
    /// refactorized after 40.
    pub fn reused_factorization(precision: Precision) -> Self {
        LinearStrategy::Pcg {
            precision,
            max_iterations: 300,
            refactor_after: 40,
        }
    }

    /// BFGS on a reused single-precision factorization: at most 15 updates, refactorized when
    /// an iteration leaves more than half of the residual (falls back to double precision when
    /// f32 cannot solve the tangent).
    pub fn bfgs() -> Self {
        LinearStrategy::QuasiNewton {
            bfgs_updates: 15,
            refactor_ratio: 0.5,
            precision: Precision::Single,
            reuse_across_increments: false,
        }
    }

    /// Modified Newton: the reused factorization alone, no BFGS updates.
    pub fn modified_newton() -> Self {
        LinearStrategy::QuasiNewton {
            bfgs_updates: 0,
            refactor_ratio: 0.5,
            precision: Precision::Double,
            reuse_across_increments: false,
        }
    }
}

/// Where the solver is, for progress reports.
#[derive(Clone, Copy, Debug)]
pub struct Progress {
    /// The load fraction being solved for, in (0, 1].
    pub load_fraction: f64,
    /// Newton iteration within the increment.
    pub iteration: usize,
    /// Residual relative to the increment's reference force.
    pub residual: f64,
}

/// A progress callback.
pub type ProgressFn = Arc<dyn Fn(&Progress) + Send + Sync>;

/// Solver settings; `Default` is good for tissue problems.
#[derive(Clone)]
pub struct SolverOptions {
    /// Converged when `|r| <= residual_tolerance * max(|r_0|, |lambda f_ext|)` (2-norms, N).
    pub residual_tolerance: f64,
    /// Newton iterations per increment before it is cut.
    pub max_iterations: usize,
    pub line_search: bool,
    pub linear: LinearStrategy,
    pub ordering: OrderingChoice,
    /// Run the numeric Cholesky and the triangular solves on rayon's threads (faer `Par::rayon`)
    /// rather than on one thread. Off by default for `.inp` decks: on a machine shared with
    /// other work the threads compete with it and the sequential kernels win; scenarios turn it
    /// on (`scenario::solver_options`), since their factorizations dominate a sweep.
    pub parallel_factorization: bool,
    pub volumetric: VolumetricTreatment,
    /// Exact or element-wise positive semi-definite tangent (see [`TangentTreatment`]).
    pub tangent: TangentTreatment,
    /// Test the rigid-body modes against the constraints before solving.
    pub check_rigid_modes: bool,
    pub progress: Option<ProgressFn>,
}

impl Default for SolverOptions {
    fn default() -> Self {
        SolverOptions {
            residual_tolerance: 1e-8,
            max_iterations: 20,
            line_search: true,
            linear: LinearStrategy::default(),
            ordering: OrderingChoice::NestedDissection,
            parallel_factorization: false,
            volumetric: VolumetricTreatment::MeanDilatation,
            tangent: TangentTreatment::Exact,
            check_rigid_modes: true,
            progress: None,
        }
    }
}

impl std::fmt::Debug for SolverOptions {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SolverOptions")
            .field("residual_tolerance", &self.residual_tolerance)
            .field("max_iterations", &self.max_iterations)
            .field("line_search", &self.line_search)
            .field("linear", &self.linear)
            .field("ordering", &self.ordering)
            .field("parallel_factorization", &self.parallel_factorization)
            .field("volumetric", &self.volumetric)
            .field("tangent", &self.tangent)
            .field("check_rigid_modes", &self.check_rigid_modes)
            .field("progress", &self.progress.is_some())
            .finish()
    }
}

/// A converged solution.
#[derive(Clone, Debug, Serialize)]
pub struct Solution {
    /// Displacement per mesh node (mm); zero for nodes that belong to nothing.
    pub displacement: Vec<[f64; 3]>,
    pub stats: SolveStats,
}

/// Solves `problem` with `options`: the simple entry.
pub fn solve(problem: &Problem, options: &SolverOptions) -> Result<Solution, SolveError> {
    Solver::new(problem, options)?.solve()
}

/// The constitutive laws of the problem's materials.
pub fn build_materials(problem: &Problem) -> Result<Vec<Arc<dyn Hyperelastic>>, SolveError> {
    problem
        .materials
        .iter()
        .map(|m| {
            m.model
                .build()
                .map(Arc::from)
                .map_err(|e| SolveError::Input(format!("material '{}': {e}", m.name)))
        })
        .collect()
}

/// The solver with its reusable workspace: DOF map, element geometry, sparsity pattern,
/// colouring and symbolic factorization are computed once in [`Solver::new`].
pub struct Solver<'p> {
    /// Borrowed from the caller, or owned once [`Solver::reload`] has replaced it.
    problem: Cow<'p, Problem>,
    options: SolverOptions,
    model: Model,
    newton: Newton,
    setup_seconds: f64,
    warnings: Vec<String>,
    /// The work of failed attempts since the last converged solve, added to that solve's
    /// statistics so that counts and times include what was thrown away.
    failed_work: SolveStats,
}

impl<'p> Solver<'p> {
    /// Prepares the solve, building the materials from their models.
    pub fn new(problem: &'p Problem, options: &SolverOptions) -> Result<Self, SolveError> {
        Self::with_materials(problem, build_materials(problem)?, options)
    }

    /// Prepares the solve of a problem it keeps (for a solver that outlives its caller's
    /// problem, reloaded with the next one by [`Solver::reload`]).
    pub fn owning(
        problem: Problem,
        options: &SolverOptions,
    ) -> Result<Solver<'static>, SolveError> {
        let materials = build_materials(&problem)?;
        let Solver {
            options,
            model,
            newton,
            setup_seconds,
            warnings,
            ..
        } = Solver::with_materials(&problem, materials, options)?;
        Ok(Solver {
            problem: Cow::Owned(problem),
            options,
            model,
            newton,
            setup_seconds,
            warnings,
            failed_work: SolveStats::default(),
        })
    }

    /// Prepares the solve with given laws, `materials[k]` for `problem.materials[k]`.
    pub fn with_materials(
        problem: &'p Problem,
        materials: Vec<Arc<dyn Hyperelastic>>,
        options: &SolverOptions,
    ) -> Result<Self, SolveError> {
        let start = Instant::now();
        if materials.len() != problem.materials.len() {
            return Err(SolveError::Input(format!(
                "{} material laws given for {} materials",
                materials.len(),
                problem.materials.len()
            )));
        }
        validate_step(&problem.step)?;
        let mut model = Model::new(problem, materials, options.volumetric)?;
        model.tangent = options.tangent;
        let mut warnings = problem.warnings.clone();
        if !model.map.unused_nodes.is_empty() {
            warnings.push(format!(
                "{} nodes belong to no element, truss or equation and are left out (first: node {})",
                model.map.unused_nodes.len(),
                constraints::node_id(problem, model.map.unused_nodes[0])
            ));
        }
        if !problem.step.nlgeom && !problem.fibres.is_empty() {
            warnings.push(
                "small-strain analysis (no NLGEOM) uses the isotropic initial moduli: fibre terms and activation are ignored".into(),
            );
        }
        if options.check_rigid_modes {
            let modes = constraints::free_rigid_modes(problem, &model.map);
            if !modes.is_empty() {
                return Err(SolveError::Singular { modes });
            }
        }
        if model.unknowns() == 0 {
            return Err(SolveError::Input(
                "every degree of freedom is prescribed: nothing to solve".into(),
            ));
        }
        let permutation = match options.ordering {
            OrderingChoice::NestedDissection => Some(ordering::nested_dissection(&model)),
            _ => None,
        };
        let cholesky = linear::Cholesky::analyse(
            &model.pattern,
            options.ordering,
            permutation.as_deref(),
            options.parallel_factorization,
        )
        .map_err(SolveError::Input)?;
        let newton = Newton::new(&model, cholesky);
        Ok(Solver {
            problem: Cow::Borrowed(problem),
            options: options.clone(),
            model,
            newton,
            setup_seconds: start.elapsed().as_secs_f64(),
            warnings,
            failed_work: SolveStats::default(),
        })
    }

    /// Takes new solver settings for the next solves; `false` (nothing changed) when they
    /// differ in what the set-up depends on (ordering, parallel factorization, volumetric
    /// treatment, the rigid-mode check): then make a new solver.
    pub fn set_options(&mut self, options: &SolverOptions) -> bool {
        let o = &self.options;
        let same_setup = o.ordering == options.ordering
            && o.parallel_factorization == options.parallel_factorization
            && o.volumetric == options.volumetric
            && o.check_rigid_modes == options.check_rigid_modes;
        if same_setup {
            self.options = options.clone();
            self.model.tangent = options.tangent;
        }
        same_setup
    }

    /// Replaces the problem by `problem`, which must differ from it in its loads only (forces,
    /// gravity, prescribed displacements, activations, material parameters: one input of a
    /// sweep changed). Keeps the DOF map, element geometry, pattern, colouring and symbolic
    /// analysis, so that the next solve skips the set-up. `Err` says what differs in structure:
    /// then make a new solver.
    pub fn reload(&mut self, problem: Problem) -> Result<(), String> {
        let start = Instant::now();
        validate_step(&problem.step).map_err(|e| e.to_string())?;
        let materials = build_materials(&problem).map_err(|e| e.to_string())?;
        self.model.reload(&problem, materials)?;
        self.problem = Cow::Owned(problem);
        self.setup_seconds = start.elapsed().as_secs_f64();
        Ok(())
    }

    /// The discretised model (DOF map, pattern, elements).
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// Solves from the undeformed state up to the full load.
    pub fn solve(&mut self) -> Result<Solution, SolveError> {
        let zero = vec![0.0; self.model.unknowns()];
        self.run(zero, 0.0, 1.0, true)
    }

    /// Solves for the loads scaled by `load_scale`, starting Newton from `initial_displacement`
    /// (per mesh node, mm; e.g. the previous solution of a continuation sweep) in one increment.
    /// If that increment fails, falls back to ramping the load from the undeformed state.
    pub fn solve_from(
        &mut self,
        initial_displacement: &[[f64; 3]],
        load_scale: f64,
    ) -> Result<Solution, SolveError> {
        match self.try_solve_from(initial_displacement, load_scale) {
            Err(SolveError::Input(why)) => Err(SolveError::Input(why)),
            Err(_) => {
                let zero = vec![0.0; self.model.unknowns()];
                self.run(zero, 0.0, load_scale, true)
            }
            solved => solved,
        }
    }

    /// [`Solver::solve_from`] without the fallback: one increment from `initial_displacement`,
    /// `Err` when Newton does not converge from there (or an element inverts). The caller can
    /// then step from a converged state in smaller steps of its own inputs, which a load scale
    /// cannot express (a sweep changes one thread's force, not every load at once).
    pub fn try_solve_from(
        &mut self,
        initial_displacement: &[[f64; 3]],
        load_scale: f64,
    ) -> Result<Solution, SolveError> {
        if initial_displacement.len() != self.model.map.node_count {
            return Err(SolveError::Input(format!(
                "the initial displacement has {} nodes, the mesh {}",
                initial_displacement.len(),
                self.model.map.node_count
            )));
        }
        let mut u = vec![0.0; self.model.unknowns()];
        for (r, &d) in self.model.map.free_to_full.iter().enumerate() {
            u[r] = initial_displacement[d as usize / 3][d as usize % 3];
        }
        self.newton.exact_below = newton::EXACT_BELOW_FROM_PREDICTION;
        let predicted = self.run(u, load_scale, load_scale, false);
        self.newton.exact_below = newton::EXACT_BELOW;
        predicted
    }

    fn new_stats(&self) -> SolveStats {
        SolveStats {
            nodes: self.problem.mesh.node_count(),
            elements: self.problem.mesh.element_count(),
            trusses: self.problem.trusses.len(),
            dofs: self.model.unknowns(),
            matrix_nnz: self.model.pattern.nnz(),
            factor_nnz: self.newton.cholesky.factor_nnz(),
            warnings: self.warnings.clone(),
            seconds: Seconds {
                setup: self.setup_seconds,
                ..Default::default()
            },
            ..Default::default()
        }
    }

    /// Load stepping from `(u, lambda0)` to `target`; `ramp` false allows one increment only.
    fn run(
        &mut self,
        mut u: Vec<f64>,
        lambda0: f64,
        target: f64,
        ramp: bool,
    ) -> Result<Solution, SolveError> {
        let start = Instant::now();
        let mut stats = self.new_stats();
        let outcome = self.run_steps(&mut u, lambda0, target, ramp, &mut stats);
        stats.seconds.total = self.setup_seconds + start.elapsed().as_secs_f64();
        let lambda = match outcome {
            Ok(lambda) => lambda,
            Err(error) => {
                // The set-up is counted once, in the solve that converges.
                stats.seconds.total -= self.setup_seconds;
                stats.seconds.setup = 0.0;
                self.failed_work.absorb(&stats);
                return Err(error);
            }
        };
        stats.absorb(&std::mem::take(&mut self.failed_work));
        stats.converged_fraction = lambda;
        let mut displacement = vec![[0.0; 3]; self.model.map.node_count];
        self.model.map.expand(&u, lambda, &mut displacement);
        stats.max_displacement_mm = displacement
            .iter()
            .map(|d| (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt())
            .fold(0.0, f64::max);
        Ok(Solution {
            displacement,
            stats,
        })
    }

    /// The increments of [`Solver::run`]: `u` ends at the converged state; the load fraction
    /// reached.
    fn run_steps(
        &mut self,
        u: &mut Vec<f64>,
        lambda0: f64,
        target: f64,
        ramp: bool,
        stats: &mut SolveStats,
    ) -> Result<f64, SolveError> {
        let step = self.problem.step;
        let nonlinear = step.nlgeom || self.problem.trusses.iter().any(|t| t.tension_only);
        let (max_inc, min_inc) = if nonlinear {
            (step.max_increment, step.min_increment)
        } else {
            (1.0, 1.0)
        };
        let mut lambda = lambda0;
        let mut increment = if ramp {
            (step.initial_increment.min(max_inc)) * target.abs().max(1e-300)
        } else {
            0.0
        };
        let span = (target - lambda0).abs().max(1e-300);
        let mut previous: Option<(Vec<f64>, f64)> = None;
        let mut with_predictor = true;
        loop {
            let next = if ramp {
                if target > lambda {
                    (lambda + increment).min(target)
                } else {
                    (lambda - increment).max(target)
                }
            } else {
                target
            };
            let before = u.clone();
            // Predictor: extrapolate the last converged increment.
            if let (Some((du_prev, dl_prev)), true) = (&previous, with_predictor) {
                let factor = (next - lambda) / dl_prev;
                for (ui, di) in u.iter_mut().zip(du_prev) {
                    *ui += factor * di;
                }
            }
            let outcome = self
                .newton
                .increment(&self.model, u, next, &self.options, stats);
            match outcome {
                Ok(report) => {
                    let du: Vec<f64> = u.iter().zip(&before).map(|(a, b)| a - b).collect();
                    previous = Some((du, next - lambda));
                    with_predictor = true;
                    lambda = next;
                    stats.load_steps += 1;
                    stats.increments.push(newton_record(lambda, &report));
                    if (lambda - target).abs() <= 1e-12 * span || !ramp {
                        break;
                    }
                    if report.iterations <= 5 {
                        increment = (increment * 1.5).min(max_inc * span);
                    }
                }
                Err(failure) => {
                    *u = before;
                    if newton::trace_enabled() {
                        eprintln!(
                            "increment to {next:.4} failed: {}",
                            self.describe_failure(&failure)
                        );
                    }
                    stats
                        .cutback_reasons
                        .push(format!("{next:.4}: {}", self.describe_failure(&failure)));
                    if let IncrementFailure::ZeroPivot(unknown) = failure {
                        return Err(self.singular_error(unknown));
                    }
                    if with_predictor && previous.is_some() {
                        with_predictor = false;
                        stats.cutbacks += 1;
                        continue;
                    }
                    stats.cutbacks += 1;
                    increment *= 0.25;
                    if !ramp || increment < min_inc * span * (1.0 - 1e-9) {
                        return Err(self.failure_error(failure, lambda, next));
                    }
                    with_predictor = true;
                }
            }
        }
        Ok(lambda)
    }

    fn describe_failure(&self, failure: &IncrementFailure) -> String {
        match failure {
            IncrementFailure::Inverted(inv) => format!(
                "element {} inverted (det F = {:.3e})",
                assembly::element_id(&self.problem, inv.element),
                inv.jacobian
            ),
            IncrementFailure::Diverged(why) => why.clone(),
            IncrementFailure::ZeroPivot(unknown) => format!(
                "zero pivot at {}",
                self.model.map.describe_free(&self.problem, *unknown)
            ),
        }
    }

    fn singular_error(&self, unknown: usize) -> SolveError {
        SolveError::Singular {
            modes: vec![format!(
                "no stiffness at {} (a mechanism: a node held only by trusses or a slack cable, or a part held at too few points)",
                self.model.map.describe_free(&self.problem, unknown)
            )],
        }
    }

    fn failure_error(&self, failure: IncrementFailure, lambda: f64, attempted: f64) -> SolveError {
        match failure {
            IncrementFailure::Inverted(inv) => SolveError::InvertedElement {
                element_id: assembly::element_id(&self.problem, inv.element),
                fraction: attempted,
            },
            IncrementFailure::Diverged(why) => SolveError::NotConverged {
                last_converged_fraction: lambda,
                hint: format!(
                    "{why}; the increment was cut down to the minimum ({:e}); try a smaller *STATIC minimum increment, more Newton iterations, or check for a material instability or a load that exceeds what the model can carry",
                    self.problem.step.min_increment
                ),
            },
            IncrementFailure::ZeroPivot(unknown) => self.singular_error(unknown),
        }
    }
}

fn newton_record(lambda: f64, report: &newton::IncrementReport) -> IncrementRecord {
    IncrementRecord {
        load_fraction: lambda,
        iterations: report.iterations,
        residuals: report.residuals.clone(),
    }
}

fn validate_step(step: &problem::Step) -> Result<(), SolveError> {
    let ok = step.min_increment > 0.0
        && step.min_increment <= step.initial_increment
        && step.initial_increment <= step.max_increment
        && step.max_increment <= 1.0;
    if ok {
        Ok(())
    } else {
        Err(SolveError::Input(format!(
            "*STATIC increments must satisfy 0 < minimum <= initial <= maximum <= 1 (got initial {}, minimum {}, maximum {})",
            step.initial_increment, step.min_increment, step.max_increment
        )))
    }
}
