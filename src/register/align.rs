//! Global alignment: similarity transforms (rotation, uniform scale, translation) from point
//! pairs (Umeyama 1991), principal axes, and trimmed ICP with scaling against a surface
//! (point-to-point on exact closest points, the worst pairs dropped so that hair, neck and the
//! scan's edges do not pull); the start without landmarks that uses them is
//! [`super::orientation`]. Units: mm.

use nalgebra::{Matrix3, SymmetricEigen, Vector3};
use rayon::prelude::*;

use crate::mesh::Vec3;

use super::closest::SurfaceIndex;
use super::vec::{centroid, sub};

/// `x -> scale * rotation * x + translation`.
#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct Similarity {
    /// Rows of the rotation matrix.
    pub rotation: [[f64; 3]; 3],
    pub scale: f64,
    pub translation: Vec3,
}

impl Similarity {
    pub fn identity() -> Self {
        Similarity {
            rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            scale: 1.0,
            translation: [0.0; 3],
        }
    }

    pub fn apply(&self, x: Vec3) -> Vec3 {
        let r = &self.rotation;
        [0, 1, 2].map(|i| {
            self.scale * (r[i][0] * x[0] + r[i][1] * x[1] + r[i][2] * x[2]) + self.translation[i]
        })
    }

    /// The inverse map, `y -> rotation^T * (y - translation) / scale`.
    pub fn inverse(&self) -> Similarity {
        let r = to_matrix(&self.rotation).transpose();
        let s = 1.0 / self.scale;
        let t = r * Vector3::from(self.translation) * -s;
        Similarity {
            rotation: from_matrix(&r),
            scale: s,
            translation: [t[0], t[1], t[2]],
        }
    }

    /// `self` after `first`.
    pub fn compose(&self, first: &Similarity) -> Similarity {
        let a = to_matrix(&self.rotation);
        let b = to_matrix(&first.rotation);
        let t = self.apply(first.translation);
        Similarity {
            rotation: from_matrix(&(a * b)),
            scale: self.scale * first.scale,
            translation: t,
        }
    }
}

pub(crate) fn to_matrix(r: &[[f64; 3]; 3]) -> Matrix3<f64> {
    Matrix3::from_fn(|i, j| r[i][j])
}

pub(crate) fn from_matrix(m: &Matrix3<f64>) -> [[f64; 3]; 3] {
    [0, 1, 2].map(|i| [m[(i, 0)], m[(i, 1)], m[(i, 2)]])
}

/// The least-squares similarity taking `source[i]` to `target[i]` (Umeyama), optionally without
/// scaling.
pub fn fit_similarity(
    source: &[Vec3],
    target: &[Vec3],
    with_scale: bool,
) -> crate::Result<Similarity> {
    if source.len() != target.len() || source.len() < 3 {
        return Err(crate::Error::Invalid(format!(
            "similarity fit: needs at least 3 point pairs, has {} and {}",
            source.len(),
            target.len()
        )));
    }
    let cs = centroid(source);
    let ct = centroid(target);
    let mut cov = Matrix3::<f64>::zeros();
    let mut var_s = 0.0;
    for (s, t) in source.iter().zip(target) {
        let a = Vector3::from(sub(*s, cs));
        let b = Vector3::from(sub(*t, ct));
        cov += b * a.transpose();
        var_s += a.norm_squared();
    }
    let n = source.len() as f64;
    cov /= n;
    var_s /= n;
    let svd = cov.svd(true, true);
    let (u, v_t) = (svd.u.expect("asked for U"), svd.v_t.expect("asked for V"));
    let mut d = Matrix3::<f64>::identity();
    if (u.determinant() * v_t.determinant()) < 0.0 {
        d[(2, 2)] = -1.0;
    }
    let rotation = u * d * v_t;
    let scale = if with_scale && var_s > 0.0 {
        (svd.singular_values.component_mul(&d.diagonal())).sum() / var_s
    } else {
        1.0
    };
    let rc = rotation * Vector3::from(cs) * scale;
    let translation = [ct[0] - rc[0], ct[1] - rc[1], ct[2] - rc[2]];
    Ok(Similarity {
        rotation: from_matrix(&rotation),
        scale,
        translation,
    })
}

/// Centroid, principal axes (columns, by decreasing variance) and variances of a point set.
pub(crate) fn principal_axes(points: &[Vec3]) -> (Vec3, Matrix3<f64>, Vector3<f64>) {
    let c = centroid(points);
    let mut cov = Matrix3::<f64>::zeros();
    for p in points {
        let a = Vector3::from(sub(*p, c));
        cov += a * a.transpose();
    }
    cov /= points.len().max(1) as f64;
    let eig = SymmetricEigen::new(cov);
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    let axes = Matrix3::from_columns(&order.map(|i| eig.eigenvectors.column(i).into_owned()));
    let values = Vector3::from(order.map(|i| eig.eigenvalues[i]));
    (c, axes, values)
}

