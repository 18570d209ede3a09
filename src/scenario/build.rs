//! From a scenario and its face model to the finite element problem.
//!
//! * Materials: one per layer (the model's defaults or the scenario's overrides), muscle fibres
//!   from the model, activations from the scenario's muscles and paralysis tone.
//! * Bone: the `bone_attached` nodes are held, and with them the deep nodes held like bone over
//!   the orbits, the nasal cartilage and on the fascia of the jaw muscles (`orbit_held`,
//!   `nasal_cartilage_held`, `fascia_held`, when the model has them: [`FaceModel::held_nodes`]);
//!   those over a moved bone follow its rigid move.
//! * Gravity: density times g over every layer.
//! * Threads: cone nodes tied to the hypodermis, wire trusses, the pull at the uppermost cone.

use std::collections::BTreeMap;

use glam::{DMat3, DVec3};

use super::file::{BoneMove, PointSpec, Scenario};
use super::locate::ElementLocator;
use super::skin::SkinNormals;
use super::threads::{lay_thread, ThreadGeometry, Tissue};
use crate::fem::problem::{BodyLoad, Boundary, NamedMaterial, Problem, Section, Step};
use crate::mesh::face_model::FaceModel;
use crate::mesh::Vec3;
use crate::{Error, Result};

/// A scenario turned into a problem, with what is needed to report on it.
pub struct BuiltScenario {
    pub problem: Problem,
    /// The nodes of the face model (the threads' cone nodes come after them).
    pub model_nodes: usize,
    pub threads: Vec<ThreadGeometry>,
    /// Landmark name -> node index.
    pub landmarks: BTreeMap<String, u32>,
    pub skin_nodes: Vec<u32>,
    pub warnings: Vec<String>,
}

/// Builds the problem of `scenario` over `model`.
pub fn build(scenario: &Scenario, model: &FaceModel) -> Result<BuiltScenario> {
    let mut problem = Problem {
        mesh: model.mesh.clone(),
        step: Step::default(),
        ..Problem::default()
    };
    let mut warnings = Vec::new();
    add_materials(scenario, model, &mut problem)?;
    problem.fibres = model.fibres.clone();
    problem.activation = activations(scenario, model, &mut warnings)?;
    add_bone_boundaries(scenario, model, &mut problem)?;
    if let Some(gravity) = &scenario.gravity {
        let direction = DVec3::from_array(gravity.direction).normalize();
        let acceleration = (direction * gravity.g).to_array();
        for layer in &model.layers {
            problem.body_loads.push(BodyLoad {
                element_set: layer.clone(),
                acceleration,
            });
        }
    }
    let skin_nodes = model.mesh.node_set("skin_surface")?.to_vec();
    let threads = add_threads(scenario, model, &skin_nodes, &mut problem)?;
    let landmarks = model
        .landmarks
        .iter()
        .map(|(name, l)| (name.clone(), l.node))
        .collect();
    Ok(BuiltScenario {
        problem,
        model_nodes: model.mesh.node_count(),
        threads,
        landmarks,
        skin_nodes,
        warnings,
    })
}

/// The position of a point given directly or by a landmark.
pub fn resolve_point(spec: &PointSpec, model: &FaceModel) -> Result<Vec3> {
    match spec {
        PointSpec::Point { point } => Ok(*point),
        PointSpec::Landmark { landmark, offset } => {
            let l = model.landmarks.get(landmark).ok_or_else(|| {
                Error::Invalid(format!(
                    "no landmark named '{landmark}' in the model; it has: {}",
                    model
                        .landmarks
                        .keys()
                        .cloned()
                        .collect::<Vec<_>>()
                        .join(", ")
                ))
            })?;
            Ok((DVec3::from_array(l.position) + DVec3::from_array(*offset)).to_array())
        }
    }
}

fn add_materials(scenario: &Scenario, model: &FaceModel, problem: &mut Problem) -> Result<()> {
    for name in scenario.materials.keys() {
        if !model.layers.contains(name) {
            return Err(Error::Invalid(format!(
                "materials.{name}: the model has no such layer; its layers are {}",
                model.layers.join(", ")
            )));
        }
    }
    let density_override = scenario.gravity.as_ref().and_then(|g| g.density);
    for layer in &model.layers {
        let default = model.materials.get(layer).ok_or_else(|| {
            Error::Invalid(format!(
                "the model gives no material for its layer '{layer}'"
            ))
        })?;
        let (material_model, density) = match scenario.materials.get(layer) {
            Some(o) => (o.model.clone(), o.density.unwrap_or(default.density)),
            None => (default.model.clone(), default.density),
        };
        problem.materials.push(NamedMaterial {
            name: layer.clone(),
            model: material_model,
            density: density_override.unwrap_or(density),
        });
        problem.sections.push(Section {
            element_set: layer.clone(),
            material: layer.clone(),
        });
    }
    Ok(())
}

