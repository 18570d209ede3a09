//! The midline landmarks from the profile ([`super::profile`]) and the confidences' rules.
//! Lengths are the generic model's (mm) times the start's scale, so that a smaller face is
//! searched over a smaller window.

use std::collections::BTreeMap;

use crate::mesh::Vec3;

use super::super::align::Similarity;
use super::super::closest::SurfaceIndex;
use super::super::vec::dist;
use super::frame::{symmetry_plane, FaceFrame, SymmetryFit};
use super::profile::{
    behind_chord as profile_depth, deepest_between, envelope, lowest_near, midline_cut,
    most_anterior, Feature, ProfilePoint,
};
use super::AutoLandmark;

/// Window about the start's estimate in which the nose tip is searched (model mm, up and down).
const NOSE_WINDOW_MM: f64 = 15.0;
/// The forehead band above the start's nasion where the glabella is searched (model mm).
const GLABELLA_BAND_MM: (f64, f64) = (0.0, 40.0);
/// Window about the start's pogonion (model mm, up and down) in which the chin's most anterior
/// point anchors the chin's outline.
const CHIN_WINDOW_MM: f64 = 12.0;
/// The chin's outline under the pogonion: within this radius and at most this far behind it
/// (model mm).
const CHIN_RADIUS_MM: f64 = 30.0;
const CHIN_BACK_MM: f64 = 15.0;
/// The prominence (mm) at which a profile feature counts as fully defined: the nose's
/// projection out of the chord from nasion to subnasale, the nasion's depth behind the chord
/// pronasale to glabella, the subnasale's behind pronasale to upper lip, the lips' and the
/// chin's protrusions, the stomion's depth between the lips, the menton's drop under the
/// pogonion.
const FULL_PROMINENCE_MM: [(&str, f64); 8] = [
    ("pronasale", 10.0),
    ("nasion", 4.0),
    ("subnasale", 3.0),
    ("labrale_superius", 1.5),
    ("stomion", 1.5),
    ("labrale_inferius", 1.5),
    ("pogonion", 2.0),
    ("menton", 8.0),
];
/// A landmark this far (model mm) from the start's estimate has its confidence halved
/// (Gaussian): faces differ from the generic one by some millimetres, not centimetres.
const HALF_CONFIDENCE_SHIFT_MM: f64 = 10.0;
/// A left-right pair this asymmetric across the symmetry plane (model mm) has its confidence
/// halved (Gaussian).
const HALF_CONFIDENCE_ASYMMETRY_MM: f64 = 6.0;

/// The midline landmarks found, with the frame they were found in.
pub struct Midline {
    pub found: BTreeMap<String, AutoLandmark>,
    pub frame: FaceFrame,
    pub symmetry: SymmetryFit,
}

/// A Gaussian factor that is 1/2 at `half`.
fn falloff(x: f64, half: f64) -> f64 {
    (-(x / half).powi(2) * std::f64::consts::LN_2).exp()
}

fn full_prominence(name: &str) -> f64 {
    FULL_PROMINENCE_MM
        .iter()
        .find(|(n, _)| *n == name)
        .map_or(1.0, |(_, v)| *v)
}

/// The patient's skin vertices in the face's region: the box of the start's landmark estimates
/// (start frame) widened by 15 model mm sideways, 30 up, 10 down, 25 behind and 15 in front.
fn face_points(frame: &FaceFrame, prior: &[Vec3], skin: &SurfaceIndex) -> Vec<Vec3> {
    let s = frame.scale;
    let local: Vec<Vec3> = prior.iter().map(|p| frame.local(*p)).collect();
    let lo = |a: usize| local.iter().map(|l| l[a]).fold(f64::INFINITY, f64::min);
    let hi = |a: usize| local.iter().map(|l| l[a]).fold(f64::NEG_INFINITY, f64::max);
    let half_width = lo(0).abs().max(hi(0).abs()) + 15.0 * s;
    let (up_lo, up_hi) = (lo(1) - 10.0 * s, hi(1) + 30.0 * s);
    let (ant_lo, ant_hi) = (lo(2) - 25.0 * s, hi(2) + 15.0 * s);
    skin.positions()
        .iter()
        .copied()
        .filter(|p| {
            let l = frame.local(*p);
            l[0].abs() <= half_width
                && (up_lo..=up_hi).contains(&l[1])
                && (ant_lo..=ant_hi).contains(&l[2])
        })
        .collect()
}

