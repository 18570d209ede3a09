//! The deep fascia along a column: where the CT shows the subcutaneous fat ending on a muscle.
//!
//! Over the temporalis and the masseter the face's soft tissue (skin, SMAS, fat) ends on the
//! deep temporal and masseteric fascia, and the bone lies 10 to 25 mm deeper under the muscle
//! (see [`crate::model::attachments`], `fascia_held`). On a CT the fascia is the fat-to-muscle
//! interface: fat is about -100 HU, muscle +40 to +60 HU, and the interface is where the value
//! rises through the midpoint, -30 HU by default. A thin fibrous septum or a vessel in the fat
//! also rises through it, for a millimetre or two; a muscle stays above it for several
//! millimetres, so a crossing counts only when the values stay at or above the threshold for
//! `min_run_mm` past it (and bone, denser still, counts as well: where the muscle is thin the
//! fascia lies on the periosteum). Units: mm and HU.

use crate::mesh::ImageVolume;
use crate::mesh::Vec3;

use super::vec::{add, scale};

/// Sampling step along a column (mm): a quarter of a head CT's typical 1 mm pixels.
pub const STEP_MM: f64 = 0.25;

/// What marks the fascia.
#[derive(Clone, Copy, Debug)]
pub struct Interface {
    /// The value the profile rises through, between fat and muscle (HU).
    pub threshold_hu: f64,
    /// How far past the crossing the values must stay at or above the threshold (mm).
    pub min_run_mm: f64,
}

impl Default for Interface {
    fn default() -> Self {
        Interface {
            threshold_hu: -30.0,
            min_run_mm: 4.0,
        }
    }
}

/// The depth (mm along the unit `direction` from `origin`) of the first rise of the CT through
/// the threshold at a depth in `[from, to]` that is followed by `min_run_mm` at or above it,
/// interpolated linearly between the two samples around it; `None` when there is none, or when
/// the column leaves the volume first.
pub fn first_rise(
    ct: &ImageVolume,
    origin: Vec3,
    direction: Vec3,
    window: (f64, f64),
    interface: &Interface,
) -> Option<f64> {
    rises(ct, origin, direction, window, interface, true)
        .first()
        .copied()
}

/// Every such rise in `[from, to]`, in depth order (see [`first_rise`]); those found before the
/// column leaves the volume.
pub fn all_rises(
    ct: &ImageVolume,
    origin: Vec3,
    direction: Vec3,
    window: (f64, f64),
    interface: &Interface,
) -> Vec<f64> {
    rises(ct, origin, direction, window, interface, false)
}

fn rises(
    ct: &ImageVolume,
    origin: Vec3,
    direction: Vec3,
    (from, to): (f64, f64),
    interface: &Interface,
    first_only: bool,
) -> Vec<f64> {
    let threshold = interface.threshold_hu;
    let value = |t: f64| ct.sample_world(add(origin, scale(direction, t)), 0);
    let steps = ((to + interface.min_run_mm - from) / STEP_MM)
        .ceil()
        .max(0.0) as usize;
    let mut found = Vec::new();
    let Some(mut previous) = value(from) else {
        return found;
    };
    // The crossing being checked: its depth and the depth its run must reach.
    let mut candidate: Option<(f64, f64)> = None;
    for i in 1..=steps {
        let t = from + i as f64 * STEP_MM;
        let Some(v) = value(t) else {
            break;
        };
        if let Some((crossing, end)) = candidate {
            if v < threshold {
                candidate = None;
            } else if t >= end {
                found.push(crossing);
                candidate = None;
                if first_only {
                    break;
                }
            }
        } else if previous < threshold && v >= threshold {
            let crossing = t - STEP_MM * (v - threshold) / (v - previous);
            if crossing > to {
                break;
            }
            candidate = Some((crossing, crossing + interface.min_run_mm));
        }
        previous = v;
    }
    found
}

