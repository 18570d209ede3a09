//! The fit's global start: the similarity and thin-plate spline of given landmarks, or without
//! them the orientation search (a volume's declared frame, a surface's searched one), the
//! automatic landmarks found from it and, for a surface, their similarity and spline. Units: mm.

use crate::mesh::{Landmarks, Vec3, VolumeMesh};

use super::super::align::{fit_similarity, IcpOutcome, MODEL_TO_RAS};
use super::super::closest::SurfaceIndex;
use super::super::landmarks::{self, AutoLandmarks, ModelLandmarks};
use super::super::orientation::{surface_start, volume_start, ModelFace, PatientSkin, StartSearch};
use super::super::tps::ThinPlateSpline;
use super::{FitModel, FitParams, Patient};

/// Landmark pairs present on both sides, by name.
fn common_landmarks(model: &Landmarks, patient: &Landmarks) -> (Vec<Vec3>, Vec<Vec3>) {
    let mut src = Vec::new();
    let mut dst = Vec::new();
    for (name, p) in model.names.iter().zip(&model.positions) {
        if let Some(q) = patient.get(name) {
            src.push(*p);
            dst.push(q);
        }
    }
    (src, dst)
}

/// Why the start's orientation is not certain, and what to do (`None` when certain, or when only
/// the scale is implausible: that has its own warning).
fn orientation_warning(search: &StartSearch) -> Option<String> {
    if search.orientation_certain {
        return None;
    }
    let (other, angle) = search
        .runner_up_two_way_face_mm
        .as_ref()
        .zip(search.runner_up_angle_deg)?;
    Some(format!(
        "the face's orientation is not certain without landmarks: the start's two-way face distance is {:.1} mm (p95), another orientation {angle:.0} degrees away gives {:.1} mm; fit with landmarks",
        search.two_way_face_mm.p95, other.p95
    ))
}

/// Moves every node by the global start; returns its name and, for the starts without
/// landmarks, the similarity found (its scale and ICP residual tell whether it is plausible).
pub(super) fn global_start(
    model: &FitModel,
    patient: &Patient,
    skin_index: &SurfaceIndex,
    mesh: &mut VolumeMesh,
    params: &FitParams,
    warnings: &mut Vec<String>,
) -> crate::Result<(String, Option<IcpOutcome>, Option<AutoLandmarks>)> {
    if let (Some(ml), Some(pl)) = (model.landmarks, patient.landmarks) {
        let (src, dst) = common_landmarks(ml, pl);
        if src.len() >= 4 {
            warp_by_landmarks(&src, &dst, params, mesh)?;
            return Ok(("landmarks_tps".into(), None, None));
        }
        warnings.push(format!(
            "only {} landmark names are common to the model and the patient (4 needed); started without landmarks instead",
            src.len()
        ));
    }
    // The search fits and scores about 1,000 skin nodes spread over the model: enough to place
    // it and cheap on a CT's million-triangle skin.
    let face = ModelFace::new(mesh, model.skin_nodes)?;
    let skin = PatientSkin::new(&patient.skin.positions, skin_index, patient.scanned_region);
    let (name, refined) = match patient.scanned_region {
        Some(_) => (
            "anatomical_axes_icp",
            volume_start(&face, &skin, MODEL_TO_RAS)?,
        ),
        None => ("orientation_search_icp", surface_start(&face, &skin)?),
    };
    warnings.extend(refined.search.as_ref().and_then(orientation_warning));
    if !(0.7..=1.4).contains(&refined.transform.scale) {
        warnings.push(format!(
            "the start scaled the generic model by {:.2} (ICP residual {:.1} mm): an implausible head size, the placement is probably wrong; fit with landmarks",
            refined.transform.scale, refined.rms_mm
        ));
    }
    let auto = model.landmarks.and_then(|ml| {
        let model_skin = ModelLandmarks::skin_of(mesh, model.skin_nodes);
        let found = landmarks::detect(
            &ModelLandmarks {
                landmarks: ml,
                skin: &model_skin,
            },
            skin_index,
            patient.scanned_region,
            &refined.transform,
        );
        match found {
            Ok(auto) => Some(auto),
            Err(e) => {
                warnings.push(format!("no automatic landmarks: {e}"));
                None
            }
        }
    });
    // For a surface in an unknown frame, confident automatic landmarks replace the search's
    // similarity as the start (their similarity and thin-plate spline, as given landmarks are
    // used): the features then meet the model's. A volume declares its frame and its start is
    // the ICP around it; a CT often cuts the lower face, so which landmarks are confident varies
    // with the crop, and the start must not switch with it: its landmarks are reported only.
    let confident = auto.as_ref().filter(|a| a.confident);
    match (confident, model.landmarks) {
        (Some(auto), Some(ml)) if patient.scanned_region.is_none() => {
            let found = confident_landmarks(auto);
            let (src, dst) = common_landmarks(ml, &found);
            warp_by_landmarks(&src, &dst, params, mesh)?;
        }
        _ => {
            for p in &mut mesh.positions {
                *p = refined.transform.apply(*p);
            }
        }
    }
    Ok((name.into(), Some(refined), auto))
}

/// The automatic landmarks at or above [`landmarks::CONFIDENT`].
fn confident_landmarks(auto: &AutoLandmarks) -> Landmarks {
    let (names, positions) = auto
        .landmarks
        .iter()
        .filter(|(_, l)| l.confidence >= landmarks::CONFIDENT)
        .map(|(n, l)| (n.clone(), l.position_mm))
        .unzip();
    Landmarks { names, positions }
}

/// Moves every node by the similarity from the model's landmarks `src` onto the patient's `dst`,
/// then the thin-plate spline that takes them the rest of the way.
fn warp_by_landmarks(
    src: &[Vec3],
    dst: &[Vec3],
    params: &FitParams,
    mesh: &mut VolumeMesh,
) -> crate::Result<()> {
    let similarity = fit_similarity(src, dst, true)?;
    let moved: Vec<Vec3> = src.iter().map(|p| similarity.apply(*p)).collect();
    let tps = ThinPlateSpline::fit(&moved, dst, params.tps_regularisation)?;
    for p in &mut mesh.positions {
        *p = tps.apply(similarity.apply(*p));
    }
    Ok(())
}
