//! The midline profile: the patient's skin cut by the face's symmetry plane, its front envelope,
//! and the soft-tissue landmarks on it (the anthropometric definitions, in the face's frame):
//!
//! * pronasale: the most anterior point of the nose;
//! * nasion: the deepest point of the profile behind the chord from the pronasale to the
//!   forehead's most anterior point above it (the glabella);
//! * labrale superius, labrale inferius, pogonion: the most prominent points of the upper lip,
//!   the lower lip and the chin (in front of the chord between their neighbouring concavities);
//! * subnasale: the deepest point behind the chord pronasale to labrale superius (the corner
//!   where the columella meets the lip);
//! * stomion: the deepest point behind the chord between the lips (the fissure);
//! * menton: the lowest point of the chin's outline (the cut's points under the pogonion).
//!
//! Each comes with its prominence (mm): how far the feature stands out of the chord or its
//! surroundings, against which the confidence is judged. Units: mm, the face's frame.

use crate::mesh::Vec3;

use super::super::closest::SurfaceIndex;
use super::frame::FaceFrame;

/// Height of the envelope's bins (mm).
const BIN_MM: f64 = 0.5;
/// Half-width of the envelope's smoothing (bins): a 1.5 mm moving median.
const SMOOTH_BINS: usize = 1;

/// One point of the profile: height (up), depth (anterior) in the face frame, and the skin point.
#[derive(Clone, Copy, Debug)]
pub struct ProfilePoint {
    pub up: f64,
    pub anterior: f64,
    pub point: Vec3,
}

/// The cut of the skin by the symmetry plane: every crossing of a triangle's edge with it.
pub fn midline_cut(frame: &FaceFrame, skin: &SurfaceIndex) -> Vec<ProfilePoint> {
    let positions = skin.positions();
    let side: Vec<f64> = positions.iter().map(|p| frame.local(*p)[0]).collect();
    let mut out = Vec::new();
    for t in skin.triangles() {
        for k in 0..3 {
            let (a, b) = (t[k] as usize, t[(k + 1) % 3] as usize);
            // Each edge is seen from its two triangles; take it once.
            if a > b || (side[a] > 0.0) == (side[b] > 0.0) {
                continue;
            }
            let w = side[a] / (side[a] - side[b]);
            let p = [0, 1, 2].map(|i| positions[a][i] + w * (positions[b][i] - positions[a][i]));
            let l = frame.local(p);
            out.push(ProfilePoint {
                up: l[1],
                anterior: l[2],
                point: p,
            });
        }
    }
    out
}

/// The front envelope of the cut between heights `lo` and `hi`: per `BIN_MM` bin the most
/// anterior point, top to bottom, its depth smoothed by a moving median; empty bins are skipped.
pub fn envelope(cut: &[ProfilePoint], lo: f64, hi: f64) -> Vec<ProfilePoint> {
    let bins = ((hi - lo) / BIN_MM).ceil().max(0.0) as usize;
    let mut best: Vec<Option<ProfilePoint>> = vec![None; bins];
    for p in cut {
        if p.up < lo || p.up >= hi {
            continue;
        }
        let b = (((hi - p.up) / BIN_MM) as usize).min(bins.saturating_sub(1));
        if best[b].is_none_or(|q| p.anterior > q.anterior) {
            best[b] = Some(*p);
        }
    }
    let raw: Vec<ProfilePoint> = best.into_iter().flatten().collect();
    (0..raw.len())
        .map(|i| {
            let from = i.saturating_sub(SMOOTH_BINS);
            let to = (i + SMOOTH_BINS + 1).min(raw.len());
            let mut depths: Vec<f64> = raw[from..to].iter().map(|p| p.anterior).collect();
            depths.sort_by(f64::total_cmp);
            ProfilePoint {
                anterior: depths[depths.len() / 2],
                ..raw[i]
            }
        })
        .collect()
}

/// A feature found on the profile: its index in the envelope and its prominence (mm).
#[derive(Clone, Copy, Debug)]
pub struct Feature {
    pub index: usize,
    pub prominence_mm: f64,
}

/// The most anterior point of `env[range]`.
pub fn most_anterior(env: &[ProfilePoint], range: std::ops::Range<usize>) -> Option<usize> {
    range
        .filter(|&i| i < env.len())
        .max_by(|&a, &b| env[a].anterior.total_cmp(&env[b].anterior))
}

/// Depth of `q` behind the chord from `a` to `b` in the (up, anterior) plane (mm; positive
/// behind, i.e. toward the head).
pub fn behind_chord(a: &ProfilePoint, b: &ProfilePoint, q: &ProfilePoint) -> f64 {
    let (du, da) = (b.up - a.up, b.anterior - a.anterior);
    let length = (du * du + da * da).sqrt().max(1e-9);
    // The chord's anterior normal in the plane: (-da, du) or its opposite, whichever points
    // forward.
    let (nu, na) = if du >= 0.0 { (-da, du) } else { (da, -du) };
    -((q.up - a.up) * nu + (q.anterior - a.anterior) * na) / length
}

/// The deepest point strictly between envelope indices `a` and `b` behind their chord.
pub fn deepest_between(env: &[ProfilePoint], a: usize, b: usize) -> Option<Feature> {
    let (a, b) = (a.min(b), a.max(b));
    (a + 1..b)
        .map(|i| Feature {
            index: i,
            prominence_mm: behind_chord(&env[a], &env[b], &env[i]),
        })
        .max_by(|x, y| x.prominence_mm.total_cmp(&y.prominence_mm))
}

/// The lowest point of the cut within `radius` of `centre` (a point of the profile) and not more
/// than `back` mm behind it: the chin's outline under the pogonion.
pub fn lowest_near(
    cut: &[ProfilePoint],
    centre: &ProfilePoint,
    radius: f64,
    back: f64,
) -> Option<ProfilePoint> {
    cut.iter()
        .filter(|p| {
            let (du, da) = (p.up - centre.up, p.anterior - centre.anterior);
            du <= 0.0 && da >= -back && (du * du + da * da).sqrt() <= radius
        })
        .min_by(|a, b| a.up.total_cmp(&b.up))
        .copied()
}
