//! Automatic facial landmarks on the patient's skin, each with a confidence, found from the
//! surface's geometry once the start without landmarks ([`super::orientation`]) has placed the
//! generic model (its orientation, position and scale):
//!
//! 1. The start's images of the model's own landmarks are the first estimates.
//! 2. The face's symmetry plane is found from the skin itself ([`frame::symmetry_plane`]), which
//!    corrects the start's turn and sideways shift.
//! 3. The midline landmarks (nasion, pronasale, subnasale, labrale superius and inferius,
//!    stomion, pogonion, menton) are the anthropometric features of the skin's cut by that plane
//!    ([`profile`]).
//! 4. The landmarks off the midline (endocanthions, exocanthions, cheilions) are the model's,
//!    carried by a rigid ICP of the model's skin around each onto the patient's skin: a local
//!    match of the eye's corner or the mouth's corner shape (`patch.rs`); the endocanthion is
//!    then the bottom of the outer skin's hollow at the eye's medial corner.
//! 5. The model's landmarks are put on the confident ones found ([`landmark_start`]) and the
//!    steps run once more from that start, so that the result depends on the face rather than
//!    on where the orientation search's ICP stopped.
//!
//! Confidence (0..1) says how well defined the feature was: the prominence of a profile feature
//! against the skin's noise, how far it moved from the start's estimate, how well a patch
//! matched, and how symmetric a left-right pair is. Frame and units: the patient's input frame,
//! mm. Side names are the subject's, as the model's (`_left` toward the subject's left).

use std::collections::BTreeMap;
use std::time::Instant;

use crate::mesh::{Landmarks, TriSurface, Vec3, VolumeMesh};

use super::align::{fit_similarity, IcpOutcome, Similarity};
use super::closest::SurfaceIndex;

pub mod frame;
mod patch;
pub mod profile;
mod rules;

pub use frame::{FaceFrame, SymmetryFit};

/// The landmarks detected, in the order written.
pub const NAMES: [&str; 14] = [
    "nasion",
    "pronasale",
    "subnasale",
    "labrale_superius",
    "stomion",
    "labrale_inferius",
    "pogonion",
    "menton",
    "endocanthion_right",
    "endocanthion_left",
    "exocanthion_right",
    "exocanthion_left",
    "cheilion_right",
    "cheilion_left",
];

/// The landmarks found on the midline profile; the others are matched patches.
const MIDLINE: [&str; 8] = [
    "nasion",
    "pronasale",
    "subnasale",
    "labrale_superius",
    "stomion",
    "labrale_inferius",
    "pogonion",
    "menton",
];

/// The iBUG 300-W 68-point markup's counterparts of the landmarks (the points, averaged when
/// two), for comparing with a 68-point file such as a menpo `.ljson`: the nose bridge's top
/// (28) for the nasion, the nose tip (31), the columella's base (34), the eyes' corners (37,
/// 40, 43, 46), the mouth's corners (49, 55), the lips' outer midpoints (52, 58), the inner lips'
/// midpoints (63, 67) for the stomion and the chin's lowest point (9) for the menton. The
/// pogonion has none.
pub const IBUG_COUNTERPARTS: [(&str, &[&str]); 13] = [
    ("nasion", &["ibug_28"]),
    ("pronasale", &["ibug_31"]),
    ("subnasale", &["ibug_34"]),
    ("labrale_superius", &["ibug_52"]),
    ("stomion", &["ibug_63", "ibug_67"]),
    ("labrale_inferius", &["ibug_58"]),
    ("menton", &["ibug_09"]),
    ("endocanthion_right", &["ibug_40"]),
    ("endocanthion_left", &["ibug_43"]),
    ("exocanthion_right", &["ibug_37"]),
    ("exocanthion_left", &["ibug_46"]),
    ("cheilion_right", &["ibug_49"]),
    ("cheilion_left", &["ibug_55"]),
];

/// Landmarks at or above this confidence count as confident: the start may use them.
pub const CONFIDENT: f64 = 0.5;
/// Confident landmarks needed for the landmark start ([`landmark_start`]).
pub const MIN_CONFIDENT: usize = 6;

