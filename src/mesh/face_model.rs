//! The layered face model passed from `model` (generic) to `register` (fitted) to `scenario`:
//! a [`VolumeMesh`] with its tissue layers, muscles, fibres, attachments, landmarks and default
//! materials.
//!
//! # File format (`.json`)
//!
//! One JSON object (UTF-8, written atomically: temp file then rename):
//!
//! | key | content |
//! |---|---|
//! | `format` | `"facetwin-face-model"` |
//! | `version` | `1` |
//! | `frame` | units (`"mm"`) and the meaning of the axes and origin |
//! | `mesh` | the [`VolumeMesh`]: `positions` (mm), `node_ids`, `elements` (`{"kind":"Hex8","nodes":[8 indices]}`, 0-based, C3D8 order), `element_ids`, `node_sets`, `element_sets` (0-based indices) |
//! | `fibres` | one `[x, y, z]` per element: unit fibre direction in the reference frame for muscle elements, `[0, 0, 0]` elsewhere |
//! | `layers` | layer names from the surface inwards; each is an element set |
//! | `muscles` | per muscle (each side): name (an element set), origin and insertion (mm), shape (`band` or `ring`) |
//! | `landmarks` | name -> `{node, position, source}`: a skin node index, its position (mm) and what it stands for |
//! | `materials` | layer name -> `{model, density, citation}`; `model` as [`MaterialModel`] (MPa, 1/MPa), density t/mm³ |
//! | `provenance` | what the model was built from and how |
//!
//! Element sets: the layers `skin`, `dermis`, `hypodermis`, `muscle` (each the whole layer), one
//! set per muscle and side (`zygomaticus_major_left`, ...). Node sets: `skin_surface`,
//! `bone_attached` (deep nodes on bone), `mandible_attached`, `maxilla_attached` (subsets of it),
//! `orbit_held`, `nasal_cartilage_held`, `fascia_held` (deep nodes held like bone but not on
//! bone: over the orbits, over the nasal cartilage, on the deep fascia over the temporalis and
//! the masseter; [`HELD_NOT_BONE_SETS`]; absent from models built before
//! them, whose `bone_attached` held them), `free` (see [`crate::model::attachments`]) and
//! `depth_limited` (skin nodes whose column was shortened below the tabled depth to keep the
//! elements valid; may be empty). The scenarios hold `bone_attached` and every held set alike;
//! the CT fit pairs only `bone_attached` with the bone.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::{Landmarks, Vec3, VolumeMesh};
use crate::mesh::material::MaterialModel;
use crate::{Error, Result};

pub const FACE_MODEL_FORMAT: &str = "facetwin-face-model";
pub const FACE_MODEL_VERSION: u32 = 1;

/// The node sets of deep nodes held like bone in the scenarios but not lying on bone (the CT fit
/// does not pair them with the bone), with what the fit's report calls them.
pub const HELD_NOT_BONE_SETS: [(&str, &str); 3] = [
    ("orbit_held", "held over the orbit: not bone"),
    (
        "nasal_cartilage_held",
        "held over the nasal cartilage: not bone",
    ),
    (
        FASCIA_HELD,
        "held on the deep fascia over the temporalis and the masseter: not bone",
    ),
];

/// The held set whose nodes the CT fit places on the fat-to-muscle interface (the deep temporal
/// and masseteric fascia) rather than at their neighbours' depth.
pub const FASCIA_HELD: &str = "fascia_held";

/// Units and axes of the model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModelFrame {
    /// Length unit of every position ("mm").
    pub units: String,
    pub x: String,
    pub y: String,
    pub z: String,
    pub origin: String,
}

/// One named landmark: a skin node and its position.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModelLandmark {
    /// Node index into `mesh.positions`.
    pub node: u32,
    /// The node's position (mm).
    pub position: Vec3,
    /// What it stands for, e.g. "MediaPipe vertex 168" or "mean of MediaPipe vertices 132, 58".
    pub source: String,
}

/// A layer's default material.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LayerMaterial {
    pub model: MaterialModel,
    /// Mass density (t/mm³).
    pub density: f64,
    pub citation: String,
}

/// How a muscle's element set was chosen and its fibres directed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MuscleShape {
    /// A straight band of the given width (mm) from origin to insertion; fibres origin -> insertion.
    Band { width: f64 },
    /// A ring around the mouth; fibres circumferential.
    Ring,
}

/// One muscle of one side.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MuscleInfo {
    /// Its element set.
    pub name: String,
    /// Skin point over the origin (mm).
    pub origin: Vec3,
    /// Skin point over the insertion (mm); for a ring, its centre.
    pub insertion: Vec3,
    pub shape: MuscleShape,
    /// The anatomy it follows.
    pub description: String,
}

/// What the model was made from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    pub generator: String,
    pub source: String,
    /// SHA-256 of the source file.
    pub source_sha256: String,
    /// Parameters of the construction (resolution, grid spacing, ...).
    pub parameters: BTreeMap<String, f64>,
    /// Literature behind the depths, layers and muscles.
    pub references: Vec<String>,
}

