//! The independent random validation set of a training: seeded Latin hypercube inputs that the
//! greedy choice of training points never sees. The training stops on their errors and the file
//! states them, so the stated error is one measured on inputs the training did not choose.
//!
//! The stated figure is the largest error over the set: an estimate of the largest error over the
//! whole input box, which fresh random inputs should not exceed by much. A thread's response is
//! steepest near 0 N, where the tissue takes up the pull, and a ROM's error is largest there, in
//! a small part of the box; inputs drawn uniformly meet that part rarely, so their max varied
//! by a factor of several between seeds. A thread force's coordinate is therefore drawn from the
//! plan's mixture density ([`crate::rom::plan::FORCE_PLAN_WARP`]: 2.6 times the uniform density
//! at 0 N, 0.69 times at the top), other inputs uniformly.

use super::super::format::InputSpec;
use super::{errors_at, HeldOutErrors};
use crate::rom::plan::{validation_warp, warped};
use crate::rom::RomFile;
use crate::Result;

/// The random validation set's size and seed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RandomValidation {
    /// Inputs drawn (each one full solve, on top of the training budget). At least 1.
    pub samples: usize,
    /// Seed of the draw: the same seed, inputs and count give the same inputs.
    pub seed: u64,
}

/// Size of the validation set unless one is given. Why 50: the max over 30 inputs, uniform ones
/// especially, was often exceeded by more than half by the max of 50 fresh uniform inputs on
/// steep responses (`rom validate`'s check; tests/rom.rs measures it); each input costs one
/// full solve (a sweep state for one input).
pub const DEFAULT_VALIDATION_SAMPLES: usize = 50;

/// Seed of the validation set unless one is given. Any fixed number: `rom validate` draws its
/// inputs uniformly from its own seed, and the hypercube mixes its seed first (`mix`), so even
/// the same number gives other inputs there.
pub const DEFAULT_VALIDATION_SEED: u64 = 1;

impl Default for RandomValidation {
    fn default() -> Self {
        Self::new()
    }
}

impl RandomValidation {
    /// Defaults: [`DEFAULT_VALIDATION_SAMPLES`] inputs and [`DEFAULT_VALIDATION_SEED`].
    pub fn new() -> Self {
        RandomValidation {
            samples: DEFAULT_VALIDATION_SAMPLES,
            seed: DEFAULT_VALIDATION_SEED,
        }
    }

    /// The inputs (input units): a Latin hypercube, one sample in each of `samples` slices of
    /// equal probability of every input, placed at random within its slice, the slices paired at
    /// random between inputs. A thread force's slices are those of the mixture density of
    /// [`crate::rom::plan::FORCE_PLAN_WARP`] (narrower near 0 N), other inputs' are equal parts
    /// of their range.
    pub fn points(&self, inputs: &[InputSpec]) -> Vec<Vec<f64>> {
        let n = self.samples;
        let mut random = XorShift::new(mix(self.seed));
        let slices: Vec<Vec<usize>> = inputs.iter().map(|_| random.permutation(n)).collect();
        (0..n)
            .map(|i| {
                inputs
                    .iter()
                    .zip(&slices)
                    .map(|(spec, slice)| {
                        let quantile = (slice[i] as f64 + random.uniform()) / n as f64;
                        let unit = warped(quantile, validation_warp(spec));
                        spec.min + unit * (spec.max - spec.min)
                    })
                    .collect()
            })
            .collect()
    }
}

/// SplitMix64's finalizer: spreads a small seed over all 64 bits (never 0 out, for xorshift).
fn mix(seed: u64) -> u64 {
    let mut z = seed.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    (z ^ (z >> 31)).max(1)
}

/// xorshift64*: a seeded generator, so that a draw of inputs can be repeated.
pub struct XorShift(u64);

impl XorShift {
    /// The generator from `seed` (0 is taken as 1: xorshift never leaves 0).
    pub fn new(seed: u64) -> Self {
        XorShift(seed.max(1))
    }

    /// The next number, uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
    }

    /// A random permutation of `0..n` (Fisher-Yates).
    fn permutation(&mut self, n: usize) -> Vec<usize> {
        let mut order: Vec<usize> = (0..n).collect();
        for i in (1..n).rev() {
            let j = ((self.uniform() * (i + 1) as f64) as usize).min(i);
            order.swap(i, j);
        }
        order
    }
}

/// The validation inputs and their full solves (skin displacement, mm, `3n` each).
pub(crate) struct ValidationSolves {
    pub(crate) points: Vec<Vec<f64>>,
    pub(crate) exact: Vec<Vec<f64>>,
}

impl ValidationSolves {
    /// A ROM's errors on the validation inputs.
    pub(crate) fn errors(&self, rom: &RomFile) -> Result<HeldOutErrors> {
        let all: Vec<usize> = (0..self.points.len()).collect();
        errors_at(rom, &all, |i| &self.points[i], |i| &self.exact[i])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn inputs() -> Vec<InputSpec> {
        [(0.0, 20.0), (0.0, 20.0), (0.0, 5.0)]
            .iter()
            .enumerate()
            .map(|(k, &(min, max))| InputSpec {
                name: format!("muscles.muscle{}", k + 1),
                unit: "1".into(),
                min,
                max,
                default: 0.0,
            })
            .collect()
    }

    #[test]
    fn the_hypercube_puts_one_sample_in_every_slice_of_every_input() {
        let inputs = inputs();
        let set = RandomValidation {
            samples: 17,
            seed: 5,
        };
        let points = set.points(&inputs);
        assert_eq!(points.len(), 17);
        for (k, spec) in inputs.iter().enumerate() {
            let mut slices: Vec<usize> = points
                .iter()
                .map(|p| ((p[k] - spec.min) / (spec.max - spec.min) * 17.0) as usize)
                .collect();
            slices.sort_unstable();
            assert_eq!(slices, (0..17).collect::<Vec<_>>(), "input {k}");
        }
        assert_eq!(
            points,
            set.points(&inputs),
            "the same seed, the same inputs"
        );
        let other = RandomValidation { seed: 6, ..set };
        assert_ne!(points, other.points(&inputs), "another seed, other inputs");
    }

    #[test]
    fn thread_forces_are_drawn_crowded_towards_zero() {
        let force = InputSpec {
            name: "thread1.force".into(),
            unit: "N".into(),
            min: 0.0,
            max: 20.0,
            default: 0.0,
        };
        let set = RandomValidation {
            samples: 400,
            seed: 3,
        };
        let points = set.points(std::slice::from_ref(&force));
        let below = |newtons: f64| points.iter().filter(|p| p[0] < newtons).count() as f64 / 400.0;
        // The mixture (u + ln(1 + u / 0.1) / ln 11) / 2 of the plan: 0.16 below 0.4 N (u = 0.02,
        // uniform 0.02), 0.55 below 4 N (u = 0.2), 0.95 below 18 N.
        let c = crate::rom::plan::FORCE_PLAN_WARP;
        for (newtons, tolerance) in [(0.4, 0.01), (4.0, 0.01), (18.0, 0.01)] {
            let u: f64 = newtons / 20.0;
            let expected = 0.5 * (u + (u / c).ln_1p() / (1.0 / c).ln_1p());
            let fraction = below(newtons);
            assert!(
                (fraction - expected).abs() <= tolerance,
                "below {newtons} N: {fraction}, the mixture gives {expected}"
            );
        }
    }
}
