//! The POD bases of one greedy step, built once for all the interpolation kinds the trainer
//! compares: of the snapshots alone and, with slopes, of the snapshots and their derivatives;
//! and each kind's error at the held-out points before quantization.

use super::super::format::{InterpolationData, InterpolationKind};
use super::super::interp::Interpolant;
use super::super::pod::{pod, pod_with_directions, Pod};
use super::{SnapshotSource, Snapshots, TrainConfig};
use crate::{Error, Result};

/// One greedy step's training data and the POD bases built from them once for all the kinds
/// compared: of the snapshots alone, and (with slopes) of the snapshots and their derivatives.
pub(super) struct Bases {
    samples: Vec<f64>,
    fields: Vec<Vec<f64>>,
    /// Per training point, input after input, `3n` each (empty without slopes).
    slopes: Vec<Vec<f64>>,
    values_only: Pod,
    with_slopes: Option<Pod>,
}

impl Bases {
    pub(super) fn new<F: SnapshotSource>(
        config: &TrainConfig,
        points: &[Vec<f64>],
        training: &[usize],
        snapshots: &Snapshots<'_, F>,
    ) -> Result<Self> {
        let fields: Vec<Vec<f64>> = training
            .iter()
            .map(|&i| snapshots.get(i).to_vec())
            .collect();
        let samples: Vec<f64> = training
            .iter()
            .flat_map(|&i| points[i].iter().copied())
            .collect();
        let values_only = pod(&fields, config.truncation())?;
        if !config.slopes {
            return Ok(Bases {
                samples,
                fields,
                slopes: Vec::new(),
                values_only,
                with_slopes: None,
            });
        }
        let slopes: Vec<Vec<f64>> = training
            .iter()
            .map(|&i| snapshots.slopes[i].clone().unwrap_or_default())
            .collect();
        let with_slopes = Some(pod_with_directions(
            &fields,
            &slope_directions(config, &slopes),
            config.truncation(),
        )?);
        Ok(Bases {
            samples,
            fields,
            slopes,
            values_only,
            with_slopes,
        })
    }
}

/// The derivatives as displacement changes over a typical spacing of the training points
/// (each input's range over `points^(1/d)`), so that their projection error counts in mm in the
/// SVD like the snapshots'.
fn slope_directions(config: &TrainConfig, slopes: &[Vec<f64>]) -> Vec<Vec<f64>> {
    let d = config.inputs.len();
    let per_axis = (slopes.len().max(1) as f64).powf(1.0 / d as f64).max(1.0);
    let mut directions = Vec::with_capacity(slopes.len() * d);
    for point in slopes {
        let n = point.len() / d.max(1);
        for (input, slope) in config.inputs.iter().zip(point.chunks_exact(n.max(1))) {
            let spacing = (input.max - input.min) / per_axis;
            directions.push(slope.iter().map(|v| v * spacing).collect());
        }
    }
    directions
}

impl Bases {
    /// The basis the kind is built on.
    pub(super) fn basis_for(&self, kind: InterpolationKind) -> &Pod {
        match (&self.with_slopes, kind.has_slopes()) {
            (Some(basis), true) => basis,
            _ => &self.values_only,
        }
    }

    /// The samples, the reduced coordinates there and (Hermite kinds) their derivatives
    /// towards each input, on `basis`.
    pub(super) fn interpolation_data(
        &self,
        basis: &Pod,
        kind: InterpolationKind,
        inputs: usize,
    ) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let coordinates: Vec<f64> = self.fields.iter().flat_map(|f| basis.project(f)).collect();
        let slopes: Vec<f64> = if kind.has_slopes() {
            self.slopes
                .iter()
                .flat_map(|point| point.chunks_exact(point.len() / inputs))
                .flat_map(|slope| basis.project_direction(slope))
                .collect()
        } else {
            Vec::new()
        };
        (self.samples.clone(), coordinates, slopes)
    }

    /// The largest per-node error (mm) at the held-out points of the ROM of `kind` before its
    /// modes are quantized.
    pub(super) fn unquantized_max_error<F: SnapshotSource>(
        &self,
        config: &TrainConfig,
        kind: InterpolationKind,
        points: &[Vec<f64>],
        held_out: &[usize],
        snapshots: &Snapshots<'_, F>,
    ) -> Result<f64> {
        let basis = self.basis_for(kind);
        let (samples, coordinates, slopes) =
            self.interpolation_data(basis, kind, config.inputs.len());
        let k = basis.mode_count();
        let data = InterpolationData {
            samples,
            coordinates,
            slopes,
        };
        let interpolant = Interpolant::from_data(kind, &config.inputs, &data, k)
            .map_err(|e| Error::Invalid(format!("{kind:?}: {e}")))?;
        let n3 = basis.mean.len();
        let mut q = vec![0.0; k];
        let mut u = vec![0.0; n3];
        let mut worst = 0.0f64;
        for &i in held_out {
            interpolant.evaluate(&points[i], &mut q);
            u.copy_from_slice(&basis.mean);
            for (mode, &qm) in basis.modes.chunks_exact(n3).zip(&q) {
                for (ui, phi) in u.iter_mut().zip(mode) {
                    *ui += qm * phi;
                }
            }
            for (a, b) in u.chunks_exact(3).zip(snapshots.get(i).chunks_exact(3)) {
                let e = (0..3).map(|c| (a[c] - b[c]).powi(2)).sum::<f64>();
                worst = worst.max(e.sqrt());
            }
        }
        Ok(worst)
    }
}
