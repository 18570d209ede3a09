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
//! Columns whose ray misses the bone within the model's depth + reach (on the sample CT 751 of
//! 2,670: a defect of the right frontal bone, the orbits' openings and rims, the nasal aperture
//! and the nose's cartilage, the lateral cheeks where the bone lies deeper than the model's
//! depth + 12 mm) are paired from their neighbours: the paired columns' depth ratios (patient
//! over model), spread by a Gaussian over the skin, predict each one's depth; the bone is taken
//! near that depth only (along the column, else the closest bone point, not behind a wall, not
//! slanted much and at most 1.5 mm off the column), so that a column over an opening is not
//! pulled onto the rim or the far wall of the orbit; where there is no bone near it, the bone node goes to the predicted depth
//! along its column (a smooth continuation of the bone around the opening) and is reported as
//! over an opening.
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
use super::fascia::{all_rises, first_rise, Interface};
use super::vec::{add, dot, norm, scale, sub};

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
    /// ratio (1.8 there on the sample CT) crossed them and inverted the elements. Never
    /// shallower than the model's own depth for that reason.
    pub min_bottom_edge_fraction: f64,
    /// What marks the deep fascia on the CT for the `fascia_held` columns.
    pub fascia: Interface,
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
    /// Columns whose bone node was put on the bone (the three kinds below).
    pub paired: usize,
    /// First crossing of the bone along the column within the model's depth + reach.
    pub paired_along_column: usize,
    /// Their ray missed the bone within the model's reach, but crossed it farther, near the
    /// depth the paired neighbours predict (tissue thicker than the model's).
    pub paired_along_column_at_neighbour_depth: usize,
    /// Closest bone point to the neighbours' predicted depth, within `neighbour_reach_mm`, not
    /// behind a wall, slanted at most `max_slant_degrees` and at most `max_lateral_mm` off the
    /// column (the ray slipped past an edge or through a thin wall below the threshold).
    pub paired_closest_point: usize,
    /// Columns whose ray left the scanned region before meeting bone: the CT does not show the
    /// bone under them (e.g. just above its last slice). Not covered.
    pub ray_left_scan: usize,
    /// Columns whose ray met no bone within the model's depth + reach (before the neighbour
    /// pairing).
    pub ray_missed_within_model_reach: usize,
    /// Columns with no bone near their neighbours' depth (over the orbits' openings, the nasal
    /// aperture and the nose's cartilage, a defect of the skull): their bone node goes to the
    /// depth their neighbours predict, along the column (a smooth continuation of the
    /// surrounding bone), not onto the bone.
    pub over_opening: usize,
    /// Of those, the ones continued shallower than their neighbours predict so that the columns
    /// do not cross (see `min_bottom_edge_fraction`).
    pub over_opening_capped: usize,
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
    /// First crossing along the column beyond the model's reach, near the neighbours' depth.
    AlongColumnAtNeighbourDepth { ratio: f64 },
    /// The closest bone point to the neighbours' depth.
    ClosestPoint { ratio: f64 },
    /// No bone near the neighbours' depth: placed at that depth along the column (`capped`:
    /// shallower, where the columns converge).
    OverOpening { ratio: f64, capped: bool },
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
                | Pairing::AlongColumnAtNeighbourDepth { .. }
                | Pairing::ClosestPoint { .. }
        )
    }

    /// The patient's tissue depth over the model's, for the columns with a target.
    fn ratio(&self) -> Option<f64> {
        match *self {
            Pairing::AlongColumn { ratio, .. }
            | Pairing::AlongColumnAtNeighbourDepth { ratio }
            | Pairing::ClosestPoint { ratio }
            | Pairing::OverOpening { ratio, .. }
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
    pub region: Option<(Vec3, Vec3)>,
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
    let missed = candidates
        .iter()
        .zip(&found)
        .filter(|(c, f)| c.held.is_none() && f.1 == Pairing::NoBone)
        .count();
    if let Some(ct) = patient.ct {
        settle_fascia(&candidates, &mut found, ct, params);
    }
    pair_by_neighbours(&candidates, &mut found, patient.surface, params);
    let mut report = BonePairingReport {
        columns: candidates.iter().filter(|c| c.held.is_none()).count(),
        ray_missed_within_model_reach: missed,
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
            Pairing::AlongColumnAtNeighbourDepth { .. } => {
                report.paired_along_column_at_neighbour_depth += 1
            }
            Pairing::ClosestPoint { .. } => report.paired_closest_point += 1,
            Pairing::OverOpening { capped, .. } => {
                report.over_opening += 1;
                report.over_opening_capped += usize::from(capped);
            }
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
        let at = |q: f64| ratios[((q * (ratios.len() - 1) as f64).round()) as usize];
        report.depth_ratio_p05_p50_p95 = [at(0.05), at(0.5), at(0.95)];
    }
    report.held_not_bone = held.into_iter().filter(|h| h.columns > 0).collect();
    (targets, pairings, report)
}

/// One column: the first crossing along it from the fitted skin node, within the model's depth
/// plus the reach; else whether the ray left the scan first; else `NoBone` (paired later from
/// its neighbours). A `fascia_held` column, when the CT is given, goes to the fascia instead
/// ([`super::fascia::first_rise`] from the thinnest tissue down to the same reach). Not the
/// nearest bone point to the model's depth, unconstrained: tried on the sample CT (within 4 mm
/// of the model's bone node), it paired 220 more columns but slanted them so much that 80
/// elements inverted and 2 could not be repaired.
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
    if let Some((t, _)) = hit {
        let clamped = t < params.min_tissue_mm;
        let t = t.max(params.min_tissue_mm);
        let ratio = t / c.depth;
        return (at(t), Pairing::AlongColumn { ratio, clamped });
    }
    if let Some(exit) = patient.region.map(|r| ray_exit(c.origin, c.direction, r)) {
        if exit < reach {
            return (None, Pairing::LeftScan);
        }
    }
    (None, Pairing::NoBone)
}

