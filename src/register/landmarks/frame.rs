//! The face's own frame on the patient's skin: its symmetry plane found from the surface, and the
//! up and anterior axes of the start within it. Units: mm, the patient's frame.

use rayon::prelude::*;

use crate::mesh::Vec3;

use super::super::align::Similarity;
use super::super::closest::SurfaceIndex;
use super::super::vec::{add, cross, dist, dot, mat_vec, norm, scale, sub};

/// Iterations of the symmetry plane's fixed point, and its convergence: the normal turns by less
/// than this (radians) and the plane moves by less than [`CONVERGED_MM`].
const SYMMETRY_ITERATIONS: usize = 30;
const CONVERGED_RAD: f64 = 1e-5;
const CONVERGED_MM: f64 = 1e-3;
/// Fraction of the mirrored points, nearest to the surface first, that estimate the plane: the
/// rest (the scan's ragged edges, hair, an ear seen on one side only) are not symmetric.
const SYMMETRY_KEEP: f64 = 0.7;
/// Points closer than this to the plane (mm) tell little about its normal and are left out.
const NEAR_PLANE_MM: f64 = 5.0;
/// Most face points the plane's estimate uses.
const SYMMETRY_POINTS: usize = 4000;

/// An orthonormal right-handed frame on the patient's face: `lateral` toward the subject's left,
/// `up` superior, `anterior` out of the face (`lateral x up`), as the generic model's x, y, z.
#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct FaceFrame {
    /// A point of the symmetry plane (the plane is `dot(lateral, p - origin) = 0`).
    pub origin: Vec3,
    pub lateral: Vec3,
    pub up: Vec3,
    pub anterior: Vec3,
    /// The start's scale of the generic model: the patient's face is this many times the model's.
    pub scale: f64,
}

impl FaceFrame {
    /// The frame the start gives: the model's axes turned into the patient frame, its origin the
    /// start's image of `model_origin` (a model point on its midline).
    pub fn of_start(start: &Similarity, model_origin: Vec3) -> Self {
        let axis = |a: Vec3| mat_vec(&start.rotation, a);
        FaceFrame {
            origin: start.apply(model_origin),
            lateral: axis([1.0, 0.0, 0.0]),
            up: axis([0.0, 1.0, 0.0]),
            anterior: axis([0.0, 0.0, 1.0]),
            scale: start.scale,
        }
    }

    /// `p` in the frame: (lateral, up, anterior) mm from the origin.
    pub fn local(&self, p: Vec3) -> Vec3 {
        let d = sub(p, self.origin);
        [dot(d, self.lateral), dot(d, self.up), dot(d, self.anterior)]
    }

    /// The patient-frame point of local coordinates `l`.
    pub fn world(&self, l: Vec3) -> Vec3 {
        add(
            self.origin,
            add(
                scale(self.lateral, l[0]),
                add(scale(self.up, l[1]), scale(self.anterior, l[2])),
            ),
        )
    }

    /// `p` mirrored across the symmetry plane.
    pub fn mirror(&self, p: Vec3) -> Vec3 {
        sub(
            p,
            scale(self.lateral, 2.0 * dot(sub(p, self.origin), self.lateral)),
        )
    }

    /// The frame with its lateral axis `normal` (unit, toward the subject's left) through
    /// `origin`; up is the old up made orthogonal to it.
    fn with_plane(&self, normal: Vec3, origin: Vec3) -> Self {
        let up = sub(self.up, scale(normal, dot(self.up, normal)));
        let up = scale(up, 1.0 / norm(up));
        FaceFrame {
            origin,
            lateral: normal,
            up,
            anterior: cross(normal, up),
            scale: self.scale,
        }
    }
}

/// How the symmetry plane was found.
#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct SymmetryFit {
    /// Turn of the plane from the start's midline plane (degrees).
    pub turned_deg: f64,
    /// Root mean square distance of the kept mirrored points to the skin (mm): a symmetric face
    /// scanned well gives about a millimetre.
    pub mirror_rms_mm: f64,
    pub points: usize,
    pub iterations: usize,
}

/// The face's symmetry plane from `points` (patient skin points on the face): each point mirrored
/// across the current plane is paired with the skin's closest point, which is taken as its
/// mirror image; the plane bisecting the pairs is the next estimate (the normal along the pairs'
/// sign-aligned differences, through their midpoints), until it settles. Starts from `start`'s
/// midline plane and keeps its up axis as near as the new plane allows.
pub fn symmetry_plane(
    start: &FaceFrame,
    points: &[Vec3],
    skin: &SurfaceIndex,
) -> (FaceFrame, SymmetryFit) {
    let stride = points.len().div_ceil(SYMMETRY_POINTS).max(1);
    let sample: Vec<Vec3> = points.iter().copied().step_by(stride).collect();
    let mut frame = *start;
    let mut fit = SymmetryFit {
        turned_deg: 0.0,
        mirror_rms_mm: f64::NAN,
        points: 0,
        iterations: 0,
    };
    for it in 0..SYMMETRY_ITERATIONS {
        let mut pairs: Vec<(f64, Vec3, Vec3)> = sample
            .par_iter()
            .filter(|p| dot(sub(**p, frame.origin), frame.lateral).abs() >= NEAR_PLANE_MM)
            .map(|p| {
                let hit = skin.closest(frame.mirror(*p));
                (hit.distance, *p, hit.point)
            })
            .collect();
        if pairs.len() < 20 {
            break;
        }
        pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
        pairs.truncate((pairs.len() as f64 * SYMMETRY_KEEP).ceil() as usize);
        let mut normal = [0.0; 3];
        for (_, p, q) in &pairs {
            let d = sub(*p, *q);
            let sign = if dot(d, frame.lateral) >= 0.0 {
                1.0
            } else {
                -1.0
            };
            normal = add(normal, scale(d, sign));
        }
        let length = norm(normal);
        if length == 0.0 {
            break;
        }
        let normal = scale(normal, 1.0 / length);
        let offset = pairs
            .iter()
            .map(|(_, p, q)| dot(scale(add(*p, *q), 0.5), normal))
            .sum::<f64>()
            / pairs.len() as f64;
        // The new origin: the old one moved onto the new plane.
        let origin = sub(
            frame.origin,
            scale(normal, dot(frame.origin, normal) - offset),
        );
        let turn = dot(normal, frame.lateral).clamp(-1.0, 1.0).acos();
        let moved = dist(origin, frame.origin);
        frame = frame.with_plane(normal, origin);
        fit.points = pairs.len();
        fit.iterations = it + 1;
        fit.mirror_rms_mm =
            (pairs.iter().map(|p| p.0 * p.0).sum::<f64>() / pairs.len() as f64).sqrt();
        if turn < CONVERGED_RAD && moved < CONVERGED_MM {
            break;
        }
    }
    fit.turned_deg = dot(frame.lateral, start.lateral)
        .clamp(-1.0, 1.0)
        .acos()
        .to_degrees();
    (frame, fit)
}
