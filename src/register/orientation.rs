//! The global start without landmarks: which way the face looks and where it is, found from the
//! patient's skin itself, and how sure that is.
//!
//! A 3D camera's surface comes in any frame, so the orientation is searched: the 24 rotations of
//! the cube group (the data's own axes, in any order and sense) and the 24 that put the model's
//! principal axes on the patient's (in any order and sense). For each, the model is turned, its
//! nose tip put on the patient's most extreme point along the turned anterior axis, and trimmed
//! ICP with scaling fits it ([`super::align::icp`]). Every result is scored by its two-way face
//! distance ([`TwoWayDistance`]): what trimmed ICP ignores (the part of the model hanging off the
//! patient, the patient's surface under the model that it does not explain, a nose in the air)
//! is what tells a face from the side of a head. The four best distinct orientations are refined
//! from perturbed starts ([`PERTURB_DEG`] about each axis; ICP finds the shift), the best by the
//! score is kept and polished by ICP on both directions' pairs, the score's own terms (trimmed
//! ICP alone shrinks the model and stops where its start decides).
//!
//! A volume (CT, MRI) declares its patient frame: the declared orientation, and it turned by
//! ±[`PERTURB_DEG`] and twice that about each axis (a head nodding, turning or tilting in the
//! scanner), each with the nose on the front, are the starts; the best is polished the same way.
//! The cube group's other orientations are scored only to give the runner-up, so that a wrong
//! declared frame shows.
//!
//! The orientation is certain ([`StartSearch::orientation_certain`]) when the chosen start is
//! plausible (scale within [`PLAUSIBLE_SCALE`]) and the best start of a clearly different
//! orientation (more than [`DISTINCT_DEG`] away) has a two-way face distance at least
//! [`CERTAIN_RATIO`] times and [`CERTAIN_MARGIN_MM`] mm above the chosen one's (p95). Units: mm,
//! degrees.

use std::time::Instant;

use nalgebra::{Matrix3, Rotation3, Unit, Vector3};
use rayon::prelude::*;

use crate::mesh::{ScannedRegion, TriSurface, Vec3, VolumeMesh};

use super::align::{
    fit_similarity, from_matrix, icp, principal_axes, to_matrix, IcpOutcome, Similarity,
};
use super::closest::{Hit, SurfaceIndex};
use super::surface::boundary_surface;
use super::vec::{bounds, dist, dot, mat_vec, sub};

/// The model frame's anterior axis (out of the face; see `model::generic`).
pub const ANTERIOR: Vec3 = [0.0, 0.0, 1.0];
/// Model skin points that ICP fits and the score measures.
const FIT_POINTS: usize = 1000;
/// Model skin points of the screening ICP (one per orientation candidate).
const SCREEN_POINTS: usize = 300;
/// Patient skin points the reverse distance (patient to model) samples.
const PATIENT_POINTS: usize = 8000;
/// Fraction of the nearest pairs each ICP iteration keeps.
const KEEP: f64 = 0.7;
/// Screening and refinement ICP iterations.
const SCREEN_ITERATIONS: usize = 15;
const REFINE_ITERATIONS: usize = 30;
/// Iterations of the screening ICP of a volume's other orientations (only the runner-up).
const RUNNER_UP_ITERATIONS: usize = 10;
/// Rotation of the perturbed refinement starts about each axis (degrees, both senses).
pub const PERTURB_DEG: f64 = 12.0;
/// Orientations further apart than this (degrees) are different answers.
pub const DISTINCT_DEG: f64 = 30.0;
/// Distinct orientations refined from perturbed starts (the screening ranks a right orientation
/// that its short ICP left half-fitted below a wrong one at times).
const REFINED_ORIENTATIONS: usize = 4;
/// Iterations of the chosen start's final two-way ICP, and its convergence: no model point moves
/// farther than this in an iteration (mm).
const POLISH_ITERATIONS: usize = 40;
const CONVERGED_MM: f64 = 0.01;
/// Fraction of each direction's nearest pairs the two-way ICP keeps.
const TWO_WAY_KEEP: f64 = 0.9;
/// Scales of the generic model a real head takes.
pub const PLAUSIBLE_SCALE: std::ops::RangeInclusive<f64> = 0.7..=1.4;
/// The runner-up must be this many times worse (two-way p95) for the orientation to be certain.
pub const CERTAIN_RATIO: f64 = 1.5;
/// ... and at least this much worse (mm).
pub const CERTAIN_MARGIN_MM: f64 = 2.0;
/// Patient points farther than this from the placed model skin (mm) are not under it.
const REACH_MM: f64 = 25.0;
/// A point counts as facing a surface when its offset to the closest point makes at most this
/// angle's cosine with the surface normal there (beyond an edge it lies sideways).
const FACING_COS: f64 = 0.85;
/// Offsets shorter than this (mm) count as on the surface whatever their direction.
const ON_SURFACE_MM: f64 = 1.0;
/// Patient points deeper than this behind the placed model's skin (mm) are inside the face (a
/// CT's skin surface also lines the nasal cavity, the sinuses and the airway) and not counted:
/// a model in front of the patient's face shows in the model-to-patient direction instead.
const BEHIND_MM: f64 = 2.0;
/// Model skin within this distance of the nose tip (model mm) is the nose.
const NOSE_RADIUS_MM: f64 = 20.0;

