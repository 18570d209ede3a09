//! Bone pairing along the columns: each column of the layered model (skin node down to its
//! bone-attached node) is a ray from the fitted skin inward, in the column's own direction; its
//! bone node goes to the first crossing of the patient's bone surface along that ray.
//!
//! Why along the column and not to the closest bone point: a CT's bone surface at +300 HU also
//! holds the inner table of the skull, the sinus walls and the orbits' floors, and closest
//! points (or a surface registration with a reach of 15 mm) land on whichever wall is nearest,
//! often the wrong one, folding the column. The first crossing inward from the skin is the outer
//! surface of the bone under that piece of skin, and moving the bone node along its own column
//! keeps the column straight, so its elements stay valid. Units: mm.
//!
//! A column whose ray misses the bone's iso-surface but meets a bony wall too thin for it in
//! front of a cavity (+150 to +300 HU at partial volume: the maxilla's front over the maxillary
//! sinus, the piriform aperture's rim; [`beneath::thin_wall`]) within the model's depth + reach
//! is put on that wall's front and counted as on the bone ([`Pairing::OnThinWall`]).
//!
//! Columns whose ray misses the bone within the model's depth + reach (over a defect of the
//! skull, the orbits' openings and rims, the nasal aperture and the nose's cartilage, the
//! lateral cheeks where the bone lies deeper than the reach) are paired from their neighbours:
//! the paired columns' depth ratios (patient
//! over model), spread by a Gaussian over the skin, predict each one's depth; the bone is taken
//! near that depth only (along the column, else the closest bone point, not behind a wall, not
//! slanted much and at most 1.5 mm off the column), so that a column over an opening is not
//! pulled onto the rim or the far wall of the orbit; where there is no bone near it, the bone node goes to the predicted depth
//! along its column (a smooth continuation of the bone around the opening) and is reported as
//! over an opening. Of those, the ones where the CT shows no bone at all (over a defect of the
//! skull, over an air cavity with no bone in front of it, over soft tissue in a patch too small
//! for a defect: a muscle the model's attachment missed) are told apart (`beneath.rs`): the
//! report does not count them as covered by the bone. And a column over an opening whose ray,
//! past its predicted depth, meets the bone through soft tissue only (the rim of a defect, a
//! sunken bone flap: the skull steps down under thick scar) is put on that bone, or on the
//! front of bone too thin for the iso-surface there, or as near it as keeps the columns from
//! crossing ([`Pairing::BelowStep`], `beneath::step_down`).
//!
//! Columns ending on a node held like bone but not on bone (the model's `orbit_held` and
//! `nasal_cartilage_held`: over the eye and the orbital fat, over the nasal cartilage) are not
//! paired with the bone at all: their bone node goes to the depth their paired neighbours predict
//! along the column, with the same convergence limit as the columns over an opening, and the
//! report counts them by set ([`BonePairingReport::held_not_bone`]), apart from the
//! bone-attached columns. The columns of `fascia_held` (over the temporalis and the masseter)
//! are placed, when the CT itself is given, on the deep fascia: the first fat-to-muscle rise of
//! the CT along the column ([`super::fascia`]) within the model's depth + reach; only where
//! there is none do they take their neighbours' depth (from the bone and fascia pairs around).

use rayon::prelude::*;

use crate::mesh::face_model::{FASCIA_HELD, HELD_NOT_BONE_SETS};
use crate::mesh::ImageVolume;
use crate::mesh::Vec3;

use super::closest::SurfaceIndex;
use super::fascia::{first_rise, Interface};
use super::qa::sorted_quantile;
use super::vec::{add, norm, scale, sub};

mod beneath;
mod neighbours;
pub use beneath::{thin_bone_front_near, thin_wall, BeneathRule};
use neighbours::{pair_by_neighbours, settle_fascia};

