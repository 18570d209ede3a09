//! The scenario file: what the surgeon wants to predict, over a face model.
//!
//! JSON, read with serde; unknown fields are errors (a misspelt field must not be silently ignored).
//! Units: mm, N, degrees, mm/s², t/mm³, MPa. Every number can be overridden on the command line by
//! its dotted name (`--set thread1.force=5`, see [`Scenario::set`]).
//!
//! ```json
//! {
//!   "model": "generic.json",
//!   "gravity": { "direction": [0, -1, 0], "g": 9810 },
//!   "paralysis": { "side": "left", "tone": 0.0, "healthy_tone": 0.1 },
//!   "threads": [{
//!     "name": "thread1",
//!     "first_cone": { "landmark": "cheilion_left", "offset": [8, 6, 0] },
//!     "toward": { "landmark": "ibug_17" },
//!     "force": 2.0
//!   }],
//!   "bone_moves": [{ "name": "advance", "bone": "mandible", "translation": [0, 0, 3],
//!                    "rotation": [0, 0, 0], "pivot": { "landmark": "pogonion" } }],
//!   "muscles": { "zygomaticus_major_right": 0.5 },
//!   "rom": { "inputs": [{ "name": "thread1.force", "min": 0, "max": 20 }] }
//! }
//! ```

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::fem::material::MaterialModel;
use crate::mesh::Vec3;
use crate::{Error, Result};

/// A clinical scenario.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// The face model file (`facetwin model generic` or `model fit` output), relative to the
    /// scenario file.
    pub model: String,
    /// Per-layer material overrides (layer name -> material); the model's defaults otherwise.
    #[serde(default)]
    pub materials: BTreeMap<String, LayerOverride>,
    #[serde(default)]
    pub gravity: Option<Gravity>,
    #[serde(default)]
    pub paralysis: Option<Paralysis>,
    #[serde(default)]
    pub threads: Vec<Thread>,
    #[serde(default)]
    pub bone_moves: Vec<BoneMove>,
    /// Muscle activations in [0, 1] by muscle name (the model's muscle element sets, e.g.
    /// `zygomaticus_major_left`); they take precedence over the paralysis tone.
    #[serde(default)]
    pub muscles: BTreeMap<String, f64>,
    /// The inputs of a reduced order model trained over this scenario.
    #[serde(default)]
    pub rom: Option<RomSpec>,
}

/// A layer's material replaced.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LayerOverride {
    pub model: MaterialModel,
    /// Mass density (t/mm³); the model's when absent.
    #[serde(default)]
    pub density: Option<f64>,
}

/// Gravity on the whole model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Gravity {
    /// Direction of gravity in the model frame (normalised); `[0, -1, 0]` is an upright patient.
    #[serde(default = "default_gravity_direction")]
    pub direction: Vec3,
    /// Acceleration (mm/s²).
    #[serde(default = "default_g")]
    pub g: f64,
    /// Tissue density (t/mm³) for every layer; each layer's own density when absent.
    #[serde(default)]
    pub density: Option<f64>,
}

fn default_gravity_direction() -> Vec3 {
    [0.0, -1.0, 0.0]
}

fn default_g() -> f64 {
    9810.0
}

/// Which side of the face.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Side {
    Left,
    Right,
}

impl Side {
    pub fn suffix(self) -> &'static str {
        match self {
            Side::Left => "_left",
            Side::Right => "_right",
        }
    }
}

/// Facial paralysis: the muscles of one side lose their tone.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Paralysis {
    /// The paralysed side (the subject's).
    pub side: Side,
    /// Activation of the paralysed side's muscles in [0, 1]; 0 = fully paralysed.
    #[serde(default)]
    pub tone: f64,
    /// Resting tone of the healthy side's muscles in [0, 1].
    #[serde(default = "default_healthy_tone")]
    pub healthy_tone: f64,
}

fn default_healthy_tone() -> f64 {
    0.1
}