/// The two-way distance of a placed model's face and the patient's skin (mm). Each direction
/// counts only the points that face the other surface (their closest point not past its edge),
/// so a scan that covers less than the model, or a head that extends beyond the face, does not
/// count against a right start.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct TwoWayDistance {
    /// Model face skin to the patient's skin: 95th percentile and mean.
    pub model_to_patient_p95: f64,
    pub model_to_patient_mean: f64,
    /// Fraction of the model points (inside the scanned region) that face the patient's skin.
    pub model_coverage: f64,
    /// The patient's skin under the placed model (within 25 mm, facing it, not more than 2 mm
    /// behind its skin) to the model's skin.
    pub patient_to_model_p95: f64,
    pub patient_to_model_mean: f64,
    pub patient_points: usize,
    /// The model's nose (skin within 20 mm of its tip) to the patient's skin, 95th percentile:
    /// a face looks forward and its nose protrudes; on the side of a head it hangs in the air.
    pub nose_p95: f64,
    /// The score: the largest of the three p95s.
    pub p95: f64,
}

/// How the orientation search chose the start and how sure it is, for the report.
#[derive(Clone, Debug, serde::Serialize)]
pub struct StartSearch {
    /// The chosen start's two-way face distance.
    pub two_way_face_mm: TwoWayDistance,
    /// The best start of a clearly different orientation (more than 30 degrees away), if any.
    pub runner_up_two_way_face_mm: Option<TwoWayDistance>,
    /// Its rotation from the chosen start (degrees).
    pub runner_up_angle_deg: Option<f64>,
    /// The chosen scale is plausible and the runner-up clearly worse (see the module).
    pub orientation_certain: bool,
    /// ICP runs scored (orientation candidates and perturbed starts).
    pub candidates_tried: usize,
    /// For a volume: the chosen start's rotation from the orientation its declared patient frame
    /// gives (degrees); `None` for a surface in an unknown frame.
    pub angle_from_declared_frame_deg: Option<f64>,
    /// Wall time of the search (s).
    pub seconds: f64,
}

/// The generic model's face as the start sees it (model frame).
pub struct ModelFace {
    /// Skin nodes that ICP fits and the score measures (about [`FIT_POINTS`]).
    points: Vec<Vec3>,
    /// Fewer, for the screening ICP.
    screen: Vec<Vec3>,
    /// The nose: skin nodes near the most anterior one.
    nose: Vec<Vec3>,
    nose_tip: Vec3,
    /// The skin surface (the mesh's boundary faces on skin nodes).
    index: SurfaceIndex,
    bounds: (Vec3, Vec3),
}

