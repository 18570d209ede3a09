//! What the CT shows beneath the columns over an opening, for the ones where it shows no bone
//! at all: a defect of the skull, an air cavity with no bone in front of it, soft tissue; and
//! the thin bony walls in front of a cavity that the bone's iso-surface misses. The first three
//! have no bone surface for the node to be near, so the report counts them apart from the
//! covered nodes.
//!
//! A column over an opening found no bone near the depth its neighbours predict. Under an
//! anatomical opening the CT shows what fills it: the orbit's fat (about -100 HU), the air of the
//! nasal cavity or a sinus (-1000), or bone deeper than the prediction.
//!
//! - **A defect of the skull** (a craniectomy, a cranioplasty's site, a burr hole): the dura and
//!   the brain (+20 to +45 HU) right under the scalp, soft tissue, neither fat nor air nor bone,
//!   for centimetres. A column is over one when, over `window_mm` beyond the depth it was placed
//!   at (past at most `scalp_fat_mm` of fat right under it: a node placed a little shallow lies
//!   in the scalp's fat), the CT stays below the bone's value and at or above
//!   `soft_tissue_min_hu` (the fat-to-muscle midpoint) at all but `outlier_fraction` of the
//!   samples, and it belongs to a
//!   patch of such columns at least `min_defect_diameter_mm` across: a single column over soft
//!   tissue is more likely a muscle or gland the model's attachments missed than a hole in the
//!   skull (a craniectomy or cranioplasty leaves such a defect).
//! - **An air cavity with no bone in front of it**: from the skin down to `window_mm` beyond the
//!   placed depth the CT reaches air (below `air_hu`) with nothing at or above `thin_bone_hu`
//!   before it: skin, fat, cartilage (+80 to +130 HU) and mucosa over the air. That is the nasal
//!   aperture beyond the model's `nasal_cartilage_held` (where a patient's nasal bones end
//!   higher than the generic model's), or a sinus wall too thin to show. Thin bone shows
//!   above `thin_bone_hu` even at partial volume: a column whose ray meets such a wall in front
//!   of air ([`thin_wall`]) is put on the wall's front and stays covered.
//! - **Soft tissue in a patch too small for a defect**: the same reading as over a defect, but
//!   fewer columns than `min_defect_diameter_mm` holds: a muscle or gland the model's attachment
//!   missed (the masseter's front). Not covered either, and counted apart.
//!
//! And the opposite case, bone deeper than predicted: a column over an opening whose ray meets
//! the bone's iso-surface within `window_mm` beyond its placed depth, through soft tissue only
//! (no air, no more fat than the scalp's), is over a step of the skull, not a hole: the rim of
//! a defect where the bone slopes away under thick scar, a sunken bone flap. The skull is
//! there, under this piece of skin, only deeper than the neighbours predict; [`step_down`] puts
//! the column's bone node on it. Where the ray meets no iso-surface there, the first value at or
//! above `thin_bone_hu` is that bone's front: the bone thins toward a defect's edge and shows
//! only at partial volume, as a sinus's wall does. Where the bone lies deeper than the columns
//! can reach without crossing, the node goes as deep as they can, short of it. Only a column
//! not read as a defect is looked at so: faint values under a defect's soft tissue (broad humps
//! below the bone's value: the dura, scar over a cranioplasty) do not make it covered.
//!
//! Units: mm and HU.

use crate::mesh::{ImageVolume, Vec3};

use super::super::closest::SurfaceIndex;
use super::super::fascia::STEP_MM;
use super::super::vec::{add, dist, scale};
use super::neighbours::{convergence_limit, ring};
use super::{BonePairingParams, Column, Pairing};

