//! Stage 5: clinical scenarios over a model (threads, gravity and paralysis, bone moves, muscle
//! activations) and parameter sweeps by continuation.
//!
//! * [`file`](mod@file): the scenario JSON and its overrides by dotted name (`thread1.force`).
//! * [`build`](mod@build): scenario + face model -> [`Problem`](crate::fem::Problem).
//! * `threads`, `skin`, `locate`: laying threads in the hypodermis and tying their cones.
//! * `predictor`: the start of each sweep solve, extrapolated from the last states.
//! * `path`: from a solved state to the next inputs, in halved steps if the prediction fails.
//! * [`report`]: landmark displacements and the left-right asymmetry at the lip commissures.
//!
//! The entry is [`Case`]: load once, then [`Case::solve`] for any input values, or
//! [`Case::sweep`] for a sequence solved by continuation.

pub mod build;
pub mod file;
mod locate;
mod path;
pub(crate) mod predictor;
pub mod report;
mod skin;
mod threads;

pub use build::BuiltScenario;
pub use file::Scenario;
pub use locate::{ElementLocator, Location};
pub use path::Converged;
pub use report::ScenarioReport;
pub use threads::ThreadGeometry;

use std::path::{Path, PathBuf};

use crate::fem::{self, Solution, SolverOptions};
use crate::mesh::face_model::FaceModel;
use crate::Result;

/// The `model` of a scenario that asks for the default generic model.
pub const GENERIC_MODEL: &str = "generic";

/// A scenario with its face model loaded.
pub struct Case {
    pub scenario: Scenario,
    pub model: FaceModel,
    /// Where the model was read from.
    pub model_path: PathBuf,
    /// The solver of the last solve, kept for the next one when only loads change (a sweep,
    /// ROM training): its set-up and symbolic analysis are reused. Each solve factorizes
    /// afresh: the last state's factorization is a poor start at the next load and costs more
    /// iterations and factorizations than it saves.
    solver: Option<fem::Solver<'static>>,
}

/// What [`Case::solve_state`] does when Newton fails from the given start.
#[derive(Clone, Copy, PartialEq)]
enum Fallback {
    /// Ramp the whole load from the undeformed state.
    RampFromRest,
    /// Nothing: the error is returned (the caller takes smaller steps, `path.rs`).
    None,
}

/// One solved state of a scenario.
pub struct SolvedState {
    pub built: BuiltScenario,
    pub solution: Solution,
    pub report: ScenarioReport,
    /// Von Mises stress per element (MPa).
    pub von_mises: Vec<f64>,
    /// Smallest Jacobian determinant per element.
    pub min_jacobians: Vec<f64>,
}

impl Case {
    /// A scenario over a model already in memory (`model_path` says where it came from).
    pub fn new(scenario: Scenario, model: FaceModel, model_path: PathBuf) -> Case {
        Case {
            scenario,
            model,
            model_path,
            solver: None,
        }
    }

    /// Reads the scenario and the model it names (relative to the scenario file; `"generic"`
    /// builds the default generic model from the sample data's MediaPipe face).
    pub fn open(scenario_path: &Path) -> Result<Case> {
        let scenario = Scenario::read(scenario_path)?;
        let (model, model_path) = if scenario.model == GENERIC_MODEL {
            let face = crate::imaging::samples::require(crate::imaging::samples::MEDIAPIPE_OBJ)?;
            let (model, _) = crate::model::generic::build(&face, &Default::default())?;
            (model, face)
        } else {
            let base = scenario_path.parent().unwrap_or(Path::new("."));
            let path = base.join(&scenario.model);
            (FaceModel::load(&path)?, path)
        };
        Ok(Case::new(scenario, model, model_path))
    }

    /// Sets inputs by dotted name (`thread1.force`).
    pub fn set_all(&mut self, values: &[(String, f64)]) -> Result<()> {
        for (name, value) in values {
            self.scenario.set(name, *value)?;
        }
        Ok(())
    }