impl ModelFace {
    /// The face of `mesh` (in the model frame: anterior +z), its skin given by `skin_nodes`.
    pub fn new(mesh: &VolumeMesh, skin_nodes: &[u32]) -> crate::Result<Self> {
        let n = mesh.node_count();
        let mut on_skin = vec![false; n];
        for &v in skin_nodes {
            *on_skin.get_mut(v as usize).ok_or_else(|| {
                crate::Error::Invalid(format!(
                    "model skin node set refers to node {v} beyond the {n} nodes"
                ))
            })? = true;
        }
        let skin: Vec<Vec3> = skin_nodes
            .iter()
            .map(|&v| mesh.positions[v as usize])
            .collect();
        let nose_tip = skin
            .iter()
            .copied()
            .max_by(|a, b| dot(*a, ANTERIOR).total_cmp(&dot(*b, ANTERIOR)))
            .ok_or_else(|| crate::Error::Invalid("the model has no skin nodes".into()))?;
        let surface = TriSurface {
            positions: mesh.positions.clone(),
            triangles: boundary_surface(mesh, &on_skin),
            ..Default::default()
        };
        let strided = |count: usize| -> Vec<Vec3> {
            let stride = skin.len().div_ceil(count).max(1);
            skin.iter().copied().step_by(stride).collect()
        };
        Ok(ModelFace {
            points: strided(FIT_POINTS),
            screen: strided(SCREEN_POINTS),
            nose: skin
                .iter()
                .copied()
                .filter(|p| dist(*p, nose_tip) <= NOSE_RADIUS_MM)
                .collect(),
            nose_tip,
            index: SurfaceIndex::new(&surface)?,
            bounds: bounds(&skin),
        })
    }

    /// The skin points that ICP fits (model frame).
    pub fn points(&self) -> &[Vec3] {
        &self.points
    }
}

/// The patient's side: the skin, its index and the scanned region.
pub struct PatientSkin<'a> {
    pub positions: &'a [Vec3],
    pub index: &'a SurfaceIndex,
    /// The box the data covers (a volume's scanned region); `None` for a surface.
    pub region: Option<ScannedRegion>,
    /// About [`PATIENT_POINTS`] skin vertices inside the region, for the reverse distance.
    sample: Vec<Vec3>,
}

impl<'a> PatientSkin<'a> {
    pub fn new(
        positions: &'a [Vec3],
        index: &'a SurfaceIndex,
        region: Option<ScannedRegion>,
    ) -> Self {
        let inside: Vec<Vec3> = positions
            .iter()
            .copied()
            .filter(|p| in_region(region, *p))
            .collect();
        let stride = inside.len().div_ceil(PATIENT_POINTS).max(1);
        PatientSkin {
            positions,
            index,
            region,
            sample: inside.into_iter().step_by(stride).collect(),
        }
    }
}

fn in_region(region: Option<ScannedRegion>, p: Vec3) -> bool {
    region.is_none_or(|r| r.contains(p))
}

/// Whether `p` faces the surface at its closest point `hit` (not past the surface's edge).
fn faces(index: &SurfaceIndex, p: Vec3, hit: &Hit) -> bool {
    hit.distance <= ON_SURFACE_MM
        || dot(sub(p, hit.point), index.normal(hit.triangle)).abs() >= FACING_COS * hit.distance
}

fn percentile(values: &mut [f64], q: f64) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    values.sort_by(f64::total_cmp);
    let k = ((values.len() - 1) as f64 * q).round() as usize;
    values[k]
}

fn mean(values: &[f64]) -> f64 {
    values.iter().sum::<f64>() / values.len().max(1) as f64
}

/// The patient's sample points under the model placed by `transform`: within [`REACH_MM`] of its
/// skin, facing it, at most [`BEHIND_MM`] behind it; each with its closest model skin point
/// (model frame) and the patient point.
fn under_model<'s>(
    face: &'s ModelFace,
    patient: &'s PatientSkin,
    transform: &Similarity,
) -> impl ParallelIterator<Item = (Hit, Vec3)> + 's {
    let back = transform.inverse();
    let reach = REACH_MM / transform.scale;
    let behind = BEHIND_MM / transform.scale;
    let (lo, hi) = face.bounds;
    patient.sample.par_iter().filter_map(move |p| {
        let q = back.apply(*p);
        if (0..3).any(|a| q[a] < lo[a] - reach || q[a] > hi[a] + reach) {
            return None;
        }
        let hit = face.index.closest(q);
        let depth = dot(sub(q, hit.point), face.index.normal(hit.triangle));
        (hit.distance <= reach && depth >= -behind && faces(&face.index, q, &hit))
            .then_some((hit, *p))
    })
}