/// What marks the columns over an opening where the CT shows no bone.
#[derive(Clone, Copy, Debug)]
pub struct BeneathRule {
    /// How far beyond the column's placed depth the CT is read (mm): deeper than the skull is
    /// thick (5 to 10 mm over the forehead), so that bone under a thin gap is found.
    pub window_mm: f64,
    /// The least value that is soft tissue and not fat (HU).
    pub soft_tissue_min_hu: f64,
    /// The bone's value (HU), the bone surface's iso-value.
    pub bone_hu: f64,
    /// The share of the samples that may be below `soft_tissue_min_hu` over a defect (a
    /// vessel, a thin layer of fat under the scalp).
    pub outlier_fraction: f64,
    /// The most fat right under a node that is passed before the window over a defect begins
    /// (mm): the scalp's fat is a few mm thick; the orbit's fat, 10 mm and more, is not passed.
    pub scalp_fat_mm: f64,
    /// The smallest defect counted (mm across): a burr hole is 10 to 14 mm.
    pub min_defect_diameter_mm: f64,
    /// Air (HU): below the fat's window (-190 to -30 HU). Not lower: a narrow cavity (the
    /// nasal cavity under the dorsum, 2 to 3 mm across) shows -200 to -350 HU at partial volume
    /// on a CT of 1 mm voxels, never -1000.
    pub air_hu: f64,
    /// The least value that is bone, however thin, and not cartilage (HU).
    pub thin_bone_hu: f64,
    /// How far beyond a thin wall's front the cavity it closes may begin (mm): the wall and
    /// the mucosa lining the cavity (a sinus's is 1 to 5 mm thick on a CT).
    pub wall_to_air_mm: f64,
}

impl Default for BeneathRule {
    fn default() -> Self {
        BeneathRule {
            window_mm: 20.0,
            soft_tissue_min_hu: -30.0,
            bone_hu: crate::imaging::BONE_HU,
            outlier_fraction: 0.05,
            scalp_fat_mm: 3.0,
            min_defect_diameter_mm: 10.0,
            air_hu: -200.0,
            thin_bone_hu: 150.0,
            wall_to_air_mm: 6.0,
        }
    }
}

/// Where the profiles read from a skin point begin (mm under it): past the skin's iso-surface
/// (-300 HU), whose first samples would read as air.
const UNDER_SKIN_MM: f64 = 1.0;

/// The CT's values along a column from `at` (unit `direction`), `from` to `to` mm, every
/// [`STEP_MM`]; `None` when they leave the volume.
fn profile(ct: &ImageVolume, at: Vec3, direction: Vec3, from: f64, to: f64) -> Option<Vec<f64>> {
    let steps = ((to - from) / STEP_MM).round().max(0.0) as usize;
    (0..=steps)
        .map(|i| ct.sample_world(add(at, scale(direction, from + i as f64 * STEP_MM)), 0))
        .collect()
}

/// The index of the first value of a profile read from 1 mm under the skin that is air (below
/// `air_hu`), past the skin's own edge: where the CT blurs the skin over a few mm (thick slices,
/// a column oblique to them) the first values may still read below `air_hu` while they rise
/// from the skin's iso-value (-300 HU) toward the tissue; those are the skin, not a cavity.
fn first_air(values: &[f64], air_hu: f64) -> Option<usize> {
    let edge = values
        .windows(2)
        .take_while(|w| w[0] < air_hu && w[1] > w[0])
        .count();
    values[edge..]
        .iter()
        .position(|&v| v < air_hu)
        .map(|i| edge + i)
}

/// The depth of a profile read from `from` (mm) where it crosses `level` between its samples
/// `i - 1` and `i`, interpolated linearly; the depth of sample `i` when it is the first.
fn crossing_depth(values: &[f64], i: usize, level: f64, from: f64) -> f64 {
    if i == 0 {
        return from;
    }
    let (before, at) = (values[i - 1], values[i]);
    from + STEP_MM * ((i - 1) as f64 + (level - before) / (at - before))
}

