//! The second passes of the bone pairing, over the columns the first crossing did not settle:
//! the fascia columns' look at their neighbours' depth ([`settle_fascia`]), and the columns that
//! missed the bone, paired or continued from the depth their paired neighbours predict
//! ([`pair_by_neighbours`]). Units: mm.

use rayon::prelude::*;

use crate::mesh::{ImageVolume, Vec3};

use super::super::closest::SurfaceIndex;
use super::super::fascia::all_rises;
use super::super::vec::{add, dot, norm, scale, sub};
use super::{fascia_set, BonePairingParams, Column, Pairing};

/// A second look at the columns placed on the fascia: each takes, of the CT's rises along it
/// within the model's depth + reach, the one nearest the depth its fascia neighbours predict
/// (their weighted median depth ratio, Gaussian weights of half `neighbour_sigma_mm` over the
/// start frame's skin), if it lies within `neighbour_reach_mm` of it; a column with none there
/// is left to [`pair_by_neighbours`] (at that depth). Why: the first rise is sometimes a thick
/// septum or vessel in the fat, or lies under a muscle's edge where the next column's is on the
/// bone, and a step of up to 10 mm between neighbouring columns shears their elements.
pub(super) fn settle_fascia(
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

/// Unpairs the columns whose first crossing along the column lies more than
/// `neighbour_reach_mm` deeper than the median of their [`ring`]'s first crossings (at least 3
/// of them paired): such a ray slipped past a rim (the lateral orbital rim, the end of the
/// nasal bones) to bone far behind it, and the elements between it and its neighbours on the
/// rim invert (or the repair moves the bone node far off the bone). They are paired again
/// from their neighbours, like the misses. One
/// pass, on the first crossings only, so that an unpaired column does not unpair the next.
/// Returns how many.
pub(super) fn unpair_slips(
    candidates: &[Column],
    found: &mut [(Option<Vec3>, Pairing)],
    params: &BonePairingParams,
) -> usize {
    let depth = |i: usize| match found[i].1 {
        Pairing::AlongColumn { ratio, .. } | Pairing::OnThinWall { ratio }
            if candidates[i].held.is_none() =>
        {
            Some(ratio * candidates[i].depth)
        }
        _ => None,
    };
    let slipped: Vec<usize> = (0..found.len())
        .into_par_iter()
        .filter(|&i| {
            let Some(own) = depth(i) else {
                return false;
            };
            let mut around: Vec<f64> = ring(&candidates[i], candidates)
                .into_iter()
                .filter_map(|(_, o)| depth(o))
                .collect();
            if around.len() < 3 {
                return false;
            }
            around.sort_by(f64::total_cmp);
            own > around[around.len() / 2] + params.neighbour_reach_mm
        })
        .collect();
    for &i in &slipped {
        found[i] = (None, Pairing::NoBone);
    }
    slipped.len()
}

/// The columns whose ray missed: each gets the depth ratio its paired neighbours predict
/// (Gaussian weights over the start frame's skin), then the bone near that depth (along the
/// column, else the closest point with the checks of [`closest_near`]), else that depth along
/// the column (over an opening). Repeated for `neighbour_rounds` so that wide regions of
/// misses get priors from the pairs found around them; the openings are placed last.
pub(super) fn pair_by_neighbours(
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
/// model's own depth). The nearest columns: its [`ring`].
pub(super) fn convergence_limit(c: &Column, all: &[Column], keep: f64) -> f64 {
    let near = ring(c, all);
    if near.is_empty() {
        return f64::INFINITY;
    }
    let own = scale(c.direction, c.depth);
    let mut limit = f64::INFINITY;
    for (_, o) in near {
        let o = &all[o];
        let edge = sub(o.anchor, c.anchor);
        let closing = dot(sub(scale(o.direction, o.depth), own), edge);
        if closing < 0.0 {
            limit = limit.min((1.0 - keep) * dot(edge, edge) / -closing);
        }
    }
    limit.max(1.0)
}

/// The columns around `c` (their distances at the skin, start frame, and indices into `all`):
/// of the 8 closest skin anchors (a structured grid's ring), those within twice the closest
/// one's distance (not across an opening of the grid).
pub(super) fn ring(c: &Column, all: &[Column]) -> Vec<(f64, usize)> {
    let mut near: Vec<(f64, usize)> = all
        .iter()
        .enumerate()
        .map(|(i, o)| (norm(sub(o.anchor, c.anchor)), i))
        .filter(|(d, _)| *d > 1e-9)
        .collect();
    let k = near.len().min(8);
    if k == 0 {
        return near;
    }
    near.select_nth_unstable_by(k - 1, |a, b| a.0.total_cmp(&b.0));
    near.truncate(k);
    let closest = near.iter().map(|n| n.0).fold(f64::INFINITY, f64::min);
    near.retain(|(d, _)| *d <= 2.0 * closest);
    near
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