/// The two-way face distance of the model placed by `transform` (model to patient frame).
pub fn two_way(face: &ModelFace, patient: &PatientSkin, transform: &Similarity) -> TwoWayDistance {
    let to_patient: Vec<(f64, bool)> = face
        .points
        .par_iter()
        .map(|m| transform.apply(*m))
        .filter(|p| in_region(patient.region, *p))
        .map(|p| {
            let hit = patient.index.closest(p);
            (hit.distance, faces(patient.index, p, &hit))
        })
        .collect();
    let mut facing: Vec<f64> = to_patient.iter().filter(|d| d.1).map(|d| d.0).collect();
    let coverage = facing.len() as f64 / to_patient.len().max(1) as f64;
    let mut nose: Vec<f64> = face
        .nose
        .par_iter()
        .map(|m| transform.apply(*m))
        .filter(|p| in_region(patient.region, *p))
        .map(|p| patient.index.closest(p).distance)
        .collect();
    let mut under: Vec<f64> = under_model(face, patient, transform)
        .map(|(hit, _)| hit.distance * transform.scale)
        .collect();
    let model_to_patient_mean = mean(&facing);
    let patient_to_model_mean = mean(&under);
    let model_to_patient_p95 = percentile(&mut facing, 0.95);
    let patient_to_model_p95 = percentile(&mut under, 0.95);
    let nose_p95 = percentile(&mut nose, 0.95);
    // A side with nothing to measure counts as far (the model hangs off the data).
    let far = |v: f64| if v.is_nan() { REACH_MM } else { v };
    TwoWayDistance {
        model_to_patient_p95,
        model_to_patient_mean,
        model_coverage: coverage,
        patient_to_model_p95,
        patient_to_model_mean,
        patient_points: under.len(),
        nose_p95,
        p95: far(model_to_patient_p95)
            .max(far(patient_to_model_p95))
            .max(far(nose_p95)),
    }
}

/// Pairs of the two-way distance under `transform`: (model-frame point, patient point) for the
/// model points facing the patient's skin and for the patient points under the placed model,
/// each direction's farthest `1 - TWO_WAY_KEEP` dropped.
fn two_way_pairs(
    face: &ModelFace,
    patient: &PatientSkin,
    transform: &Similarity,
) -> (Vec<Vec3>, Vec<Vec3>) {
    let mut forward: Vec<(f64, Vec3, Vec3)> = face
        .points
        .par_iter()
        .filter(|m| in_region(patient.region, transform.apply(**m)))
        .filter_map(|m| {
            let p = transform.apply(*m);
            let hit = patient.index.closest(p);
            faces(patient.index, p, &hit).then_some((hit.distance, *m, hit.point))
        })
        .collect();
    let mut reverse: Vec<(f64, Vec3, Vec3)> = under_model(face, patient, transform)
        .map(|(hit, p)| (hit.distance, hit.point, p))
        .collect();
    let mut source = Vec::new();
    let mut target = Vec::new();
    for pairs in [&mut forward, &mut reverse] {
        pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
        let kept = (pairs.len() as f64 * TWO_WAY_KEEP).ceil() as usize;
        for (_, m, p) in pairs.iter().take(kept) {
            source.push(*m);
            target.push(*p);
        }
    }
    (source, target)
}

/// ICP on both directions' pairs ([`two_way_pairs`]) with scaling: what the score measures, so
/// that the chosen start sits at its minimum rather than where trimming alone would shrink it.
fn two_way_icp(
    face: &ModelFace,
    patient: &PatientSkin,
    start: Similarity,
    iterations: usize,
) -> crate::Result<Similarity> {
    let mut transform = start;
    for _ in 0..iterations {
        let (source, target) = two_way_pairs(face, patient, &transform);
        if source.len() < 10 {
            break;
        }
        let next = fit_similarity(&source, &target, true)?;
        let moved = face
            .points
            .iter()
            .map(|p| dist(next.apply(*p), transform.apply(*p)))
            .fold(0.0, f64::max);
        transform = next;
        if moved < CONVERGED_MM {
            break;
        }
    }
    Ok(transform)
}

/// One scored start.
#[derive(Clone, Debug)]
struct Candidate {
    outcome: IcpOutcome,
    score: TwoWayDistance,
}

impl Candidate {
    fn plausible(&self) -> bool {
        PLAUSIBLE_SCALE.contains(&self.outcome.transform.scale)
    }

    /// Ranking: plausible before implausible, then by the two-way p95.
    fn key(&self) -> (bool, f64) {
        (!self.plausible(), self.score.p95)
    }

    fn rotation(&self) -> Matrix3<f64> {
        to_matrix(&self.outcome.transform.rotation)
    }
}