/// The depth (mm from the skin point `skin` along the unit `direction`) of the front of a bony
/// wall too thin for the bone's iso-surface, between 1 mm under the skin and `reach`: the first
/// value at or above `thin_bone_hu` (interpolated), with no air before it and air within
/// `wall_to_air_mm` beyond it. Such a wall is a sinus's or the nasal cavity's (the maxilla's
/// front over the maxillary sinus, the piriform aperture's rim): under a mm thick, it shows
/// +150 to +300 HU at partial volume, where cartilage stays below +130. `None` when there is
/// none or the column leaves the volume first.
pub fn thin_wall(
    ct: &ImageVolume,
    skin: Vec3,
    direction: Vec3,
    reach: f64,
    rule: &BeneathRule,
) -> Option<f64> {
    let from = UNDER_SKIN_MM;
    let values = profile(ct, skin, direction, from, reach + rule.wall_to_air_mm)?;
    let within = ((reach - from) / STEP_MM).floor().max(0.0) as usize + 1;
    let wall = values
        .iter()
        .take(within)
        .position(|&v| v >= rule.thin_bone_hu)?;
    if first_air(&values[..wall], rule.air_hu).is_some() {
        return None;
    }
    let behind = (rule.wall_to_air_mm / STEP_MM).round() as usize;
    let end = (wall + behind + 1).min(values.len());
    if !values[wall..end].iter().any(|&v| v < rule.air_hu) {
        return None;
    }
    Some(crossing_depth(&values, wall, rule.thin_bone_hu, from))
}

/// Whether the column from the skin point `skin` (unit `direction`) reaches air within
/// `depth` + the rule's window with no value at or above `thin_bone_hu` before it (from 1 mm
/// under the skin, past its iso-surface); `false` when it leaves the volume first.
pub fn air_without_bone_beneath(
    ct: &ImageVolume,
    skin: Vec3,
    direction: Vec3,
    depth: f64,
    rule: &BeneathRule,
) -> bool {
    let Some(values) = profile(ct, skin, direction, UNDER_SKIN_MM, depth + rule.window_mm) else {
        return false;
    };
    match first_air(&values, rule.air_hu) {
        Some(air) => values[..air].iter().all(|&v| v < rule.thin_bone_hu),
        None => false,
    }
}

/// The depth (mm from the skin point `skin` along the unit `direction`) where the column first
/// meets air between 1 mm under the skin and `depth`: where the patient's tissue ends on a
/// cavity (the nasal cavity behind the cartilage, a sinus); `None` when it meets none there or
/// leaves the volume first. Interpolated between the two samples around the crossing.
pub fn air_before(
    ct: &ImageVolume,
    skin: Vec3,
    direction: Vec3,
    depth: f64,
    rule: &BeneathRule,
) -> Option<f64> {
    let from = UNDER_SKIN_MM;
    let values = profile(ct, skin, direction, from, depth)?;
    let air = first_air(&values, rule.air_hu)?;
    if air > 0 && values[air - 1] < rule.air_hu {
        // At the top of the skin's edge: no crossing to interpolate.
        return Some(from + STEP_MM * air as f64);
    }
    Some(crossing_depth(&values, air, rule.air_hu, from))
}

/// Ends the columns placed at a predicted depth (over an opening, where the CT shows no bone,
/// held like bone but not on bone) on the air their column meets before that depth, at the
/// air's wall: a node at a depth its neighbours predict may otherwise lie inside the patient's
/// nasal cavity (where the patient's nasal bones end higher than the generic model assumes). Never
/// shallower than `min_tissue_mm`. Returns how many columns it ended so.
pub(super) fn stop_at_air(
    candidates: &[Column],
    found: &mut [(Option<Vec3>, Pairing)],
    ct: &ImageVolume,
    rule: &BeneathRule,
    min_tissue_mm: f64,
) -> usize {
    let mut stopped = 0;
    for (c, (target, pairing)) in candidates.iter().zip(found.iter_mut()) {
        let predicted = pairing.at_predicted_depth();
        let Some(at) = target.filter(|_| predicted) else {
            continue;
        };
        let depth = dist(at, c.origin);
        let Some(wall) = air_before(ct, c.origin, c.direction, depth, rule) else {
            continue;
        };
        let wall = wall.max(min_tissue_mm);
        if wall < depth {
            *target = Some(add(c.origin, scale(c.direction, wall)));
            pairing.set_ratio(wall / c.depth);
            stopped += 1;
        }
    }
    stopped
}

