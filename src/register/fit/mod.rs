//! The patient fit, end to end: a global start (landmark similarity + thin-plate spline when both
//! sides have at least 4 common named landmarks; else the orientation search of
//! [`super::orientation`]: for a volume's data, around the orientation its patient frame gives; for
//! a surface in an unknown frame, over the cube group and principal axes), the elastic surface
//! registration of the skin nodes (matched only inside the scanned region), the bone pairing of
//! each column along its own direction when a bone surface is given (`bone.rs`; the columns that
//! miss from their neighbours' depth, continued over the openings; the columns of the nodes held
//! like bone but not on bone, over the orbits and the nasal cartilage, placed at their neighbours'
//! depth without a pairing, and those on the deep fascia over the jaw muscles placed on the CT's
//! fat-to-muscle interface, `fascia.rs`), the column extension to the inner nodes (harmonic where a
//! node is on no column) (`place_by_surfaces`) — or, with [`FitMethod::Image`], the registration of
//! the model's reference volume to the CT in their place (`place_by_image`, `image_fit.rs`) — then
//! the repair of bad elements and the quality report. Units: mm.

use std::time::Instant;

use crate::mesh::face_model::HELD_NOT_BONE_SETS;
use crate::mesh::ImageVolume;
use crate::mesh::{Landmarks, ScannedRegion, TriSurface, Vec3, VolumeMesh};

use super::bone::{BonePairingParams, Pairing};
use super::closest::SurfaceIndex;
use super::image_fit::ImageFitParams;
use super::qa::{distances, summarize, within_percent, QaReport};
use super::repair::{jacobian_stats, repair, RepairParams, RepairReport};
use super::surface::{boundary_surface, ElasticParams};

pub mod checks;
mod report;
mod stages;
mod start;
use report::{bone_figures, fascia_check, patient_skin_to_model, thin_bone_distances, BoneNodes};
use stages::{place_by_image, place_by_surfaces, AfterStart, Placed};
use start::global_start;

/// The generic model as the fit sees it.
pub struct FitModel<'a> {
    pub mesh: &'a VolumeMesh,
    /// Nodes on the outer skin surface.
    pub skin_nodes: &'a [u32],
    /// Nodes attached to bone (the inner boundary on the bone), paired with a CT's bone. The
    /// nodes of the mesh's held-but-not-bone node sets ([`HELD_NOT_BONE_SETS`]: over the orbits,
    /// over the nasal cartilage), when it has them, are placed at their paired neighbours' depth
    /// instead and reported apart (a node in both is taken as bone-attached).
    pub bone_nodes: &'a [u32],
    /// Named landmarks on the model (e.g. ibug_01..ibug_68), mm in the model's frame.
    pub landmarks: Option<&'a Landmarks>,
}

/// The patient's data.
pub struct Patient<'a> {
    pub skin: &'a TriSurface,
    pub bone: Option<&'a TriSurface>,
    /// The CT itself (HU), when the data came from one: the `fascia_held` nodes are placed on
    /// the deep fascia it shows (see [`super::fascia`]).
    pub ct: Option<&'a ImageVolume>,
    pub landmarks: Option<&'a Landmarks>,
    /// The box the data covers (a CT's scanned region, RAS mm); skin outside is extrapolated and
    /// left out of the distances. Given only for a volume's data, which are in the volume's
    /// patient frame (RAS), so the start may use the model's anatomical axes.
    pub scanned_region: Option<ScannedRegion>,
}

/// Fit settings.
#[derive(Clone, Debug)]
pub struct FitParams {
    pub elastic: ElasticParams,
    /// Elements below this scaled Jacobian are repaired.
    pub min_scaled_jacobian: f64,
    /// Thin-plate spline smoothing (mm; 0 = exact at the landmarks).
    pub tps_regularisation: f64,
    pub bone: BonePairingParams,
    /// The surface fit (default) or the image-based alternative.
    pub method: FitMethod,
    /// Settings of the image-based fit.
    pub image: ImageFitParams,
}

/// How the model is fitted after the global start.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FitMethod {
    /// [`FitMethod::Surface`], with a CT or a scan (the report gives the one that ran). The
    /// surface fit is the default because it depends continuously on its input: the image fit's
    /// optimiser stops on its iteration cap before it converges, so a change in the eighth digit
    /// of the voxel size moves its nodes by millimetres.
    #[default]
    Auto,
    /// Elastic registration of the skin nodes to the patient's skin, the bone pairing along the
    /// columns (with a CT) and the column extension to the inner nodes.
    Surface,
    /// The model voxelised into CT-like values and registered to the CT as an image (B-spline,
    /// Mattes mutual information); every node moves by the field ([`super::image_fit`]).
    Image,
    /// The image fit as the start of the surface fit: the columns' directions and the depths
    /// over the openings come from the registered model, the skin and the bone from the
    /// surfaces. The registered model's columns are nearer the patient's bone than the global
    /// start's, so more bone-attached nodes are paired with it; but it inherits the image fit's
    /// dependence on the optimiser's path (see [`FitMethod::Auto`]).
    ImageThenSurface,
}

