//! The planning page's 3D skin: a case file as one triangulated surface in world mm, the frame
//! the slices, the outline and the threads share (a fit registers the model to the CT or scan).
//!
//! * a face model (`.json`, the case's own or a fit's `fitted.json`): its skin, the outer
//!   boundary faces over `skin_surface` (as the outline draws it), compacted to those vertices;
//! * a scan (`.obj`, `.stl`, `.ply`): the surface as read;
//! * a CT (`.nii`, `.nii.gz`, or DICOM: a `.zip`, `.dcm` or folder): the skin at -300 HU, its
//!   largest piece (as the fit takes it), clustered down to at most [`MAX_VERTICES`] so the page
//!   gets a few MB at most.
//!
//! With it go the anatomical view directions when the file says them (the page's front view):
//! from the model's eye and chin landmarks, else its frame's words; patient RAS for a CT.

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::SystemTime;

use serde::Serialize;

use crate::imaging::components::{largest_component, subset};
use crate::imaging::decimate::decimate_to;
use crate::imaging::marching_cubes::extract_isosurface;
use crate::imaging::read_surface;
use crate::mesh::face_model::ModelFrame;
use crate::mesh::vec3::{cross, dot, sub};
use crate::mesh::{FaceModel, Vec3};
use crate::{Error, Result};

/// The most vertices a CT's skin is sent with (its marching-cubes surface has millions).
pub const MAX_VERTICES: usize = 60_000;

// The skin iso-level of a CT, HU: the fit's (`app::fit::ct_patient_of`).
use crate::imaging::SKIN_HU;

/// What the page draws: flat arrays, positions in mm rounded to 0.01 mm.
#[derive(Debug, Serialize)]
pub struct SkinMesh {
    /// What the surface is, for the page's caption.
    pub source: String,
    pub vertices: usize,
    /// x, y, z of each vertex, mm.
    pub positions: Vec<f64>,
    /// Three vertex indices per triangle, counter-clockwise seen from outside when the file
    /// says so (the page lights both sides).
    pub triangles: Vec<u32>,
    /// Unit vectors toward the patient's front and top in this frame, when known.
    pub anterior: Option<Vec3>,
    pub superior: Option<Vec3>,
}

/// The surface of a workspace file, by its extension.
pub fn skin_mesh(path: &Path) -> Result<SkinMesh> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_lowercase())
        .unwrap_or_default();
    let (surface, source, axes) = if name.ends_with(".json") {
        let model = FaceModel::load(path)?;
        let skin = super::outline::model_skin(&model)?;
        let axes = landmark_axes(&model).or_else(|| frame_axes(&model.frame));
        (
            subset(&skin, |_| true),
            "the model's skin".to_string(),
            axes,
        )
    } else if [".nii", ".nii.gz", ".zip", ".dcm"]
        .iter()
        .any(|e| name.ends_with(e))
        || path.is_dir()
    {
        let volume = crate::imaging::read_volume(path)?;
        let skin = largest_component(&extract_isosurface(&volume, SKIN_HU)?).0;
        if skin.triangles.is_empty() {
            return Err(Error::Invalid(format!(
                "{}: no skin surface at {SKIN_HU} HU; is it a CT in HU?",
                path.display()
            )));
        }
        let (skin, _) = decimate_to(&skin, MAX_VERTICES);
        let ras = Some(([0.0, 1.0, 0.0], [0.0, 0.0, 1.0]));
        (skin, format!("the CT's skin at {SKIN_HU} HU"), ras)
    } else if [".obj", ".stl", ".ply"].iter().any(|e| name.ends_with(e)) {
        (read_surface(path)?, "the scan".to_string(), None)
    } else {
        return Err(Error::Invalid(format!(
            "{}: no surface in this file: choose a model (.json), a scan (.obj, .stl, .ply) or a CT (.nii, .nii.gz, a DICOM .zip or folder)",
            path.display()
        )));
    };
    if surface.triangles.is_empty() {
        return Err(Error::Invalid(format!(
            "{}: the surface has no triangles",
            path.display()
        )));
    }
    Ok(SkinMesh {
        source,
        vertices: surface.positions.len(),
        positions: surface
            .positions
            .iter()
            .flatten()
            .map(|v| (v * 100.0).round() / 100.0)
            .collect(),
        triangles: surface.triangles.iter().flatten().copied().collect(),
        anterior: axes.map(|a| a.0),
        superior: axes.map(|a| a.1),
    })
}

type Axes = (Vec3, Vec3);