/// Puts on the bone the columns over an opening (still [`Pairing::OverOpening`] once
/// [`mark_no_bone_shown`] has run) whose ray meets bone beyond their placed depth, within the
/// rule's window, through soft tissue only ([`soft_tissue_down_to`]): the skull steps down under
/// them ([`Pairing::BelowStep`]). The bone is the iso-surface's first crossing, else (none, or
/// not reached through soft tissue) the front of bone too thin for it ([`thin_bone_front`]),
/// reached so. Not deeper than keeps the columns from
/// crossing (`min_bottom_edge_fraction`, as for the openings: a convex skin's columns
/// converge): a column whose bone lies deeper stops there, short of it (`capped`). Why only
/// then, and not every ray that meets bone deeper than its neighbours': a ray through fat (the
/// orbit's) or air (a sinus) to bone far behind is over an opening, the bone behind it another
/// wall (the orbit's floor, the sinus's back).
pub(super) fn step_down(
    candidates: &[Column],
    found: &mut [(Option<Vec3>, Pairing)],
    ct: &ImageVolume,
    bone: &SurfaceIndex,
    params: &BonePairingParams,
) {
    let rule = &params.beneath;
    for (c, f) in candidates.iter().zip(found.iter_mut()) {
        let Pairing::OverOpening { ratio, .. } = f.1 else {
            continue;
        };
        let placed = ratio * c.depth;
        let reached = |t: &f64| soft_tissue_down_to(ct, c, placed, *t, rule);
        let surface = bone
            .first_hit(c.origin, c.direction, placed, placed + rule.window_mm)
            .map(|(t, _)| t)
            .filter(reached);
        let thin_front = || thin_bone_front(ct, c, placed, rule).filter(reached);
        let Some((t, thin)) = surface
            .map(|t| (t, false))
            .or_else(|| thin_front().map(|t| (t, true)))
        else {
            continue;
        };
        // Never shallower than placed: a column already placed past the limit (at the least
        // tissue depth) or at it (capped over the opening) stays where it is, short of the bone.
        let deepest = (convergence_limit(c, candidates, params.min_bottom_edge_fraction) * c.depth)
            .max(placed);
        let capped = t > deepest;
        let t = t.min(deepest);
        *f = (
            Some(add(c.origin, scale(c.direction, t))),
            Pairing::BelowStep {
                ratio: t / c.depth,
                thin,
                capped,
            },
        );
    }
}

/// The depth (mm under the skin point, along column `c`) of the first value at or above
/// `thin_bone_hu` between `placed` and the rule's window past it, interpolated: the front of
/// bone too thin for the iso-surface (under 1 mm, at partial volume; cartilage stays below
/// it). `None` when there is none, when the node at `placed` already lies in such a value (not
/// a step: bright tissue at the predicted depth), or when the window leaves the volume.
///
/// Nothing here tells thin bone from other tissue as bright (a calcified dura, a vessel with
/// contrast): what keeps the defect's dura and scar out is that a column over a defect has
/// been read as one before ([`mark_no_bone_shown`]), and a thin wall in front of a cavity is
/// found first where the model reaches it ([`thin_wall`]).
fn thin_bone_front(ct: &ImageVolume, c: &Column, placed: f64, rule: &BeneathRule) -> Option<f64> {
    let values = profile(ct, c.origin, c.direction, placed, placed + rule.window_mm)?;
    let front = values.iter().position(|&v| v >= rule.thin_bone_hu)?;
    (front > 0).then(|| crossing_depth(&values, front, rule.thin_bone_hu, placed))
}