impl FitMethod {
    /// The method that runs: [`FitMethod::Auto`] resolved.
    pub fn resolve(self) -> FitMethod {
        match self {
            FitMethod::Auto => FitMethod::Surface,
            method => method,
        }
    }
}

impl Default for FitParams {
    fn default() -> Self {
        FitParams {
            elastic: ElasticParams::default(),
            min_scaled_jacobian: 0.05,
            tps_regularisation: 0.5,
            bone: BonePairingParams::default(),
            method: FitMethod::Auto,
            image: ImageFitParams::default(),
        }
    }
}

/// The fitted mesh and its report.
pub struct Fit {
    pub mesh: VolumeMesh,
    pub report: QaReport,
    /// Distance of each node to the patient's skin (mm; NaN for non-skin or unmeasured nodes).
    pub node_distance: Vec<f64>,
    /// Distance of each column's deepest node to the patient's bone surface (mm; NaN for the
    /// other nodes, those outside the scan and every node of a fit without a bone surface).
    pub node_bone_distance: Vec<f64>,
    /// How each column's deepest node was placed by the bone pairing (by node; empty without a
    /// bone surface).
    pub bone_pairings: Vec<(u32, Pairing)>,
}

fn flags(n: usize, nodes: &[u32]) -> crate::Result<Vec<bool>> {
    let mut f = vec![false; n];
    for &v in nodes {
        let slot = f.get_mut(v as usize).ok_or_else(|| {
            crate::Error::Invalid(format!(
                "model node set refers to node index {v} beyond the {n} nodes"
            ))
        })?;
        *slot = true;
    }
    Ok(f)
}

/// The largest share of elements below the quality threshold (%) that the repair takes on: a
/// fit folds a few dozen elements of eighteen thousand where the skin or the bone bends
/// sharply (0.25 % at most on the samples); one that folds more has put whole regions in the
/// wrong place, and relaxing them would take minutes to report the same failure.
const MAX_REPAIRABLE_PERCENT: usize = 1;

/// Runs the fit; see the module documentation.
pub fn fit(model: &FitModel, patient: &Patient, params: &FitParams) -> crate::Result<Fit> {
    fit_with_progress(model, patient, params, &|_| {})
}

/// Wall time of each stage of the fit (s), in the report so that slow stages show.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct StageSeconds {
    pub global_start: f64,
    /// The image-based fit's registration (`--method image`; 0 for the surface fit).
    pub image_registration: f64,
    pub elastic_skin: f64,
    pub bone_pairing: f64,
    pub extension: f64,
    pub repair: f64,
    pub distances: f64,
}

/// Times the stages: `lap` returns the seconds since the previous lap.
struct Laps(Instant);

impl Laps {
    fn lap(&mut self) -> f64 {
        let now = Instant::now();
        let seconds = (now - self.0).as_secs_f64();
        self.0 = now;
        seconds
    }
}

