//! The independent random validation set of a training: seeded Latin hypercube inputs that the
//! greedy choice of training points never sees. The training stops on their errors and the file
//! states them, so the stated error is one measured on inputs the training did not choose.

use super::super::format::InputSpec;
use super::{push_node_errors, HeldOutErrors};
use crate::rom::eval::Evaluator;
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

/// Seed of the validation set unless one is given. Any fixed number: `rom validate` draws its
/// inputs uniformly from its own seed, and the hypercube mixes its seed first (`mix`), so even
/// the same number gives other inputs there.
pub const DEFAULT_VALIDATION_SEED: u64 = 1;

impl RandomValidation {
    /// Defaults: 30 inputs for one input, 10 per input for more (30 for three threads). Why:
    /// a fresh input exceeds the max of `n` random ones with probability about 1 / (n + 1),
    /// and each costs one full solve.
    pub fn new(input_count: usize) -> Self {
        RandomValidation {
            samples: if input_count <= 1 {
                30
            } else {
                10 * input_count
            },
            seed: DEFAULT_VALIDATION_SEED,
        }
    }

    /// The inputs (input units): a Latin hypercube over the inputs' ranges, one sample in each
    /// of `samples` equal slices of every input's range, uniform within its slice, the slices
    /// paired at random between inputs.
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
                        let unit = (slice[i] as f64 + random.uniform()) / n as f64;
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
        let mut evaluator = Evaluator::new(rom)?;
        let mut out = vec![0.0f32; 3 * rom.vertex_count()];
        let mut per_point = Vec::with_capacity(self.points.len());
        let mut per_node = Vec::with_capacity(self.points.len() * rom.vertex_count());
        for (x, exact) in self.points.iter().zip(&self.exact) {
            evaluator.evaluate(x, &mut out)?;
            per_point.push(push_node_errors(&out, exact, &mut per_node));
        }
        Ok(HeldOutErrors {
            per_point,
            per_node,
        })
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
                name: format!("thread{}.force", k + 1),
                unit: "N".into(),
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
}