/// Settings of the pairing.
#[derive(Clone, Debug)]
pub struct BonePairingParams {
    /// How far beyond the model's own tissue depth a column looks for bone (mm).
    pub reach_beyond_model_mm: f64,
    /// The thinnest soft tissue left between skin and bone (mm): the skin and dermis layers
    /// (1.3 mm in the generic model) must fit. Bone found shallower is placed at this depth.
    pub min_tissue_mm: f64,
    /// Width of the Gaussian (over the start frame's skin, mm) that spreads the paired columns'
    /// depth ratios (patient over model) to the columns whose ray missed the bone: about three
    /// of the generic model's 3 mm elements, so that a column's prior comes from its ring of
    /// neighbours and not from the other side of the face.
    pub neighbour_sigma_mm: f64,
    /// How far from the depth its neighbours predict a column that missed may find its bone
    /// (mm), along the column or as the closest bone point. Bounded so that a column over an
    /// opening (an orbit, the nasal aperture, a skull defect) is not pulled onto the rim or a
    /// wall behind the opening (the back of the orbit, the septum).
    pub neighbour_reach_mm: f64,
    /// The largest angle between a column and its skin-to-bone segment for a closest-point
    /// pairing (degrees): a steeper slant shears the column's elements (the earlier nearest-
    /// point fallback inverted 80 elements).
    pub max_slant_degrees: f64,
    /// The farthest a closest-point pairing may move a bone node sideways off its column (mm):
    /// half of the generic model's 3 mm elements. A column over an opening, a few mm inside its
    /// rim, would otherwise be pulled onto the rim, squashing the elements between it and the
    /// rim's own column; it is continued instead (and is then within this distance of the rim).
    pub max_lateral_mm: f64,
    /// Rounds of the neighbour pairing: each round's pairs inform the next round's priors, so
    /// that the prior spreads into wide regions of misses (the lateral cheeks).
    pub neighbour_rounds: usize,
    /// A column continued over an opening goes no deeper than keeps each edge of its bottom
    /// face to its nearest columns at least this fraction of that edge's length at the skin
    /// (projected on it): where the skin is strongly convex (the nose's tip and columella, over
    /// the nasal aperture) the columns converge, and continuing them at their neighbours' depth
    /// ratio (well above 1 under the nose's tip) crosses them and inverts the elements. Never
    /// shallower than the model's own depth for that reason.
    pub min_bottom_edge_fraction: f64,
    /// What marks the deep fascia on the CT for the `fascia_held` columns.
    pub fascia: Interface,
    /// What marks, on the CT, the columns over an opening where it shows no bone: over a defect
    /// of the skull, over an air cavity with no bone in front of it.
    pub beneath: BeneathRule,
}

impl Default for BonePairingParams {
    fn default() -> Self {
        BonePairingParams {
            reach_beyond_model_mm: 12.0,
            min_tissue_mm: 1.5,
            neighbour_sigma_mm: 9.0,
            neighbour_reach_mm: 5.0,
            max_slant_degrees: 35.0,
            max_lateral_mm: 1.5,
            neighbour_rounds: 3,
            min_bottom_edge_fraction: 0.25,
            fascia: Interface::default(),
            beneath: BeneathRule::default(),
        }
    }
}

/// One column's bone: where its bone node goes.
#[derive(Clone, Copy, Debug)]
pub struct BoneTarget {
    /// The column's deepest (bone-attached) node.
    pub node: u32,
    pub position: Vec3,
}

/// What a column's deepest node is, for the pairing (per node).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum ColumnBottom {
    /// Not paired (outside the scanned region, or not a held node).
    #[default]
    Ignored,
    /// A bone-attached node inside the scanned region: paired with the bone.
    Bone,
    /// A node of the held-but-not-bone set `HELD_NOT_BONE_SETS[k]` (k below its length) inside
    /// the scanned region: placed at its neighbours' depth, never paired with the bone.
    Held(u8),
}