/// [`fit`], telling `progress` the name of each stage as it begins.
pub fn fit_with_progress(
    model: &FitModel,
    patient: &Patient,
    params: &FitParams,
    progress: &dyn Fn(&str),
) -> crate::Result<Fit> {
    let clock = Instant::now();
    let mut laps = Laps(clock);
    let mut stages = StageSeconds::default();
    let n = model.mesh.node_count();
    if model.skin_nodes.is_empty() {
        return Err(crate::Error::Invalid(
            "the model has no skin nodes (node set skin_surface is empty)".into(),
        ));
    }
    let skin_flag = flags(n, model.skin_nodes)?;
    let bone_flag = flags(n, model.bone_nodes)?;
    let mut held_set: Vec<Option<u8>> = vec![None; n];
    for (k, (name, _)) in HELD_NOT_BONE_SETS.iter().enumerate() {
        let Some(set) = model.mesh.node_sets.get(*name) else {
            continue;
        };
        for (v, &f) in flags(n, set)?.iter().enumerate() {
            if f && !bone_flag[v] {
                held_set[v] = Some(k as u8);
            }
        }
    }
    let skin_index = SurfaceIndex::new(patient.skin)?;
    let mut mesh = model.mesh.clone();
    let mut warnings = Vec::new();

    progress("global start (landmarks, or an orientation search without them)");
    let (start, start_transform, automatic_landmarks) = global_start(
        model,
        patient,
        &skin_index,
        &mut mesh,
        params,
        &mut warnings,
    )?;

    let after_start = mesh.positions.clone();
    let jacobian_after_start = jacobian_stats(&mesh, params.min_scaled_jacobian);
    stages.global_start = laps.lap();
    let skin_triangles = boundary_surface(&mesh, &skin_flag);
    let after = AfterStart {
        model,
        patient,
        params,
        skin_index: &skin_index,
        skin_triangles: &skin_triangles,
        start: &after_start,
        skin_flag: &skin_flag,
        bone_flag: &bone_flag,
        held_set: &held_set,
    };
    let method = params.method.resolve();
    let image = match method {
        FitMethod::Image | FitMethod::ImageThenSurface => Some(place_by_image(
            &mut mesh,
            &after,
            &mut stages,
            &mut laps,
            progress,
        )?),
        FitMethod::Surface | FitMethod::Auto => None,
    };
    let placed = match image {
        Some(image) if method == FitMethod::Image => image,
        image => {
            // After the image fit, the registered model is the surface fit's start.
            let registered = image.as_ref().map(|_| mesh.positions.clone());
            let after = AfterStart {
                start: registered.as_deref().unwrap_or(after.start),
                ..after
            };
            let mut placed = place_by_surfaces(
                &mut mesh,
                &after,
                &mut warnings,
                &mut stages,
                &mut laps,
                progress,
            )?;
            placed.image_registration = image.and_then(|i| i.image_registration);
            placed
        }
    };
    let Placed {
        known,
        bone_fit,
        bone_pairing,
        bone_pairings,
        bone_columns,
        dropped,
        image_registration,
    } = placed;

    stages.extension = laps.lap();
    progress("repair of bad elements");
    let threshold = params.min_scaled_jacobian;
    let before = jacobian_stats(&mesh, threshold);
    let guessed = guessed_bone_nodes(mesh.node_count(), &bone_pairings);
    let surface_normals = surface_normals(
        &mesh,
        &known,
        &skin_flag,
        &skin_index,
        bone_fit.as_ref().map(|(index, _)| index),
    );
    let repairable = before.below_threshold * 100 <= before.elements * MAX_REPAIRABLE_PERCENT;
    let repair_report = if repairable {
        repair(
            &mut mesh,
            &RepairParams {
                min_scaled_jacobian: threshold,
                fixed: known.clone(),
                sweeps: 20,
                max_rings: 2,
                release_fixed: true,
                guessed,
                surface_normals,
            },
        )?
    } else {
        warnings.push(format!(
            "{} of {} elements are below the scaled Jacobian {threshold} after the placement (more than {MAX_REPAIRABLE_PERCENT} %): a misfit of whole regions, which a local repair cannot mend; not repaired (give landmarks, or check the data's frame and units)",
            before.below_threshold, before.elements
        ));
        RepairReport {
            bad_elements_before: before.below_threshold,
            bad_elements_after: before.below_threshold,
            ..RepairReport::default()
        }
    };
    let after = jacobian_stats(&mesh, threshold);
    if after.below_threshold > 0 {
        warnings.push(format!(
            "{} elements remain below the scaled Jacobian {threshold} (ids {:?}); refine the model there or fit with landmarks",
            after.below_threshold,
            &repair_report.unrepaired_element_ids[..repair_report.unrepaired_element_ids.len().min(10)]
        ));
    }

    stages.repair = laps.lap();
    progress("skin distances");
    let measured: Vec<u32> = model
        .skin_nodes
        .iter()
        .copied()
        .filter(|&v| inside(patient.scanned_region, mesh.positions[v as usize]))
        .collect();
    let excluded = model.skin_nodes.len() - measured.len();
    if excluded > 0 {
        warnings.push(format!(
            "{excluded} skin nodes lie outside the patient data's scanned region (e.g. the lower face below a CT's last slice): their fit is extrapolated and not measured"
        ));
    }
    let points: Vec<Vec3> = measured
        .iter()
        .map(|&v| mesh.positions[v as usize])
        .collect();
    let d = distances(&points, &skin_index);
    let mut node_distance = vec![f64::NAN; n];
    for (&v, &dv) in measured.iter().zip(&d) {
        node_distance[v as usize] = dv;
    }
    let fascia = patient
        .ct
        .and_then(|ct| fascia_check(ct, &mesh, &bone_columns, &bone_pairings, &params.bone));
    let thin_bone = patient
        .ct
        .map(|ct| thin_bone_distances(ct, &mesh, &bone_columns, &bone_pairings, &params.bone))
        .unwrap_or_default();
    let bone = bone_figures(&mesh, bone_fit.as_ref(), &thin_bone, fascia);
    let patient_to_model =
        patient_skin_to_model(&mesh, model, patient, &skin_index, &skin_triangles);
    let hausdorff = summarize(&d).max.max(patient_to_model.distance_mm.max);
    let anatomy_checks = anatomy_checks_of(model, &mesh, &skin_triangles, &skin_index);
    let automatic_landmarks_to_model =
        automatic_landmarks
            .as_ref()
            .zip(model.landmarks)
            .map(|(auto, ml)| {
                let used = auto.confident && patient.scanned_region.is_none();
                checks::landmark_agreement(
                    auto,
                    ml,
                    &model.mesh.positions,
                    &mesh.positions,
                    model.skin_nodes,
                    used,
                )
            });
    stages.distances = laps.lap();
    let mut report = QaReport {
        status: checks::FitStatus::Ok,
        status_reasons: Vec::new(),
        anatomy_checks,
        automatic_landmarks,
        automatic_landmarks_to_model,
        start,
        method,
        image_registration,
        stage_seconds: stages,
        skin_distance_mm: summarize(&d),
        within_2mm_percent: within_percent(&d, 2.0),
        bone_distance_mm: bone.covered,
        bone_distance_paired_mm: bone.on_bone,
        bone_distance_along_column_mm: bone.along_column,
        bone_distance_near_predicted_depth_mm: bone.near_predicted_depth,
        bone_distance_on_thin_wall_mm: bone.on_thin_wall,
        bone_distance_below_step_mm: bone.below_step,
        bone_distance_over_openings_mm: bone.over_opening,
        bone_distance_over_skull_defect_mm: bone.over_skull_defect,
        bone_distance_over_air_cavity_mm: bone.over_air_cavity,
        bone_distance_over_soft_tissue_mm: bone.over_soft_tissue,
        bone_distance_held_not_bone_mm: bone.held,
        bone_within_2mm_percent: bone.covered_within_2mm,
        bone_within_2mm_percent_counting_no_bone_shown: bone.all_within_2mm,
        bone_paired_within_2mm_percent: bone.on_bone_within_2mm,
        patient_skin_to_model: Some(patient_to_model),
        skin_hausdorff_both_ways_mm: hausdorff,
        bone_pairing,
        start_transform,
        bone_matches_dropped: dropped,
        min_scaled_jacobian: after.min_scaled_jacobian,
        jacobian_after_start,
        jacobian_before_repair: before,
        jacobian_after_repair: after,
        repaired_elements: repair_report.repaired_elements,
        repair: repair_report,
        skin_nodes_measured: measured.len(),
        skin_nodes_excluded: excluded,
        warnings,
        seconds: clock.elapsed().as_secs_f64(),
    };
    (report.status, report.status_reasons) = checks::assess(&report);
    Ok(Fit {
        mesh,
        report,
        node_distance,
        node_bone_distance: bone.node_distance,
        bone_pairings,
    })
}

