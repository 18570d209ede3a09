//! The kinds of job: each runs an existing pipeline stage in-process and writes its results into
//! the folder it is given (the job runner makes that folder appear whole when the job is done).
//! Paths come from the client and are taken relative to the case folder, never outside it.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use super::jobs::JobContext;
use super::security::resolve_under;
use crate::app::fit::{fit_face, FitRequest, PatientData};
use crate::app::solve::{solve_scenario, write_json};
use crate::app::train::{train_to_file, InputRange, TrainObserver, TrainSetup, TrainedRom};
use crate::fem::SolverOptions;
use crate::imaging::{read_landmarks, read_surface};
use crate::mesh::FaceModel;
use crate::register::fit::{FitMethod, FitParams};
use crate::scenario::{Scenario, GENERIC_MODEL};
use crate::{Error, Result};

/// A file of the case named by the client.
fn case_file(case_dir: &Path, relative: &str, what: &str) -> Result<PathBuf> {
    resolve_under(case_dir, relative).map_err(|_| {
        Error::Invalid(format!(
            "{what} '{relative}': no such file in the case folder (give a path relative to it; upload it first)"
        ))
    })
}

/// Solves a scenario of the case with the given inputs.
pub fn solve(
    case_dir: &Path,
    scenario: &str,
    set: &BTreeMap<String, f64>,
    out: &Path,
    context: &Arc<JobContext>,
) -> Result<serde_json::Value> {
    let start = Instant::now();
    let path = case_file(case_dir, scenario, "scenario")?;
    context.report(0.0, "reading the scenario and its model");
    scenario_model(case_dir, &path)?;
    let values: Vec<(String, f64)> = set.iter().map(|(k, v)| (k.clone(), *v)).collect();
    context.report(0.02, "building the FE problem");
    let options = SolverOptions {
        progress: Some(context.solver_progress(0.05, 0.95)),
        ..crate::scenario::solver_options()
    };
    let mut summary = solve_scenario(&path, &values, out, &options)?.report;
    context.report(0.96, "writing the results");
    summary["scenario"] = scenario.into();
    summary["wall_seconds"] = start.elapsed().as_secs_f64().into();
    write_json(&out.join("stats.json"), &summary)?;
    Ok(summary)
}

/// The model a scenario of the case names: inside the case folder (relative to the scenario
/// file, as `scenario::Case` reads it), or `None` for the generic model built from the sample data.
pub fn scenario_model(case_dir: &Path, scenario_path: &Path) -> Result<Option<PathBuf>> {
    let scenario = Scenario::read(scenario_path)?;
    if scenario.model == GENERIC_MODEL {
        return Ok(None);
    }
    let base = scenario_path.parent().unwrap_or(case_dir);
    let outside = || {
        Error::Invalid(format!(
            "the scenario's model '{}' is not a file of the case folder: upload the model into the case and name it there",
            scenario.model
        ))
    };
    let path = base
        .join(&scenario.model)
        .canonicalize()
        .map_err(|_| outside())?;
    let root = case_dir
        .canonicalize()
        .map_err(|e| Error::io(case_dir, e))?;
    if path.starts_with(&root) && path.is_file() {
        Ok(Some(path))
    } else {
        Err(outside())
    }
}

/// What a training job asks for (the fields of the `train` job).
pub struct TrainRequest<'a> {
    pub scenario: &'a str,
    pub inputs: &'a BTreeMap<String, [f64; 2]>,
    pub set: &'a BTreeMap<String, f64>,
    pub tolerance: Option<f64>,
    pub budget: Option<usize>,
    pub held_out: Option<usize>,
}

impl TrainRequest<'_> {
    /// The same training as `facetwin rom train SCENARIO --input NAME=FROM:TO --set NAME=VALUE`.
    fn setup(&self, scenario: PathBuf) -> TrainSetup {
        TrainSetup {
            scenario,
            inputs: self
                .inputs
                .iter()
                .map(|(name, [from, to])| InputRange {
                    name: name.clone(),
                    from: *from,
                    to: *to,
                })
                .collect(),
            set: self.set.iter().map(|(n, v)| (n.clone(), *v)).collect(),
            tolerance: self.tolerance,
            budget: self.budget,
            held_out: self.held_out,
            validation_samples: None,
            validation_seed: None,
            // The jobs' progress counts separate solves against the budget: the plan trainer.
            sweep_points: None,
            max_training: None,
            no_slopes: false,
            plan: true,
        }
    }
}