/// Per-element activation: explicit muscle activations first, else the paralysis tone of the
/// muscle's side.
fn activations(
    scenario: &Scenario,
    model: &FaceModel,
    warnings: &mut Vec<String>,
) -> Result<Vec<f64>> {
    let muscle_names: Vec<&str> = model.muscles.iter().map(|m| m.name.as_str()).collect();
    for name in scenario.muscles.keys() {
        if !muscle_names.contains(&name.as_str()) {
            return Err(Error::Invalid(format!(
                "muscles.{name}: the model has no such muscle; it has {}",
                muscle_names.join(", ")
            )));
        }
    }
    let mut activation = vec![0.0; model.mesh.element_count()];
    for name in &muscle_names {
        let level = scenario.muscles.get(*name).copied().or_else(|| {
            scenario.paralysis.as_ref().map(|p| {
                if name.ends_with(p.side.suffix()) {
                    p.tone
                } else {
                    p.healthy_tone
                }
            })
        });
        let Some(level) = level else { continue };
        for &e in model.mesh.element_set(name)? {
            activation[e as usize] = level;
        }
    }
    if scenario.paralysis.is_some() && muscle_names.is_empty() {
        warnings.push("paralysis given but the model has no muscles: it has no effect".into());
    }
    Ok(activation)
}

/// Holds the bone-attached nodes and the nodes held like bone ([`FaceModel::held_nodes`]); those
/// over a moved bone follow its rigid move.
fn add_bone_boundaries(
    scenario: &Scenario,
    model: &FaceModel,
    problem: &mut Problem,
) -> Result<()> {
    let mut moved: BTreeMap<u32, Vec3> = BTreeMap::new();
    let mut bones_seen = Vec::new();
    for bone_move in &scenario.bone_moves {
        if bones_seen.contains(&bone_move.bone) {
            return Err(Error::Invalid(format!(
                "bone move {}: the {:?} is moved twice; combine the moves into one",
                bone_move.name, bone_move.bone
            )));
        }
        bones_seen.push(bone_move.bone);
        let pivot = DVec3::from_array(resolve_point(&bone_move.pivot, model)?);
        for &n in model.mesh.node_set(bone_move.bone.node_set())? {
            let p = DVec3::from_array(model.mesh.positions[n as usize]);
            moved.insert(n, rigid_displacement(bone_move, pivot, p).to_array());
        }
    }
    for n in model.held_nodes()? {
        let value = moved.get(&n).copied().unwrap_or([0.0; 3]);
        for dof in 0..3u8 {
            problem.boundaries.push(Boundary {
                node: n,
                dof,
                value: value[dof as usize],
            });
        }
    }
    Ok(())
}

/// The displacement of a point of a bone moved rigidly: rotation about the pivot (x, then y, then
/// z axis), then translation, both scaled by the amplitude.
pub fn rigid_displacement(bone_move: &BoneMove, pivot: DVec3, p: DVec3) -> DVec3 {
    let a = bone_move.amplitude;
    let [rx, ry, rz] = bone_move.rotation.map(|deg| (deg * a).to_radians());
    let rotation =
        DMat3::from_rotation_z(rz) * DMat3::from_rotation_y(ry) * DMat3::from_rotation_x(rx);
    let moved = pivot + rotation * (p - pivot) + DVec3::from_array(bone_move.translation) * a;
    moved - p
}

fn add_threads(
    scenario: &Scenario,
    model: &FaceModel,
    skin_nodes: &[u32],
    problem: &mut Problem,
) -> Result<Vec<ThreadGeometry>> {
    if scenario.threads.is_empty() {
        return Ok(Vec::new());
    }
    let locator = ElementLocator::new(&model.mesh);
    let layer_of = model.element_layers();
    let element_layer: Vec<Option<&str>> = layer_of
        .iter()
        .map(|l| l.map(|k| model.layers[k as usize].as_str()))
        .collect();
    let skin = SkinNormals::new(&model.mesh, skin_nodes);
    let tissue = Tissue {
        locator: &locator,
        element_layer: &element_layer,
        skin: &skin,
    };
    let mut geometries = Vec::new();
    for thread in &scenario.threads {
        let first = resolve_point(&thread.first_cone, model)?;
        let toward = resolve_point(&thread.toward, model)?;
        let next_node = problem.mesh.node_count() as u32;
        let parts = lay_thread(thread, first, toward, &tissue, next_node)?;
        for &c in &parts.geometry.cones {
            problem.mesh.push_node(c);
        }
        problem.constraints.extend(parts.constraints);
        problem.trusses.extend(&parts.geometry.wire);
        problem.forces.extend(parts.force);
        geometries.push(parts.geometry);
    }
    Ok(geometries)
}