    /// Builds and solves the scenario as it stands; `initial` (node displacements, mm) starts
    /// Newton from a previous state of the same case (a continuation sweep). If Newton fails
    /// from there, the load is ramped from rest.
    pub fn solve(
        &mut self,
        options: &SolverOptions,
        initial: Option<&[[f64; 3]]>,
    ) -> Result<SolvedState> {
        self.solve_state(options, initial, Fallback::RampFromRest)
    }

    fn solve_state(
        &mut self,
        options: &SolverOptions,
        initial: Option<&[[f64; 3]]>,
        fallback: Fallback,
    ) -> Result<SolvedState> {
        let built = build::build(&self.scenario, &self.model)?;
        let solver = self.solver_for(&built.problem, options)?;
        let solution = match (initial, fallback) {
            (Some(start), Fallback::RampFromRest)
                if start.len() == built.problem.mesh.node_count() =>
            {
                solver.solve_from(start, 1.0)?
            }
            (Some(start), Fallback::None) => solver.try_solve_from(start, 1.0)?,
            _ => solver.solve()?,
        };
        let von_mises = fem::post::von_mises(solver.model(), &solution.displacement);
        let min_jacobians = fem::post::min_jacobians(solver.model(), &solution.displacement);
        let report = report::report(&self.model, &built, &solution);
        Ok(SolvedState {
            built,
            solution,
            report,
            von_mises,
            min_jacobians,
        })
    }

    /// `du/dF` (mm/N per mesh node) at the converged `state` (node displacements, mm) of the
    /// scenario as it stands, for the input `THREAD.force`. The pull enters as the fixed nodal
    /// force `pull_direction * force` at the thread's last cone node (`threads.rs`), so its
    /// derivative is `pull_direction` there; the tangent is the exact one at `state`
    /// ([`fem::Solver::load_sensitivity`]).
    pub fn force_sensitivity(
        &mut self,
        input: &str,
        state: &[[f64; 3]],
        options: &SolverOptions,
    ) -> Result<fem::LoadSensitivity> {
        let mut all = self.force_sensitivities(&[input], state, options)?;
        Ok(all.remove(0))
    }

    /// [`Case::force_sensitivity`] for several thread forces at once, from one factorization.
    pub fn force_sensitivities(
        &mut self,
        inputs: &[&str],
        state: &[[f64; 3]],
        options: &SolverOptions,
    ) -> Result<Vec<fem::LoadSensitivity>> {
        let built = build::build(&self.scenario, &self.model)?;
        let d_forces: Vec<Vec<fem::problem::NodalForce>> = inputs
            .iter()
            .map(|input| pull_derivative(&built, input))
            .collect::<Result<_>>()?;
        let slices: Vec<&[fem::problem::NodalForce]> = d_forces.iter().map(Vec::as_slice).collect();
        let solver = self.solver_for(&built.problem, options)?;
        Ok(solver.load_sensitivities(state, &slices)?)
    }

    /// The last solve's solver reloaded with `problem` when only its loads changed, else a
    /// new one.
    fn solver_for(
        &mut self,
        problem: &fem::Problem,
        options: &SolverOptions,
    ) -> Result<&mut fem::Solver<'static>> {
        let reused = match &mut self.solver {
            Some(solver) => solver.set_options(options) && solver.reload(problem.clone()).is_ok(),
            None => false,
        };
        if !reused {
            self.solver = None;
            self.solver = Some(fem::Solver::owning(problem.clone(), options)?);
        }
        Ok(self.solver.as_mut().expect("set above"))
    }

    /// Solves for each value of one input in turn, each solve starting from the last.
    /// `on_state` is handed every state as soon as it is solved (to write it out at once, or to
    /// hand it on to a writer thread while the next state solves).
    pub fn sweep(
        &mut self,
        name: &str,
        values: &[f64],
        options: &SolverOptions,
        mut on_state: impl FnMut(usize, f64, SolvedState) -> Result<()>,
    ) -> Result<()> {
        // The last solved states: the start of each solve is their extrapolation (a
        // predictor), which on a smooth response lands close to the answer, so Newton only
        // corrects it.
        let mut history = predictor::History::new(values);
        let names = [name.to_string()];
        for (i, &value) in values.iter().enumerate() {
            let start = history.predict(value);
            let state = match history.last() {
                Some((last_value, last_state)) => {
                    let from = path::Converged {
                        values: &[last_value],
                        displacement: last_state,
                    };
                    self.solve_continued(&names, from, &[value], start.as_deref(), options)?
                }
                None => {
                    self.scenario.set(name, value)?;
                    self.solve(options, None)?
                }
            };
            history.push(value, state.solution.displacement.clone());
            on_state(i, value, state)?;
        }
        Ok(())
    }
}

