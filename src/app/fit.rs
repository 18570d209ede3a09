//! Fitting a face model to a patient: the patient read from a skin scan or a CT, the fit
//! (landmarks, elastic skin registration, bone pairing, repair, quality report), the fitted
//! model with its landmarks moved. `facetwin model fit` and the server's fit jobs run these.

use std::path::Path;

use crate::imaging::components::{largest_component, subset, triangle_components};
use crate::imaging::surface_io::check_head_extent;
use crate::imaging::{extract_isosurface, read_scan, Units};
use crate::mesh::vec3::bounds;
use crate::mesh::{FaceModel, ImageVolume, Landmarks, ScannedRegion, TriSurface, Vec3};
use crate::register::fit::{fit_with_progress, Fit, FitModel, FitParams, Patient};

/// The patient's skin (and bone) surfaces, the CT itself and the scanned region (RAS mm).
pub struct PatientData {
    pub skin: TriSurface,
    pub bone: Option<TriSurface>,
    pub ct: Option<ImageVolume>,
    pub region: Option<ScannedRegion>,
}

impl PatientData {
    /// A skin scan (OBJ, STL or PLY) in `units` (default mm).
    pub fn from_scan(path: &Path, units: Option<Units>) -> crate::Result<Self> {
        Ok(PatientData {
            skin: read_scan(path, units)?.0,
            bone: None,
            ct: None,
            region: None,
        })
    }

    /// A CT (HU; NIfTI, or a DICOM folder, DICOMDIR or .zip, `series` its SeriesInstanceUID):
    /// see [`ct_patient_in`].
    pub fn from_ct(path: &Path, units: Option<Units>, series: Option<&str>) -> crate::Result<Self> {
        let ct = ct_patient_in(path, units, series)?;
        Ok(PatientData {
            skin: ct.skin,
            bone: Some(ct.bone),
            ct: Some(ct.volume),
            region: Some(ct.region),
        })
    }
}

/// A fit's inputs: the model with its landmarks (empty: none), the patient with theirs.
pub struct FitRequest<'a> {
    pub model: &'a FaceModel,
    pub model_landmarks: &'a Landmarks,
    pub patient: &'a PatientData,
    pub patient_landmarks: Option<&'a Landmarks>,
    pub params: &'a FitParams,
}

/// A finished fit: the fitted model (its landmarks on their nodes' new positions) and the fit's
/// report and per-node measures (`fit.mesh` is the fitted model's mesh, moved into `model`).
pub struct FittedFace {
    pub model: FaceModel,
    pub fit: Fit,
}

/// Fits `request.model` to the patient, telling `progress` each stage by name.
pub fn fit_face(request: &FitRequest, progress: &dyn Fn(&str)) -> crate::Result<FittedFace> {
    let model = request.model;
    let skin_nodes = model.mesh.node_set("skin_surface")?.to_vec();
    let bone_nodes = model.mesh.node_set("bone_attached")?.to_vec();
    let landmarks = request.model_landmarks;
    let fit_model = FitModel {
        mesh: &model.mesh,
        skin_nodes: &skin_nodes,
        bone_nodes: &bone_nodes,
        landmarks: (!landmarks.names.is_empty()).then_some(landmarks),
    };
    let data = request.patient;
    let patient = Patient {
        skin: &data.skin,
        bone: data.bone.as_ref(),
        ct: data.ct.as_ref(),
        landmarks: request.patient_landmarks,
        scanned_region: data.region,
    };
    let mut fit = fit_with_progress(&fit_model, &patient, request.params, progress)?;
    let mut fitted = model.clone();
    fitted.mesh = std::mem::take(&mut fit.mesh);
    for landmark in fitted.landmarks.values_mut() {
        landmark.position = fitted.mesh.positions[landmark.node as usize];
    }
    Ok(FittedFace { model: fitted, fit })
}