/// A point given directly or by a landmark of the model plus an offset.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged, deny_unknown_fields)]
pub enum PointSpec {
    /// `{ "point": [x, y, z] }` (mm, model frame).
    Point { point: Vec3 },
    /// `{ "landmark": "cheilion_left", "offset": [dx, dy, dz] }` (mm).
    Landmark {
        landmark: String,
        #[serde(default)]
        offset: Vec3,
    },
}

/// A barbed tensor thread: a wire carrying hollow cones, laid in the hypodermis and pulled at its
/// upper extremity towards its anchor.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Thread {
    /// Its name, the prefix of its inputs (`thread1.force`).
    pub name: String,
    /// Where the first (lowest) cone sits, on or near the skin; it is taken down to the depth.
    pub first_cone: PointSpec,
    /// The point the thread runs towards (its anchor side, e.g. the temple).
    pub toward: PointSpec,
    /// Pull at the upper extremity along the thread towards the anchor (N), 0 to 20.
    #[serde(default)]
    pub force: f64,
    /// Number of cones.
    #[serde(default = "default_cones")]
    pub cones: usize,
    /// Distance between successive cones along the thread (mm).
    #[serde(default = "default_cone_spacing")]
    pub cone_spacing: f64,
    /// Total length of the thread from the first cone to its upper extremity (mm).
    #[serde(default = "default_thread_length")]
    pub length: f64,
    /// Depth of the thread below the skin (mm); the middle of the hypodermis when absent.
    #[serde(default)]
    pub depth: Option<f64>,
    #[serde(default)]
    pub wire: Wire,
    #[serde(default)]
    pub cone: Cone,
}

fn default_cones() -> usize {
    4
}

fn default_cone_spacing() -> f64 {
    8.0
}

fn default_thread_length() -> f64 {
    60.0
}

/// The thread's wire: a resorbable polymer monofilament.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Wire {
    /// Diameter (mm).
    pub diameter: f64,
    /// Young's modulus (MPa). Default: poly-L-lactic acid fibre, about 3 GPa (Middleton and
    /// Tipton 2000, Biomaterials 21:2335).
    pub modulus: f64,
}

impl Default for Wire {
    fn default() -> Self {
        Wire {
            diameter: 0.4,
            modulus: 3000.0,
        }
    }
}

/// A hollow cone on the wire (the barb that holds the tissue).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Cone {
    /// Height along the wire (mm).
    pub height: f64,
    /// Base diameter (mm), the end facing the anchor.
    pub base_diameter: f64,
    /// Top diameter (mm).
    pub top_diameter: f64,
    /// Radius (mm) around the cone's axis of the tissue its barb holds. The tie averages the
    /// tissue displacement over this cylinder (as long as the cone), so the pull is spread over
    /// the fat and septa the barb engages instead of the few nodes of the element the 1.27 mm
    /// cone happens to sit in; being set in mm, not in elements, it makes the answer converge
    /// as the mesh is refined (a pull tied to one element is a point load, whose displacement
    /// grows without bound under refinement). At least the base radius.
    #[serde(default = "default_engagement_radius")]
    pub engagement_radius: f64,
}

fn default_engagement_radius() -> f64 {
    3.0
}

impl Default for Cone {
    fn default() -> Self {
        Cone {
            height: 2.54,
            base_diameter: 1.27,
            top_diameter: 0.53,
            engagement_radius: default_engagement_radius(),
        }
    }
}

/// Which bone moves.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Bone {
    Mandible,
    Maxilla,
}

impl Bone {
    /// The model's node set of the soft tissue attached to this bone.
    pub fn node_set(self) -> &'static str {
        match self {
            Bone::Mandible => "mandible_attached",
            Bone::Maxilla => "maxilla_attached",
        }
    }
}