/// The columns of one held-but-not-bone node set, for the report.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct HeldPairing {
    /// The node set (`orbit_held`, `nasal_cartilage_held`).
    pub set: String,
    /// What it is, e.g. "held over the orbit: not bone".
    pub description: String,
    /// Its columns inside the scanned region.
    pub columns: usize,
    /// Placed on the deep fascia: the CT's first fat-to-muscle rise along the column
    /// (`fascia_held` only, when the CT is given).
    pub on_fascia: usize,
    /// Placed at the depth their paired neighbours predict, along the column.
    pub at_neighbour_depth: usize,
    /// Of those, continued shallower than predicted so that the columns do not cross.
    pub capped: usize,
    /// The ray left the scanned region within the model's depth + reach: not placed (carried
    /// by the column extension).
    pub ray_left_scan: usize,
}

/// What the pairing found, for the report.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct BonePairingReport {
    /// Columns ending on a bone-attached node inside the scanned region (the held-but-not-bone
    /// columns are counted apart, in `held_not_bone`).
    pub columns: usize,
    /// Columns whose bone node was put on the bone (the five kinds below).
    pub paired: usize,
    /// First crossing of the bone along the column within the model's depth + reach.
    pub paired_along_column: usize,
    /// No crossing within the model's depth + reach, but a bony wall in front of a cavity too
    /// thin for the bone's iso-surface (+150 to +300 HU at partial volume): on its front.
    pub on_thin_wall: usize,
    /// Their ray missed the bone within the model's reach, but crossed it farther, near the
    /// depth the paired neighbours predict (tissue thicker than the model's).
    pub paired_along_column_at_neighbour_depth: usize,
    /// Closest bone point to the neighbours' predicted depth, within `neighbour_reach_mm`, not
    /// behind a wall, slanted at most `max_slant_degrees` and at most `max_lateral_mm` off the
    /// column (the ray slipped past an edge or through a thin wall below the threshold).
    pub paired_closest_point: usize,
    /// No bone near the neighbours' predicted depth, but the bone along the column deeper,
    /// within the beneath rule's window, past soft tissue only (no air, no more fat than the
    /// scalp's): the skull steps down there, at the rim of a defect or under a sunken bone
    /// flap. On it, or on the front of bone too thin for the iso-surface (at or above the
    /// rule's `thin_bone_hu`) where the ray meets no iso-surface.
    pub below_step: usize,
    /// Of those, the ones on the front of bone too thin for the iso-surface.
    pub below_step_on_thin_bone: usize,
    /// Columns below a step whose bone lies deeper than keeps the columns from crossing
    /// (`min_bottom_edge_fraction`): placed at that depth, short of the bone (not counted in
    /// `paired`, but covered: the CT shows bone under them).
    pub below_step_capped: usize,
    /// Columns whose ray left the scanned region before meeting bone: the CT does not show the
    /// bone under them (e.g. just above its last slice). Not covered.
    pub ray_left_scan: usize,
    /// Columns whose first crossing lay more than `neighbour_reach_mm` deeper than the median of
    /// their ring's (the ray slipped past a rim, the orbit's or the nasal bones' edge, to bone far
    /// behind it, beside columns on the rim itself): paired again from their neighbours, as the
    /// misses are (counted with them below).
    pub slipped_past_a_rim: usize,
    /// Columns whose ray met no bone (nor a thin wall) within the model's depth + reach
    /// (before the neighbour pairing).
    pub ray_missed_within_model_reach: usize,
    /// Columns with no bone near their neighbours' depth (over the orbits' openings, the nasal
    /// aperture and the nose's cartilage, thin bone): their bone node goes to the depth their
    /// neighbours predict, along the column (a smooth continuation of the surrounding bone), not
    /// onto the bone. Those where the CT shows no bone at all are counted apart (the next two).
    pub over_opening: usize,
    /// Columns over a defect of the skull (no bone, the brain's soft tissue beneath; see
    /// [`BeneathRule`]), placed like those over an opening: the CT shows no bone under them.
    /// Not covered: the patient has no bone there to be near.
    pub over_skull_defect: usize,
    /// Columns over an air cavity with no bone in front of it (the nasal aperture beyond the
    /// model's `nasal_cartilage_held`, a sinus wall too thin to show), placed like those over an
    /// opening. Not covered, as the CT shows no bone under them.
    pub over_air_cavity: usize,
    /// Columns over soft tissue with no bone beneath for the rule's window, like those over a
    /// defect, but in too small a patch to be one (a muscle the model's attachment missed),
    /// placed like those over an opening. Not covered, as the CT shows no bone under them.
    pub over_soft_tissue: usize,
    /// Of those, the ones continued shallower than their neighbours predict so that the columns
    /// do not cross (see `min_bottom_edge_fraction`).
    pub over_opening_capped: usize,
    /// Columns placed at a predicted depth (over an opening, where the CT shows no bone, held
    /// but not on bone, short of a step's bone) that met air before it and end on the air's
    /// wall instead (the nasal cavity behind the cartilage), so that no node lies in the
    /// patient's airway.
    pub stopped_at_air: usize,
    /// Columns whose bone lay shallower than `min_tissue_mm` (placed at that depth).
    pub clamped_to_min_tissue: usize,
    /// Patient tissue depth over the model's, over the paired columns: 5th, 50th, 95th percentile.
    pub depth_ratio_p05_p50_p95: [f64; 3],
    /// The columns of the nodes held like bone but not on bone (over the orbits, over the nasal
    /// cartilage), one entry per set that has columns: not paired with the bone.
    pub held_not_bone: Vec<HeldPairing>,
}

