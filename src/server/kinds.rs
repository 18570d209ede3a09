//! The kinds of job: each runs an existing pipeline stage in-process and writes its results into
//! the folder it is given (the job runner makes that folder appear whole when the job is done).
//! Paths come from the client and are taken relative to the case folder, never outside it.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use super::jobs::JobContext;
use super::security::resolve_under;
use crate::fem::SolverOptions;
use crate::files::write_atomically;
use crate::imaging::components::largest_component;
use crate::imaging::{extract_isosurface, read_landmarks, read_nifti_volume, read_surface};
use crate::mesh::{FaceModel, TriSurface};
use crate::register::closest::bounds;
use crate::register::fit::{fit as fit_model, FitModel, FitParams, Patient};
use crate::scenario::Case;
use crate::{Error, Result};

/// A file of the case named by the client.
fn case_file(case_dir: &Path, relative: &str, what: &str) -> Result<PathBuf> {
    resolve_under(case_dir, relative).map_err(|_| {
        Error::Invalid(format!(
            "{what} '{relative}': no such file in the case folder (give a path relative to it; upload it first)"
        ))
    })
}

fn write_json(path: &Path, value: &serde_json::Value) -> Result<()> {
    let text = serde_json::to_string_pretty(value).unwrap_or_default();
    write_atomically(path, text.as_bytes())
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
    let mut case = Case::open(&path)?;
    let values: Vec<(String, f64)> = set.iter().map(|(k, v)| (k.clone(), *v)).collect();
    case.set_all(&values)?;
    context.report(0.02, "building the FE problem");
    let options = SolverOptions {
        progress: Some(context.solver_progress(0.05, 0.95)),
        ..SolverOptions::default()
    };
    let state = case.solve(&options, None)?;
    context.report(0.96, "writing the results");
    crate::cli::scenario::write_state(out, &state)?;
    let mut summary = crate::cli::scenario::state_json(&state)?;
    summary["scenario"] = scenario.into();
    summary["wall_seconds"] = start.elapsed().as_secs_f64().into();
    write_json(&out.join("stats.json"), &summary)?;
    Ok(summary)
}

/// The files of a fit, relative to the case folder.
pub struct FitInputs<'a> {
    pub model: &'a str,
    pub skin: Option<&'a str>,
    pub ct: Option<&'a str>,
    pub landmarks: Option<&'a str>,
}

/// Fits a face model of the case to the patient's skin scan or CT (as `facetwin model fit`).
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
    let (skin, bone) = match (inputs.skin, inputs.ct) {
        (Some(skin), None) => (
            read_surface(case_file(case_dir, skin, "skin surface")?)?,
            None,
        ),
        (None, Some(ct)) => {
            context.report(
                0.05,
                "extracting skin (-300 HU) and bone (+300 HU) from the CT",
            );
            let (skin, bone) = ct_surfaces(&case_file(case_dir, ct, "CT")?)?;
            (skin, Some(bone))
        }
        _ => {
            return Err(Error::Invalid(
                "a fit needs exactly one of \"skin\" (OBJ/STL/PLY) or \"ct\" (NIfTI)".into(),
            ))
        }
    };
    let region = bone.is_some().then(|| {
        let (lo, hi) = bounds(&skin.positions);
        (lo.map(|v| v + 2.0), hi.map(|v| v - 2.0))
    });
    let skin_nodes = model.mesh.node_set("skin_surface")?.to_vec();
    let bone_nodes = model.mesh.node_set("bone_attached")?.to_vec();
    context.report(0.2, "fitting: landmarks, elastic skin registration, repair");
    let result = fit_model(
        &FitModel {
            mesh: &model.mesh,
            skin_nodes: &skin_nodes,
            bone_nodes: &bone_nodes,
            landmarks: (!model_landmarks.names.is_empty()).then_some(&model_landmarks),
        },
        &Patient {
            skin: &skin,
            bone: bone.as_ref(),
            landmarks: patient_landmarks.as_ref(),
            scanned_region: region,
        },
        &FitParams::default(),
    )?;
    context.report(0.95, "writing the fitted model");
    let mut fitted = model.clone();
    fitted.mesh = result.mesh;
    for landmark in fitted.landmarks.values_mut() {
        landmark.position = fitted.mesh.positions[landmark.node as usize];
    }
    fitted.save(&out.join("fitted.json"))?;
    let mut report = result.report;
    report.seconds = start.elapsed().as_secs_f64();
    let summary = serde_json::to_value(&report)
        .map_err(|e| Error::Invalid(format!("cannot encode the fit report: {e}")))?;
    write_json(&out.join("fit_report.json"), &summary)?;
    Ok(summary)
}

/// Skin at -300 HU and bone at +300 HU, each the largest connected piece (drops the head-rest).
fn ct_surfaces(path: &Path) -> Result<(TriSurface, TriSurface)> {
    let volume = read_nifti_volume(path)?;
    let skin = largest_component(&extract_isosurface(&volume, -300.0)?).0;
    let bone = largest_component(&extract_isosurface(&volume, 300.0)?).0;
    if skin.triangles.is_empty() || bone.triangles.is_empty() {
        return Err(Error::Invalid(format!(
            "{}: no skin (-300 HU) or bone (+300 HU) surface found; is it a CT in HU?",
            path.display()
        )));
    }
    Ok((skin, bone))
}
