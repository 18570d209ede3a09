//! Solving: an Abaqus/CalculiX deck, a scenario, or a sweep of one scenario input by
//! continuation, and writing the results (`displacements.csv` in mm, `result.vtu`, `stats.json`
//! or a sweep's `summary.json`). `facetwin solve`, `facetwin sweep` and the server's solve jobs
//! run these.

use std::fmt::Write as _;
use std::path::Path;
use std::time::Instant;

use crate::fem::inp::read_inp;
use crate::fem::vtu::{write_vtu, CellField};
use crate::fem::{self, Problem, Solution, SolverOptions};
use crate::files::write_atomically;
use crate::scenario::{Case, SolvedState};
use crate::{Error, Result};

/// A scenario solved and written: the solver's statistics merged with the scenario's report
/// ([`state_json`]) and the model file the scenario named.
pub struct ScenarioSolved {
    pub report: serde_json::Value,
    pub model_path: std::path::PathBuf,
}

/// Solves `scenario` with the inputs `set` (dotted names) and writes [`write_state`]'s files to
/// `out` (created if missing). `stats.json` is the caller's: it adds what it knows.
pub fn solve_scenario(
    scenario: &Path,
    set: &[(String, f64)],
    out: &Path,
    options: &SolverOptions,
) -> Result<ScenarioSolved> {
    let mut case = Case::open(scenario)?;
    case.set_all(set)?;
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    let state = case.solve(options, None)?;
    write_state(out, &state)?;
    Ok(ScenarioSolved {
        report: state_json(&state)?,
        model_path: case.model_path.clone(),
    })
}

/// Writes `value` as pretty JSON to `path`, atomically.
pub fn write_json(path: &Path, value: &serde_json::Value) -> Result<()> {
    let text = serde_json::to_string_pretty(value).unwrap_or_default();
    write_atomically(path, text.as_bytes())
}

/// The solver statistics with the scenario's report merged in.
pub fn state_json(state: &SolvedState) -> Result<serde_json::Value> {
    let mut value = serde_json::to_value(&state.solution.stats)
        .map_err(|e| Error::Invalid(format!("statistics: {e}")))?;
    let report =
        serde_json::to_value(&state.report).map_err(|e| Error::Invalid(format!("report: {e}")))?;
    for (key, v) in report.as_object().into_iter().flatten() {
        value[key] = v.clone();
    }
    if let Some(w) = value["warnings"].as_array_mut() {
        w.extend(state.built.warnings.iter().map(|s| serde_json::json!(s)));
    }
    Ok(value)
}

/// `displacements.csv` over the model's nodes (the thread cone nodes are left out) and
/// `result.vtu`, for `facetwin solve`, sweeps and the server's solve jobs.
pub fn write_state(dir: &Path, state: &SolvedState) -> Result<()> {
    let problem = &state.built.problem;
    // The model nodes only in the CSV (the VTU keeps the cone nodes, to draw the threads).
    let n = state.built.model_nodes;
    let csv = displacement_csv(
        &problem.mesh.node_ids[..n],
        &state.solution.displacement[..n],
    );
    write_atomically(&dir.join("displacements.csv"), csv.as_bytes())?;
    write_result_vtu(
        dir,
        problem,
        &state.solution,
        &state.von_mises,
        &state.min_jacobians,
    )
}

/// A sweep: one scenario input over a sequence of values, the others fixed.
pub struct SweepRequest<'a> {
    pub scenario: &'a Path,
    /// The dotted name of the swept input (e.g. `thread1.force`) and its values.
    pub name: &'a str,
    pub values: &'a [f64],
    /// Other inputs fixed for the whole sweep.
    pub set: &'a [(String, f64)],
    /// Where `state_NNN/` and `summary.json` go (created if missing).
    pub out: &'a Path,
    pub options: &'a SolverOptions,
}

/// Solves the sweep by continuation; every state is written as soon as it is solved (with
/// `summary.json` updated), so a stopped sweep keeps what it finished. `written` is told of
/// each value whose state is on disk. Returns the final summary.
pub fn sweep(request: &SweepRequest, written: &(dyn Fn(f64) + Sync)) -> Result<serde_json::Value> {
    let start = Instant::now();
    let mut case = Case::open(request.scenario)?;
    case.set_all(request.set)?;
    let out = request.out;
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    let writer = StateWriter {
        out,
        name: request.name,
        values: request.values,
        start,
        written,
    };
    // The states are written on a second thread while the next one solves: the solver's
    // factorization runs on one core, so the files cost no wall time (a bounded channel keeps
    // at most one solved state waiting).
    let states = std::thread::scope(|scope| -> Result<Vec<serde_json::Value>> {
        let (send, receive) = std::sync::mpsc::sync_channel::<(usize, f64, SolvedState)>(1);
        let written = scope.spawn(move || writer.write_all(receive));
        let solved = case.sweep(
            request.name,
            request.values,
            request.options,
            |i, value, state| {
                // A closed channel means the writer failed: its error is reported below.
                let _ = send.send((i, value, state));
                Ok(())
            },
        );
        drop(send);
        let states = written
            .join()
            .map_err(|_| Error::Invalid("the state writer thread panicked".into()))??;
        solved.map(|()| states)
    })?;
    Ok(sweep_summary(request.name, request.values, &states, start))
}