/// The depth (mm from the skin point `skin` along the unit `direction`) of the front of thin
/// bone nearest `depth`, within `span` mm of it: of the rises through `thin_bone_hu` along the
/// column (interpolated), the one nearest; how the QA finds again, after the repair, the bone a
/// node below a step was put on when it was too thin for the iso-surface. `None` when there is
/// none or the column leaves the volume.
pub fn thin_bone_front_near(
    ct: &ImageVolume,
    skin: Vec3,
    direction: Vec3,
    depth: f64,
    span: f64,
    rule: &BeneathRule,
) -> Option<f64> {
    let from = (depth - span).max(UNDER_SKIN_MM);
    let values = profile(ct, skin, direction, from, depth + span)?;
    (1..values.len())
        .filter(|&i| values[i] >= rule.thin_bone_hu && values[i - 1] < rule.thin_bone_hu)
        .map(|i| crossing_depth(&values, i, rule.thin_bone_hu, from))
        .min_by(|a, b| (a - depth).abs().total_cmp(&(b - depth).abs()))
}

/// Whether the CT along column `c` from `from` to `to` mm under its skin point is soft tissue:
/// no air (below `air_hu`) and no run of fat (below `soft_tissue_min_hu`) longer than
/// `scalp_fat_mm`; `false` when it leaves the volume.
fn soft_tissue_down_to(
    ct: &ImageVolume,
    c: &Column,
    from: f64,
    to: f64,
    rule: &BeneathRule,
) -> bool {
    let Some(values) = profile(ct, c.origin, c.direction, from, to) else {
        return false;
    };
    let most_fat = (rule.scalp_fat_mm / STEP_MM).round() as usize;
    let mut fat = 0;
    for &v in &values {
        if v < rule.air_hu {
            return false;
        }
        fat = if v < rule.soft_tissue_min_hu {
            fat + 1
        } else {
            0
        };
        if fat > most_fat {
            return false;
        }
    }
    true
}

/// Whether the CT beneath `at` (along the unit `direction`) is soft tissue with no bone for the
/// rule's window, past at most `scalp_fat_mm` of fat right under `at`; `false` when the window
/// leaves the volume.
pub fn soft_tissue_beneath(
    ct: &ImageVolume,
    at: Vec3,
    direction: Vec3,
    rule: &BeneathRule,
) -> bool {
    let Some(all) = profile(ct, at, direction, 0.0, rule.scalp_fat_mm + rule.window_mm) else {
        return false;
    };
    let most_fat = (rule.scalp_fat_mm / STEP_MM).round() as usize;
    let fat = all
        .iter()
        .take(most_fat)
        .take_while(|&&v| v < rule.soft_tissue_min_hu && v >= rule.air_hu)
        .count();
    let window = (rule.window_mm / STEP_MM).round() as usize + 1;
    let values = &all[fat..(fat + window).min(all.len())];
    let fat_or_air = values
        .iter()
        .filter(|&&v| v < rule.soft_tissue_min_hu)
        .count();
    values.iter().all(|&v| v < rule.bone_hu)
        && fat_or_air as f64 <= rule.outlier_fraction * values.len() as f64
}