/// A rigid move of the mandible or the maxilla (orthognathic surgery), scaled by `amplitude`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoneMove {
    /// Its name, the prefix of its inputs (`advance.amplitude`).
    pub name: String,
    pub bone: Bone,
    /// Translation (mm, model frame).
    #[serde(default)]
    pub translation: Vec3,
    /// Rotation angles about the x, y then z axes through the pivot (degrees).
    #[serde(default)]
    pub rotation: Vec3,
    /// The centre of rotation.
    pub pivot: PointSpec,
    /// Scales translation and rotation together (0 = no move, 1 = as given).
    #[serde(default = "one")]
    pub amplitude: f64,
}

fn one() -> f64 {
    1.0
}

/// One input of a reduced order model: a scenario number by its dotted name.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RomInputSpec {
    /// Dotted name, e.g. `thread1.force`.
    pub name: String,
    /// Unit shown to the surgeon; derived from the name when absent (N for a force).
    #[serde(default)]
    pub unit: Option<String>,
    pub min: f64,
    pub max: f64,
}

/// The ROM over this scenario.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RomSpec {
    pub inputs: Vec<RomInputSpec>,
    /// Target maximum error over all skin nodes (mm).
    #[serde(default = "default_rom_tolerance")]
    pub tolerance: f64,
    /// Most full solves the training may spend.
    #[serde(default = "default_rom_budget")]
    pub budget: usize,
}

fn default_rom_tolerance() -> f64 {
    0.01
}

fn default_rom_budget() -> usize {
    40
}

impl Scenario {
    /// Reads and validates a scenario file.
    pub fn read(path: &Path) -> Result<Scenario> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        Self::parse(&text, &path.display().to_string())
    }

    /// Parses and validates scenario text; `file` names it in errors.
    pub fn parse(text: &str, file: &str) -> Result<Scenario> {
        let scenario: Scenario = serde_json::from_str(text).map_err(|e| {
            Error::parse(
                file,
                e.line(),
                format!("{e} (scenario format: see the README)"),
            )
        })?;
        scenario
            .validate()
            .map_err(|m| Error::Invalid(format!("{file}: {m}")))?;
        Ok(scenario)
    }

    /// Overrides one number by its dotted name: a top-level field path (`gravity.g`,
    /// `muscles.zygomaticus_major_left`) or a named thread or bone move first
    /// (`thread1.force`, `advance.translation.2`, counting from 0 in arrays).
    pub fn set(&mut self, name: &str, value: f64) -> Result<()> {
        let mut json = serde_json::to_value(&*self)
            .map_err(|e| Error::Invalid(format!("cannot encode the scenario: {e}")))?;
        let segments: Vec<&str> = name.split('.').collect();
        let slot = resolve_mut(&mut json, &segments).ok_or_else(|| {
            Error::Invalid(format!("--set {name}: {}", self.unknown_name_hint(name)))
        })?;
        if !(slot.is_number() || slot.is_null()) {
            return Err(Error::Invalid(format!(
                "--set {name}: that field is not a number (it is {slot})"
            )));
        }
        *slot = serde_json::json!(value);
        let updated: Scenario = serde_json::from_value(json)
            .map_err(|e| Error::Invalid(format!("--set {name}={value}: {e}")))?;
        updated
            .validate()
            .map_err(|m| Error::Invalid(format!("--set {name}={value}: {m}")))?;
        *self = updated;
        Ok(())
    }

    /// Reads back a number by its dotted name (see [`Scenario::set`]).
    pub fn get(&self, name: &str) -> Result<f64> {
        let mut json = serde_json::to_value(self)
            .map_err(|e| Error::Invalid(format!("cannot encode the scenario: {e}")))?;
        let segments: Vec<&str> = name.split('.').collect();
        resolve_mut(&mut json, &segments)
            .and_then(|v| v.as_f64())
            .ok_or_else(|| Error::Invalid(format!("{name}: {}", self.unknown_name_hint(name))))
    }

    fn unknown_name_hint(&self, name: &str) -> String {
        let mut names: Vec<String> = self
            .threads
            .iter()
            .map(|t| format!("{}.force", t.name))
            .collect();
        names.extend(
            self.bone_moves
                .iter()
                .map(|b| format!("{}.amplitude", b.name)),
        );
        names.extend(self.muscles.keys().map(|m| format!("muscles.{m}")));
        names.push("gravity.g".into());
        format!(
            "no such number '{name}' in the scenario; for example: {}",
            names.join(", ")
        )
    }

    /// Checks ranges and names; the message names the field.
    pub fn validate(&self) -> std::result::Result<(), String> {
        let mut seen = std::collections::BTreeSet::new();
        for t in &self.threads {
            if !seen.insert(t.name.as_str()) {
                return Err(format!("two threads or bone moves are named '{}'", t.name));
            }
            validate_thread(t)?;
        }
        for b in &self.bone_moves {
            if !seen.insert(b.name.as_str()) {
                return Err(format!("two threads or bone moves are named '{}'", b.name));
            }
            if !b.amplitude.is_finite() {
                return Err(format!("bone move {}: amplitude must be a number", b.name));
            }
        }
        if let Some(g) = &self.gravity {
            let n = g.direction.iter().map(|c| c * c).sum::<f64>().sqrt();
            if n < 1e-12 || !n.is_finite() {
                return Err("gravity.direction must be a non-zero vector".into());
            }
            if !(g.g >= 0.0 && g.g.is_finite()) {
                return Err(format!(
                    "gravity.g must be >= 0 mm/s² (9810 on Earth), not {}",
                    g.g
                ));
            }
        }
        if let Some(p) = &self.paralysis {
            check_unit_interval("paralysis.tone", p.tone)?;
            check_unit_interval("paralysis.healthy_tone", p.healthy_tone)?;
        }
        for (m, a) in &self.muscles {
            check_unit_interval(&format!("muscles.{m}"), *a)?;
        }
        if let Some(rom) = &self.rom {
            for input in &rom.inputs {
                if input.min.partial_cmp(&input.max) != Some(std::cmp::Ordering::Less) {
                    return Err(format!("rom input {}: min must be below max", input.name));
                }
                self.get(&input.name)
                    .map_err(|e| format!("rom input: {e}"))?;
            }
            if !is_positive(rom.tolerance) {
                return Err("rom.tolerance must be > 0 mm".into());
            }
        }
        Ok(())
    }
}

