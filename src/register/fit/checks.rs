//! What the fit did not optimise, measured after it, and the fit's status from those figures.
//!
//! The skin distance the fit leads with is measured against the surface the elastic step
//! projected the skin nodes onto, so it is near zero whatever happened. These checks look at
//! the patient's own anatomy where the fit put the face:
//!
//! * **Mirror symmetry.** A face is nearly symmetric about its mid-sagittal plane. The generic
//!   model is exactly symmetric, so the fitted model carries that plane (the mid-points and
//!   directions of its mirrored skin-node pairs). The patient's skin under the fitted face,
//!   mirrored in that plane, must lie close to the patient's skin again. A face placed on the side
//!   of a head, tilted or turned, mirrors onto air or into the head.
//! * **The nose.** The patient's skin at the fitted pronasale must project in front of the skin
//!   around it, as a nose does.
//!
//! [`assess`] turns these, the patient's skin to the model over the face, the start's scale and
//! the elements' validity into `ok`, `doubtful` or `failed` with its reasons. Units: mm.

use std::collections::HashMap;

use crate::mesh::{Landmarks, Vec3};
use crate::register::closest::SurfaceIndex;
use crate::register::qa::{DistanceStats, QaReport};
use crate::register::vec::{add, dot, norm, scale, sub};

/// The fit's verdict.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FitStatus {
    /// Every check within its limit.
    #[default]
    Ok,
    /// A check near its limit: look at the fit (the QA VTU) before using it.
    Doubtful,
    /// A gross misplacement or an invalid mesh: do not use the fitted model.
    Failed,
}

/// The checks' figures, written in the report as `anatomy_checks`.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct AnatomyChecks {
    /// The patient's skin vertices under the fitted face (within 3 mm of the model's skin),
    /// mirrored in the fitted model's mid-sagittal plane: their distance to the patient's skin
    /// (mm). `None` when the model has no mirrored node pairs or no patient skin lies under it.
    pub mirrored_skin_distance_mm: Option<MirrorDistance>,
    /// How far the patient's skin at the fitted pronasale lies in front of the mean of the
    /// patient's skin 25 to 40 mm around it, along the fitted face's forward direction (mm); a
    /// nose projects 15 to 35 mm. `None` when the model has no pronasale.
    pub nose_projection_mm: Option<f64>,
}

/// Median and 90th percentile of the mirrored distances, and how many were measured.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct MirrorDistance {
    pub p50: f64,
    pub p90: f64,
    pub count: usize,
}

/// Limits of [`assess`]: above `doubtful` a figure makes the fit doubtful, above `failed` failed.
#[derive(Clone, Copy, Debug)]
pub struct Limit {
    pub doubtful: f64,
    pub failed: f64,
}

/// The patient's skin to the model over the face, 95th percentile (mm): twice the 1.5 mm a good
/// fit reaches is a misfit.
pub const REVERSE_P95_MM: Limit = Limit {
    doubtful: 1.5,
    failed: 3.0,
};
/// The same, maximum (mm).
pub const REVERSE_MAX_MM: Limit = Limit {
    doubtful: 3.0,
    failed: 10.0,
};
/// The 90th percentile distance of the mirrored skin (mm). Faces are asymmetric by a few
/// millimetres over most of their surface; a face mirrored about a wrong plane puts its nose,
/// eyes or mouth a centimetre or more off (the median stays small over the smooth parts, which
/// mirror onto a nearby piece of skin, so the check reads the upper tail).
pub const MIRROR_P90_MM: Limit = Limit {
    doubtful: 5.0,
    failed: 10.0,
};
/// The smallest nose projection (mm) below which no nose stands where the fit put the
/// pronasale (doubtful below 10, failed below 5).
pub const NOSE_PROJECTION_MM: Limit = Limit {
    doubtful: 10.0,
    failed: 5.0,
};
/// The scale of a start without landmarks: adult heads differ from the generic one by about
/// 15 % in size; beyond 25 % the start has fitted something else.
pub const START_SCALE: Limit = Limit {
    doubtful: 0.15,
    failed: 0.25,
};

/// Patient skin within this distance of the fitted model's skin is "under the face" (mm).
const UNDER_FACE_MM: f64 = 3.0;