fn landmark(
    name: &str,
    point: Vec3,
    prominence: f64,
    estimate: Vec3,
    scale: f64,
    rule: &'static str,
) -> (String, AutoLandmark) {
    let defined = (prominence / full_prominence(name)).clamp(0.0, 1.0);
    let near = falloff(dist(point, estimate), HALF_CONFIDENCE_SHIFT_MM * scale);
    (
        name.to_string(),
        AutoLandmark {
            position_mm: point,
            confidence: defined * near,
            rule,
        },
    )
}

/// The lower profile's features between the pronasale (`p`) and the menton, top to bottom:
/// subnasale (concave), labrale superius (convex), stomion (concave), labrale inferius (convex),
/// the mentolabial sulcus (concave, not reported) and the pogonion (convex). Each is the
/// extremum of the profile between its neighbours relative to their chord: the deepest behind
/// it for a concave feature, the most in front for a convex one, which does not depend on the
/// face's tilt as "most anterior" would. Starting from the start's estimates' heights, the
/// features are recomputed in turn until none moves.
const LOWER: [(&str, bool); 6] = [
    ("subnasale", true),
    ("labrale_superius", false),
    ("stomion", true),
    ("labrale_inferius", false),
    ("mentolabial_sulcus", true),
    ("pogonion", false),
];
/// Features of the lower profile are looked for only this far (model mm) above the end of the
/// data's profile when the chin is not in the data.
const CUT_MARGIN_MM: f64 = 5.0;
/// Rounds of the lower profile's alternation.
const LOWER_ROUNDS: usize = 20;

fn lower_features(profile: &[ProfilePoint], starts: &[f64]) -> Option<Vec<Feature>> {
    let last = profile.len().checked_sub(1)?;
    let nearest = |up: f64| {
        (1..last)
            .min_by(|&a, &b| {
                (profile[a].up - up)
                    .abs()
                    .total_cmp(&(profile[b].up - up).abs())
            })
            .unwrap_or(1)
    };
    let mut index: Vec<usize> = std::iter::once(0)
        .chain(starts.iter().map(|&u| nearest(u)))
        .chain(std::iter::once(last))
        .collect();
    // Strictly increasing, so that each feature has its own stretch.
    for k in 1..index.len() {
        index[k] = index[k].max(index[k - 1] + 1);
    }
    let count = starts.len();
    if index[count + 1] > last {
        return None;
    }
    let mut features = vec![
        Feature {
            index: 0,
            prominence_mm: 0.0,
        };
        count
    ];
    for _ in 0..LOWER_ROUNDS {
        let mut moved = false;
        for k in 1..=count {
            let (lo, hi) = (index[k - 1], index[k + 1]);
            let concave = LOWER[k - 1].1;
            let sign = if concave { 1.0 } else { -1.0 };
            let depth: Vec<(usize, f64)> = (lo + 1..hi)
                .map(|i| {
                    (
                        i,
                        sign * profile_depth(&profile[lo], &profile[hi], &profile[i]),
                    )
                })
                .collect();
            let best = depth.iter().copied().max_by(|a, b| a.1.total_cmp(&b.1))?;
            moved |= best.0 != index[k];
            index[k] = best.0;
            features[k - 1] = Feature {
                index: best.0,
                prominence_mm: best.1,
            };
        }
        if !moved {
            break;
        }
    }
    Some(features)
}

/// The envelope index of the subnasale's start (its estimate's height).
fn found_sn(env: &[ProfilePoint], p: usize, height: &dyn Fn(&str) -> f64) -> usize {
    let up = height("subnasale");
    (p + 1..env.len())
        .min_by(|&a, &b| (env[a].up - up).abs().total_cmp(&(env[b].up - up).abs()))
        .unwrap_or(p)
}