fn validate_thread(t: &Thread) -> std::result::Result<(), String> {
    let name = &t.name;
    if !(0.0..=20.0).contains(&t.force) {
        return Err(format!(
            "thread {name}: force {} N is outside 0..20 N",
            t.force
        ));
    }
    if t.cones == 0 {
        return Err(format!("thread {name}: cones must be at least 1"));
    }
    if !is_positive(t.cone_spacing) {
        return Err(format!("thread {name}: cone_spacing must be > 0 mm"));
    }
    let span = t.cone_spacing * (t.cones - 1) as f64;
    if t.length
        .partial_cmp(&span)
        .is_none_or(|o| o == std::cmp::Ordering::Less)
    {
        return Err(format!(
            "thread {name}: length {} mm is shorter than its cones span ({span} mm)",
            t.length
        ));
    }
    if !(is_positive(t.wire.diameter) && is_positive(t.wire.modulus)) {
        return Err(format!(
            "thread {name}: wire diameter (mm) and modulus (MPa) must be > 0"
        ));
    }
    let c = &t.cone;
    if !(is_positive(c.height) && is_positive(c.base_diameter) && is_positive(c.top_diameter)) {
        return Err(format!(
            "thread {name}: cone height and diameters must be > 0 mm"
        ));
    }
    if !(c.engagement_radius.is_finite() && c.engagement_radius >= 0.5 * c.base_diameter) {
        return Err(format!(
            "thread {name}: cone.engagement_radius {} mm must be at least the cone's base radius ({} mm)",
            c.engagement_radius,
            0.5 * c.base_diameter
        ));
    }
    if let Some(d) = t.depth {
        if !is_positive(d) {
            return Err(format!(
                "thread {name}: depth must be > 0 mm below the skin"
            ));
        }
    }
    Ok(())
}