/// The checks of the module doc on a fitted mesh: `original` and `fitted` are the node
/// positions before and after the fit, `skin_nodes` the model's skin nodes, `model_landmarks`
/// the model's landmarks in its own frame.
pub fn anatomy_checks(
    original: &[Vec3],
    fitted: &[Vec3],
    skin_nodes: &[u32],
    model_landmarks: Option<&Landmarks>,
    patient_skin: &SurfaceIndex,
    model_skin: &SurfaceIndex,
) -> AnatomyChecks {
    let plane = mirror_plane(original, fitted, skin_nodes);
    let mirrored_skin_distance_mm =
        plane.and_then(|plane| mirrored_distance(plane, patient_skin, model_skin));
    let nose_projection_mm = model_landmarks
        .and_then(|l| l.get("pronasale"))
        .and_then(|tip| nearest_node(original, skin_nodes, tip))
        .zip(plane)
        .map(|(tip, plane)| nose_projection(fitted[tip as usize], plane, fitted, patient_skin));
    AnatomyChecks {
        mirrored_skin_distance_mm,
        nose_projection_mm,
    }
}

/// A plane through `point` with unit `normal`.
#[derive(Clone, Copy, Debug)]
struct Plane {
    point: Vec3,
    normal: Vec3,
}

impl Plane {
    fn mirror(&self, p: Vec3) -> Vec3 {
        let d = dot(sub(p, self.point), self.normal);
        sub(p, scale(self.normal, 2.0 * d))
    }
}

/// The fitted model's mid-sagittal plane: the generic model is symmetric about its x = 0 plane,
/// so each skin node off it has a partner at its mirror image. After the fit the pairs'
/// mid-points lie on the face's mid-plane and their differences point across it.
fn mirror_plane(original: &[Vec3], fitted: &[Vec3], skin_nodes: &[u32]) -> Option<Plane> {
    let key = |p: Vec3| p.map(|x| (x * 1000.0).round() as i64);
    let by_position: HashMap<[i64; 3], u32> = skin_nodes
        .iter()
        .map(|&v| (key(original[v as usize]), v))
        .collect();
    let mut across = [0.0; 3];
    let mut middle = [0.0; 3];
    let mut pairs = 0usize;
    for &v in skin_nodes {
        let p = original[v as usize];
        if p[0] <= 0.5 {
            continue;
        }
        let Some(&partner) = by_position.get(&key([-p[0], p[1], p[2]])) else {
            continue;
        };
        let (a, b) = (fitted[v as usize], fitted[partner as usize]);
        let d = sub(a, b);
        let length = norm(d);
        if length > 0.0 {
            across = add(across, scale(d, 1.0 / length));
            middle = add(middle, scale(add(a, b), 0.5));
            pairs += 1;
        }
    }
    let length = norm(across);
    (pairs >= 10 && length > 0.0).then(|| Plane {
        point: scale(middle, 1.0 / pairs as f64),
        normal: scale(across, 1.0 / length),
    })
}

fn mirrored_distance(
    plane: Plane,
    patient_skin: &SurfaceIndex,
    model_skin: &SurfaceIndex,
) -> Option<MirrorDistance> {
    use rayon::prelude::*;
    let mut d: Vec<f64> = patient_skin
        .positions()
        .par_iter()
        .filter(|p| model_skin.closest(**p).distance <= UNDER_FACE_MM)
        .map(|p| patient_skin.closest(plane.mirror(*p)).distance)
        .collect();
    if d.is_empty() {
        return None;
    }
    d.sort_by(f64::total_cmp);
    let at = |q: f64| d[((q * d.len() as f64) as usize).min(d.len() - 1)];
    Some(MirrorDistance {
        p50: at(0.5),
        p90: at(0.9),
        count: d.len(),
    })
}

fn nearest_node(positions: &[Vec3], nodes: &[u32], target: Vec3) -> Option<u32> {
    nodes.iter().copied().min_by(|&a, &b| {
        let da = norm(sub(positions[a as usize], target));
        let db = norm(sub(positions[b as usize], target));
        da.total_cmp(&db)
    })
}