/// Which start was used, for the report.
#[derive(Clone, Debug, serde::Serialize)]
pub struct IcpOutcome {
    pub transform: Similarity,
    /// Root mean square of the kept closest-point distances (mm).
    pub rms_mm: f64,
    pub iterations: usize,
    /// How the orientation search chose this start and how sure it is (its fields sit beside
    /// these in the report); `None` for a bare ICP.
    #[serde(flatten)]
    pub search: Option<super::orientation::StartSearch>,
}

/// The generic model's frame (x toward the subject's left, y up, z out of the face; see
/// `model::generic`) in a volume's patient frame (RAS: x toward the subject's right, y anterior,
/// z superior), as rows.
pub const MODEL_TO_RAS: [[f64; 3]; 3] = [[-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]];

/// Trimmed ICP: each iteration pairs every transformed model point with its closest surface
/// point, keeps the `keep` fraction of nearest pairs and refits the similarity.
pub fn icp(
    model: &[Vec3],
    surface: &SurfaceIndex,
    start: Similarity,
    iterations: usize,
    with_scale: bool,
    keep: f64,
) -> crate::Result<IcpOutcome> {
    let mut transform = start;
    let mut rms = f64::INFINITY;
    let mut done = 0;
    for it in 0..iterations {
        let moved: Vec<Vec3> = model.par_iter().map(|p| transform.apply(*p)).collect();
        let mut pairs: Vec<(f64, usize, Vec3)> = moved
            .par_iter()
            .enumerate()
            .map(|(i, p)| {
                let h = surface.closest(*p);
                (h.distance, i, h.point)
            })
            .collect();
        pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
        let n =
            ((pairs.len() as f64 * keep).ceil() as usize).clamp(3.min(pairs.len()), pairs.len());
        let kept = &pairs[..n];
        let new_rms = (kept.iter().map(|p| p.0 * p.0).sum::<f64>() / n.max(1) as f64).sqrt();
        let src: Vec<Vec3> = kept.iter().map(|p| model[p.1]).collect();
        let dst: Vec<Vec3> = kept.iter().map(|p| p.2).collect();
        transform = fit_similarity(&src, &dst, with_scale)?;
        done = it + 1;
        if (rms - new_rms).abs() < 1e-4 * new_rms.max(1e-9) {
            rms = new_rms;
            break;
        }
        rms = new_rms;
    }
    Ok(IcpOutcome {
        transform,
        rms_mm: rms,
        iterations: done,
        search: None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::register::vec::dist;

    fn rotation_about(axis: usize, angle: f64) -> [[f64; 3]; 3] {
        let (s, c) = angle.sin_cos();
        let mut r = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        let (a, b) = ((axis + 1) % 3, (axis + 2) % 3);
        r[a][a] = c;
        r[a][b] = -s;
        r[b][a] = s;
        r[b][b] = c;
        r
    }

    #[test]
    fn umeyama_recovers_a_similarity() {
        let truth = Similarity {
            rotation: rotation_about(1, 0.4),
            scale: 1.3,
            translation: [5.0, -2.0, 7.0],
        };
        let src: Vec<Vec3> = (0..10)
            .map(|i| [i as f64, (i * i) as f64 * 0.3, (i as f64).sin() * 4.0])
            .collect();
        let dst: Vec<Vec3> = src.iter().map(|p| truth.apply(*p)).collect();
        let got = fit_similarity(&src, &dst, true).unwrap();
        for p in &src {
            assert!(dist(got.apply(*p), truth.apply(*p)) < 1e-9);
        }
    }

    #[test]
    fn icp_from_a_near_start_finds_a_scaled_ellipsoid() {
        // An ellipsoid surface (distinct axes) and a rotated, scaled, shifted copy of its points.
        let mut sphere = crate::register::test_support::sphere(1.0, 20);
        for p in &mut sphere.positions {
            *p = [40.0 * p[0], 25.0 * p[1], 15.0 * p[2]];
        }
        let truth = Similarity {
            rotation: rotation_about(2, 0.5),
            scale: 1.2,
            translation: [10.0, 4.0, -3.0],
        };
        let mut target = sphere.clone();
        for p in &mut target.positions {
            *p = truth.apply(*p);
        }
        let index = SurfaceIndex::new(&target).unwrap();
        let start = Similarity {
            rotation: rotation_about(2, 0.35),
            scale: 1.0,
            translation: [0.0; 3],
        };
        let outcome = icp(&sphere.positions, &index, start, 60, true, 1.0).unwrap();
        assert!(outcome.rms_mm < 0.05, "{outcome:?}");
        assert!((outcome.transform.scale - 1.2).abs() < 0.01);
    }
}