/// The lower profile's landmarks ([`LOWER`]) and the menton, put with `put`.
fn put_lower(
    put: &mut dyn FnMut(&str, Vec3, f64, &'static str),
    env: &[ProfilePoint],
    cut: &[ProfilePoint],
    p: usize,
    height: &dyn Fn(&str) -> f64,
    s: f64,
) {
    let reach = CHIN_WINDOW_MM * s;
    let chin = (p + 1..env.len())
        .filter(|&i| (env[i].up - height("pogonion")).abs() <= reach)
        .max_by(|&a, &b| env[a].anterior.total_cmp(&env[b].anterior));
    let me = chin.and_then(|c| lowest_near(cut, &env[c], CHIN_RADIUS_MM * s, CHIN_BACK_MM * s));
    let h = |n: &str| height(n);
    let all_starts = [
        h("subnasale"),
        h("labrale_superius"),
        h("stomion"),
        h("labrale_inferius"),
        0.5 * (h("labrale_inferius") + h("pogonion")),
        h("pogonion"),
    ];
    // Without the chin (a CT cut under the mouth) the profile ends where the data do: only the
    // features whose estimates lie at least CUT_MARGIN_MM above that end are looked for.
    let (profile, starts): (Vec<ProfilePoint>, &[f64]) = match me {
        Some(me) => {
            let mut profile: Vec<ProfilePoint> =
                env[p..].iter().copied().filter(|q| q.up > me.up).collect();
            profile.push(me);
            (profile, &all_starts)
        }
        None => {
            let profile = env[p..].to_vec();
            let end = profile.last().map_or(f64::INFINITY, |q| q.up);
            let count = all_starts
                .iter()
                .take_while(|&&u| u > end + CUT_MARGIN_MM * s)
                .count()
                .min(4);
            (profile, &all_starts[..count])
        }
    };
    if starts.is_empty() {
        return;
    }
    let Some(features) = lower_features(&profile, starts) else {
        return;
    };
    let rules = [
        "deepest midline point behind the chord pronasale to labrale superius",
        "most prominent midline point of the upper lip (in front of the chord subnasale to stomion)",
        "deepest midline point behind the chord between the lips",
        "most prominent midline point of the lower lip (in front of the chord stomion to mentolabial sulcus)",
        "",
        "most prominent midline point of the chin (in front of the chord mentolabial sulcus to menton)",
    ];
    for (k, f) in features.iter().enumerate() {
        if LOWER[k].0 != "mentolabial_sulcus" {
            put(
                LOWER[k].0,
                profile[f.index].point,
                f.prominence_mm,
                rules[k],
            );
        }
    }
    let (Some(me), Some(pog)) = (me, features.get(5)) else {
        return;
    };
    let pog = &profile[pog.index];
    put(
        "menton",
        me.point,
        pog.up - me.up,
        "lowest point of the chin's midline outline",
    );
}

/// The midline landmarks (see [`super::profile`]) on `skin`, from the start's estimates
/// `prior` (model frame) and the start.
pub fn midline(
    prior: &BTreeMap<&str, Vec3>,
    skin: &SurfaceIndex,
    region: Option<crate::mesh::ScannedRegion>,
    start: &Similarity,
) -> crate::Result<Midline> {
    let tip = prior["pronasale"];
    let start_frame = FaceFrame::of_start(start, [0.0, tip[1], tip[2]]);
    let estimates: BTreeMap<&str, Vec3> =
        prior.iter().map(|(n, p)| (*n, start.apply(*p))).collect();
    let all: Vec<Vec3> = estimates.values().copied().collect();
    let inside = |p: &Vec3| region.is_none_or(|r| r.contains(*p));
    let points: Vec<Vec3> = face_points(&start_frame, &all, skin)
        .into_iter()
        .filter(inside)
        .collect();
    let (frame, symmetry) = symmetry_plane(&start_frame, &points, skin);
    let s = frame.scale;
    let height = |name: &str| frame.local(estimates[name])[1];
    let cut: Vec<ProfilePoint> = midline_cut(&frame, skin)
        .into_iter()
        .filter(|p| inside(&p.point))
        .collect();
    let env = envelope(
        &cut,
        height("menton") - 30.0 * s,
        height("nasion") + 50.0 * s,
    );
    let window = |centre: f64, lo: f64, hi: f64| -> std::ops::Range<usize> {
        let inside: Vec<usize> = (0..env.len())
            .filter(|&i| env[i].up >= centre + lo && env[i].up <= centre + hi)
            .collect();
        inside.first().copied().unwrap_or(0)..inside.last().map_or(0, |l| l + 1)
    };
    let mut found = BTreeMap::new();
    let mut put = |name: &str, point: Vec3, prominence: f64, rule: &'static str| {
        let (k, v) = landmark(name, point, prominence, estimates[name], s, rule);
        found.insert(k, v);
    };
    let nose_reach = NOSE_WINDOW_MM * s;
    let p = most_anterior(&env, window(height("pronasale"), -nose_reach, nose_reach));
    let band = window(
        height("nasion"),
        GLABELLA_BAND_MM.0 * s,
        GLABELLA_BAND_MM.1 * s,
    );
    // The glabella: the forehead's point most in front of the chord from the nose tip to the
    // band's top (the forehead slopes back, so "most anterior" would take the band's bottom,
    // which may lie under the nasion).
    let g = p.zip(band.clone().next()).and_then(|(p, top)| {
        band.clone().min_by(|&a, &b| {
            profile_depth(&env[p], &env[top], &env[a])
                .total_cmp(&profile_depth(&env[p], &env[top], &env[b]))
        })
    });
    let n = p.zip(g).and_then(|(p, g)| deepest_between(&env, g, p));
    if let Some(p) = p {
        put_lower(&mut put, &env, &cut, p, &height, s);
    }
    if let (Some(p), Some(n)) = (p, n) {
        // The nose's projection out of the chord from the nasion to the subnasale, or to the
        // profile 15 model mm under the tip when there is none.
        let sn = found_sn(&env, p, &height);
        let projection = deepest_between(&[env[n.index], env[p], env[sn]], 0, 2)
            .map_or(0.0, |f| (-f.prominence_mm).max(0.0));
        put(
            "pronasale",
            env[p].point,
            projection,
            "most anterior point of the nose on the midline profile",
        );
        put(
            "nasion",
            env[n.index].point,
            n.prominence_mm,
            "deepest midline point behind the chord pronasale to glabella",
        );
    }
    Ok(Midline {
        found,
        frame,
        symmetry,
    })
}