/// The CT's median value over the samples 1 to 3 mm above a point (toward the skin, against
/// `direction`) and 1 to 3 mm below it: fat above and muscle below for a node on the fascia.
/// `None` where the samples leave the volume.
pub fn contrast(ct: &ImageVolume, point: Vec3, direction: Vec3) -> Option<[f64; 2]> {
    let side = |sign: f64| -> Option<f64> {
        let mut values: Vec<f64> = (0..=8)
            .map(|i| 1.0 + i as f64 * STEP_MM)
            .map(|t| ct.sample_world(add(point, scale(direction, sign * t)), 0))
            .collect::<Option<_>>()?;
        values.sort_by(f64::total_cmp);
        Some(values[values.len() / 2])
    };
    Some([side(-1.0)?, side(1.0)?])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::VoxelData;

    /// A column along +z through layers (depths in mm from z = 0, 0.5 mm voxels): skin 0..2
    /// (+30 HU), fat 2..6 (-100), a septum 6..7 (+20), fat 7..10 (-100), muscle 10..20 (+50).
    fn layered(muscle: f64) -> ImageVolume {
        let n = 60;
        let h = 0.5;
        let value = |z: f64| -> f32 {
            match z {
                z if z < 2.0 => 30.0,
                z if z < 6.0 => -100.0,
                z if z < 7.0 => 20.0,
                z if z < 10.0 => -100.0,
                _ => muscle as f32,
            }
        };
        let mut data = Vec::new();
        for k in 0..n {
            for _ in 0..4 * 4 {
                data.push(value(k as f64 * h));
            }
        }
        ImageVolume::new(
            [4, 4, n],
            ImageVolume::axis_aligned_affine([h, h, h], [0.0; 3]),
            VoxelData::F32(data),
        )
        .unwrap()
    }

    #[test]
    fn finds_the_muscle_under_the_fat_not_the_septum() {
        let ct = layered(50.0);
        let (o, d) = ([0.75, 0.75, 0.0], [0.0, 0.0, 1.0]);
        let interface = Interface::default();
        // The voxel values step between centres 0.5 mm apart: the linear profile crosses
        // -30 HU at 9.5 + 0.5 * 70 / 150 = 9.733 mm.
        let t = first_rise(&ct, o, d, (1.0, 16.0), &interface).unwrap();
        assert!((t - 9.733).abs() < 0.01, "{t}");
        // With no run required, the septum at 6 mm is taken.
        let septum = Interface {
            min_run_mm: 0.0,
            ..interface
        };
        // (from -100 HU at 5.5 mm to +20 at 6.0: -30 at 5.5 + 0.5 * 70 / 120 = 5.792).
        let s = first_rise(&ct, o, d, (1.0, 16.0), &septum).unwrap();
        assert!((s - 5.792).abs() < 0.01, "{s}");
        // Not beyond the window's end, nor from inside the muscle.
        assert_eq!(first_rise(&ct, o, d, (1.0, 9.0), &interface), None);
        assert_eq!(first_rise(&ct, o, d, (11.0, 16.0), &interface), None);
        // Leaving the volume first.
        assert_eq!(first_rise(&ct, o, d, (25.0, 40.0), &interface), None);
        // Every rise: with no run required, the septum's and the muscle's.
        let both = all_rises(&ct, o, d, (1.0, 16.0), &septum);
        assert_eq!(both.len(), 2, "{both:?}");
        assert!((both[1] - 9.733).abs() < 0.01, "{both:?}");
    }

    #[test]
    fn a_fat_column_has_no_fascia_and_the_contrast_reads_both_sides() {
        let fat_only = layered(-100.0);
        let (o, d) = ([0.75, 0.75, 0.0], [0.0, 0.0, 1.0]);
        assert_eq!(
            first_rise(&fat_only, o, d, (1.0, 16.0), &Interface::default()),
            None
        );
        let ct = layered(50.0);
        let [above, below] = contrast(&ct, [0.75, 0.75, 9.75], d).unwrap();
        assert_eq!((above, below), (-100.0, 50.0));
    }
}