/// The work directory of a training: one per scenario text, model file and inputs, so that the
/// same training started again reuses its finished solves and a changed one (a moved thread)
/// never does. The tolerance and budget are left out: they change which solves are needed, not
/// what a solve gives.
fn training_work_dir(case_dir: &Path, setup: &TrainSetup, model: Option<&Path>) -> Result<PathBuf> {
    use sha2::{Digest, Sha256};
    let mut hash = Sha256::new();
    let scenario = std::fs::read(&setup.scenario).map_err(|e| Error::io(&setup.scenario, e))?;
    hash.update(&scenario);
    match model {
        Some(path) => hash.update(std::fs::read(path).map_err(|e| Error::io(path, e))?),
        None => hash.update(GENERIC_MODEL.as_bytes()),
    }
    // The texts of `--input NAME=FROM:TO` and `--set NAME=VALUE` (numbers in Rust's shortest
    // round-trip form), so that a work directory keeps its key.
    let texts = (setup.inputs.iter().map(InputRange::to_string)).chain(
        setup
            .set
            .iter()
            .map(|(name, value)| format!("{name}={value}")),
    );
    for text in texts {
        hash.update(b"\n");
        hash.update(text.as_bytes());
    }
    let key: String = hash.finalize()[..8]
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect();
    Ok(case_dir.join("training").join(key))
}

/// Where a training stands, shared by the solver's progress callback and the training's observer
/// (both run on the job thread).
#[derive(Default)]
struct TrainProgress {
    budget: usize,
    tolerance_mm: f64,
    /// Solves stored before this job started (reused).
    reused: usize,
    /// Solves done by this job.
    fresh: usize,
    current: String,
    training_points: usize,
    max_error_mm: Option<f64>,
}

impl TrainProgress {
    fn fraction(&self) -> f64 {
        let done = (self.reused + self.fresh).saturating_sub(1) as f64;
        0.02 + 0.95 * (done / self.budget.max(1) as f64).min(1.0)
    }

    fn message(&self, solver: &str) -> String {
        let error = match self.max_error_mm {
            Some(e) => format!(
                "; held-out max error {e:.4} mm (tolerance {} mm) with {} training solves",
                self.tolerance_mm, self.training_points
            ),
            None => String::new(),
        };
        format!(
            "solve {} of at most {} ({}{}){solver}{error}",
            self.reused + self.fresh,
            self.budget,
            self.current,
            if self.reused > 0 {
                format!("; {} reused from an earlier run", self.reused)
            } else {
                String::new()
            }
        )
    }

    fn details(&self) -> serde_json::Value {
        serde_json::json!({
            "solves": self.reused + self.fresh, "reused": self.reused, "budget": self.budget,
            "current": self.current, "training_points": self.training_points,
            "max_error_mm": self.max_error_mm, "tolerance_mm": self.tolerance_mm,
        })
    }
}

/// Trains a ROM over a scenario of the case, as `facetwin rom train` (the same library entry).
pub fn train(
    case_dir: &Path,
    request: &TrainRequest,
    out: &Path,
    context: &Arc<JobContext>,
) -> Result<serde_json::Value> {
    let start = Instant::now();
    let scenario_path = case_file(case_dir, request.scenario, "scenario")?;
    context.report(0.0, "reading the scenario and its model");
    let model = scenario_model(case_dir, &scenario_path)?;
    let setup = request.setup(scenario_path);
    let work = training_work_dir(case_dir, &setup, model.as_deref())?;
    let reused = std::fs::read_dir(work.join("snapshots")).map_or(0, |d| d.count());
    let progress = Arc::new(Mutex::new(TrainProgress {
        reused,
        current: "building the FE problem".into(),
        ..TrainProgress::default()
    }));
    // Only the job thread takes the lock, and a cancel unwinds outside it (in `report`).
    let final_details =
        |p: &Mutex<TrainProgress>| p.lock().unwrap_or_else(|e| e.into_inner()).details();
    let report = |solver: &str| {
        let (fraction, message, details) = {
            let p = progress.lock().unwrap_or_else(|e| e.into_inner());
            (p.fraction(), p.message(solver), p.details())
        };
        context.report_details(fraction, message, details);
    };
    let solver_progress: crate::fem::ProgressFn = {
        let progress = Arc::clone(&progress);
        let context = Arc::clone(context);
        Arc::new(move |s: &crate::fem::Progress| {
            let (fraction, message, details) = {
                let p = progress.lock().unwrap_or_else(|e| e.into_inner());
                let solver = format!(
                    ": load {:.0}%, Newton iteration {}, residual {:.1e}",
                    100.0 * s.load_fraction,
                    s.iteration,
                    s.residual
                );
                (p.fraction(), p.message(&solver), p.details())
            };
            context.report_details(fraction, message, details);
        })
    };
    let observer = TrainObserver {
        started: Some(Box::new(|config| {
            {
                let mut p = progress.lock().unwrap_or_else(|e| e.into_inner());
                p.budget = config.max_solves;
                p.tolerance_mm = config.tolerance_mm;
            }
            report("");
        })),
        solving: Some(Box::new(|inputs: &str| {
            {
                let mut p = progress.lock().unwrap_or_else(|e| e.into_inner());
                p.fresh += 1;
                p.current = inputs.to_string();
            }
            report("");
        })),
        step: Some(Box::new(|step| {
            {
                let mut p = progress.lock().unwrap_or_else(|e| e.into_inner());
                p.training_points = step.training_points;
                p.max_error_mm = Some(step.max_error_mm);
            }
            report("");
        })),
    };
    let options = SolverOptions {
        progress: Some(solver_progress),
        ..crate::scenario::solver_options()
    };
    let trained = train_to_file(&setup, &work, &out.join("rom.ftr"), options, observer)?;
    context.report(0.98, "writing the training report");
    let mut summary = training_summary(&trained, &work, case_dir);
    summary["scenario"] = request.scenario.into();
    summary["progress"] = final_details(&progress);
    summary["wall_seconds"] = start.elapsed().as_secs_f64().into();
    write_json(&out.join("training.json"), &summary)?;
    Ok(summary)
}