/// The automatic landmarks against the fitted model's landmarks of the same names, written in
/// the report as `automatic_landmarks_to_model`: those the start did not use (all of a volume's;
/// a surface's unconfident ones) are held out, a check of the fit's correspondence that its skin
/// distances cannot give (a face slid along the skin keeps them near zero).
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct LandmarkAgreement {
    /// By landmark: the distance (mm) and whether the start was fitted to it.
    pub landmarks: std::collections::BTreeMap<String, LandmarkDistance>,
    /// Median and largest distance of the held-out ones (mm); `None` when none is held out.
    pub held_out_median_mm: Option<f64>,
    pub held_out_max_mm: Option<f64>,
    pub held_out_count: usize,
}

/// One automatic landmark's distance to the fitted model's (mm).
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct LandmarkDistance {
    pub distance_mm: f64,
    pub confidence: f64,
    pub used_by_start: bool,
}

/// [`LandmarkAgreement`] of a fit: `original` and `fitted` are the node positions before and
/// after it, `skin_nodes` the model's skin nodes (its landmarks lie on them), `used_by_start`
/// whether the confident automatic landmarks were the start.
pub fn landmark_agreement(
    auto: &crate::register::landmarks::AutoLandmarks,
    model_landmarks: &Landmarks,
    original: &[Vec3],
    fitted: &[Vec3],
    skin_nodes: &[u32],
    used_by_start: bool,
) -> LandmarkAgreement {
    let mut out = LandmarkAgreement::default();
    let mut held_out = Vec::new();
    for (name, found) in &auto.landmarks {
        let Some(node) = model_landmarks
            .get(name)
            .and_then(|at| nearest_node(original, skin_nodes, at))
        else {
            continue;
        };
        let used = used_by_start && found.confidence >= crate::register::landmarks::CONFIDENT;
        let distance_mm = norm(sub(fitted[node as usize], found.position_mm));
        if !used {
            held_out.push(distance_mm);
        }
        out.landmarks.insert(
            name.clone(),
            LandmarkDistance {
                distance_mm,
                confidence: found.confidence,
                used_by_start: used,
            },
        );
    }
    held_out.sort_by(f64::total_cmp);
    out.held_out_count = held_out.len();
    out.held_out_median_mm = (!held_out.is_empty()).then(|| held_out[(held_out.len() - 1) / 2]);
    out.held_out_max_mm = held_out.last().copied();
    out
}

/// The patient's skin point nearest the fitted pronasale, in front of the mean of the patient's
/// skin 25 to 40 mm from it, along the face's forward direction: the direction in the mid-plane
/// from the fitted skin's centroid to the tip.
fn nose_projection(tip: Vec3, plane: Plane, fitted: &[Vec3], patient_skin: &SurfaceIndex) -> f64 {
    let on_skin = patient_skin.closest(tip).point;
    let centroid = scale(
        fitted.iter().fold([0.0; 3], |acc, p| add(acc, *p)),
        1.0 / fitted.len().max(1) as f64,
    );
    let towards_tip = sub(tip, centroid);
    let forward = sub(
        towards_tip,
        scale(plane.normal, dot(towards_tip, plane.normal)),
    );
    let length = norm(forward);
    if length == 0.0 {
        return 0.0;
    }
    let forward = scale(forward, 1.0 / length);
    let ring: Vec<Vec3> = patient_skin
        .positions()
        .iter()
        .copied()
        .filter(|p| (25.0..=40.0).contains(&norm(sub(*p, on_skin))))
        .collect();
    if ring.is_empty() {
        return 0.0;
    }
    let mean = scale(
        ring.iter().fold([0.0; 3], |acc, p| add(acc, *p)),
        1.0 / ring.len() as f64,
    );
    dot(sub(on_skin, mean), forward)
}