/// Scales the confidence of each left-right pair by its asymmetry across the symmetry plane.
pub fn symmetry_confidence(found: &mut BTreeMap<String, AutoLandmark>, frame: &FaceFrame) {
    for stem in ["endocanthion", "exocanthion", "cheilion"] {
        let (left, right) = (format!("{stem}_left"), format!("{stem}_right"));
        let (Some(l), Some(r)) = (found.get(&left), found.get(&right)) else {
            continue;
        };
        let asymmetry = dist(frame.mirror(l.position_mm), r.position_mm);
        let factor = falloff(asymmetry, HALF_CONFIDENCE_ASYMMETRY_MM * frame.scale);
        for name in [&left, &right] {
            if let Some(x) = found.get_mut(name) {
                x.confidence *= factor;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_falloff_is_one_half_at_its_half_distance() {
        assert!((falloff(3.0, 3.0) - 0.5).abs() < 1e-12);
        assert!((falloff(0.0, 3.0) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn the_lower_profile_alternation_finds_the_lips_on_a_tilted_profile() {
        // A profile sloping back 0.4 mm per mm down (a tilted face), with the lips' bumps and the
        // fissure between them: top to bottom tip, subnasale, upper lip, fissure, lower lip,
        // sulcus, chin, menton.
        let shape = [
            (0.0, 0.0),
            (-10.0, -14.0),
            (-18.0, -13.0),
            (-22.0, -17.0),
            (-26.0, -14.0),
            (-34.0, -19.0),
            (-44.0, -15.0),
            (-56.0, -30.0),
        ];
        let mut profile = Vec::new();
        for w in shape.windows(2) {
            for k in 0..8 {
                let t = k as f64 / 8.0;
                let up = w[0].0 + t * (w[1].0 - w[0].0);
                let anterior = w[0].1 + t * (w[1].1 - w[0].1) + 0.4 * up;
                profile.push(ProfilePoint {
                    up,
                    anterior,
                    point: [0.0; 3],
                });
            }
        }
        let (up, anterior) = shape[7];
        profile.push(ProfilePoint {
            up,
            anterior: anterior + 0.4 * up,
            point: [0.0; 3],
        });
        let f = lower_features(&profile, &[-12.0, -20.0, -23.0, -28.0, -38.0, -40.0]).unwrap();
        let heights: Vec<f64> = f.iter().map(|f| profile[f.index].up).collect();
        assert_eq!(
            heights,
            vec![-10.0, -18.0, -22.0, -26.0, -34.0, -44.0],
            "{f:?}"
        );
        assert!(f.iter().all(|f| f.prominence_mm > 0.0), "{f:?}");
    }
}
