//! The stages between the global start and the repair: the surface fit (elastic skin
//! registration, bone pairing along the columns, column extension) and the image fit (the
//! model's reference volume registered to the CT). Units: mm.

use crate::mesh::{Vec3, VolumeMesh};

use super::super::bone::{
    pair_columns_with_bone, BonePairingParams, ColumnBottom, Pairing, PatientBone,
};
use super::super::closest::SurfaceIndex;
use super::super::image_fit::fit_to_ct_image;
use super::super::qa::{distances, summarize};
use super::super::surface::{column_extension, elastic_fit, skin_columns};
use super::super::vec::sub;
use super::{inside, BoneNodes, FitModel, FitParams, Laps, Patient, StageSeconds};

/// What the stages after the global start read.
#[derive(Clone, Copy)]
pub(super) struct AfterStart<'a> {
    pub(super) model: &'a FitModel<'a>,
    pub(super) patient: &'a Patient<'a>,
    pub(super) params: &'a FitParams,
    pub(super) skin_index: &'a SurfaceIndex,
    pub(super) skin_triangles: &'a [[u32; 3]],
    /// The positions after the global start (the columns' directions).
    pub(super) start: &'a [Vec3],
    pub(super) skin_flag: &'a [bool],
    pub(super) bone_flag: &'a [bool],
    /// Each node's held-but-not-bone set, if any.
    pub(super) held_set: &'a [Option<u8>],
}

/// What those stages leave for the repair and the report.
pub(super) struct Placed {
    /// Nodes put on a patient surface: the repair keeps them unless it must free them.
    pub(super) known: Vec<bool>,
    pub(super) bone_fit: Option<(SurfaceIndex, BoneNodes)>,
    pub(super) bone_pairing: Option<super::super::bone::BonePairingReport>,
    pub(super) bone_pairings: Vec<(u32, Pairing)>,
    /// The columns (skin node first) as the bone pairing saw them.
    pub(super) bone_columns: Vec<Vec<u32>>,
    /// Bone matches the column extension dropped.
    pub(super) dropped: usize,
    pub(super) image_registration: Option<super::super::image_fit::ImageFitOutcome>,
}

/// The image-based fit: every node moved by the registration of the model's reference volume
/// to the CT; no node is on a surface, so the repair may move any.
pub(super) fn place_by_image(
    mesh: &mut VolumeMesh,
    after: &AfterStart,
    stages: &mut StageSeconds,
    laps: &mut Laps,
    progress: &dyn Fn(&str),
) -> crate::Result<Placed> {
    let (model, patient) = (after.model, after.patient);
    let region = patient.scanned_region;
    let n = mesh.node_count();
    let mut bone_fit = None;
    let ct = patient.ct.ok_or_else(|| {
        crate::Error::Invalid(
            "the image-based fit needs the patient's CT itself (a volume, not a surface scan)"
                .into(),
        )
    })?;
    progress("image registration of the model's reference volume to the CT");
    let skin_distance = |mesh: &VolumeMesh| {
        let points: Vec<Vec3> = model
            .skin_nodes
            .iter()
            .map(|&v| mesh.positions[v as usize])
            .filter(|&p| inside(region, p))
            .collect();
        summarize(&distances(&points, after.skin_index))
    };
    let before = skin_distance(mesh);
    let mut outcome = fit_to_ct_image(
        mesh,
        model.skin_nodes,
        model.bone_nodes,
        ct,
        &after.params.image,
    )?;
    outcome.skin_distance_before_mm = Some(before);
    let image_registration = Some(outcome);
    if let Some(bone) = patient.bone {
        let covered: Vec<u32> = model
            .bone_nodes
            .iter()
            .copied()
            .filter(|&v| inside(region, after.start[v as usize]))
            .collect();
        bone_fit = Some((SurfaceIndex::new(bone)?, BoneNodes::covered_only(covered)));
    }
    stages.image_registration = laps.lap();
    Ok(Placed {
        known: vec![false; n],
        bone_fit,
        bone_pairing: None,
        bone_pairings: Vec::new(),
        bone_columns: Vec::new(),
        dropped: 0,
        image_registration,
    })
}