/// A CT's surfaces (RAS mm), the box it scanned and the CT itself (HU; the fit finds the deep
/// fascia in it).
pub struct CtPatient {
    pub skin: TriSurface,
    pub bone: TriSurface,
    pub region: ScannedRegion,
    pub volume: ImageVolume,
}

/// Reads a CT (HU; NIfTI, or a DICOM folder, DICOMDIR or .zip): see [`ct_patient_of`].
pub fn ct_patient(path: &Path) -> crate::Result<CtPatient> {
    ct_patient_in(path, None, None)
}

/// [`ct_patient`] with the voxel sizes' unit given (`None`: the header's) and, for DICOM, the
/// SeriesInstanceUID (`None`: the CT with the most slices), checked to be a head's size.
pub fn ct_patient_in(
    path: &Path,
    units: Option<Units>,
    series: Option<&str>,
) -> crate::Result<CtPatient> {
    let mut volume = crate::imaging::read_volume_series(path, series)?;
    if let Some(units) = units {
        volume = volume.with_length_unit(units.to_mm());
    }
    let (lo, hi) = voxel_centre_bounds(&volume);
    check_head_extent(path, "volume", [0, 1, 2].map(|a| hi[a] - lo[a]), units)?;
    ct_patient_of(&volume).map_err(|e| crate::Error::Invalid(format!("{}: {e}", path.display())))
}

/// Skin at -300 HU, the largest connected piece (drops the head-rest), and bone at +300 HU, every
/// piece of at least 2% of the largest one's triangles: the maxilla's alveolar bone and the
/// teeth are often joined to the skull only through bone thinner than the threshold shows, and
/// the bone pairing needs them; specks (calcifications, noise) are dropped, since a column's ray
/// would stop on one. The region is the volume's [`scanned_region`].
pub fn ct_patient_of(volume: &ImageVolume) -> crate::Result<CtPatient> {
    let skin = largest_component(&extract_isosurface(volume, crate::imaging::SKIN_HU)?).0;
    let bone = major_components(&extract_isosurface(volume, crate::imaging::BONE_HU)?, 0.02);
    if skin.triangles.is_empty() || bone.triangles.is_empty() {
        return Err(crate::Error::Invalid(
            "no skin (-300 HU) or bone (+300 HU) surface found; is it a CT in HU?".into(),
        ));
    }
    Ok(CtPatient {
        skin,
        bone,
        region: scanned_region(volume),
        volume: volume.clone(),
    })
}

/// The region a volume scanned: its grid of voxel centres, 2 mm inside (an oriented box for an
/// oblique or turned grid), so that the cut planes (the iso-surface's caps, half a voxel outside
/// the last slice) do not count as skin. Taken from the volume, not from the skin's bounds:
/// those would also trim 2 mm off where the skin closes inside the field of view (the nose
/// tip, the vertex), leaving the most anterior skin unmeasured.
pub fn scanned_region(volume: &ImageVolume) -> ScannedRegion {
    ScannedRegion::of_volume(volume, 2.0)
}

/// The axis-aligned box (RAS mm) around a volume's voxel centres.
fn voxel_centre_bounds(volume: &ImageVolume) -> (Vec3, Vec3) {
    let last = volume.dims.map(|d| d.saturating_sub(1) as f64);
    let corners: Vec<Vec3> = (0..8)
        .map(|c| {
            let ijk: Vec3 = std::array::from_fn(|a| if (c >> a) & 1 == 1 { last[a] } else { 0.0 });
            volume.voxel_to_world(ijk)
        })
        .collect();
    bounds(&corners)
}

/// The connected pieces of `surface` with at least `fraction` of the largest one's triangles.
fn major_components(surface: &TriSurface, fraction: f64) -> TriSurface {
    let (component, sizes) = triangle_components(surface);
    let least = fraction * sizes.first().copied().unwrap_or(0) as f64;
    subset(surface, |t| sizes[component[t] as usize] as f64 >= least)
}