/// The status of a fit from its report (see the module doc) and the reasons, each naming the
/// figure and its limit.
pub fn assess(report: &QaReport) -> (FitStatus, Vec<String>) {
    let mut verdict = Verdict::default();
    if report.jacobian_after_repair.non_positive > 0 {
        verdict.fail(format!(
            "{} elements are inverted after the repair: the mesh cannot be solved",
            report.jacobian_after_repair.non_positive
        ));
    } else if report.jacobian_after_repair.below_threshold > 0 {
        verdict.doubt(format!(
            "{} elements remain below the scaled Jacobian threshold after the repair",
            report.jacobian_after_repair.below_threshold
        ));
    }
    if let Some(start) = &report.start_transform {
        verdict.above(
            (start.transform.scale - 1.0).abs(),
            START_SCALE,
            &format!(
                "the start without landmarks scaled the generic model by {:.2}",
                start.transform.scale
            ),
            "times the generic head's size off 1",
        );
        if let Some(search) = start.search.as_ref().filter(|s| !s.orientation_certain) {
            verdict.doubt(format!(
                "the face's orientation is not certain without landmarks (its two-way face distance p95 {:.1} mm; the best other orientation {}): fit with landmarks",
                search.two_way_face_mm.p95,
                match (&search.runner_up_two_way_face_mm, search.runner_up_angle_deg) {
                    (Some(r), Some(angle)) => format!("{angle:.0} degrees away, {:.1} mm", r.p95),
                    _ => "none".into(),
                }
            ));
        }
    }
    // Only for a surface searched in an unknown frame (a volume's frame is declared, and a CT's
    // cut may leave the lower face's landmarks out).
    let searched = report.start == "orientation_search_icp";
    if let Some(auto) = report
        .automatic_landmarks
        .as_ref()
        .filter(|a| searched && !a.confident)
    {
        let confident = auto
            .landmarks
            .values()
            .filter(|l| l.confidence >= crate::register::landmarks::CONFIDENT)
            .count();
        verdict.doubt(format!(
            "only {confident} of the {} automatic facial landmarks are confident ({} needed): the face's features were not all found where the start put the face; fit with landmarks",
            auto.landmarks.len(),
            crate::register::landmarks::MIN_CONFIDENT
        ));
    }
    if let Some(reverse) = &report.patient_skin_to_model {
        reverse_checks(&mut verdict, &reverse.distance_mm);
    }
    if let Some(mirror) = &report.anatomy_checks.mirrored_skin_distance_mm {
        verdict.above(
            mirror.p90,
            MIRROR_P90_MM,
            &format!(
                "the patient's skin under the face, mirrored in the fitted face's mid-plane, lies {:.1} mm (p90) from the patient's skin",
                mirror.p90
            ),
            "mm",
        );
    }
    if let Some(projection) = report.anatomy_checks.nose_projection_mm {
        verdict.below(
            projection,
            NOSE_PROJECTION_MM,
            &format!(
                "the patient's skin at the fitted nose tip projects {projection:.1} mm in front of the skin around it"
            ),
            "mm",
        );
    }
    verdict.finish()
}

fn reverse_checks(verdict: &mut Verdict, distance: &DistanceStats) {
    if distance.count == 0 {
        verdict.fail(
            "no patient skin lies under the fitted face: the face is not on the patient".into(),
        );
        return;
    }
    verdict.above(
        distance.p95,
        REVERSE_P95_MM,
        &format!(
            "the patient's skin to the model over the face: p95 {:.2} mm",
            distance.p95
        ),
        "mm",
    );
    verdict.above(
        distance.max,
        REVERSE_MAX_MM,
        &format!(
            "the patient's skin to the model over the face: max {:.2} mm",
            distance.max
        ),
        "mm",
    );
}

#[derive(Default)]
struct Verdict {
    status: FitStatus,
    reasons: Vec<String>,
}

impl Verdict {
    fn fail(&mut self, reason: String) {
        self.status = FitStatus::Failed;
        self.reasons.push(reason);
    }

    fn doubt(&mut self, reason: String) {
        if self.status == FitStatus::Ok {
            self.status = FitStatus::Doubtful;
        }
        self.reasons.push(reason);
    }

    fn above(&mut self, value: f64, limit: Limit, what: &str, unit: &str) {
        if value > limit.failed {
            self.fail(format!("{what} (failed above {} {unit})", limit.failed));
        } else if value > limit.doubtful {
            self.doubt(format!("{what} (doubtful above {} {unit})", limit.doubtful));
        }
    }