/// The surface fit: the elastic registration of the skin nodes, the bone pairing along the
/// columns (with a bone surface), the column extension to the inner nodes.
pub(super) fn place_by_surfaces(
    mesh: &mut VolumeMesh,
    after: &AfterStart,
    warnings: &mut Vec<String>,
    stages: &mut StageSeconds,
    laps: &mut Laps,
    progress: &dyn Fn(&str),
) -> crate::Result<Placed> {
    let AfterStart {
        model,
        patient,
        params,
        skin_index,
        skin_triangles,
        start: after_start,
        skin_flag,
        bone_flag,
        held_set,
    } = *after;
    let region = patient.scanned_region;
    let n = mesh.node_count();
    let mut known = skin_flag.to_vec();
    let mut bone_fit = None;
    let mut bone_pairing = None;
    let mut bone_pairings = Vec::new();
    progress("elastic registration of the skin");
    let outcome = elastic_fit(
        &mut mesh.positions,
        model.skin_nodes,
        skin_triangles,
        skin_index,
        &params.elastic,
        &|p| inside(region, p),
    );
    if outcome.matched_percent < 70.0 {
        warnings.push(format!(
        "only {:.0}% of the model's skin nodes found a consistent point on the patient's skin; the rest were carried by their neighbours",
        outcome.matched_percent
    ));
    }
    stages.elastic_skin = laps.lap();
    let columns = skin_columns(mesh, model.skin_nodes);
    let bone_columns = columns.clone();
    let mut displacement: Vec<Vec3> = mesh
        .positions
        .iter()
        .zip(after_start)
        .zip(&known)
        .map(|((p, q), k)| if *k { sub(*p, *q) } else { [0.0; 3] })
        .collect();
    if let Some(bone) = patient.bone {
        progress("bone pairing along the columns");
        let bone_index = SurfaceIndex::new(bone)?;
        let bottoms: Vec<ColumnBottom> = (0..n)
            .map(|v| match (bone_flag[v], held_set[v]) {
                _ if !inside(region, after_start[v]) => ColumnBottom::Ignored,
                (true, _) => ColumnBottom::Bone,
                (false, Some(k)) => ColumnBottom::Held(k),
                (false, None) => ColumnBottom::Ignored,
            })
            .collect();
        let (targets, pairings, report) = pair_columns_with_bone(
            &columns,
            after_start,
            &mesh.positions,
            &bottoms,
            &PatientBone {
                surface: &bone_index,
                ct: patient.ct,
                region,
            },
            &params.bone,
        );
        for t in &targets {
            let v = t.node as usize;
            displacement[v] = sub(t.position, after_start[v]);
            known[v] = true;
        }
        warnings.extend(bone_pairing_warnings(&report, &params.bone));
        bone_fit = Some((bone_index, BoneNodes::of(&pairings)));
        bone_pairings = pairings;
        bone_pairing = Some(report);
    }
    stages.bone_pairing = laps.lap();
    progress("extension to the inner nodes (along the columns)");
    // The bone targets lie on their own column (at least `min_tissue_mm` deep): none is
    // implausible, so nothing is dropped by depth.
    let columns = column_extension(
        mesh,
        after_start,
        model.skin_nodes,
        &known,
        &mut displacement,
        0.0,
    );
    let dropped = columns.rejected_bottoms.len();
    for &v in &columns.rejected_bottoms {
        known[v as usize] = false;
    }
    if !columns.rejected_bottoms.is_empty() {
        warnings.push(format!(
        "{} bone-attached nodes found no plausible bone match (it would have crossed the skin); they keep the model's tissue depth below the fitted skin",
        columns.rejected_bottoms.len()
    ));
    }
    for (p, (q, d)) in mesh
        .positions
        .iter_mut()
        .zip(after_start.iter().zip(&displacement))
    {
        *p = [q[0] + d[0], q[1] + d[1], q[2] + d[2]];
    }
    Ok(Placed {
        known,
        bone_fit,
        bone_pairing,
        bone_pairings,
        bone_columns,
        dropped,
        image_registration: None,
    })
}