/// One automatic landmark.
#[derive(Clone, Debug, serde::Serialize)]
pub struct AutoLandmark {
    /// On the patient's skin, the patient's input frame (mm).
    pub position_mm: Vec3,
    /// 0 (a guess) .. 1 (a well-defined feature).
    pub confidence: f64,
    /// The rule that found it.
    pub rule: &'static str,
}

/// The automatic landmarks and how they were found, for the fit's report.
#[derive(Clone, Debug, serde::Serialize)]
pub struct AutoLandmarks {
    /// Always "patient input frame, mm".
    pub frame: &'static str,
    pub landmarks: BTreeMap<String, AutoLandmark>,
    /// At least [`MIN_CONFIDENT`] landmarks are confident (at least [`CONFIDENT`]).
    pub confident: bool,
    /// The face's frame the landmarks were found in: the symmetry plane through `origin` with
    /// normal `lateral` (toward the subject's left), `up` and `anterior` (patient frame).
    pub face_frame: FaceFrame,
    /// The symmetry plane's fit.
    pub symmetry: SymmetryFit,
    /// Wall time of the detection (s), the start's search not included.
    pub seconds: f64,
}

impl AutoLandmarks {
    /// The landmarks as a named point list (patient frame, mm), e.g. for a `.mrk.json`.
    pub fn as_landmarks(&self) -> Landmarks {
        let mut out = Landmarks::default();
        for name in NAMES {
            if let Some(l) = self.landmarks.get(name) {
                out.names.push(name.to_string());
                out.positions.push(l.position_mm);
            }
        }
        out
    }

    /// Confidences by name, in the order of [`Self::as_landmarks`].
    pub fn confidences(&self) -> Vec<f64> {
        NAMES
            .iter()
            .filter_map(|n| self.landmarks.get(*n).map(|l| l.confidence))
            .collect()
    }
}

impl AutoLandmarks {
    /// Writes the landmarks as a 3D Slicer point list (`.mrk.json`): the patient frame taken as
    /// RAS mm (facetwin's frame for volumes and for surfaces without frame information), written
    /// in LPS with `coordinateSystem` stated; each point's description gives its confidence and
    /// rule.
    pub fn write_markups(&self, path: impl AsRef<std::path::Path>) -> crate::Result<()> {
        let descriptions: Vec<String> = NAMES
            .iter()
            .filter_map(|n| self.landmarks.get(*n))
            .map(|l| format!("automatic, confidence {:.2}: {}", l.confidence, l.rule))
            .collect();
        crate::imaging::landmarks_io::write_slicer_markups_described(
            path,
            &self.as_landmarks(),
            &descriptions,
        )
    }
}

/// The start without landmarks ([`super::orientation`]: around the declared RAS frame when a
/// `region` is given, i.e. for a volume's skin; searched for a surface) and the landmarks
/// detected from it, for a caller that has not run the fit's own start. `mesh`, `skin_nodes`
/// and `model_landmarks` are the generic model's (model frame).
pub fn detect_with_own_start(
    mesh: &VolumeMesh,
    skin_nodes: &[u32],
    model_landmarks: &Landmarks,
    skin: &SurfaceIndex,
    region: Option<crate::mesh::ScannedRegion>,
) -> crate::Result<(AutoLandmarks, IcpOutcome)> {
    use super::orientation::{surface_start, volume_start, ModelFace, PatientSkin};
    let face = ModelFace::new(mesh, skin_nodes)?;
    let patient = PatientSkin::new(skin.positions(), skin, region);
    let start = match region {
        Some(_) => volume_start(&face, &patient, super::align::MODEL_TO_RAS)?,
        None => surface_start(&face, &patient)?,
    };
    let model_skin = ModelLandmarks::skin_of(mesh, skin_nodes);
    let model = ModelLandmarks {
        landmarks: model_landmarks,
        skin: &model_skin,
    };
    Ok((detect(&model, skin, region, &start.transform)?, start))
}

/// The generic model as the detection sees it (the model's frame, mm).
pub struct ModelLandmarks<'a> {
    /// The model's named landmarks: at least those of [`NAMES`].
    pub landmarks: &'a Landmarks,
    /// The model's skin surface (e.g. [`ModelLandmarks::skin_of`]).
    pub skin: &'a TriSurface,
}