/// How one column was paired.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Pairing {
    /// First crossing along the column, at this depth over the model's.
    AlongColumn { ratio: f64, clamped: bool },
    /// No crossing of the bone's iso-surface along the column, but a bony wall too thin for it
    /// in front of a cavity, within the model's depth + reach (see [`beneath::thin_wall`]): on
    /// its front, at this depth over the model's.
    OnThinWall { ratio: f64 },
    /// First crossing along the column beyond the model's reach, near the neighbours' depth.
    AlongColumnAtNeighbourDepth { ratio: f64 },
    /// The closest bone point to the neighbours' depth.
    ClosestPoint { ratio: f64 },
    /// No bone near the neighbours' depth, but the bone along the column deeper, past soft
    /// tissue only: the skull steps down under this piece of skin (the rim of a defect, a
    /// sunken bone flap; see `beneath::step_down`). On it, at this depth over the model's;
    /// `thin`: on the front of bone too thin for the iso-surface; `capped`: short of it, as
    /// deep as keeps the columns from crossing, so not on the bone.
    BelowStep {
        ratio: f64,
        thin: bool,
        capped: bool,
    },
    /// No bone near the neighbours' depth: placed at that depth along the column (`capped`:
    /// shallower, where the columns converge).
    OverOpening { ratio: f64, capped: bool },
    /// Over a defect of the skull: no bone near the neighbours' depth and the brain's soft
    /// tissue beneath (see [`BeneathRule`]); placed as over an opening.
    OverSkullDefect { ratio: f64, capped: bool },
    /// Over an air cavity with no bone in front of it: no bone near the neighbours' depth and,
    /// from the skin, soft tissue and cartilage over air (see [`BeneathRule`]); placed as over
    /// an opening.
    OverAirCavity { ratio: f64, capped: bool },
    /// Over soft tissue with no bone beneath, as over a defect, but in too small a patch to be
    /// one (a muscle or gland the model's attachment missed: the masseter); placed as over an
    /// opening.
    OverSoftTissue { ratio: f64, capped: bool },
    /// Held like bone, not on bone (node set `HELD_NOT_BONE_SETS[set]`): placed at the
    /// neighbours' depth along the column (`capped` as for `OverOpening`).
    Held { set: u8, ratio: f64, capped: bool },
    /// Held like bone, on the deep fascia (node set `HELD_NOT_BONE_SETS[set]`, `fascia_held`):
    /// the CT's first fat-to-muscle rise along the column.
    OnFascia { set: u8, ratio: f64 },
    /// The ray left the scanned region first.
    LeftScan,
    /// Not paired yet (the ray missed within the model's reach); no column keeps this at the end.
    NoBone,
}