/// True for a finite number above zero (false for NaN).
fn is_positive(x: f64) -> bool {
    x.is_finite() && x > 0.0
}

fn check_unit_interval(field: &str, value: f64) -> std::result::Result<(), String> {
    if (0.0..=1.0).contains(&value) {
        Ok(())
    } else {
        Err(format!(
            "{field} = {value}: an activation or tone must lie in [0, 1]"
        ))
    }
}

/// Walks a dotted path; a segment that is not a key of the top-level object is looked up as the
/// `name` of an element of its arrays (threads, bone moves).
fn resolve_mut<'v>(
    value: &'v mut serde_json::Value,
    segments: &[&str],
) -> Option<&'v mut serde_json::Value> {
    let (first, rest) = segments.split_first()?;
    let is_key = value.get(*first).is_some();
    let next = if is_key {
        value.get_mut(*first)?
    } else {
        value
            .as_object_mut()?
            .values_mut()
            .filter_map(|v| v.as_array_mut())
            .flat_map(|a| a.iter_mut())
            .find(|item| item.get("name").and_then(|n| n.as_str()) == Some(*first))?
    };
    descend(next, rest)
}

fn descend<'v>(
    value: &'v mut serde_json::Value,
    segments: &[&str],
) -> Option<&'v mut serde_json::Value> {
    let Some((first, rest)) = segments.split_first() else {
        return Some(value);
    };
    let next = match value {
        serde_json::Value::Array(items) => items.get_mut(first.parse::<usize>().ok()?)?,
        serde_json::Value::Object(map) => map.get_mut(*first)?,
        _ => return None,
    };
    descend(next, rest)
}

#[cfg(test)]
mod tests {
    use super::*;

    const CHEEK: &str = r#"{
        "model": "m.json",
        "gravity": {},
        "threads": [{ "name": "thread1", "first_cone": {"landmark": "cheilion_left", "offset": [5, 5, 0]},
                      "toward": {"point": [60, 40, 0]}, "force": 2 }],
        "bone_moves": [{ "name": "advance", "bone": "mandible", "translation": [0, 0, 3],
                         "pivot": {"landmark": "pogonion"} }],
        "rom": { "inputs": [{ "name": "thread1.force", "min": 0, "max": 20 }] }
    }"#;

    #[test]
    fn parses_defaults_and_overrides_by_dotted_name() {
        let mut s = Scenario::parse(CHEEK, "cheek.json").unwrap();
        assert_eq!(s.threads[0].cones, 4);
        assert_eq!(s.gravity.as_ref().unwrap().g, 9810.0);
        s.set("thread1.force", 5.0).unwrap();
        assert_eq!(s.threads[0].force, 5.0);
        s.set("advance.translation.2", 4.0).unwrap();
        assert_eq!(s.bone_moves[0].translation[2], 4.0);
        s.set("gravity.g", 0.0).unwrap();
        assert_eq!(s.get("gravity.g").unwrap(), 0.0);
    }

    #[test]
    fn errors_name_the_field() {
        let mut s = Scenario::parse(CHEEK, "cheek.json").unwrap();
        let e = s.set("thread1.force", 25.0).unwrap_err().to_string();
        assert!(e.contains("outside 0..20 N"), "{e}");
        let e = s.set("thread9.force", 1.0).unwrap_err().to_string();
        assert!(e.contains("thread1.force"), "{e}");
        let bad = CHEEK.replace("\"force\": 2", "\"forse\": 2");
        let e = Scenario::parse(&bad, "cheek.json").unwrap_err().to_string();
        assert!(e.contains("forse") && e.contains("cheek.json"), "{e}");
    }
}