fn better(a: &Candidate, b: &Candidate) -> std::cmp::Ordering {
    let (ka, kb) = (a.key(), b.key());
    ka.0.cmp(&kb.0).then(ka.1.total_cmp(&kb.1))
}

/// Rotation angle between two rotations (degrees).
pub fn angle_between_deg(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    let c = (((a * b.transpose()).trace() - 1.0) / 2.0).clamp(-1.0, 1.0);
    c.acos().to_degrees()
}

/// The 24 rotations of the cube group: the signed permutation matrices of determinant +1.
pub fn cube_rotations() -> Vec<Matrix3<f64>> {
    let permutations = [
        [0, 1, 2],
        [0, 2, 1],
        [1, 0, 2],
        [1, 2, 0],
        [2, 0, 1],
        [2, 1, 0],
    ];
    let mut out = Vec::with_capacity(24);
    for p in permutations {
        for signs in 0..8 {
            let m = Matrix3::from_fn(|i, j| {
                if p[i] == j {
                    if (signs >> i) & 1 == 1 {
                        -1.0
                    } else {
                        1.0
                    }
                } else {
                    0.0
                }
            });
            if m.determinant() > 0.0 {
                out.push(m);
            }
        }
    }
    out
}

/// Principal axes as a proper rotation (columns).
fn proper_axes(points: &[Vec3]) -> Matrix3<f64> {
    let (_, mut axes, _) = principal_axes(points);
    if axes.determinant() < 0.0 {
        axes.set_column(2, &(-axes.column(2)));
    }
    axes
}

/// The model turned by `rotation`, its nose tip on the patient's most extreme skin point (inside
/// the region) along the turned anterior axis.
fn nose_on_front(face: &ModelFace, patient: &PatientSkin, rotation: &Matrix3<f64>) -> Similarity {
    let r = from_matrix(rotation);
    let front = mat_vec(&r, ANTERIOR);
    let tip = patient
        .positions
        .iter()
        .copied()
        .filter(|p| in_region(patient.region, *p))
        .max_by(|a, b| dot(*a, front).total_cmp(&dot(*b, front)))
        .unwrap_or([0.0; 3]);
    Similarity {
        rotation: r,
        scale: 1.0,
        translation: sub(tip, mat_vec(&r, face.nose_tip)),
    }
}

/// Trimmed ICP with scaling from `start` on `points` (those that land inside the region, chosen
/// again after a first pass when there is a region), then scored.
fn fit_from(
    face: &ModelFace,
    patient: &PatientSkin,
    start: Similarity,
    points: &[Vec3],
    iterations: usize,
) -> crate::Result<Option<Candidate>> {
    let passes: &[usize] = if patient.region.is_some() {
        &[iterations, iterations / 2]
    } else {
        &[iterations]
    };
    let mut transform = start;
    let mut outcome = None;
    for &n in passes {
        let covered: Vec<Vec3> = points
            .iter()
            .copied()
            .filter(|p| in_region(patient.region, transform.apply(*p)))
            .collect();
        if covered.len() < 10 {
            return Ok(None);
        }
        let result = icp(&covered, patient.index, transform, n, true, KEEP)?;
        transform = result.transform;
        outcome = Some(result);
    }
    Ok(outcome.map(|outcome| Candidate {
        score: two_way(face, patient, &outcome.transform),
        outcome,
    }))
}

/// Trimmed ICP with scaling from `start` (model to patient frame) as the refinement runs it, and
/// the result's two-way face distance; `None` when fewer than 10 model points land inside the
/// patient's scanned region. Lets a caller score a start of its own choosing.
pub fn fit_and_score(
    face: &ModelFace,
    patient: &PatientSkin,
    start: Similarity,
) -> crate::Result<Option<(IcpOutcome, TwoWayDistance)>> {
    Ok(
        fit_from(face, patient, start, &face.points, REFINE_ITERATIONS)?
            .map(|c| (c.outcome, c.score)),
    )
}

/// `transform` turned by `rotation` about the placed model's centre.
fn perturbed(face: &ModelFace, transform: &Similarity, rotation: &Matrix3<f64>) -> Similarity {
    let centre = transform.apply(face_centre(face));
    let r = rotation * to_matrix(&transform.rotation);
    let turned = Similarity {
        rotation: from_matrix(&r),
        scale: transform.scale,
        translation: [0.0; 3],
    };
    Similarity {
        translation: sub(centre, turned.apply(face_centre(face))),
        ..turned
    }
}