/// A second look at the columns placed on the fascia: each takes, of the CT's rises along it
/// within the model's depth + reach, the one nearest the depth its fascia neighbours predict
/// (their weighted median depth ratio, Gaussian weights of half `neighbour_sigma_mm` over the
/// start frame's skin), if it lies within `neighbour_reach_mm` of it; a column with none there
/// is left to [`pair_by_neighbours`] (at that depth). Why: the first rise is sometimes a thick
/// septum or vessel in the fat, or lies under a muscle's edge where the next column's is on the
/// bone, and the step of up to 10 mm between neighbouring columns sheared their elements (on
/// the sample CT 74 elements were bad before the repair, whose largest move was 15 mm).
fn settle_fascia(
    candidates: &[Column],
    found: &mut [(Option<Vec3>, Pairing)],
    ct: &ImageVolume,
    params: &BonePairingParams,
) {
    let on_fascia: Vec<(Vec3, f64)> = candidates
        .iter()
        .zip(found.iter())
        .filter_map(|(c, f)| match f.1 {
            Pairing::OnFascia { ratio, .. } => Some((c.anchor, ratio)),
            _ => None,
        })
        .collect();
    let sigma = 0.5 * params.neighbour_sigma_mm;
    let settled: Vec<(usize, (Option<Vec3>, Pairing))> = (0..found.len())
        .into_par_iter()
        .filter_map(|i| {
            let Pairing::OnFascia { set, .. } = found[i].1 else {
                return None;
            };
            let c = &candidates[i];
            let predicted = weighted_median_ratio(c.anchor, &on_fascia, sigma)? * c.depth;
            let window = (params.min_tissue_mm, c.depth + params.reach_beyond_model_mm);
            let nearest = all_rises(ct, c.origin, c.direction, window, &params.fascia)
                .into_iter()
                .min_by(|a, b| (a - predicted).abs().total_cmp(&(b - predicted).abs()));
            let placed = match nearest {
                Some(t) if (t - predicted).abs() <= params.neighbour_reach_mm => (
                    Some(add(c.origin, scale(c.direction, t))),
                    Pairing::OnFascia {
                        set,
                        ratio: t / c.depth,
                    },
                ),
                _ => (None, Pairing::NoBone),
            };
            Some((i, placed))
        })
        .collect();
    for (i, placed) in settled {
        found[i] = placed;
    }
}