/// What the report warns of after the bone pairing: the columns over an opening, and each
/// held-but-not-bone set's placement.
fn bone_pairing_warnings(
    report: &super::super::bone::BonePairingReport,
    params: &BonePairingParams,
) -> Vec<String> {
    // Each kind of column the report counts apart, with what it means, where there are any.
    let counted = [
        (
            report.over_opening,
            format!(
                "{} of {} bone-attached nodes inside the scanned region found no bone (+300 HU) within {} mm of the depth their paired neighbours predict (bone thinner than the threshold shows, an opening outside the model's held-but-not-bone sets): they lie at that depth along their column, not on the bone (see bone_distance_over_openings_mm)",
                report.over_opening, report.columns, params.neighbour_reach_mm
            ),
        ),
        (
            report.over_skull_defect,
            format!(
                "{} bone-attached nodes lie over a defect of the skull: no bone near the depth their neighbours predict and the CT shows soft tissue, not bone, fat or air, for {} mm beneath them (the dura and the brain; a craniectomy, a burr hole): they lie at that depth along their column and are not counted as covered (see bone_distance_over_skull_defect_mm and bone_within_2mm_percent_counting_no_bone_shown); check the scenario's boundary there",
                report.over_skull_defect, params.beneath.window_mm
            ),
        ),
        (
            report.over_air_cavity,
            format!(
                "{} bone-attached nodes lie over an air cavity with no bone in front of it: no bone near the depth their neighbours predict and, from the skin, only soft tissue and cartilage (below {} HU) over air (the nasal aperture beyond the model's nasal_cartilage_held, a sinus wall too thin to show): they lie at that depth along their column and are not counted as covered (see bone_distance_over_air_cavity_mm and bone_within_2mm_percent_counting_no_bone_shown)",
                report.over_air_cavity, params.beneath.thin_bone_hu
            ),
        ),
        (
            report.over_soft_tissue,
            format!(
                "{} bone-attached nodes lie over soft tissue with no bone for {} mm beneath them, in patches too small to be a defect of the skull (a muscle or gland the model's bone attachment missed, e.g. the masseter in front of the mandible's ramus): they lie at the depth their neighbours predict and are not counted as covered (see bone_distance_over_soft_tissue_mm and bone_within_2mm_percent_counting_no_bone_shown); check whether they should be held there",
                report.over_soft_tissue, params.beneath.window_mm
            ),
        ),
        (
            report.on_thin_wall,
            format!(
                "{} bone-attached nodes lie on a bony wall in front of a cavity too thin for the bone surface (+{} to +300 HU on the CT, a sinus's or the nasal cavity's): measured against that wall along their column (see bone_distance_on_thin_wall_mm)",
                report.on_thin_wall, params.beneath.thin_bone_hu
            ),
        ),
        (
            report.below_step,
            format!(
                "{} bone-attached nodes lie on bone deeper than their neighbours predict, found along their column within {} mm past that depth through soft tissue only (the +{} HU surface, else the front of bone too thin for it, +{} HU or more): the skull steps down under them (the rim of a defect, a sunken bone flap), and their columns are longer than their neighbours' (see bone_distance_below_step_mm and the fit's VTU, bone_pairing 20); check the model there",
                report.below_step, params.beneath.window_mm, params.beneath.bone_hu, params.beneath.thin_bone_hu
            ),
        ),
        (
            report.below_step_capped,
            format!(
                "{} bone-attached nodes lie above bone below a step of the skull but short of it: as deep as keeps their columns from crossing their neighbours' (see bone_distance_below_step_mm and the fit's VTU, bone_pairing 21)",
                report.below_step_capped
            ),
        ),
    ];
    let mut warnings: Vec<String> = counted
        .into_iter()
        .filter(|(count, _)| *count > 0)
        .map(|(_, warning)| warning)
        .collect();
    for held in &report.held_not_bone {
        let fascia = if held.on_fascia > 0 {
            format!(
            "{} lie on the deep fascia the CT shows (its first rise from fat through {} HU along their column), the other {}",
            held.on_fascia,
            params.fascia.threshold_hu,
            held.columns - held.on_fascia
        )
        } else {
            "they lie".to_string()
        };
        warnings.push(format!(
        "{} nodes of {} ({}) were not paired with the bone: {fascia} at the depth their paired neighbours predict along their column (see bone_distance_held_not_bone_mm)",
        held.columns, held.set, held.description
    ));
    }
    warnings
}