/// [`checks::anatomy_checks`] of the fitted mesh.
fn anatomy_checks_of(
    model: &FitModel,
    mesh: &VolumeMesh,
    skin_triangles: &[[u32; 3]],
    patient_skin: &SurfaceIndex,
) -> checks::AnatomyChecks {
    let Ok(model_skin) = SurfaceIndex::new(&TriSurface {
        positions: mesh.positions.clone(),
        triangles: skin_triangles.to_vec(),
        ..Default::default()
    }) else {
        return checks::AnatomyChecks::default();
    };
    checks::anatomy_checks(
        &model.mesh.positions,
        &mesh.positions,
        model.skin_nodes,
        model.landmarks,
        patient_skin,
        &model_skin,
    )
}

/// The normal of the patient surface under each node put on one (skin nodes on the skin, bone
/// nodes on the bone; from the closest triangle), for the repair to slide them along it when it
/// must move them.
fn surface_normals(
    mesh: &VolumeMesh,
    known: &[bool],
    skin_flag: &[bool],
    skin: &SurfaceIndex,
    bone: Option<&SurfaceIndex>,
) -> Vec<Option<Vec3>> {
    (0..mesh.node_count())
        .map(|v| {
            let index = match (known[v], skin_flag[v]) {
                (false, _) => return None,
                (true, true) => skin,
                (true, false) => bone?,
            };
            let hit = index.closest(mesh.positions[v]);
            // Only where the node is on that surface (not a guessed depth, not the fascia).
            (hit.distance <= 0.5).then(|| index.normal(hit.triangle))
        })
        .collect()
}