    fn below(&mut self, value: f64, limit: Limit, what: &str, unit: &str) {
        if value < limit.failed {
            self.fail(format!("{what} (failed below {} {unit})", limit.failed));
        } else if value < limit.doubtful {
            self.doubt(format!("{what} (doubtful below {} {unit})", limit.doubtful));
        }
    }

    fn finish(self) -> (FitStatus, Vec<String>) {
        (self.status, self.reasons)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A symmetric half-cylinder "face" in the model frame (x left, y up, z forward) with a nose.
    fn symmetric_face() -> (Vec<Vec3>, Vec<u32>) {
        let mut points = Vec::new();
        for i in -20..=20 {
            for j in -20..=20 {
                let (x, y) = (i as f64 * 3.0, j as f64 * 3.0);
                let nose = 20.0 * (-(x * x + y * y) / 200.0).exp();
                points.push([x, y, nose - x * x / 120.0]);
            }
        }
        let nodes = (0..points.len() as u32).collect();
        (points, nodes)
    }

    fn surface_of(points: &[Vec3]) -> SurfaceIndex {
        let n = 41u32;
        let mut triangles = Vec::new();
        for i in 0..n - 1 {
            for j in 0..n - 1 {
                let a = i * n + j;
                triangles.push([a, a + n, a + 1]);
                triangles.push([a + 1, a + n, a + n + 1]);
            }
        }
        SurfaceIndex::new(&crate::mesh::TriSurface {
            positions: points.to_vec(),
            triangles,
            ..Default::default()
        })
        .unwrap()
    }

    #[test]
    fn a_face_on_itself_is_symmetric_and_has_a_nose() {
        let (points, nodes) = symmetric_face();
        let skin = surface_of(&points);
        let landmarks = Landmarks {
            names: vec!["pronasale".into()],
            positions: vec![[0.0, 0.0, 20.0]],
        };
        let checks = anatomy_checks(&points, &points, &nodes, Some(&landmarks), &skin, &skin);
        let mirror = checks.mirrored_skin_distance_mm.unwrap();
        assert!(mirror.p90 < 1e-6, "{mirror:?}");
        let nose = checks.nose_projection_mm.unwrap();
        assert!(nose > 15.0, "{nose}");
    }

    #[test]
    fn a_face_placed_off_its_mid_plane_is_not() {
        let (points, nodes) = symmetric_face();
        let skin = surface_of(&points);
        // The model's face moved 30 mm sideways onto the patient's face: its mid-plane is
        // 30 mm off the patient's and its nose tip on the patient's cheek.
        let fitted: Vec<Vec3> = points
            .iter()
            .map(|p| {
                let x = p[0] + 30.0;
                [x, p[1], skin_height(x, p[1])]
            })
            .collect();
        let model_skin = surface_of(&fitted);
        let landmarks = Landmarks {
            names: vec!["pronasale".into()],
            positions: vec![[0.0, 0.0, 20.0]],
        };
        let checks = anatomy_checks(
            &points,
            &fitted,
            &nodes,
            Some(&landmarks),
            &skin,
            &model_skin,
        );
        let mirror = checks.mirrored_skin_distance_mm.unwrap();
        assert!(mirror.p90 > MIRROR_P90_MM.failed, "{mirror:?}");
        let nose = checks.nose_projection_mm.unwrap();
        assert!(nose < NOSE_PROJECTION_MM.failed, "{nose}");
    }

    fn skin_height(x: f64, y: f64) -> f64 {
        20.0 * (-(x * x + y * y) / 200.0).exp() - x * x / 120.0
    }

    #[test]
    fn the_verdict_takes_the_worst_check() {
        let mut report = QaReport::default();
        assert_eq!(assess(&report).0, FitStatus::Ok);
        report.anatomy_checks.nose_projection_mm = Some(8.0);
        assert_eq!(assess(&report).0, FitStatus::Doubtful);
        report.jacobian_after_repair.non_positive = 2;
        let (status, reasons) = assess(&report);
        assert_eq!(status, FitStatus::Failed);
        assert_eq!(reasons.len(), 2, "{reasons:?}");
        assert!(reasons[0].contains("inverted"), "{reasons:?}");
    }
}
