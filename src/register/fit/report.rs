//! The fit's measurements after the repair, for its report: the bone-attached nodes by how the
//! pairing placed them and their distances to the bone, the nodes on the deep fascia read back
//! from the CT, and the patient's skin to the model's. Units: mm.

use std::collections::HashMap;

use crate::mesh::face_model::{FASCIA_HELD, HELD_NOT_BONE_SETS};
use crate::mesh::{ImageVolume, Vec3, VolumeMesh};

use super::super::bone::{thin_bone_front_near, thin_wall, BonePairingParams, Pairing};
use super::super::closest::SurfaceIndex;
use super::super::qa::{
    distances, summarize, within_percent, DistanceStats, FasciaCheck, HeldDistance,
};
use super::super::surface::skin_columns;
use super::super::vec::{norm, scale, sub};
use super::{FitModel, Patient};

/// The bone figures of the report: distances (mm) to the bone surface of each group of
/// [`BoneNodes`] and the shares within 2 mm (%); all `None` (and `held` empty) without a bone
/// surface.
#[derive(Default)]
pub(super) struct BoneFigures {
    pub covered: Option<DistanceStats>,
    pub on_bone: Option<DistanceStats>,
    pub along_column: Option<DistanceStats>,
    pub near_predicted_depth: Option<DistanceStats>,
    /// To the thin wall read back from the CT, or the bone surface if nearer; `None` also
    /// when there are none.
    pub on_thin_wall: Option<DistanceStats>,
    /// `None` also when there are none.
    pub below_step: Option<DistanceStats>,
    pub over_opening: Option<DistanceStats>,
    /// `None` also when there are none.
    pub over_skull_defect: Option<DistanceStats>,
    /// `None` also when there are none.
    pub over_air_cavity: Option<DistanceStats>,
    /// `None` also when there are none.
    pub over_soft_tissue: Option<DistanceStats>,
    pub held: Vec<HeldDistance>,
    pub covered_within_2mm: Option<f64>,
    pub on_bone_within_2mm: Option<f64>,
    /// Over the covered nodes and those where the CT shows no bone.
    pub all_within_2mm: Option<f64>,
    /// Each node's distance to the bone (mm, as above), by node: NaN for the nodes not at the
    /// bottom of a bone-attached or held column, those whose ray left the scan, and every node
    /// without a bone surface. For the QA VTU, where ParaView shows which nodes are off the bone.
    pub node_distance: Vec<f64>,
}

/// Measures the bone-attached nodes of `mesh` after the repair against the bone surface, by
/// group (dropped matches too); a node on thin bone against that bone (`thin_bone`, from
/// [`thin_bone_distances`]) where it is nearer; `fascia` goes with the `fascia_held` set's
/// entry.
pub(super) fn bone_figures(
    mesh: &VolumeMesh,
    bone_fit: Option<&(SurfaceIndex, BoneNodes)>,
    thin_bone: &HashMap<u32, f64>,
    fascia: Option<FasciaCheck>,
) -> BoneFigures {
    let mut node_distance = vec![f64::NAN; mesh.node_count()];
    let Some((index, nodes)) = bone_fit else {
        return BoneFigures {
            node_distance,
            ..BoneFigures::default()
        };
    };
    let all = [
        nodes.covered.as_slice(),
        &nodes.over_skull_defect,
        &nodes.over_air_cavity,
        &nodes.over_soft_tissue,
    ]
    .concat();
    // Every group below is a part of `all` or of a held set: measured once, per node.
    for set in std::iter::once(&all).chain(&nodes.held) {
        let points: Vec<Vec3> = set.iter().map(|&v| mesh.positions[v as usize]).collect();
        for (&v, d) in set.iter().zip(distances(&points, index)) {
            node_distance[v as usize] = match thin_bone.get(&v) {
                Some(&wall) => d.min(wall),
                None => d,
            };
        }
    }
    let to_bone =
        |set: &[u32]| -> Vec<f64> { set.iter().map(|&v| node_distance[v as usize]).collect() };
    let stats = |set: &[u32]| Some(summarize(&to_bone(set)));
    let within = |set: &[u32]| Some(within_percent(&to_bone(set), 2.0));
    let some = |set: &[u32]| (!set.is_empty()).then(|| summarize(&to_bone(set)));
    let held = HELD_NOT_BONE_SETS
        .iter()
        .zip(&nodes.held)
        .filter(|(_, set)| !set.is_empty())
        .map(|((set, description), nodes)| HeldDistance {
            set: set.to_string(),
            description: description.to_string(),
            distance_mm: summarize(&to_bone(nodes)),
            fascia: fascia.clone().filter(|_| *set == FASCIA_HELD),
        })
        .collect();
    BoneFigures {
        covered: stats(&nodes.covered),
        on_bone: stats(&nodes.on_bone),
        along_column: stats(&nodes.along_column),
        near_predicted_depth: stats(&nodes.near_predicted_depth),
        on_thin_wall: some(&nodes.on_thin_wall),
        below_step: some(&nodes.below_step),
        over_opening: stats(&nodes.over_opening),
        over_skull_defect: some(&nodes.over_skull_defect),
        over_air_cavity: some(&nodes.over_air_cavity),
        over_soft_tissue: some(&nodes.over_soft_tissue),
        held,
        covered_within_2mm: within(&nodes.covered),
        on_bone_within_2mm: within(&nodes.on_bone),
        all_within_2mm: within(&all),
        node_distance,
    }
}