/// The figures of a finished training (those `facetwin rom train --json` prints).
fn training_summary(trained: &TrainedRom, work: &Path, case_dir: &Path) -> serde_json::Value {
    let outcome = &trained.outcome;
    let v = &outcome.rom.header.validation;
    let solves = &trained.solve_seconds;
    let history: Vec<_> = outcome
        .history
        .iter()
        .map(|s| serde_json::json!({"training_points": s.training_points, "modes": s.modes, "max_error_mm": s.max_error_mm}))
        .collect();
    serde_json::json!({
        "rom": "rom.ftr", "file_size_bytes": trained.size,
        "work": work.strip_prefix(case_dir).unwrap_or(work).display().to_string(),
        "stop_reason": v.stop_reason, "tolerance_mm": trained.config.tolerance_mm,
        "budget": trained.config.max_solves,
        "training_points": outcome.training_points, "held_out_points": outcome.held_out_points,
        "max_error_mm": v.max_error_mm, "p95_error_mm": v.p95_error_mm, "validation": v,
        "modes": outcome.rom.mode_count(),
        "solves_total": v.training_solves as usize + outcome.validation_points.len(),
        "solves_now": outcome.fresh_solves,
        "mean_solve_seconds": if solves.is_empty() { 0.0 } else { solves.iter().sum::<f64>() / solves.len() as f64 },
        "inputs": outcome.rom.header.inputs, "history": history,
    })
}

/// The files of a fit, relative to the case folder.
pub struct FitInputs<'a> {
    pub model: &'a str,
    pub skin: Option<&'a str>,
    pub ct: Option<&'a str>,
    pub landmarks: Option<&'a str>,
    pub method: FitMethod,
}

/// The case file the fit writes its automatic landmarks to (3D Slicer point list, LPS mm).
pub const AUTO_LANDMARKS_FILE: &str = "auto_landmarks.mrk.json";

/// Fits a face model of the case to the patient's skin scan or CT (as `facetwin model fit`);
/// without landmarks, its automatic landmarks are written to the case as [`AUTO_LANDMARKS_FILE`].
pub fn fit(
    case_dir: &Path,
    inputs: FitInputs,
    out: &Path,
    context: &Arc<JobContext>,
) -> Result<serde_json::Value> {
    let start = Instant::now();
    context.report(0.0, "reading the model");
    let model = FaceModel::load(&case_file(case_dir, inputs.model, "model")?)?;
    let model_landmarks = model.landmark_set();
    let patient_landmarks = match inputs.landmarks {
        Some(p) => Some(read_landmarks(case_file(case_dir, p, "landmarks")?)?),
        None => None,
    };
    context.report(0.05, "reading the patient");
    // The CT as the CLI's fit reads it (bone pieces, the volume's scanned region).
    let patient = match (inputs.skin, inputs.ct) {
        (Some(skin), None) => PatientData {
            skin: read_surface(case_file(case_dir, skin, "skin surface")?)?,
            bone: None,
            ct: None,
            region: None,
        },
        (None, Some(ct)) => {
            context.report(
                0.05,
                "extracting skin (-300 HU) and bone (+300 HU) from the CT",
            );
            PatientData::from_ct(&case_file(case_dir, ct, "CT")?, None, None)?
        }
        _ => {
            return Err(Error::Invalid(
                "a fit needs exactly one of \"skin\" (OBJ/STL/PLY) or \"ct\" (NIfTI)".into(),
            ))
        }
    };
    context.report(0.2, "fitting: landmarks, elastic skin registration, repair");
    let request = FitRequest {
        model: &model,
        model_landmarks: &model_landmarks,
        patient: &patient,
        patient_landmarks: patient_landmarks.as_ref(),
        params: &FitParams {
            method: inputs.method,
            ..FitParams::default()
        },
    };
    let fitted = fit_face(&request, &|_| {})?;
    context.report(0.95, "writing the fitted model");
    fitted.model.save(&out.join("fitted.json"))?;
    let result = fitted.fit;
    // The planning page's "Load automatic" reads them from the case, to be moved and saved.
    if let Some(auto) = &result.report.automatic_landmarks {
        auto.write_markups(case_dir.join(AUTO_LANDMARKS_FILE))?;
    }
    let mut report = result.report;
    report.seconds = start.elapsed().as_secs_f64();
    let summary = serde_json::to_value(&report)
        .map_err(|e| Error::Invalid(format!("cannot encode the fit report: {e}")))?;
    write_json(&out.join("fit_report.json"), &summary)?;
    Ok(summary)
}