impl Pairing {
    /// Whether the bone node was put on the bone.
    pub fn on_bone(&self) -> bool {
        matches!(
            self,
            Pairing::AlongColumn { .. }
                | Pairing::OnThinWall { .. }
                | Pairing::AlongColumnAtNeighbourDepth { .. }
                | Pairing::ClosestPoint { .. }
                | Pairing::BelowStep { capped: false, .. }
        )
    }

    /// Whether the bone node was placed at the depth its neighbours predict (over an opening,
    /// where the CT shows no bone, held like bone but not on bone) or at the depth that keeps
    /// the columns from crossing (short of a step's bone): a guess, not a feature of the CT.
    pub fn at_predicted_depth(&self) -> bool {
        matches!(
            self,
            Pairing::BelowStep { capped: true, .. }
                | Pairing::OverOpening { .. }
                | Pairing::OverSkullDefect { .. }
                | Pairing::OverAirCavity { .. }
                | Pairing::OverSoftTissue { .. }
                | Pairing::Held { .. }
        )
    }

    /// Sets the depth ratio of a column placed at a predicted depth (over an opening, where the
    /// CT shows no bone, held, short of a step's bone); the others keep theirs.
    fn set_ratio(&mut self, depth_ratio: f64) {
        match self {
            Pairing::BelowStep {
                ratio,
                capped: true,
                ..
            }
            | Pairing::OverOpening { ratio, .. }
            | Pairing::OverSkullDefect { ratio, .. }
            | Pairing::OverAirCavity { ratio, .. }
            | Pairing::OverSoftTissue { ratio, .. }
            | Pairing::Held { ratio, .. } => *ratio = depth_ratio,
            _ => {}
        }
    }

    /// The patient's tissue depth over the model's, for the columns with a target.
    fn ratio(&self) -> Option<f64> {
        match *self {
            Pairing::AlongColumn { ratio, .. }
            | Pairing::OnThinWall { ratio }
            | Pairing::AlongColumnAtNeighbourDepth { ratio }
            | Pairing::ClosestPoint { ratio }
            | Pairing::BelowStep { ratio, .. }
            | Pairing::OverOpening { ratio, .. }
            | Pairing::OverSkullDefect { ratio, .. }
            | Pairing::OverAirCavity { ratio, .. }
            | Pairing::OverSoftTissue { ratio, .. }
            | Pairing::Held { ratio, .. }
            | Pairing::OnFascia { ratio, .. } => Some(ratio),
            Pairing::LeftScan | Pairing::NoBone => None,
        }
    }
}

/// One column as the pairing sees it: the fitted skin node (the ray's origin), the unit
/// direction and the model's depth (from the start frame), the skin node's start position
/// (for the neighbour weights).
#[derive(Clone, Copy, Debug)]
struct Column {
    bottom: u32,
    /// The held-but-not-bone set of the bottom node, if it is one.
    held: Option<u8>,
    origin: Vec3,
    direction: Vec3,
    depth: f64,
    anchor: Vec3,
}

/// What the patient's data show of the bone and the fascia.
#[derive(Clone, Copy)]
pub struct PatientBone<'a> {
    /// The bone surface (+300 HU).
    pub surface: &'a SurfaceIndex,
    /// The CT itself (HU), for the fascia of the `fascia_held` columns; without it they are
    /// placed at their neighbours' depth like the other held sets.
    pub ct: Option<&'a ImageVolume>,
    /// The scanned region (RAS mm), where a ray leaving it stops looking.
    pub region: Option<crate::mesh::ScannedRegion>,
}

/// The index of `fascia_held` in [`HELD_NOT_BONE_SETS`].
pub fn fascia_set() -> u8 {
    HELD_NOT_BONE_SETS
        .iter()
        .position(|(name, _)| *name == FASCIA_HELD)
        .expect("fascia_held is a held set") as u8
}