/// The Gaussian-weighted median of the known ratios around `anchor` (within 3 sigma, itself
/// excluded); `None` when none is that near.
fn weighted_median_ratio(anchor: Vec3, known: &[(Vec3, f64)], sigma: f64) -> Option<f64> {
    let reach_sq = (3.0 * sigma).powi(2);
    let mut near: Vec<(f64, f64)> = known
        .iter()
        .filter_map(|&(p, ratio)| {
            let d = sub(p, anchor);
            let d_sq = dot(d, d);
            (d_sq > 1e-12 && d_sq < reach_sq)
                .then(|| (ratio, (-0.5 * d_sq / (sigma * sigma)).exp()))
        })
        .collect();
    if near.is_empty() {
        return None;
    }
    near.sort_by(|a, b| a.0.total_cmp(&b.0));
    let half = 0.5 * near.iter().map(|n| n.1).sum::<f64>();
    let mut sum = 0.0;
    for (ratio, w) in &near {
        sum += w;
        if sum >= half {
            return Some(*ratio);
        }
    }
    near.last().map(|n| n.0)
}

/// The columns whose ray missed: each gets the depth ratio its paired neighbours predict
/// (Gaussian weights over the start frame's skin), then the bone near that depth (along the
/// column, else the closest point with the checks of [`closest_near`]), else that depth along
/// the column (over an opening). Repeated for `neighbour_rounds` so that wide regions of
/// misses get priors from the pairs found around them; the openings are placed last.
fn pair_by_neighbours(
    candidates: &[Column],
    found: &mut [(Option<Vec3>, Pairing)],
    bone: &SurfaceIndex,
    params: &BonePairingParams,
) {
    let rounds = params.neighbour_rounds.max(1);
    for round in 0..rounds {
        let last = round + 1 == rounds;
        let known_of = |keep: &dyn Fn(&Pairing) -> bool| -> Vec<(Vec3, f64)> {
            candidates
                .iter()
                .zip(found.iter())
                .filter(|(_, f)| keep(&f.1))
                .filter_map(|(c, f)| Some((c.anchor, f.1.ratio()?)))
                .collect()
        };
        let known = known_of(&|p| p.on_bone());
        // A fascia column's neighbours are mostly on the fascia, not on the bone.
        let known_fascia = known_of(&|p| p.on_bone() || matches!(p, Pairing::OnFascia { .. }));
        let open: Vec<usize> = (0..found.len())
            .filter(|&i| found[i].1 == Pairing::NoBone)
            .collect();
        if open.is_empty() {
            return;
        }
        let paired: Vec<(usize, (Option<Vec3>, Pairing))> = open
            .par_iter()
            .filter_map(|&i| {
                let c = &candidates[i];
                if c.held.is_some() && !last {
                    // Placed in the last round, from every pair the rounds found.
                    return None;
                }
                let around = match c.held {
                    Some(set) if set == fascia_set() => &known_fascia,
                    _ => &known,
                };
                let ratio = predicted_ratio(c.anchor, around, params.neighbour_sigma_mm);
                let result = match c.held {
                    Some(_) => None,
                    None => pair_at_predicted_depth(c, ratio, bone, params),
                };
                match result {
                    Some(hit) => Some((i, hit)),
                    None if last => {
                        let limit =
                            convergence_limit(c, candidates, params.min_bottom_edge_fraction);
                        let capped = ratio > limit;
                        let depth = (ratio.min(limit) * c.depth).max(params.min_tissue_mm);
                        let at = add(c.origin, scale(c.direction, depth));
                        let ratio = depth / c.depth;
                        let pairing = match c.held {
                            Some(set) => Pairing::Held { set, ratio, capped },
                            None => Pairing::OverOpening { ratio, capped },
                        };
                        Some((i, (Some(at), pairing)))
                    }
                    None => None,
                }
            })
            .collect();
        for (i, hit) in paired {
            found[i] = hit;
        }
    }
}