fn face_centre(face: &ModelFace) -> Vec3 {
    let (lo, hi) = face.bounds;
    [0, 1, 2].map(|a| 0.5 * (lo[a] + hi[a]))
}

/// The perturbed starts around a start: itself and turned by ±[`PERTURB_DEG`] about each axis
/// (about the placed model's centre; ICP finds the shift).
fn perturbations(face: &ModelFace, transform: &Similarity) -> Vec<Similarity> {
    let mut starts = vec![*transform];
    for axis in [Vector3::x(), Vector3::y(), Vector3::z()] {
        for sign in [-1.0, 1.0] {
            let r = Rotation3::from_axis_angle(
                &Unit::new_normalize(axis),
                sign * PERTURB_DEG.to_radians(),
            );
            starts.push(perturbed(face, transform, r.matrix()));
        }
    }
    starts
}

/// `rotation` and, for a volume's multi-start, turned by ±[`PERTURB_DEG`] and twice that about
/// each axis of the patient frame (a head nodding, turning or tilting in the scanner).
fn turned_about_axes(rotation: &Matrix3<f64>) -> Vec<Matrix3<f64>> {
    let mut out = vec![*rotation];
    for axis in [Vector3::x(), Vector3::y(), Vector3::z()] {
        for deg in [
            -2.0 * PERTURB_DEG,
            -PERTURB_DEG,
            PERTURB_DEG,
            2.0 * PERTURB_DEG,
        ] {
            let r = Rotation3::from_axis_angle(&Unit::new_normalize(axis), deg.to_radians());
            out.push(r.matrix() * rotation);
        }
    }
    out
}

/// Scores every start (in parallel); failed ones (no model point inside the region) drop out.
fn run_all(
    face: &ModelFace,
    patient: &PatientSkin,
    starts: &[Similarity],
    points: &[Vec3],
    iterations: usize,
) -> crate::Result<Vec<Candidate>> {
    let results: Vec<crate::Result<Option<Candidate>>> = starts
        .par_iter()
        .map(|s| fit_from(face, patient, *s, points, iterations))
        .collect();
    let mut out = Vec::new();
    for r in results {
        out.extend(r?);
    }
    Ok(out)
}

/// The best candidate of each distinct orientation, best first, at most `count`.
fn distinct_leaders(mut candidates: Vec<Candidate>, count: usize) -> Vec<Candidate> {
    candidates.sort_by(better);
    let mut leaders: Vec<Candidate> = Vec::new();
    for c in candidates {
        if leaders.len() == count {
            break;
        }
        let r = c.rotation();
        if leaders
            .iter()
            .all(|l| angle_between_deg(&l.rotation(), &r) > DISTINCT_DEG)
        {
            leaders.push(c);
        }
    }
    leaders
}

/// The best of the perturbed starts around `leader` (itself included).
fn refine(
    face: &ModelFace,
    patient: &PatientSkin,
    leader: &Candidate,
) -> crate::Result<Vec<Candidate>> {
    let starts = perturbations(face, &leader.outcome.transform);
    run_all(face, patient, &starts, &face.screen, REFINE_ITERATIONS)
}

/// The chosen start with the search's figures: the best of `chosen` after a longer ICP (so that
/// it does not depend on which perturbed start won), the runner-up the best of `others` more
/// than [`DISTINCT_DEG`] away.
fn conclude(
    face: &ModelFace,
    patient: &PatientSkin,
    chosen: Vec<Candidate>,
    others: Vec<Candidate>,
    declared: Option<&Matrix3<f64>>,
    tried: usize,
    clock: Instant,
) -> crate::Result<IcpOutcome> {
    let best = chosen.into_iter().min_by(better).ok_or_else(|| {
        crate::Error::Invalid(
            "start: no orientation put enough of the model inside the patient data; give landmarks"
                .into(),
        )
    })?;
    let polished = two_way_icp(face, patient, best.outcome.transform, POLISH_ITERATIONS)?;
    let best = Candidate {
        score: two_way(face, patient, &polished),
        outcome: IcpOutcome {
            transform: polished,
            ..best.outcome
        },
    };
    let r = best.rotation();
    let runner_up = others
        .into_iter()
        .filter(|c| angle_between_deg(&c.rotation(), &r) > DISTINCT_DEG)
        .min_by(better);
    let certain = best.plausible()
        && runner_up.as_ref().is_none_or(|u| {
            !u.plausible()
                || (u.score.p95 >= CERTAIN_RATIO * best.score.p95
                    && u.score.p95 >= best.score.p95 + CERTAIN_MARGIN_MM)
        });
    let mut outcome = best.outcome;
    outcome.search = Some(StartSearch {
        two_way_face_mm: best.score,
        runner_up_angle_deg: runner_up
            .as_ref()
            .map(|u| angle_between_deg(&u.rotation(), &r)),
        runner_up_two_way_face_mm: runner_up.map(|u| u.score),
        orientation_certain: certain,
        candidates_tried: tried,
        angle_from_declared_frame_deg: declared.map(|d| angle_between_deg(&r, d)),
        seconds: clock.elapsed().as_secs_f64(),
    });
    Ok(outcome)
}