impl ModelLandmarks<'_> {
    /// The skin surface of a model mesh: its boundary faces on the `skin_nodes`.
    pub fn skin_of(mesh: &VolumeMesh, skin_nodes: &[u32]) -> TriSurface {
        let mut on_skin = vec![false; mesh.node_count()];
        for &v in skin_nodes {
            if let Some(f) = on_skin.get_mut(v as usize) {
                *f = true;
            }
        }
        TriSurface {
            positions: mesh.positions.clone(),
            triangles: super::surface::boundary_surface(mesh, &on_skin),
            ..Default::default()
        }
    }
}

/// Detects the landmarks on the patient's `skin` given the `start` that places the model on it
/// (model to patient frame): see the module. `region` is the box the data covers (a volume's
/// scanned region; `None` for a surface): the skin outside it (a volume's cut planes) is not
/// looked at. A landmark whose feature the skin does not show (a chin cut off) is left out.
/// Errors when the model lacks one of [`NAMES`].
pub fn detect(
    model: &ModelLandmarks,
    skin: &SurfaceIndex,
    region: Option<crate::mesh::ScannedRegion>,
    start: &Similarity,
) -> crate::Result<AutoLandmarks> {
    let clock = Instant::now();
    let first = detect_once(model, skin, region, start)?;
    let mut out = match landmark_start(&first, model.landmarks)? {
        Some(refined) => detect_once(model, skin, region, &refined)?,
        None => first,
    };
    out.seconds = clock.elapsed().as_secs_f64();
    Ok(out)
}

/// One pass of [`detect`] from `start`.
fn detect_once(
    model: &ModelLandmarks,
    skin: &SurfaceIndex,
    region: Option<crate::mesh::ScannedRegion>,
    start: &Similarity,
) -> crate::Result<AutoLandmarks> {
    let clock = Instant::now();
    let mut prior = BTreeMap::new();
    for name in NAMES {
        let p = model.landmarks.get(name).ok_or_else(|| {
            crate::Error::Invalid(format!(
                "automatic landmarks: the model has no landmark '{name}'; rebuild it with `model build`"
            ))
        })?;
        prior.insert(name, p);
    }
    let mut landmarks = rules::midline(&prior, skin, region, start)?;
    let frame = landmarks.frame;
    for name in NAMES.iter().filter(|n| !MIDLINE.contains(n)) {
        let mut found = patch::matched(name, prior[name], model.skin, skin, start)?;
        if name.starts_with("endocanthion") {
            if let Some(p) = patch::deepest_near(&frame, skin, found.position_mm) {
                found.position_mm = p;
                found.rule = "deepest skin point of the hollow at the eye's medial corner, about the model's matched there";
            }
        }
        landmarks.found.insert(name.to_string(), found);
    }
    rules::symmetry_confidence(&mut landmarks.found, &frame);
    let confident = landmarks
        .found
        .values()
        .filter(|l| l.confidence >= CONFIDENT)
        .count()
        >= MIN_CONFIDENT;
    Ok(AutoLandmarks {
        frame: "patient input frame, mm",
        landmarks: landmarks.found,
        confident,
        face_frame: frame,
        symmetry: landmarks.symmetry,
        seconds: clock.elapsed().as_secs_f64(),
    })
}

/// The similarity (model to patient frame) that puts the model's landmarks on the confident
/// automatic ones (least squares, with scale); `None` with fewer than [`MIN_CONFIDENT`]
/// confident landmarks the model also has. The start's refinement where the orientation search
/// found a face.
pub fn landmark_start(
    auto: &AutoLandmarks,
    model: &Landmarks,
) -> crate::Result<Option<Similarity>> {
    let mut source = Vec::new();
    let mut target = Vec::new();
    for (name, l) in &auto.landmarks {
        if l.confidence < CONFIDENT {
            continue;
        }
        if let Some(m) = model.get(name) {
            source.push(m);
            target.push(l.position_mm);
        }
    }
    if source.len() < MIN_CONFIDENT {
        return Ok(None);
    }
    fit_similarity(&source, &target, true).map(Some)
}