/// Pairs every column whose bottom node is [`ColumnBottom::Bone`] with the bone and places those
/// whose bottom is [`ColumnBottom::Held`] at their neighbours' depth; see the module
/// documentation. `start` holds the positions after the global start (the columns' directions),
/// `fitted` those after the skin registration (the rays' origins are the fitted skin nodes).
/// Returns the targets (every such column's but those whose ray left the scan), each column's
/// pairing (by bottom node) and the summary.
pub fn pair_columns_with_bone(
    columns: &[Vec<u32>],
    start: &[Vec3],
    fitted: &[Vec3],
    bottoms: &[ColumnBottom],
    patient: &PatientBone,
    params: &BonePairingParams,
) -> (Vec<BoneTarget>, Vec<(u32, Pairing)>, BonePairingReport) {
    let candidates: Vec<Column> = columns
        .iter()
        .filter(|c| c.len() > 1)
        .filter_map(|c| Some((c[0], *c.last()?)))
        .filter(|&(_, bottom)| bottoms[bottom as usize] != ColumnBottom::Ignored)
        .filter_map(|(top, bottom)| {
            let axis = sub(start[bottom as usize], start[top as usize]);
            let depth = norm(axis);
            let held = match bottoms[bottom as usize] {
                ColumnBottom::Held(k) => Some(k),
                _ => None,
            };
            (depth > 0.0).then(|| Column {
                bottom,
                held,
                origin: fitted[top as usize],
                direction: scale(axis, 1.0 / depth),
                depth,
                anchor: start[top as usize],
            })
        })
        .collect();
    let mut found: Vec<(Option<Vec3>, Pairing)> = candidates
        .par_iter()
        .map(|c| pair_one(c, patient, params))
        .collect();
    let slipped = neighbours::unpair_slips(&candidates, &mut found, params);
    let missed = candidates
        .iter()
        .zip(&found)
        .filter(|(c, f)| c.held.is_none() && f.1 == Pairing::NoBone)
        .count();
    if let Some(ct) = patient.ct {
        settle_fascia(&candidates, &mut found, ct, params);
    }
    pair_by_neighbours(&candidates, &mut found, patient.surface, params);
    let mut stopped_at_air = 0;
    if let Some(ct) = patient.ct {
        beneath::mark_no_bone_shown(&candidates, &mut found, ct, &params.beneath);
        beneath::step_down(&candidates, &mut found, ct, patient.surface, params);
        stopped_at_air = beneath::stop_at_air(
            &candidates,
            &mut found,
            ct,
            &params.beneath,
            params.min_tissue_mm,
        );
    }
    let mut report = BonePairingReport {
        columns: candidates.iter().filter(|c| c.held.is_none()).count(),
        ray_missed_within_model_reach: missed,
        stopped_at_air,
        slipped_past_a_rim: slipped,
        ..BonePairingReport::default()
    };
    let mut held: Vec<HeldPairing> = HELD_NOT_BONE_SETS
        .iter()
        .map(|(set, description)| HeldPairing {
            set: set.to_string(),
            description: description.to_string(),
            ..HeldPairing::default()
        })
        .collect();
    let mut ratios = Vec::new();
    let mut targets = Vec::new();
    let mut pairings = Vec::with_capacity(found.len());
    for (column, (target, pairing)) in candidates.iter().zip(found) {
        if let Some(k) = column.held {
            let entry = &mut held[k as usize];
            entry.columns += 1;
            match pairing {
                Pairing::Held { capped, .. } => {
                    entry.at_neighbour_depth += 1;
                    entry.capped += usize::from(capped);
                }
                Pairing::OnFascia { .. } => entry.on_fascia += 1,
                _ => entry.ray_left_scan += 1,
            }
            if let Some(position) = target {
                targets.push(BoneTarget {
                    node: column.bottom,
                    position,
                });
            }
            pairings.push((column.bottom, pairing));
            continue;
        }
        match pairing {
            Pairing::AlongColumn { clamped, .. } => {
                report.clamped_to_min_tissue += usize::from(clamped);
                report.paired_along_column += 1;
            }
            Pairing::OnThinWall { .. } => report.on_thin_wall += 1,
            Pairing::AlongColumnAtNeighbourDepth { .. } => {
                report.paired_along_column_at_neighbour_depth += 1
            }
            Pairing::ClosestPoint { .. } => report.paired_closest_point += 1,
            Pairing::BelowStep {
                capped: false,
                thin,
                ..
            } => {
                report.below_step += 1;
                report.below_step_on_thin_bone += usize::from(thin);
            }
            Pairing::BelowStep { capped: true, .. } => report.below_step_capped += 1,
            Pairing::OverOpening { capped, .. } => {
                report.over_opening += 1;
                report.over_opening_capped += usize::from(capped);
            }
            Pairing::OverSkullDefect { .. } => report.over_skull_defect += 1,
            Pairing::OverAirCavity { .. } => report.over_air_cavity += 1,
            Pairing::OverSoftTissue { .. } => report.over_soft_tissue += 1,
            Pairing::NoBone | Pairing::Held { .. } | Pairing::OnFascia { .. } => {
                report.over_opening += 1
            }
            Pairing::LeftScan => report.ray_left_scan += 1,
        }
        if pairing.on_bone() {
            report.paired += 1;
            ratios.extend(pairing.ratio());
        }
        if let Some(position) = target {
            targets.push(BoneTarget {
                node: column.bottom,
                position,
            });
        }
        pairings.push((column.bottom, pairing));
    }
    ratios.sort_by(f64::total_cmp);
    if !ratios.is_empty() {
        report.depth_ratio_p05_p50_p95 = [0.05, 0.5, 0.95].map(|q| sorted_quantile(&ratios, q));
    }
    report.held_not_bone = held.into_iter().filter(|h| h.columns > 0).collect();
    (targets, pairings, report)
}