/// `summary.json` of a sweep: the values, one entry per state written so far, the seconds.
fn sweep_summary(
    name: &str,
    values: &[f64],
    states: &[serde_json::Value],
    start: Instant,
) -> serde_json::Value {
    serde_json::json!({
        "param": name, "values": values, "states": states,
        "seconds": start.elapsed().as_secs_f64(),
    })
}

/// Writes a sweep's states as they come (`state_NNN/` and an updated `summary.json` after each,
/// atomically, so that a stopped sweep keeps every state it wrote).
struct StateWriter<'a> {
    out: &'a Path,
    name: &'a str,
    values: &'a [f64],
    start: Instant,
    written: &'a (dyn Fn(f64) + Sync),
}

impl StateWriter<'_> {
    fn write_all(
        &self,
        states: std::sync::mpsc::Receiver<(usize, f64, SolvedState)>,
    ) -> Result<Vec<serde_json::Value>> {
        let mut entries = Vec::new();
        for (i, value, state) in states {
            let dir = self.out.join(format!("state_{i:03}"));
            std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
            write_state(&dir, &state)?;
            let mut entry = state_json(&state)?;
            entry["value"] = value.into();
            entry["dir"] = dir.display().to_string().into();
            entries.push(entry);
            let summary = sweep_summary(self.name, self.values, &entries, self.start);
            write_atomically(
                &self.out.join("summary.json"),
                serde_json::to_string_pretty(&summary)
                    .unwrap_or_default()
                    .as_bytes(),
            )?;
            (self.written)(value);
        }
        Ok(entries)
    }
}

/// Solves an Abaqus/CalculiX `.inp` deck and writes `displacements.csv`, `result.vtu` and
/// `stats.json` (the solver's statistics, the largest von Mises stress in MPa and the smallest
/// element Jacobian) to `out` (created if missing). Returns what `stats.json` holds.
pub fn solve_deck(deck: &Path, out: &Path, options: &SolverOptions) -> Result<serde_json::Value> {
    let start = Instant::now();
    if !deck.is_file() {
        return Err(Error::Invalid(format!(
            "{}: no such file (give the path of an .inp deck)",
            deck.display()
        )));
    }
    let problem = read_inp(deck)?;
    let read_seconds = start.elapsed().as_secs_f64();
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    let mut solver = fem::Solver::new(&problem, options)?;
    let solution = solver.solve()?;
    let von_mises = fem::post::von_mises(solver.model(), &solution.displacement);
    let jacobians = fem::post::min_jacobians(solver.model(), &solution.displacement);

    let write_start = Instant::now();
    write_results(out, &problem, &solution, &von_mises, &jacobians)?;
    let mut report = serde_json::to_value(&solution.stats)
        .map_err(|e| Error::Invalid(format!("statistics: {e}")))?;
    report["model"] = deck.display().to_string().into();
    report["out"] = out.display().to_string().into();
    report["read_seconds"] = read_seconds.into();
    report["write_seconds"] = write_start.elapsed().as_secs_f64().into();
    report["wall_seconds"] = start.elapsed().as_secs_f64().into();
    report["max_von_mises_mpa"] = von_mises.iter().copied().fold(0.0, f64::max).into();
    report["min_jacobian"] = jacobians
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min)
        .into();
    write_json(&out.join("stats.json"), &report)?;
    Ok(report)
}

/// `displacements.csv` over every node and `result.vtu`.
pub fn write_results(
    dir: &Path,
    problem: &Problem,
    solution: &Solution,
    von_mises: &[f64],
    jacobians: &[f64],
) -> Result<()> {
    let csv = displacement_csv(&problem.mesh.node_ids, &solution.displacement);
    write_atomically(&dir.join("displacements.csv"), csv.as_bytes())?;
    write_result_vtu(dir, problem, solution, von_mises, jacobians)
}

/// `result.vtu`: the mesh, its displacement (mm), von Mises stress (MPa) and smallest Jacobian.
pub fn write_result_vtu(
    dir: &Path,
    problem: &Problem,
    solution: &Solution,
    von_mises: &[f64],
    jacobians: &[f64],
) -> Result<()> {
    write_vtu(
        &dir.join("result.vtu"),
        &problem.mesh,
        &solution.displacement,
        &[
            CellField {
                name: "von_mises_MPa",
                values: von_mises,
            },
            CellField {
                name: "min_jacobian",
                values: jacobians,
            },
        ],
    )
}

/// `node,ux,uy,uz` (mm) with the deck's node numbers, values to full precision.
pub fn displacement_csv(node_ids: &[u64], displacement: &[[f64; 3]]) -> String {
    let mut csv = String::with_capacity(64 * displacement.len() + 16);
    csv.push_str("node,ux,uy,uz\n");
    for (id, u) in node_ids.iter().zip(displacement) {
        let _ = writeln!(csv, "{id},{:e},{:e},{:e}", u[0], u[1], u[2]);
    }
    csv
}