/// A column of one pairing kind as the repaired mesh has it: its deep node and that node's
/// position, its skin node's, the unit direction from the skin to the deep node and the length
/// (mm).
struct FinalColumn {
    bottom: u32,
    deep: Vec3,
    skin: Vec3,
    direction: Vec3,
    length: f64,
}

/// The columns (skin node first) whose deep node's pairing is of the `kind`, read back from the
/// repaired `mesh`; a column of zero length is left out.
fn final_columns(
    mesh: &VolumeMesh,
    columns: &[Vec<u32>],
    pairings: &[(u32, Pairing)],
    kind: impl Fn(&Pairing) -> bool,
) -> Vec<FinalColumn> {
    let top: HashMap<u32, u32> = columns
        .iter()
        .filter_map(|c| Some((*c.last()?, *c.first()?)))
        .collect();
    pairings
        .iter()
        .filter(|(_, p)| kind(p))
        .filter_map(|&(bottom, _)| {
            let skin = mesh.positions[*top.get(&bottom)? as usize];
            let deep = mesh.positions[bottom as usize];
            let axis = sub(deep, skin);
            let length = norm(axis);
            (length > 0.0).then(|| FinalColumn {
                bottom,
                deep,
                skin,
                direction: scale(axis, 1.0 / length),
                length,
            })
        })
        .collect()
}

/// The distance (mm) of each node put on thin bone after the repair to that bone, read back
/// from the CT along its final column (skin node to deep node): the bone has no surface at
/// +300 HU to measure against. A node on a thin wall ([`Pairing::OnThinWall`]) to the wall
/// found up to `reach_beyond_model_mm` beyond it; a node below a step on thin bone
/// ([`Pairing::BelowStep`], `thin`; also those stopped short of it, `capped`) to the rise
/// through `thin_bone_hu` nearest it along the column within `reach_beyond_model_mm` either
/// side. A node with no such bone found there is left out (measured against the bone surface).
pub(super) fn thin_bone_distances(
    ct: &ImageVolume,
    mesh: &VolumeMesh,
    columns: &[Vec<u32>],
    pairings: &[(u32, Pairing)],
    params: &BonePairingParams,
) -> HashMap<u32, f64> {
    let (rule, span) = (&params.beneath, params.reach_beyond_model_mm);
    let on_wall = |p: &Pairing| matches!(p, Pairing::OnThinWall { .. });
    let walls = final_columns(mesh, columns, pairings, on_wall)
        .into_iter()
        .filter_map(|c| {
            let wall = thin_wall(ct, c.skin, c.direction, c.length + span, rule)?;
            Some((c.bottom, (wall - c.length).abs()))
        });
    let on_step = |p: &Pairing| matches!(p, Pairing::BelowStep { thin: true, .. });
    let steps = final_columns(mesh, columns, pairings, on_step)
        .into_iter()
        .filter_map(|c| {
            let front = thin_bone_front_near(ct, c.skin, c.direction, c.length, span, rule)?;
            Some((c.bottom, (front - c.length).abs()))
        });
    walls.chain(steps).collect()
}

/// The nodes placed on the deep fascia, read back from the CT along their final column (skin
/// node to deep node) after the repair; `None` when no node was.
pub(super) fn fascia_check(
    ct: &ImageVolume,
    mesh: &VolumeMesh,
    columns: &[Vec<u32>],
    pairings: &[(u32, Pairing)],
    params: &BonePairingParams,
) -> Option<FasciaCheck> {
    let on_fascia = |p: &Pairing| matches!(p, Pairing::OnFascia { .. });
    let contrasts: Vec<[f64; 2]> = final_columns(mesh, columns, pairings, on_fascia)
        .into_iter()
        .filter_map(|c| super::super::fascia::contrast(ct, c.deep, c.direction))
        .collect();
    (!contrasts.is_empty()).then(|| FasciaCheck::of(&contrasts, params.fascia.threshold_hu))
}

