//! The placement check of the planning page: a scenario's threads laid in the case's model by
//! the scenario stage itself (`scenario::build`, which refuses a cone outside the mesh or outside
//! the hypodermis), one thread at a time so that the page can mark each invalid thread with its
//! own message before anything is solved.

use std::path::Path;

use serde::Serialize;

use super::security::resolve_under;
use crate::mesh::FaceModel;
use crate::scenario::{build, Scenario, GENERIC_MODEL};
use crate::{Error, Result};

/// The verdict on one thread.
#[derive(Debug, Serialize)]
pub struct ThreadCheck {
    pub name: String,
    pub valid: bool,
    /// Why it cannot be laid (which cone, where, in which layer), when invalid.
    pub error: Option<String>,
}

/// The verdict on a scenario: each thread, and whatever else stops the scenario from building.
#[derive(Debug, Serialize)]
pub struct PlacementCheck {
    pub valid: bool,
    pub threads: Vec<ThreadCheck>,
    /// An error not tied to one thread (materials, muscles, bone moves), when any.
    pub error: Option<String>,
    pub warnings: Vec<String>,
}

/// Checks the scenario text (as the page would save it in the case folder) against its model,
/// named relative to the case folder. Errors only for a scenario that cannot be read at all
/// (bad JSON, fields out of range) or a model that is missing.
pub fn check(case_dir: &Path, scenario_text: &str) -> Result<PlacementCheck> {
    let scenario = Scenario::parse(scenario_text, "the scenario")?;
    if scenario.model == GENERIC_MODEL {
        return Err(Error::Invalid(
            "the scenario names the generic model: upload the case's model and name it in \"model\""
                .into(),
        ));
    }
    let model_path = resolve_under(case_dir, &scenario.model).map_err(|_| {
        Error::Invalid(format!(
            "model '{}': no such file in the case folder; upload it first",
            scenario.model
        ))
    })?;
    let model = FaceModel::load(&model_path)?;
    let threads: Vec<ThreadCheck> = scenario
        .threads
        .iter()
        .map(|thread| {
            let alone = Scenario {
                threads: vec![thread.clone()],
                rom: None,
                ..scenario.clone()
            };
            let error = build::build(&alone, &model).err().map(|e| e.to_string());
            ThreadCheck {
                name: thread.name.clone(),
                valid: error.is_none(),
                error,
            }
        })
        .collect();
    let (error, warnings) = if threads.iter().all(|t| t.valid) {
        match build::build(&scenario, &model) {
            Ok(built) => (None, built.warnings),
            Err(e) => (Some(e.to_string()), Vec::new()),
        }
    } else {
        (None, Vec::new())
    };
    Ok(PlacementCheck {
        valid: error.is_none() && threads.iter().all(|t| t.valid),
        threads,
        error,
        warnings,
    })
}