/// The bone nodes placed at a depth their neighbours predict (over an opening, where the CT
/// shows no bone, held like bone) or short of a step's bone where the columns would cross:
/// guesses, which the repair frees first when it must move fixed nodes.
fn guessed_bone_nodes(node_count: usize, bone_pairings: &[(u32, Pairing)]) -> Vec<bool> {
    let mut guessed = vec![false; node_count];
    for (v, _) in bone_pairings.iter().filter(|(_, p)| p.at_predicted_depth()) {
        guessed[*v as usize] = true;
    }
    guessed
}

fn inside(region: Option<ScannedRegion>, p: Vec3) -> bool {
    region.is_none_or(|r| r.contains(p))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A layered shell: a block of 3 layers bent onto part of a sphere (outer radius 60 mm).
    pub(crate) fn shell() -> (VolumeMesh, Vec<u32>, Vec<u32>) {
        let (nx, ny, nz) = (16, 12, 3);
        let mut mesh = VolumeMesh::block([1.0, 1.0, 1.0], [nx, ny, nz]);
        for p in &mut mesh.positions {
            let theta = (p[0] - 0.5) * 1.6;
            let phi = (p[1] - 0.5) * 1.2;
            let r = 48.0 + 12.0 * p[2];
            *p = [
                r * theta.sin() * phi.cos(),
                r * phi.sin(),
                r * theta.cos() * phi.cos(),
            ];
        }
        let skin: Vec<u32> = (0..mesh.node_count() as u32)
            .filter(|&i| i as usize / ((nx + 1) * (ny + 1)) == nz)
            .collect();
        let bone: Vec<u32> = (0..mesh.node_count() as u32)
            .filter(|&i| (i as usize) < (nx + 1) * (ny + 1))
            .collect();
        (mesh, skin, bone)
    }

    #[test]
    fn fits_a_shell_to_a_bumpy_shifted_sphere() {
        let (mesh, skin, bone) = shell();
        let mut target = crate::register::test_support::sphere(1.0, 60);
        for p in &mut target.positions {
            let bump = 4.0 * (-((p[0] - 0.3).powi(2) + p[1].powi(2)) / 0.05).exp();
            let r = 63.0 + bump;
            *p = [r * p[0] + 2.0, r * p[1] - 1.0, r * p[2] + 1.5];
        }
        let model = FitModel {
            mesh: &mesh,
            skin_nodes: &skin,
            bone_nodes: &bone,
            landmarks: None,
        };
        let start_distance = summarize(&distances(
            &skin
                .iter()
                .map(|&v| mesh.positions[v as usize])
                .collect::<Vec<_>>(),
            &SurfaceIndex::new(&target).unwrap(),
        ));
        // Landmarks: a few skin nodes and their radial projections on the target.
        let names: Vec<String> = (0..6).map(|i| format!("lm{i}")).collect();
        let chosen = [
            skin[20], skin[60], skin[100], skin[140], skin[180], skin[200],
        ];
        let index = SurfaceIndex::new(&target).unwrap();
        let model_lm = Landmarks {
            names: names.clone(),
            positions: chosen.iter().map(|&v| mesh.positions[v as usize]).collect(),
        };
        let patient_lm = Landmarks {
            names,
            positions: model_lm
                .positions
                .iter()
                .map(|p| {
                    index
                        .closest([p[0] * 1.05 + 2.0, p[1] * 1.05 - 1.0, p[2] * 1.05 + 1.5])
                        .point
                })
                .collect(),
        };
        let patient = Patient {
            skin: &target,
            bone: None,
            ct: None,
            landmarks: Some(&patient_lm),
            scanned_region: None,
        };
        let model = FitModel {
            landmarks: Some(&model_lm),
            ..model
        };
        let fit = fit(&model, &patient, &FitParams::default()).unwrap();
        let r = &fit.report;
        assert_eq!(r.start, "landmarks_tps");
        assert!(start_distance.p95 > 3.0, "{start_distance:?}");
        assert!(r.skin_distance_mm.p95 < 0.5, "{r:?}");
        assert!(r.skin_distance_mm.max < 1.0, "{r:?}");
        assert_eq!(r.jacobian_after_repair.non_positive, 0);
        assert!(r.min_scaled_jacobian > 0.05);
    }
}