/// The largest depth ratio (patient over model) to which column `c` can be continued, with
/// its nearest columns at the same ratio, keeping each bottom edge to them at least `keep` of
/// its length at the skin (projected on the skin edge), in the start frame; at least 1 (the
/// model's own depth). The nearest columns: the 8 closest skin anchors (a structured grid's
/// ring), those within twice the closest one's distance.
fn convergence_limit(c: &Column, all: &[Column], keep: f64) -> f64 {
    let mut near: Vec<(f64, &Column)> = all
        .iter()
        .map(|o| (norm(sub(o.anchor, c.anchor)), o))
        .filter(|(d, _)| *d > 1e-9)
        .collect();
    let k = near.len().min(8);
    if k == 0 {
        return f64::INFINITY;
    }
    near.select_nth_unstable_by(k - 1, |a, b| a.0.total_cmp(&b.0));
    near.truncate(k);
    let closest = near.iter().map(|n| n.0).fold(f64::INFINITY, f64::min);
    let own = scale(c.direction, c.depth);
    let mut limit = f64::INFINITY;
    for (d, o) in near {
        if d > 2.0 * closest {
            continue;
        }
        let edge = sub(o.anchor, c.anchor);
        let closing = dot(sub(scale(o.direction, o.depth), own), edge);
        if closing < 0.0 {
            limit = limit.min((1.0 - keep) * dot(edge, edge) / -closing);
        }
    }
    limit.max(1.0)
}

/// Gaussian-weighted mean of the known depth ratios around `anchor` (within 3 sigma); 1 (the
/// model's depth) when no paired column is that near.
fn predicted_ratio(anchor: Vec3, known: &[(Vec3, f64)], sigma: f64) -> f64 {
    let reach_sq = (3.0 * sigma).powi(2);
    let (mut sum, mut weights) = (0.0, 0.0);
    for &(p, ratio) in known {
        let d = sub(p, anchor);
        let d_sq = dot(d, d);
        if d_sq < reach_sq {
            let w = (-0.5 * d_sq / (sigma * sigma)).exp();
            sum += w * ratio;
            weights += w;
        }
    }
    if weights > 1e-6 {
        sum / weights
    } else {
        1.0
    }
}

/// The bone near the predicted depth `ratio * depth` of a column that missed: the first
/// crossing along the column up to that depth plus the reach, if it lies within the reach of
/// it; else the closest point (see [`closest_near`]); else `None`.
fn pair_at_predicted_depth(
    c: &Column,
    ratio: f64,
    bone: &SurfaceIndex,
    params: &BonePairingParams,
) -> Option<(Option<Vec3>, Pairing)> {
    let predicted = (ratio * c.depth).max(params.min_tissue_mm);
    let reach = params.neighbour_reach_mm;
    if let Some((t, _)) = bone.first_hit(c.origin, c.direction, 0.0, predicted + reach) {
        if t >= predicted - reach && t >= params.min_tissue_mm {
            let ratio = t / c.depth;
            return Some((
                Some(add(c.origin, scale(c.direction, t))),
                Pairing::AlongColumnAtNeighbourDepth { ratio },
            ));
        }
    }
    let point = closest_near(c, predicted, bone, params)?;
    // Its depth along the column (the prediction's quantity; the node is off it by at most
    // `max_lateral_mm`).
    let ratio = dot(sub(point, c.origin), c.direction) / c.depth;
    Some((Some(point), Pairing::ClosestPoint { ratio }))
}

/// The closest bone point to the predicted bone position of a column, accepted when it is
/// within the reach of it, at least the thinnest tissue deep, slanted from the column by at
/// most `max_slant_degrees` and at most `max_lateral_mm` off the column's line, and not behind
/// another piece of bone as seen from the skin node (the inner table, an orbit's or a sinus's
/// far wall).
fn closest_near(
    c: &Column,
    predicted: f64,
    bone: &SurfaceIndex,
    params: &BonePairingParams,
) -> Option<Vec3> {
    let hit = bone.closest(add(c.origin, scale(c.direction, predicted)));
    if hit.distance > params.neighbour_reach_mm {
        return None;
    }
    let segment = sub(hit.point, c.origin);
    let length = norm(segment);
    if length < params.min_tissue_mm {
        return None;
    }
    let along = dot(segment, c.direction);
    if along < length * params.max_slant_degrees.to_radians().cos() {
        return None;
    }
    let lateral = (length * length - along * along).max(0.0).sqrt();
    if lateral > params.max_lateral_mm {
        return None;
    }
    // Stop 0.2 mm short of the point, whose own triangle the segment ends on.
    let short = 1.0 - 0.2 / length;
    if bone.first_hit(c.origin, segment, 0.0, short).is_some() {
        return None;
    }
    Some(hit.point)
}