/// The solver settings for scenarios: the defaults, with element tangents projected to positive
/// semi-definite ([`fem::TangentTreatment::Projected`]). A thread's cones pull soft fat hard
/// enough to make the exact tangent indefinite far from the thread; the projected one solves
/// a thread's pull in one load step where the exact one needs cutbacks. The numeric
/// factorization runs on rayon's threads: a sweep's time is mostly factorizations, and they
/// run faster on all cores when nothing else competes for them.
pub fn solver_options() -> SolverOptions {
    SolverOptions {
        tangent: fem::TangentTreatment::Projected,
        parallel_factorization: true,
        ..SolverOptions::default()
    }
}

/// `FROM:TO:COUNT` as `COUNT` evenly spaced values.
pub fn parse_range(text: &str) -> std::result::Result<Vec<f64>, String> {
    let parts: Vec<&str> = text.split(':').collect();
    let [from, to, count] = parts.as_slice() else {
        return Err(format!("'{text}': expected FROM:TO:COUNT, e.g. 0:20:26"));
    };
    let number = |s: &str| {
        s.trim()
            .parse::<f64>()
            .map_err(|_| format!("'{s}' is not a number"))
    };
    let (from, to) = (number(from)?, number(to)?);
    let count: usize = count
        .trim()
        .parse()
        .map_err(|_| format!("'{count}' is not a whole number of values"))?;
    if count == 0 {
        return Err("COUNT must be at least 1".into());
    }
    if count == 1 {
        return Ok(vec![from]);
    }
    Ok((0..count)
        .map(|i| from + (to - from) * i as f64 / (count - 1) as f64)
        .collect())
}

/// The derivative of the nodal forces towards `THREAD.force`: the pull direction at the
/// thread's last cone node.
fn pull_derivative(
    built: &build::BuiltScenario,
    input: &str,
) -> Result<Vec<fem::problem::NodalForce>> {
    let thread_name = input.strip_suffix(".force").ok_or_else(|| {
        crate::Error::Invalid(format!(
            "{input}: derivatives are only available for a thread's force (THREAD.force)"
        ))
    })?;
    let thread = built
        .threads
        .iter()
        .find(|t| t.name == thread_name)
        .ok_or_else(|| {
            crate::Error::Invalid(format!("{input}: the scenario has no thread {thread_name}"))
        })?;
    let node = *thread
        .cone_nodes
        .last()
        .ok_or_else(|| crate::Error::Invalid(format!("thread {thread_name} has no cone")))?;
    Ok((0..3)
        .map(|k| fem::problem::NodalForce {
            node,
            dof: k as u8,
            value: thread.pull_direction[k],
        })
        .collect())
}

#[cfg(test)]
mod tests {
    #[test]
    fn ranges() {
        assert_eq!(
            super::parse_range("0:20:5").unwrap(),
            vec![0.0, 5.0, 10.0, 15.0, 20.0]
        );
        assert!(super::parse_range("0:20").is_err());
        assert!(super::parse_range("0:x:3").is_err());
    }
}
