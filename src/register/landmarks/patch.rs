//! The landmarks off the midline: the model's skin around the landmark (the eye's corner, the
//! mouth's corner and their surroundings) matched to the patient's skin by a rigid ICP from the
//! start, the landmark carried along and put on the skin. Units: mm.

use crate::mesh::{TriSurface, Vec3};

use super::super::align::{icp, Similarity};
use super::super::closest::SurfaceIndex;
use super::super::vec::{dist, scale};
use super::frame::FaceFrame;
use super::AutoLandmark;

/// The model's skin within this radius of the landmark (model mm) is matched.
const PATCH_RADIUS_MM: f64 = 15.0;
/// Fewest model skin points a patch must have.
const MIN_PATCH_POINTS: usize = 20;
/// Points sampled on each of the model's skin triangles (its corners, edge midpoints and
/// centroid), so that a coarse model still gives a dense patch.
const BARYCENTRIC: [[f64; 3]; 7] = [
    [1.0, 0.0, 0.0],
    [0.0, 1.0, 0.0],
    [0.0, 0.0, 1.0],
    [0.5, 0.5, 0.0],
    [0.0, 0.5, 0.5],
    [0.5, 0.0, 0.5],
    [1.0 / 3.0, 1.0 / 3.0, 1.0 / 3.0],
];
/// ICP iterations and the fraction of the nearest pairs each keeps.
const ITERATIONS: usize = 40;
const KEEP: f64 = 0.9;
/// A patch matched with this root mean square residual (mm) has its confidence halved
/// (Gaussian): a scan's noise is a fraction of a millimetre.
const HALF_CONFIDENCE_RMS_MM: f64 = 1.5;
/// A landmark carried this far (model mm) from the start's estimate has its confidence halved.
const HALF_CONFIDENCE_SHIFT_MM: f64 = 10.0;

fn falloff(x: f64, half: f64) -> f64 {
    (-(x / half).powi(2) * std::f64::consts::LN_2).exp()
}

/// The landmark `name` at `model_point` (model frame) matched onto `skin`: see the module.
pub fn matched(
    name: &str,
    model_point: Vec3,
    model_skin: &TriSurface,
    skin: &SurfaceIndex,
    start: &Similarity,
) -> crate::Result<AutoLandmark> {
    let s = start.scale;
    // The patch at the patient's size, so that the ICP is rigid.
    let mut patch: Vec<Vec3> = Vec::new();
    for t in &model_skin.triangles {
        let corners = t.map(|v| model_skin.positions[v as usize]);
        for w in BARYCENTRIC {
            let p = [0, 1, 2].map(|a| (0..3).map(|k| w[k] * corners[k][a]).sum::<f64>());
            if dist(p, model_point) <= PATCH_RADIUS_MM {
                patch.push(scale(p, s));
            }
        }
    }
    if patch.len() < MIN_PATCH_POINTS {
        return Err(crate::Error::Invalid(format!(
            "automatic landmarks: the model has {} skin points within {PATCH_RADIUS_MM} mm of '{name}' ({MIN_PATCH_POINTS} needed); rebuild the model finer",
            patch.len()
        )));
    }
    let rigid = Similarity {
        scale: 1.0,
        ..*start
    };
    let outcome = icp(&patch, skin, rigid, ITERATIONS, false, KEEP)?;
    let estimate = start.apply(model_point);
    let carried = outcome.transform.apply(scale(model_point, s));
    let on_skin = skin.closest(carried).point;
    let confidence = falloff(outcome.rms_mm, HALF_CONFIDENCE_RMS_MM)
        * falloff(dist(on_skin, estimate), HALF_CONFIDENCE_SHIFT_MM * s);
    Ok(AutoLandmark {
        position_mm: on_skin,
        confidence,
        rule: "the model's skin around it matched to the patient's by rigid ICP from the start",
    })
}

/// The medial canthus's window about the matched endocanthion (model mm: sideways, up and down,
/// in depth either way).
const CANTHUS_WINDOW_MM: [f64; 3] = [8.0, 6.0, 20.0];

/// Spacing of the rays cast from the front over the canthus's window (model mm).
const RAY_STEP_MM: f64 = 0.5;

/// The endocanthion refined on the skin: the deepest point (the least anterior, in the face's
/// frame) of the outer skin, as rays cast backwards from in front of the face first meet it,
/// within [`CANTHUS_WINDOW_MM`] of the matched point: the medial corner of the eye is the bottom
/// of the hollow between the nose's side and the eyeball. Only the outer skin counts (a CT's
/// skin surface also lines the orbits' and the nose's air spaces behind it). `None` when no ray
/// meets the skin within the window.
pub fn deepest_near(frame: &FaceFrame, skin: &SurfaceIndex, around: Vec3) -> Option<Vec3> {
    let centre = frame.local(around);
    let window = CANTHUS_WINDOW_MM.map(|w| w * frame.scale);
    let step = RAY_STEP_MM * frame.scale;
    let back = [0, 1, 2].map(|a| -frame.anterior[a]);
    let steps = |half: f64| (-(half / step) as i64)..=((half / step) as i64);
    let mut best: Option<(f64, Vec3)> = None;
    for i in steps(window[0]) {
        for j in steps(window[1]) {
            let origin = frame.world([
                centre[0] + i as f64 * step,
                centre[1] + j as f64 * step,
                centre[2] + window[2],
            ]);
            let Some((t, _)) = skin.first_hit(origin, back, 0.0, 2.0 * window[2]) else {
                continue;
            };
            let depth = window[2] - t;
            if best.is_none_or(|b| depth < b.0) {
                best = Some((depth, [0, 1, 2].map(|a| origin[a] + t * back[a])));
            }
        }
    }
    best.map(|b| b.1)
}