/// Front and top from the iBUG landmarks: the outer eye corners (37, 46) give the left-right
/// axis, the chin (09) to their midpoint the top, their cross product the front.
fn landmark_axes(model: &FaceModel) -> Option<Axes> {
    let at = |name: &str| model.landmarks.get(name).map(|l| l.position);
    let (right_eye, left_eye, chin) = (at("ibug_37")?, at("ibug_46")?, at("ibug_09")?);
    // ibug_37 is the subject's right eye's outer corner: toward the subject's left is +lateral.
    let lateral = normalise(sub(left_eye, right_eye))?;
    let middle = [0, 1, 2].map(|k| 0.5 * (left_eye[k] + right_eye[k]));
    let up = sub(middle, chin);
    // Gram-Schmidt: the top perpendicular to the left-right axis.
    let along = dot(up, lateral);
    let superior = normalise([0, 1, 2].map(|k| up[k] - along * lateral[k]))?;
    // RAS: anterior = superior x right = superior x (-lateral).
    let anterior = normalise(cross(lateral, superior))?;
    Some((anterior, superior))
}

/// Front and top from the frame's words ("anterior", "out of the face", "up", ...).
fn frame_axes(frame: &ModelFrame) -> Option<Axes> {
    let mut anterior = None;
    let mut superior = None;
    for (axis, words) in [&frame.x, &frame.y, &frame.z].into_iter().enumerate() {
        let w = words.to_lowercase();
        let unit = |sign: f64| {
            let mut v = [0.0; 3];
            v[axis] = sign;
            v
        };
        if w.contains("anterior") || w.contains("out of the face") {
            anterior = Some(unit(1.0));
        } else if w.contains("posterior") {
            anterior = Some(unit(-1.0));
        } else if w.contains("superior") || w.contains("up") {
            superior = Some(unit(1.0));
        } else if w.contains("inferior") || w.contains("down") {
            superior = Some(unit(-1.0));
        }
    }
    Some((anterior?, superior?))
}

fn normalise(v: Vec3) -> Option<Vec3> {
    let n = dot(v, v).sqrt();
    (n > 1e-9).then(|| v.map(|c| c / n))
}

/// The last surface asked for, by its canonical path and modification time, as the JSON the
/// page gets (a CT's skin takes seconds to extract; the page asks again on every case change).
#[derive(Default)]
pub struct SurfaceCache {
    last: Mutex<Option<CachedSurface>>,
}

type CachedSurface = (PathBuf, Option<SystemTime>, Arc<Vec<u8>>);

impl SurfaceCache {
    pub fn get(&self, path: &Path) -> Result<Arc<Vec<u8>>> {
        let modified = std::fs::metadata(path).and_then(|m| m.modified()).ok();
        let mut last = self.last.lock().unwrap_or_else(|e| e.into_inner());
        if let Some((held, when, body)) = last.as_ref() {
            if held == path && *when == modified {
                return Ok(Arc::clone(body));
            }
        }
        let mesh = skin_mesh(path)?;
        let body = Arc::new(serde_json::to_vec(&mesh).map_err(|e| Error::Invalid(format!("{e}")))?);
        *last = Some((path.to_path_buf(), modified, Arc::clone(&body)));
        Ok(body)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(x: &str, y: &str, z: &str) -> ModelFrame {
        ModelFrame {
            units: "mm".into(),
            x: x.into(),
            y: y.into(),
            z: z.into(),
            origin: String::new(),
        }
    }

    #[test]
    fn the_generic_frame_words_give_front_and_top() {
        let generic = frame(
            "toward the subject's left",
            "up (superior)",
            "out of the face (anterior)",
        );
        assert_eq!(
            frame_axes(&generic),
            Some(([0.0, 0.0, 1.0], [0.0, 1.0, 0.0]))
        );
        let ras = frame("right", "anterior", "superior");
        assert_eq!(frame_axes(&ras), Some(([0.0, 1.0, 0.0], [0.0, 0.0, 1.0])));
        assert_eq!(frame_axes(&frame("a", "b", "c")), None);
    }

    #[test]
    fn eye_corners_and_chin_give_front_and_top_in_any_frame() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/server/block.json");
        let mut model = FaceModel::load(&path).unwrap();
        // A face in patient RAS (x toward the subject's right), chin a little forward.
        for (name, position) in [
            ("ibug_37", [40.0, 0.0, 40.0]),
            ("ibug_46", [-40.0, 0.0, 40.0]),
            ("ibug_09", [0.0, 10.0, -40.0]),
        ] {
            model.landmarks.insert(
                name.into(),
                crate::mesh::face_model::ModelLandmark {
                    node: 0,
                    position,
                    source: String::new(),
                },
            );
        }
        let (anterior, superior) = landmark_axes(&model).expect("three landmarks");
        assert!(
            anterior[1] > 0.99 && superior[2] > 0.99,
            "{anterior:?} {superior:?}"
        );
        assert!(dot(anterior, superior).abs() < 1e-12);
        // The block's own frame words when it has no such landmarks.
        model.landmarks.clear();
        assert!(landmark_axes(&model).is_none());
        assert_eq!(
            frame_axes(&model.frame),
            Some(([0.0, 0.0, 1.0], [0.0, 1.0, 0.0]))
        );
    }
}