/// Turns the columns over an opening where the CT shows no bone into
/// [`Pairing::OverAirCavity`] ([`air_without_bone_beneath`]) or [`Pairing::OverSkullDefect`]
/// (soft tissue beneath, [`soft_tissue_beneath`], in a patch of columns with no bone under them,
/// soft tissue or air, at least the rule's diameter across: its area over the grid's spacing
/// squared, the spacing the median distance from a column's skin anchor to its nearest
/// other's).
pub(super) fn mark_no_bone_shown(
    candidates: &[Column],
    found: &mut [(Option<Vec3>, Pairing)],
    ct: &ImageVolume,
    rule: &BeneathRule,
) {
    let open: Vec<usize> = (0..found.len())
        .filter(|&i| matches!(found[i].1, Pairing::OverOpening { .. }))
        .collect();
    for &i in &open {
        let c = &candidates[i];
        let Pairing::OverOpening { ratio, capped } = found[i].1 else {
            continue;
        };
        if air_without_bone_beneath(ct, c.origin, c.direction, ratio * c.depth, rule) {
            found[i].1 = Pairing::OverAirCavity { ratio, capped };
        }
    }
    let soft: Vec<usize> = open
        .into_iter()
        .filter(|&i| matches!(found[i].1, Pairing::OverOpening { .. }))
        .filter(|&i| {
            let at = found[i].0.unwrap_or(candidates[i].origin);
            soft_tissue_beneath(ct, at, candidates[i].direction, rule)
        })
        .collect();
    if soft.is_empty() {
        return;
    }
    // A defect that opens a sinus has air under part of it: the hole in the bone is both.
    let no_bone: Vec<usize> = (0..found.len())
        .filter(|&i| {
            soft.binary_search(&i).is_ok() || matches!(found[i].1, Pairing::OverAirCavity { .. })
        })
        .collect();
    let spacing = grid_spacing(candidates);
    let area = std::f64::consts::PI * (rule.min_defect_diameter_mm / 2.0).powi(2);
    let min_columns = (area / (spacing * spacing)).ceil() as usize;
    // A defect shows the brain (soft tissue) under at least its smallest area: air columns join
    // a defect's patch (a sinus it opens) but do not make one (the nasal aperture, with two
    // columns over the septum's cartilage, is no hole in the skull).
    for patch in patches(&no_bone, candidates) {
        let over_soft = patch
            .iter()
            .filter(|i| soft.binary_search(i).is_ok())
            .count();
        let defect = over_soft >= min_columns.max(2);
        for i in patch {
            if let Pairing::OverOpening { ratio, capped } = found[i].1 {
                found[i].1 = if defect {
                    Pairing::OverSkullDefect { ratio, capped }
                } else {
                    Pairing::OverSoftTissue { ratio, capped }
                };
            }
        }
    }
}

/// The median distance from a column's skin anchor to the nearest other one's (mm).
fn grid_spacing(columns: &[Column]) -> f64 {
    let mut nearest: Vec<f64> = columns
        .iter()
        .enumerate()
        .map(|(i, c)| {
            columns
                .iter()
                .enumerate()
                .filter(|&(j, _)| j != i)
                .map(|(_, o)| dist(c.anchor, o.anchor))
                .fold(f64::INFINITY, f64::min)
        })
        .filter(|d| d.is_finite())
        .collect();
    nearest.sort_by(f64::total_cmp);
    nearest.get(nearest.len() / 2).copied().unwrap_or(1.0)
}

/// The connected groups of `members` (indices into `columns`), two linked when one is in the
/// other's [`ring`].
fn patches(members: &[usize], columns: &[Column]) -> Vec<Vec<usize>> {
    let member: std::collections::HashMap<usize, usize> =
        members.iter().enumerate().map(|(k, &m)| (m, k)).collect();
    let mut links = vec![Vec::new(); members.len()];
    for (k, &m) in members.iter().enumerate() {
        for (_, o) in ring(&columns[m], columns) {
            if let Some(&l) = member.get(&o) {
                links[k].push(l);
                links[l].push(k);
            }
        }
    }
    let mut seen = vec![false; members.len()];
    let mut groups = Vec::new();
    for start in 0..members.len() {
        if seen[start] {
            continue;
        }
        seen[start] = true;
        let mut group = vec![start];
        let mut next = 0;
        while next < group.len() {
            for &l in &links[group[next]] {
                if !seen[l] {
                    seen[l] = true;
                    group.push(l);
                }
            }
            next += 1;
        }
        groups.push(group.into_iter().map(|k| members[k]).collect());
    }
    groups
}