/// One column: the first crossing along it from the fitted skin node, within the model's depth
/// plus the reach; else whether the ray left the scan first; else `NoBone` (paired later from
/// its neighbours). A `fascia_held` column, when the CT is given, goes to the fascia instead
/// ([`super::fascia::first_rise`] from the thinnest tissue down to the same reach). Not the
/// nearest bone point to the model's depth, unconstrained: that pairs more columns but slants
/// them so much that elements invert beyond what the repair can mend.
fn pair_one(
    c: &Column,
    patient: &PatientBone,
    params: &BonePairingParams,
) -> (Option<Vec3>, Pairing) {
    let reach = c.depth + params.reach_beyond_model_mm;
    let at = |t: f64| Some(add(c.origin, scale(c.direction, t)));
    let hit = match (c.held, patient.ct) {
        (Some(set), Some(ct)) if set == fascia_set() => {
            let window = (params.min_tissue_mm, reach);
            if let Some(t) = first_rise(ct, c.origin, c.direction, window, &params.fascia) {
                let ratio = t / c.depth;
                return (at(t), Pairing::OnFascia { set, ratio });
            }
            None
        }
        // Held like bone but not on bone: never paired with the bone.
        (Some(_), _) => None,
        (None, _) => patient.surface.first_hit(c.origin, c.direction, 0.0, reach),
    };
    // Bone behind air (the nasal cavity's far wall, the septum, behind a sinus) is not the bone
    // under this piece of skin: the column is over the cavity.
    let behind_air = |t: f64| {
        patient.ct.is_some_and(|ct| {
            c.held.is_none()
                && beneath::air_before(ct, c.origin, c.direction, t, &params.beneath).is_some()
        })
    };
    if let Some((t, _)) = hit.filter(|&(t, _)| !behind_air(t)) {
        let clamped = t < params.min_tissue_mm;
        let t = t.max(params.min_tissue_mm);
        let ratio = t / c.depth;
        return (at(t), Pairing::AlongColumn { ratio, clamped });
    }
    if let Some(exit) = patient.region.map(|r| r.ray_exit(c.origin, c.direction)) {
        if exit < reach {
            return (None, Pairing::LeftScan);
        }
    }
    let wall = match patient.ct {
        Some(ct) if c.held.is_none() => {
            beneath::thin_wall(ct, c.origin, c.direction, reach, &params.beneath)
        }
        _ => None,
    };
    if let Some(t) = wall {
        let t = t.max(params.min_tissue_mm);
        return (at(t), Pairing::OnThinWall { ratio: t / c.depth });
    }
    (None, Pairing::NoBone)
}

#[cfg(test)]
mod tests;