/// Where a ray starting inside the box leaves it (its parameter; 0 when it starts outside).
fn ray_exit(origin: Vec3, direction: Vec3, (lo, hi): (Vec3, Vec3)) -> f64 {
    let mut exit = f64::INFINITY;
    for a in 0..3 {
        if origin[a] < lo[a] || origin[a] > hi[a] {
            return 0.0;
        }
        if direction[a] > 0.0 {
            exit = exit.min((hi[a] - origin[a]) / direction[a]);
        } else if direction[a] < 0.0 {
            exit = exit.min((lo[a] - origin[a]) / direction[a]);
        }
    }
    exit
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::register::test_support::sphere;

    /// The bone surface alone (no CT, no scanned region).
    fn surface(index: &SurfaceIndex) -> PatientBone<'_> {
        PatientBone {
            surface: index,
            ct: None,
            region: None,
        }
    }

    /// A skull-like double wall (outer table r = 40, inner table r = 34): a column whose model
    /// bone node lies between the walls, nearer the inner one, must still pair with the outer.
    #[test]
    fn pairs_with_the_outer_wall_along_the_column() {
        let outer = sphere(40.0, 48);
        let inner = sphere(34.0, 48);
        let mut both = outer.clone();
        let offset = both.positions.len() as u32;
        both.positions.extend(&inner.positions);
        both.triangles
            .extend(inner.triangles.iter().map(|t| t.map(|v| v + offset)));
        let index = SurfaceIndex::new(&both).unwrap();
        // Skin at r = 46, the model's bone at r = 35.5 (closest wall: the inner one), on a
        // radius off the sphere's vertices.
        let radial = |r: f64| [0.8 * r, 0.48 * r, 0.36 * r];
        let start = vec![radial(46.0), radial(35.5)];
        let fitted = start.clone();
        let columns = vec![vec![0, 1]];
        let (targets, _, report) = pair_columns_with_bone(
            &columns,
            &start,
            &fitted,
            &[ColumnBottom::Bone; 2],
            &surface(&index),
            &BonePairingParams::default(),
        );
        assert_eq!(report.paired, 1, "{report:?}");
        assert!(index.closest(start[1]).distance < 2.0);
        assert!(
            (norm(targets[0].position) - 40.0).abs() < 0.2,
            "{targets:?}"
        );
        assert!((report.depth_ratio_p05_p50_p95[1] - 6.0 / 10.5).abs() < 0.02);
        // No bone within reach (the ray is aimed away from the walls): not paired.
        let away = vec![radial(46.0), radial(60.0)];
        let (targets, _, report) = pair_columns_with_bone(
            &columns,
            &away,
            &away,
            &[ColumnBottom::Bone; 2],
            &surface(&index),
            &BonePairingParams::default(),
        );
        // With no paired neighbour to predict its depth, it keeps the model's depth along its
        // column (here outward), reported as over an opening, not on the bone.
        assert_eq!(report.paired, 0, "{report:?}");
        assert_eq!(report.ray_missed_within_model_reach, 1, "{report:?}");
        assert_eq!(report.over_opening, 1, "{report:?}");
        assert_eq!(targets.len(), 1);
        assert!(
            (norm(targets[0].position) - 60.0).abs() < 1e-9,
            "{targets:?}"
        );
        // The same ray inside a scanned box that it leaves within reach: not covered.
        let (_, pairing, report) = pair_columns_with_bone(
            &columns,
            &away,
            &away,
            &[ColumnBottom::Bone; 2],
            &PatientBone {
                region: Some(([-50.0; 3], [40.0, 50.0, 50.0])),
                ..surface(&index)
            },
            &BonePairingParams::default(),
        );
        assert_eq!(pairing, vec![(1, Pairing::LeftScan)]);
        assert_eq!(report.ray_left_scan, 1);
    }

    /// The angular radius (rad) of the opening of [`shell_with_opening`].
    const OPENING: f64 = 0.25;

    /// The angle of `p` from the +z axis (rad).
    fn polar_angle(p: Vec3) -> f64 {
        (p[2] / norm(p)).clamp(-1.0, 1.0).acos()
    }

    /// A CT of the cap's tissue (0.5 mm voxels, HU by radius r and polar angle theta): skin
    /// from r = 50 to 48.5 (+30), fat (-100) down to the bone at r = 40 (+1000 inside), with a
    /// muscle (+50) from r = 44 down to the bone where 0.12 < theta: over the muscle the fascia
    /// lies at r = 44, and where the muscle is missing (theta < 0.12) on the bone itself.
    fn fascia_ct() -> ImageVolume {
        let h = 0.5;
        let (lo, n) = ([-32.0, -32.0, 28.0], [129, 129, 50]);
        let mut data = Vec::with_capacity(n[0] * n[1] * n[2]);
        for k in 0..n[2] {
            for j in 0..n[1] {
                for i in 0..n[0] {
                    let p = [
                        lo[0] + i as f64 * h,
                        lo[1] + j as f64 * h,
                        lo[2] + k as f64 * h,
                    ];
                    let r = norm(p);
                    let value = match r {
                        r if r > 50.0 => -1000.0,
                        r if r > 48.5 => 30.0,
                        r if r > 44.0 => -100.0,
                        r if r > 40.0 && polar_angle(p) > 0.12 => 50.0,
                        r if r > 40.0 => -100.0,
                        _ => 1000.0,
                    };
                    data.push(value);
                }
            }
        }
        ImageVolume::new(
            n,
            ImageVolume::axis_aligned_affine([h; 3], lo),
            crate::mesh::VoxelData::F32(data),
        )
        .unwrap()
    }

    /// The cap over [`fascia_ct`], its columns within 0.3 rad of the axis `fascia_held` and the
    /// rest bone-attached: the fascia columns must end on the fat-to-muscle interface (r = 44,
    /// depth 6 mm) where the muscle is, on the bone (r = 40) where it is missing, and the bone
    /// columns on the bone; without the CT, the fascia columns take their neighbours' depth.
    #[test]
    fn fascia_columns_end_on_the_muscle_and_the_others_on_the_bone() {
        let index = SurfaceIndex::new(&sphere(40.0, 96)).unwrap();
        let ct = fascia_ct();
        let (start, columns, directions) = radial_cap();
        let fascia = fascia_set();
        let bottoms: Vec<ColumnBottom> = directions
            .iter()
            .flat_map(|&d| {
                let bottom = if polar_angle(d) < 0.3 {
                    ColumnBottom::Held(fascia)
                } else {
                    ColumnBottom::Bone
                };
                [ColumnBottom::Ignored, bottom]
            })
            .collect();
        let patient = PatientBone {
            ct: Some(&ct),
            ..surface(&index)
        };
        let params = BonePairingParams::default();
        let (targets, pairings, report) =
            pair_columns_with_bone(&columns, &start, &start, &bottoms, &patient, &params);
        let h = &report.held_not_bone[0];
        assert_eq!(h.set, FASCIA_HELD);
        assert_eq!(h.on_fascia, h.columns, "{h:?}");
        assert_eq!(report.paired, report.columns, "{report:?}");
        let (mut on_muscle, mut on_bone) = (0, 0);
        for (target, (node, pairing)) in targets.iter().zip(&pairings) {
            let r = norm(target.position);
            let theta = polar_angle(target.position);
            match bottoms[*node as usize] {
                ColumnBottom::Held(_) => {
                    assert!(matches!(pairing, Pairing::OnFascia { .. }), "{pairing:?}");
                    // The interface is smeared over one voxel by the trilinear sampling.
                    let want = if theta > 0.12 + 0.02 {
                        44.0
                    } else if theta < 0.12 - 0.02 {
                        40.0
                    } else {
                        continue;
                    };
                    assert!((r - want).abs() < 0.5, "theta {theta:.3}: r = {r:.2}");
                    on_muscle += usize::from(want == 44.0);
                }
                _ => {
                    assert!(
                        matches!(pairing, Pairing::AlongColumn { .. }),
                        "{pairing:?}"
                    );
                    assert!((r - 40.0).abs() < 0.05, "theta {theta:.3}: r = {r:.2}");
                    on_bone += 1;
                }
            }
        }
        assert!(on_muscle >= 20 && on_bone >= 100, "{on_muscle} {on_bone}");
        // Without the CT: at the neighbours' depth (the bone's, r = 40), as the other held sets.
        let (targets, pairings, _) = pair_columns_with_bone(
            &columns,
            &start,
            &start,
            &bottoms,
            &surface(&index),
            &params,
        );
        for (target, (node, pairing)) in targets.iter().zip(&pairings) {
            if let ColumnBottom::Held(_) = bottoms[*node as usize] {
                assert!(matches!(pairing, Pairing::Held { .. }), "{pairing:?}");
                assert!((norm(target.position) - 40.0).abs() < 0.05, "{target:?}");
            }
        }
    }

    /// A bone shell (r = 40) with a round opening of [`OPENING`] about +z.
    fn shell_with_opening() -> crate::mesh::TriSurface {
        let mut shell = sphere(40.0, 96);
        let positions = shell.positions.clone();
        shell.triangles.retain(|t| {
            let centroid = t
                .iter()
                .fold([0.0; 3], |acc, &v| add(acc, positions[v as usize]));
            polar_angle(centroid) > OPENING
        });
        shell
    }

    /// A cap of 17 x 17 radial columns about +z, 0.075 rad apart (3 mm at r = 40): per column
    /// its skin node (r = 50) and its bone node (r = 38); the node positions, the columns (skin
    /// node first) and the unit directions.
    fn radial_cap() -> (Vec<Vec3>, Vec<Vec<u32>>, Vec<Vec3>) {
        let (mut start, mut columns, mut directions) = (Vec::new(), Vec::new(), Vec::new());
        for i in -8..=8 {
            for j in -8..=8 {
                let (a, b) = (0.075 * i as f64, 0.075 * j as f64);
                let d = [a.tan(), b.tan(), 1.0];
                let d = scale(d, 1.0 / norm(d));
                let top = start.len() as u32;
                start.push(scale(d, 50.0));
                start.push(scale(d, 38.0));
                columns.push(vec![top, top + 1]);
                directions.push(d);
            }
        }
        (start, columns, directions)
    }

    /// A bone shell (r = 40) with a round opening (angular radius 0.25 rad, 10 mm at r = 40)
    /// under a cap of radial columns 3 mm apart, skin at r = 50, the model's bone at r = 38
    /// (depth 12 mm; the patient's is 10 mm). The columns over the opening pass through it (the
    /// far side of the shell is out of reach): they must be continued at the depth their paired
    /// neighbours predict (r = 40) along their own column and reported as over an opening, not
    /// pulled onto the rim (a closest-point pairing within 5 mm would pull the ones 1.5 to 5 mm
    /// inside the rim onto it); those around it end on the bone along their column.
    #[test]
    fn continues_the_columns_over_an_opening() {
        let (hole, angle) = (OPENING, polar_angle);
        let index = SurfaceIndex::new(&shell_with_opening()).unwrap();
        let (start, columns, directions) = radial_cap();
        let covered = vec![ColumnBottom::Bone; start.len()];
        let params = BonePairingParams::default();
        let (targets, pairings, report) = pair_columns_with_bone(
            &columns,
            &start,
            &start,
            &covered,
            &surface(&index),
            &params,
        );
        assert_eq!(report.columns, columns.len());
        assert_eq!(targets.len(), columns.len(), "{report:?}");
        assert_eq!(
            report.paired_along_column
                + report.paired_along_column_at_neighbour_depth
                + report.paired_closest_point
                + report.over_opening
                + report.ray_left_scan,
            report.columns,
            "{report:?}"
        );
        // The rim is jagged by up to a ring of the sphere (pi / 96 rad).
        let ring = std::f64::consts::PI / 96.0;
        let inside_far = hole - ring - params.max_lateral_mm / 40.0;
        let (mut continued, mut on_bone) = (0, 0);
        for ((target, (node, pairing)), d) in targets.iter().zip(&pairings).zip(&directions) {
            assert_eq!(target.node, *node);
            let theta = angle(*d);
            let r = norm(target.position);
            let off_column = norm(sub(target.position, scale(*d, dot(target.position, *d))));
            if theta > hole + ring {
                assert!(
                    matches!(pairing, Pairing::AlongColumn { .. }),
                    "theta {theta:.3}: {pairing:?}"
                );
                assert!((r - 40.0).abs() < 0.05, "theta {theta:.3}: r = {r:.3}");
                assert!(off_column < 1e-9);
                on_bone += 1;
            } else if theta < inside_far {
                assert!(
                    matches!(pairing, Pairing::OverOpening { .. }),
                    "theta {theta:.3}: {pairing:?}"
                );
                // At the neighbours' depth (their ratio is 10 / 12 everywhere), on its column.
                assert!((r - 40.0).abs() < 0.05, "theta {theta:.3}: r = {r:.3}");
                assert!(off_column < 1e-9, "theta {theta:.3}: {off_column}");
                continued += 1;
            } else {
                // Near the rim: on the bone or continued, never more than 1.5 mm off its column.
                assert!(off_column <= params.max_lateral_mm + 1e-9, "{off_column}");
                assert!(index.closest(target.position).distance <= params.max_lateral_mm + 0.1);
            }
        }
        // The columns 1.5 to 5 mm inside the rim (theta 0.15 and 0.17) are among the continued.
        assert_eq!(continued, 21, "{report:?}");
        assert!(on_bone >= 240, "{on_bone} {report:?}");
        assert!(report.over_opening >= continued, "{report:?}");
        assert_eq!(
            report.ray_missed_within_model_reach,
            report.columns - report.paired_along_column,
            "{report:?}"
        );
    }

    /// The cap of columns over the shell with the opening: the columns over the opening and a
    /// ring over the bone beside it end on held-but-not-bone nodes. They must not be paired with
    /// the bone (not even the ring over it): every one is placed at the depth its paired
    /// neighbours predict along its column (r = 40 here), reported under its set, apart from the
    /// bone-attached columns, whose counts add up without them.
    #[test]
    fn held_columns_are_placed_at_their_neighbours_depth_and_counted_apart() {
        let (hole, angle) = (OPENING, polar_angle);
        let index = SurfaceIndex::new(&shell_with_opening()).unwrap();
        let (start, columns, directions) = radial_cap();
        let mut bottoms = Vec::new();
        for &d in &directions {
            // Held: within 0.35 rad of the axis (the opening and a ring over the bone).
            let bottom = if angle(d) < 0.35 {
                ColumnBottom::Held(1)
            } else {
                ColumnBottom::Bone
            };
            bottoms.extend([ColumnBottom::Ignored, bottom]);
        }
        let held_count = bottoms
            .iter()
            .filter(|b| matches!(b, ColumnBottom::Held(_)))
            .count();
        let params = BonePairingParams::default();
        let (targets, pairings, report) = pair_columns_with_bone(
            &columns,
            &start,
            &start,
            &bottoms,
            &surface(&index),
            &params,
        );
        assert_eq!(targets.len(), columns.len(), "{report:?}");
        assert_eq!(report.columns, columns.len() - held_count, "{report:?}");
        assert_eq!(
            report.paired + report.over_opening + report.ray_left_scan,
            report.columns,
            "{report:?}"
        );
        assert_eq!(report.held_not_bone.len(), 1, "{report:?}");
        let held = &report.held_not_bone[0];
        assert_eq!(held.set, HELD_NOT_BONE_SETS[1].0);
        assert_eq!(held.columns, held_count);
        assert_eq!(held.at_neighbour_depth, held_count);
        let mut over_bone = 0;
        for (target, (node, pairing)) in targets.iter().zip(&pairings) {
            assert_eq!(target.node, *node);
            if bottoms[*node as usize] == ColumnBottom::Bone {
                assert!(!matches!(pairing, Pairing::Held { .. }), "{pairing:?}");
                continue;
            }
            assert!(
                matches!(pairing, Pairing::Held { set: 1, .. }),
                "{pairing:?}"
            );
            // On its column at the neighbours' depth (their ratio is 10 / 12 everywhere).
            let d = scale(start[*node as usize], 1.0 / 38.0);
            let off_column = norm(sub(target.position, scale(d, dot(target.position, d))));
            assert!(off_column < 1e-9, "{off_column}");
            assert!((norm(target.position) - 40.0).abs() < 0.05, "{target:?}");
            over_bone += usize::from(angle(d) > hole + std::f64::consts::PI / 96.0);
        }
        // The ring over the bone was held too, not paired.
        assert!(over_bone >= 20, "{over_bone}");
    }
}