/// The start for a surface in an unknown frame (a 3D camera's scan): see the module.
pub fn surface_start(face: &ModelFace, patient: &PatientSkin) -> crate::Result<IcpOutcome> {
    let clock = Instant::now();
    let model_axes = proper_axes(&face.points);
    let patient_axes = proper_axes(&patient.sample);
    let cube = cube_rotations();
    let rotations: Vec<Matrix3<f64>> = cube
        .iter()
        .copied()
        .chain(
            cube.iter()
                .map(|c| patient_axes * c * model_axes.transpose()),
        )
        .collect();
    let starts: Vec<Similarity> = rotations
        .iter()
        .map(|r| nose_on_front(face, patient, r))
        .collect();
    let screened = run_all(face, patient, &starts, &face.screen, SCREEN_ITERATIONS)?;
    let mut tried = screened.len();
    let mut refined = Vec::new();
    for leader in distinct_leaders(screened.clone(), REFINED_ORIENTATIONS) {
        let group = refine(face, patient, &leader)?;
        tried += group.len();
        refined.extend(group);
    }
    let others: Vec<Candidate> = refined.iter().cloned().chain(screened).collect();
    conclude(face, patient, refined, others, None, tried, clock)
}

/// The start for a volume whose patient frame gives the model's orientation `declared` (model
/// frame to patient frame, e.g. [`super::align::MODEL_TO_RAS`]): see the module.
pub fn volume_start(
    face: &ModelFace,
    patient: &PatientSkin,
    declared: [[f64; 3]; 3],
) -> crate::Result<IcpOutcome> {
    let clock = Instant::now();
    let d = to_matrix(&declared);
    let starts: Vec<Similarity> = turned_about_axes(&d)
        .iter()
        .map(|r| nose_on_front(face, patient, r))
        .collect();
    let chosen = run_all(face, patient, &starts, &face.screen, REFINE_ITERATIONS)?;
    let mut tried = chosen.len();
    let others: Vec<Matrix3<f64>> = cube_rotations()
        .into_iter()
        .map(|c| c * d)
        .filter(|r| angle_between_deg(r, &d) > DISTINCT_DEG)
        .collect();
    let starts: Vec<Similarity> = others
        .iter()
        .map(|r| nose_on_front(face, patient, r))
        .collect();
    let screened = run_all(face, patient, &starts, &face.screen, RUNNER_UP_ITERATIONS)?;
    tried += screened.len();
    conclude(face, patient, chosen, screened, Some(&d), tried, clock)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cube_group_has_24_distinct_rotations() {
        let cube = cube_rotations();
        assert_eq!(cube.len(), 24);
        for (i, a) in cube.iter().enumerate() {
            assert!((a.determinant() - 1.0).abs() < 1e-12);
            for b in &cube[i + 1..] {
                assert!(angle_between_deg(a, b) > 89.0);
            }
        }
    }

    #[test]
    fn a_similarity_and_its_inverse_cancel() {
        let r = Rotation3::from_axis_angle(&Unit::new_normalize(Vector3::new(1.0, 2.0, 0.5)), 0.7);
        let t = Similarity {
            rotation: from_matrix(r.matrix()),
            scale: 1.3,
            translation: [4.0, -2.0, 9.0],
        };
        let p = [3.0, 1.0, -7.0];
        assert!(dist(t.inverse().apply(t.apply(p)), p) < 1e-9);
    }
}