/// The layered hexahedral face model.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct FaceModel {
    pub format: String,
    pub version: u32,
    pub frame: ModelFrame,
    pub mesh: VolumeMesh,
    /// Per element: unit fibre direction (muscle) or zero.
    pub fibres: Vec<Vec3>,
    /// Layer names, surface inwards (each an element set).
    pub layers: Vec<String>,
    pub muscles: Vec<MuscleInfo>,
    pub landmarks: BTreeMap<String, ModelLandmark>,
    pub materials: BTreeMap<String, LayerMaterial>,
    pub provenance: Provenance,
}

impl FaceModel {
    /// The landmarks as the shared [`Landmarks`] type (positions in mm).
    pub fn landmark_set(&self) -> Landmarks {
        Landmarks {
            names: self.landmarks.keys().cloned().collect(),
            positions: self.landmarks.values().map(|l| l.position).collect(),
        }
    }

    /// The layer index (0 = skin .. 3 = muscle) of every element; `None` outside every layer.
    pub fn element_layers(&self) -> Vec<Option<u8>> {
        let mut out = vec![None; self.mesh.element_count()];
        for (k, name) in self.layers.iter().enumerate() {
            if let Some(set) = self.mesh.element_sets.get(name) {
                for &e in set {
                    out[e as usize] = Some(k as u8);
                }
            }
        }
        out
    }

    /// Every deep node held in the scenarios: `bone_attached` and the [`HELD_NOT_BONE_SETS`]
    /// the model has, ascending, each once (a model without the held sets: `bone_attached`).
    pub fn held_nodes(&self) -> Result<Vec<u32>> {
        let mut held = self.mesh.node_set("bone_attached")?.to_vec();
        for (name, _) in HELD_NOT_BONE_SETS {
            if let Some(set) = self.mesh.node_sets.get(name) {
                held.extend_from_slice(set);
            }
        }
        held.sort_unstable();
        held.dedup();
        Ok(held)
    }

    /// The JSON text of the model (compact; deterministic for a given model).
    pub fn to_json(&self) -> Result<String> {
        serde_json::to_string(self)
            .map_err(|e| Error::Invalid(format!("cannot encode the face model: {e}")))
    }

    /// Writes the model as JSON, atomically.
    pub fn save(&self, path: &Path) -> Result<()> {
        write_file_atomically(path, self.to_json()?.as_bytes())
    }

    /// Reads and checks a model file.
    pub fn load(path: &Path) -> Result<FaceModel> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let model: FaceModel = serde_json::from_str(&text).map_err(|e| {
            Error::parse(
                path.display().to_string(),
                e.line(),
                format!("not a facetwin face model: {e}"),
            )
        })?;
        model
            .check()
            .map_err(|e| Error::Invalid(format!("{}: {e}", path.display())))?;
        Ok(model)
    }

    /// Checks the internal consistency: format, indices in range, one fibre per element.
    pub fn check(&self) -> Result<()> {
        if self.format != FACE_MODEL_FORMAT || self.version != FACE_MODEL_VERSION {
            return Err(Error::Invalid(format!(
                "format '{}' version {}, expected '{FACE_MODEL_FORMAT}' version {FACE_MODEL_VERSION}",
                self.format, self.version
            )));
        }
        let (nodes, elements) = (self.mesh.node_count(), self.mesh.element_count());
        if self.mesh.node_ids.len() != nodes || self.mesh.element_ids.len() != elements {
            return Err(Error::Invalid(
                "node_ids / element_ids do not match positions / elements in length".into(),
            ));
        }
        if self.fibres.len() != elements {
            return Err(Error::Invalid(format!(
                "{} fibre vectors for {elements} elements",
                self.fibres.len()
            )));
        }
        for (k, e) in self.mesh.elements.iter().enumerate() {
            if let Some(&n) = e.node_slice().iter().find(|&&n| n as usize >= nodes) {
                return Err(Error::Invalid(format!(
                    "element {} refers to node index {n}, but there are {nodes} nodes",
                    self.mesh.element_ids[k]
                )));
            }
        }
        for (name, set) in &self.mesh.node_sets {
            if let Some(&n) = set.iter().find(|&&n| n as usize >= nodes) {
                return Err(Error::Invalid(format!(
                    "node set '{name}' holds node index {n}, but there are {nodes} nodes"
                )));
            }
        }
        for (name, set) in &self.mesh.element_sets {
            if let Some(&e) = set.iter().find(|&&e| e as usize >= elements) {
                return Err(Error::Invalid(format!(
                    "element set '{name}' holds element index {e}, but there are {elements} elements"
                )));
            }
        }
        for (name, l) in &self.landmarks {
            if l.node as usize >= nodes {
                return Err(Error::Invalid(format!(
                    "landmark '{name}' is node index {}, but there are {nodes} nodes",
                    l.node
                )));
            }
        }
        Ok(())
    }
}

pub use crate::files::write_atomically as write_file_atomically;