/// The covered bone-attached nodes by how they were placed, for the bone distances.
pub(super) struct BoneNodes {
    /// Every bone-attached column's bone node whose ray did not leave the scan first and where
    /// the CT shows bone: on the bone, short of it below a step, or over an opening; not over a
    /// defect of the skull, an air cavity with no bone in front of it or soft tissue.
    covered: Vec<u32>,
    /// Over a defect of the skull: the CT shows no bone under it (not in `covered`).
    over_skull_defect: Vec<u32>,
    /// Over an air cavity with no bone in front of it (not in `covered`).
    over_air_cavity: Vec<u32>,
    /// Over soft tissue, too small a patch for a defect (not in `covered`).
    over_soft_tissue: Vec<u32>,
    /// Put on the bone (the next four together, the steps short of the bone left out).
    on_bone: Vec<u32>,
    /// First crossing along the column within the model's depth + reach.
    along_column: Vec<u32>,
    /// Bone near the neighbours' predicted depth (along the column or the closest point).
    near_predicted_depth: Vec<u32>,
    /// On a wall too thin for the bone surface, in front of a cavity.
    on_thin_wall: Vec<u32>,
    /// On the bone along the column below a step of the skull, deeper than predicted, or short
    /// of it where the columns would cross.
    below_step: Vec<u32>,
    /// Over an opening: at the depth the neighbours predict.
    over_opening: Vec<u32>,
    /// The nodes held like bone but not on bone, placed at the neighbours' depth, per
    /// [`HELD_NOT_BONE_SETS`] entry (not in `covered`).
    held: Vec<Vec<u32>>,
}

impl BoneNodes {
    /// Only the covered bone-attached nodes, for a fit without a bone pairing.
    pub(super) fn covered_only(covered: Vec<u32>) -> Self {
        BoneNodes {
            covered,
            on_bone: Vec::new(),
            along_column: Vec::new(),
            near_predicted_depth: Vec::new(),
            on_thin_wall: Vec::new(),
            below_step: Vec::new(),
            over_opening: Vec::new(),
            over_skull_defect: Vec::new(),
            over_air_cavity: Vec::new(),
            over_soft_tissue: Vec::new(),
            held: vec![Vec::new(); HELD_NOT_BONE_SETS.len()],
        }
    }

    pub(super) fn of(pairings: &[(u32, Pairing)]) -> Self {
        let select = |keep: &dyn Fn(&Pairing) -> bool| -> Vec<u32> {
            pairings
                .iter()
                .filter(|(_, p)| keep(p))
                .map(|(v, _)| *v)
                .collect()
        };
        BoneNodes {
            covered: select(&|p| {
                !matches!(
                    p,
                    Pairing::LeftScan
                        | Pairing::Held { .. }
                        | Pairing::OnFascia { .. }
                        | Pairing::OverSkullDefect { .. }
                        | Pairing::OverAirCavity { .. }
                        | Pairing::OverSoftTissue { .. }
                )
            }),
            over_skull_defect: select(&|p| matches!(p, Pairing::OverSkullDefect { .. })),
            over_air_cavity: select(&|p| matches!(p, Pairing::OverAirCavity { .. })),
            over_soft_tissue: select(&|p| matches!(p, Pairing::OverSoftTissue { .. })),
            on_bone: select(&|p| p.on_bone()),
            along_column: select(&|p| matches!(p, Pairing::AlongColumn { .. })),
            near_predicted_depth: select(&|p| {
                matches!(
                    p,
                    Pairing::AlongColumnAtNeighbourDepth { .. } | Pairing::ClosestPoint { .. }
                )
            }),
            on_thin_wall: select(&|p| matches!(p, Pairing::OnThinWall { .. })),
            below_step: select(&|p| matches!(p, Pairing::BelowStep { .. })),
            over_opening: select(&|p| matches!(p, Pairing::OverOpening { .. })),
            held: (0..HELD_NOT_BONE_SETS.len())
                .map(|k| {
                    select(&|p| match p {
                        Pairing::Held { set, .. } | Pairing::OnFascia { set, .. } => {
                            *set as usize == k
                        }
                        _ => false,
                    })
                })
                .collect(),
        }
    }
}

/// The patient's skin to the fitted model's skin (the reverse direction of `skin_distance_mm`)
/// over the face: the patient's skin vertices inside the scanned region whose closest point on
/// the model's skin is on an inner triangle (one with no node on the model's border: the face
/// outline, the eye and nostril openings and the mouth slit; the patient's scalp, ears, closed
/// eyelids and nostrils' vestibules are nearest the border and are not the model's), and which
/// are on the outer skin (a ray outward along the model's normal there does not meet the
/// patient's skin again: else the vertex lies in a cavity, the airway, that the model does not
/// have).
pub(super) fn patient_skin_to_model(
    mesh: &VolumeMesh,
    model: &FitModel,
    patient: &Patient,
    patient_skin: &SurfaceIndex,
    skin_triangles: &[[u32; 3]],
) -> super::super::qa::ReverseSkinDistance {
    let outward = outward_at_skin(mesh, model.skin_nodes);
    super::super::qa::patient_skin_to_model(
        &mesh.positions,
        skin_triangles,
        &outward,
        patient_skin,
        patient.scanned_region,
    )
}

/// Each skin node's outward direction: from its column's deepest node to it (zero for the
/// nodes of no column).
fn outward_at_skin(mesh: &VolumeMesh, skin: &[u32]) -> Vec<Vec3> {
    let mut outward = vec![[0.0; 3]; mesh.node_count()];
    for column in skin_columns(mesh, skin) {
        if let (Some(&top), Some(&bottom)) = (column.first(), column.last()) {
            outward[top as usize] = sub(
                mesh.positions[top as usize],
                mesh.positions[bottom as usize],
            );
        }
    }
    outward
}
