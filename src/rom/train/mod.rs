//! Greedy training of a ROM over an abstract source of full-order snapshots (native only).
//!
//! The snapshot source is any `FnMut(&[f64]) -> Result<Vec<f64>>`: the skin displacement (mm,
//! `3n` values, x y z per skin vertex in the order of the skin surface) for given inputs. The
//! scenario module wraps its FE solves in one; tests use analytic families.
//!
//! # The greedy loop
//!
//! 1. A deterministic **plan** of input points: the initial training points (the ends and the
//!    middle for one input; the corners and the centre of the box for two or three, the centre
//!    and the face centres beyond), then points on and near the faces and a low-discrepancy
//!    sequence (van der Corput / Halton, thread forces crowded towards 0 N; [`super::plan`]).
//! 2. The first `held_out` points of the sequence are solved and held out: the greedy loop
//!    chooses the next training point among them.
//! 3. A random validation set ([`RandomValidation`], a seeded Latin hypercube over the input
//!    ranges, thread forces crowded towards 0 N) is solved once; the greedy loop never chooses
//!    from it.
//! 4. Build the ROM from the training points (POD + interpolation + quantization: exactly the
//!    file that would be written), evaluate it at the held-out points and at the validation
//!    inputs, take the error at every skin node.
//! 5. Stop if the max error over the validation inputs is below the tolerance (`ToleranceMet`)
//!    or the budget of solves is spent (`BudgetSpent`); otherwise move the held-out point with
//!    the largest error into the training set, solve the next point of the sequence as a new
//!    held-out point, repeat. The file states the validation inputs' errors: the held-out points
//!    are biased low (their worst are moved into training), the validation inputs are not.
//!
//! Every snapshot can be kept in a [`SnapshotStore`] (one file per point, written atomically):
//! a restarted run reuses them and does only the solves that are missing. Because the plan is
//! fixed in advance, the solves can be split over machines ([`solve_shard`], `--shard I/N`) and
//! the stores merged ([`merge_stores`]); training from the merged store ([`train_from_store`])
//! then gives the same bytes as one machine with the same budget.

use super::eval::Evaluator;
use super::format::{
    InputSpec, InterpolationData, InterpolationKind, ModeEncoding, ModesInfo, Provenance, RomFile,
    RomHeader, Skin, StopReason, ValidationKind, ValidationReport,
};
use super::plan::{initial_points, plan};
use super::pod::{Pod, Truncation};
use super::quantize::{assemble, RomParts};
pub use super::shard::{solve_shard, Shard, ShardReport};
pub use super::store::{merge_stores, SnapshotStore};
use crate::{Error, Result};

mod bases;
mod validation;
use bases::Bases;
pub(crate) use validation::ValidationSolves;
pub use validation::{
    RandomValidation, XorShift, DEFAULT_VALIDATION_SAMPLES, DEFAULT_VALIDATION_SEED,
};

/// Where the trainer's full-order data come from. Any `FnMut(&[f64]) -> Result<Vec<f64>>` is a
/// source of values only.
pub trait SnapshotSource {
    /// The skin displacement at the inputs `x` (mm, `3n`: x y z per skin vertex).
    fn solve(&mut self, x: &[f64]) -> Result<Vec<f64>>;

    /// Its derivatives at `x` towards every input (mm per input unit, input after input, `3n`
    /// each), for the Hermite interpolants; `None` when this source has none.
    fn slopes(&mut self, _x: &[f64]) -> Result<Option<Vec<f64>>> {
        Ok(None)
    }
}

impl<F: FnMut(&[f64]) -> Result<Vec<f64>>> SnapshotSource for F {
    fn solve(&mut self, x: &[f64]) -> Result<Vec<f64>> {
        self(x)
    }
}

/// The skin and the names that go with it into the file.
#[derive(Clone, Debug, Default)]
pub struct SurfaceInfo {
    pub skin: Skin,
    pub regions: Vec<String>,
    pub landmarks: Vec<String>,
    pub threads: Vec<String>,
}

/// The training set-up.
#[derive(Clone, Debug)]
pub struct TrainConfig {
    pub inputs: Vec<InputSpec>,
    /// Target max displacement error per node over the random validation inputs, mm.
    pub tolerance_mm: f64,
    /// Budget of full-order solves (training and held-out together; the validation set's
    /// solves come on top).
    pub max_solves: usize,
    /// Number of held-out points (kept constant: each one moved to training is replaced).
    pub held_out: usize,
    /// Mode truncation; `None` keeps the fewest modes projecting every training snapshot within
    /// a tenth of the tolerance.
    pub truncation: Option<Truncation>,
    /// Compare the Hermite RBFs (values and gradients) as well: the source's
    /// [`SnapshotSource::slopes`] are fetched at every training point.
    pub slopes: bool,
    /// The random validation set the training stops on and the file states.
    pub validation: RandomValidation,
}

impl TrainConfig {
    /// Defaults: 0.01 mm, 8 held-out points and 40 solves for one input; for d inputs
    /// 10 d held-out points and 60 d solves; the validation set of [`RandomValidation::new`].
    pub fn new(inputs: Vec<InputSpec>) -> Self {
        let d = inputs.len().max(1);
        let (held_out, max_solves) = if d == 1 { (8, 40) } else { (10 * d, 60 * d) };
        TrainConfig {
            inputs,
            tolerance_mm: 0.01,
            max_solves,
            held_out,
            truncation: None,
            slopes: false,
            validation: RandomValidation::new(),
        }
    }

    fn truncation(&self) -> Truncation {
        self.truncation
            .unwrap_or(Truncation::MaxErrorMm(self.tolerance_mm / 10.0))
    }

    pub(crate) fn check(&self) -> Result<()> {
        if self.inputs.is_empty() {
            return Err(Error::Invalid("training needs at least one input".into()));
        }
        let initial = initial_points(&self.inputs).len();
        if self.max_solves < initial + self.held_out {
            return Err(Error::Invalid(format!(
                "a budget of {} solves is below the {initial} initial training points plus {} held-out points: raise the budget",
                self.max_solves, self.held_out
            )));
        }
        if self.held_out == 0 {
            return Err(Error::Invalid(
                "training needs at least one held-out point to choose the next training point from"
                    .into(),
            ));
        }
        if self.validation.samples == 0 {
            return Err(Error::Invalid(
                "training needs at least one random validation input to measure its error: give --validation-samples 1 or more".into(),
            ));
        }
        Ok(())
    }
}

/// One step of the greedy loop.
#[derive(Clone, Debug, PartialEq)]
pub struct GreedyStep {
    pub training_points: usize,
    pub modes: usize,
    /// Largest error over the random validation inputs and skin nodes, mm (what the stopping
    /// rule compares with the tolerance).
    pub max_error_mm: f64,
    /// Largest error over the held-out points the next training point is chosen from, mm.
    pub held_out_max_error_mm: f64,
}

/// The trained ROM and how it was reached.
#[derive(Clone, Debug)]
pub struct TrainOutcome {
    pub rom: RomFile,
    pub training_points: Vec<Vec<f64>>,
    pub held_out_points: Vec<Vec<f64>>,
    /// The random validation inputs the stated errors are measured on.
    pub validation_points: Vec<Vec<f64>>,
    pub history: Vec<GreedyStep>,
    /// Solves done by this call (not taken from the store).
    pub fresh_solves: usize,
}

/// The error (mm) of each skin vertex of an `evaluated` ROM face (`3n`, mm) against the `exact`
/// full solve, appended to `per_node`; returns their maximum.
pub(crate) fn push_node_errors(evaluated: &[f32], exact: &[f64], per_node: &mut Vec<f64>) -> f64 {
    let mut worst = 0.0f64;
    for (a, b) in evaluated.chunks_exact(3).zip(exact.chunks_exact(3)) {
        let e = (0..3)
            .map(|c| (f64::from(a[c]) - b[c]).powi(2))
            .sum::<f64>()
            .sqrt();
        worst = worst.max(e);
        per_node.push(e);
    }
    worst
}

/// One greedy step's bookkeeping, shared by both trainers: the held-out point with the largest
/// max-over-skin error (its index among `held_out` and the error, mm) and the largest error over
/// the validation inputs (`checked`, mm), shown on the progress bar and appended to `history`.
pub(crate) fn record_step(
    held_out: &[f64],
    checked: &[f64],
    training_points: usize,
    rom: &RomFile,
    bar: &indicatif::ProgressBar,
    history: &mut Vec<GreedyStep>,
) -> (usize, f64) {
    let (worst, held_out_max) =
        held_out.iter().enumerate().fold(
            (0, 0.0f64),
            |best, (i, &e)| if e > best.1 { (i, e) } else { best },
        );
    let max_error = checked.iter().fold(0.0f64, |a, &b| a.max(b));
    bar.set_message(format!(
        "{training_points} training, max error {max_error:.5} mm on {} random inputs ({held_out_max:.5} mm held out)",
        checked.len()
    ));
    history.push(GreedyStep {
        training_points,
        modes: rom.mode_count(),
        max_error_mm: max_error,
        held_out_max_error_mm: held_out_max,
    });
    (worst, held_out_max)
}

/// What the file states of a trained ROM's accuracy: its errors on the validation inputs
/// (`checked`), with the set's size and seed, and the held-out figures that steered training.
pub(crate) struct StatedValidation {
    pub(crate) checked: HeldOutErrors,
    pub(crate) set: RandomValidation,
    pub(crate) held_out_max_error_mm: f64,
    pub(crate) held_out_samples: usize,
    pub(crate) training_solves: usize,
    pub(crate) stop_reason: StopReason,
}

impl StatedValidation {
    pub(crate) fn report(self) -> ValidationReport {
        let max_error_mm = self.checked.per_point.iter().fold(0.0f64, |a, &b| a.max(b));
        ValidationReport {
            max_error_mm,
            p95_error_mm: percentile(self.checked.per_node, 0.95),
            held_out_samples: self.held_out_samples as u32,
            training_solves: self.training_solves as u32,
            stop_reason: self.stop_reason,
            kind: ValidationKind::LatinHypercube,
            samples: self.checked.per_point.len() as u32,
            seed: Some(self.set.seed),
            held_out_max_error_mm: Some(self.held_out_max_error_mm),
        }
    }
}

pub(crate) fn progress(total: usize, what: &str) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(total as u64);
    if let Ok(style) = indicatif::ProgressStyle::with_template(&format!(
        "{{bar:40}} {{pos}}/{{len}} {what} ({{elapsed}}, about {{eta}} left) {{msg}}"
    )) {
        bar.set_style(style);
    }
    bar
}

// ---------------------------------------------------------------------------------------------
// The greedy loop

/// Trains a ROM, solving with `solve` whatever the store (if any) does not already hold.
pub fn train<F: SnapshotSource>(
    config: &TrainConfig,
    surface: &SurfaceInfo,
    provenance: &Provenance,
    store: Option<&SnapshotStore>,
    solve: F,
) -> Result<TrainOutcome> {
    train_observed(config, surface, provenance, store, solve, |_| {})
}

/// [`train`], telling `on_step` the held-out error after each greedy step (the server's training
/// jobs stream it to the page).
pub fn train_observed<F, S>(
    config: &TrainConfig,
    surface: &SurfaceInfo,
    provenance: &Provenance,
    store: Option<&SnapshotStore>,
    solve: F,
    mut on_step: S,
) -> Result<TrainOutcome>
where
    F: SnapshotSource,
    S: FnMut(&GreedyStep),
{
    config.check()?;
    // The plan's points, then the validation inputs (indices from `planned` on).
    let mut points = plan(&config.inputs, config.max_solves);
    let planned = points.len();
    let validation_points = config.validation.points(&config.inputs);
    points.extend(validation_points.iter().cloned());
    let mut snapshots = Snapshots {
        points: &points,
        values: vec![None; points.len()],
        slopes: vec![None; points.len()],
        store,
        source: solve,
        fresh: 0,
        expected_len: 3 * surface.skin.vertex_count(),
        bar: progress(points.len(), "full-order solves"),
    };
    let initial = initial_points(&config.inputs).len();
    let mut training: Vec<usize> = (0..initial).collect();
    let mut held_out: Vec<usize> = (initial..initial + config.held_out).collect();
    let mut next = initial + config.held_out;
    let mut history = Vec::new();
    for &i in training.iter().chain(&held_out) {
        snapshots.fetch(i)?;
    }
    let validation = snapshots.validation_solves(planned)?;
    loop {
        for &i in training.iter().chain(&held_out) {
            snapshots.fetch(i)?;
        }
        if config.slopes {
            for &i in &training {
                snapshots.fetch_slopes(i)?;
            }
        }
        let bases = Bases::new(config, &points, &training, &snapshots)?;
        // The kinds are compared before quantization (which adds at most a tenth of the
        // tolerance, and costs a sweep of the input box per kind); only the best is quantized.
        let mut best: Option<(InterpolationKind, f64)> = None;
        let mut first_failure = None;
        for kind in interpolation_candidates(config.inputs.len(), config.slopes) {
            match bases.unquantized_max_error(config, kind, &points, &held_out, &snapshots) {
                Ok(max) if best.is_none_or(|b| max < b.1) => best = Some((kind, max)),
                Ok(_) => {}
                Err(e) => first_failure = first_failure.or(Some(e)),
            }
        }
        let Some((kind, _)) = best else {
            return Err(first_failure.unwrap_or_else(|| Error::Invalid("no interpolation".into())));
        };
        let rom = build_rom(config, surface, provenance, &bases, kind)?;
        let errors = held_out_errors(&rom, &points, &held_out, &snapshots)?;
        let checked = validation.errors(&rom)?;
        let (worst, held_out_max) = record_step(
            &errors.per_point,
            &checked.per_point,
            training.len(),
            &rom,
            &snapshots.bar,
            &mut history,
        );
        on_step(&history[history.len() - 1]);
        let max_error = history[history.len() - 1].max_error_mm;
        let stop = if max_error <= config.tolerance_mm {
            Some(StopReason::ToleranceMet)
        } else if next >= planned {
            Some(StopReason::BudgetSpent)
        } else {
            None
        };
        if let Some(stop_reason) = stop {
            snapshots.bar.finish_and_clear();
            let mut rom = rom;
            rom.header.validation = StatedValidation {
                checked,
                set: config.validation,
                held_out_max_error_mm: held_out_max,
                held_out_samples: held_out.len(),
                training_solves: training.len() + held_out.len(),
                stop_reason,
            }
            .report();
            rom.validate()?;
            return Ok(TrainOutcome {
                rom,
                training_points: training.iter().map(|&i| points[i].clone()).collect(),
                held_out_points: held_out.iter().map(|&i| points[i].clone()).collect(),
                validation_points,
                history,
                fresh_solves: snapshots.fresh,
            });
        }
        training.push(held_out.remove(worst));
        held_out.push(next);
        next += 1;
    }
}

/// Trains from a store that already holds every solve the plan can need (after [`merge_stores`]).
pub fn train_from_store(
    config: &TrainConfig,
    surface: &SurfaceInfo,
    provenance: &Provenance,
    store: &SnapshotStore,
) -> Result<TrainOutcome> {
    train(
        config,
        surface,
        provenance,
        Some(store),
        MissingFromStore(store),
    )
}

/// The source of a training from merged shards: everything should be in the store already.
struct MissingFromStore<'a>(&'a SnapshotStore);

impl SnapshotSource for MissingFromStore<'_> {
    fn solve(&mut self, x: &[f64]) -> Result<Vec<f64>> {
        Err(Error::Invalid(format!(
            "no snapshot for inputs {x:?} in {} or its merged shards: run the missing shard",
            self.0.dir().display()
        )))
    }

    fn slopes(&mut self, x: &[f64]) -> Result<Option<Vec<f64>>> {
        Err(Error::Invalid(format!(
            "no derivatives for inputs {x:?} in {} or its merged shards: run the missing shard, with the same --no-slopes setting as this merge",
            self.0.dir().display()
        )))
    }
}

struct Snapshots<'a, F> {
    points: &'a [Vec<f64>],
    values: Vec<Option<Vec<f64>>>,
    /// The derivatives at the training points (input after input), fetched when needed.
    slopes: Vec<Option<Vec<f64>>>,
    store: Option<&'a SnapshotStore>,
    source: F,
    fresh: usize,
    expected_len: usize,
    bar: indicatif::ProgressBar,
}

impl<F: SnapshotSource> Snapshots<'_, F> {
    fn fetch(&mut self, i: usize) -> Result<()> {
        if self.values[i].is_some() {
            return Ok(());
        }
        let x = &self.points[i];
        let stored = match self.store {
            Some(store) => store.load(x)?,
            None => None,
        };
        let values = match stored {
            Some(values) => values,
            None => {
                let values = self.source.solve(x)?;
                if let Some(store) = self.store {
                    store.save(x, &values)?;
                }
                self.fresh += 1;
                values
            }
        };
        check_field(x, "snapshot", &values, 1, self.expected_len / 3)?;
        self.values[i] = Some(values);
        self.bar.inc(1);
        Ok(())
    }

    /// The derivatives at point `i`: from the store, else from the source (then stored).
    fn fetch_slopes(&mut self, i: usize) -> Result<()> {
        if self.slopes[i].is_some() {
            return Ok(());
        }
        let x = &self.points[i];
        let stored = match self.store {
            Some(store) => store.load_slope(x)?,
            None => None,
        };
        let slopes = match stored {
            Some(slopes) => slopes,
            None => {
                let slopes = required_slopes(&mut self.source, x)?;
                if let Some(store) = self.store {
                    store.save_slope(x, &slopes)?;
                }
                slopes
            }
        };
        check_field(
            x,
            "derivative snapshot",
            &slopes,
            x.len(),
            self.expected_len / 3,
        )?;
        self.slopes[i] = Some(slopes);
        Ok(())
    }

    fn get(&self, i: usize) -> &[f64] {
        self.values[i].as_deref().unwrap_or(&[])
    }

    /// The validation inputs (points `from..`) solved, each from the store or the source.
    fn validation_solves(&mut self, from: usize) -> Result<ValidationSolves> {
        for i in from..self.points.len() {
            self.fetch(i)?;
        }
        Ok(ValidationSolves {
            points: self.points[from..].to_vec(),
            exact: (from..self.points.len())
                .map(|i| self.get(i).to_vec())
                .collect(),
        })
    }
}

/// The source's derivatives at `x`, which the Hermite interpolants cannot do without.
pub(crate) fn required_slopes<F: SnapshotSource>(source: &mut F, x: &[f64]) -> Result<Vec<f64>> {
    source.slopes(x)?.ok_or_else(|| {
        Error::Invalid(format!(
            "the Hermite interpolants need derivatives at {x:?}, which this snapshot source cannot give: train without slopes"
        ))
    })
}

/// A snapshot (or its derivatives, one block of `3n` per input) at `x` of `blocks * 3n` finite
/// values, `n` the skin's vertex count.
fn check_field(x: &[f64], what: &str, values: &[f64], blocks: usize, n: usize) -> Result<()> {
    let expected = blocks * 3 * n;
    if values.len() != expected {
        return Err(Error::Invalid(format!(
            "the {what} for inputs {x:?} has {} values, {blocks} x 3 x {n} skin vertices = {expected} expected",
            values.len(),
        )));
    }
    if let Some(bad) = values.iter().position(|v| !v.is_finite()) {
        return Err(Error::Invalid(format!(
            "the {what} for inputs {x:?} has a non-finite value at {bad} (vertex {}): the solve diverged",
            bad / 3 % n.max(1)
        )));
    }
    Ok(())
}

/// The interpolations the trainer compares on its held-out solves at every greedy step: for one
/// input the plain cubic spline and the spline over log-warped inputs, from a mild warp to a
/// strong one (scale 0.05 of the range is `ln(1 + F / 1 N)` over 0..20 N); for several the RBF
/// over the inputs and over the inputs log-warped, from a mild warp to `ln(1 + F / 0.2 N)`, and
/// `with_slopes` the Hermite RBFs over the same warps as well. Why the warps: a thread's response
/// is steepest in its first newtons, where a spline uniform in the force is worst.
pub(crate) fn interpolation_candidates(inputs: usize, with_slopes: bool) -> Vec<InterpolationKind> {
    const SCALES: [f64; 6] = [1.0, 0.3, 0.1, 0.05, 0.02, 0.01];
    if inputs != 1 {
        let mut kinds = vec![InterpolationKind::RbfCubicLinear];
        kinds.extend(SCALES.map(|scale| InterpolationKind::RbfCubicLinearLogWarped { scale }));
        if with_slopes {
            kinds.push(InterpolationKind::RbfCubicHermite);
            kinds.extend(SCALES.map(|scale| InterpolationKind::RbfCubicHermiteLogWarped { scale }));
        }
        return kinds;
    }
    let mut kinds = vec![InterpolationKind::CubicSplineNotAKnot];
    kinds.extend(SCALES.map(|scale| InterpolationKind::CubicSplineLogWarped { scale }));
    kinds
}

fn build_rom(
    config: &TrainConfig,
    surface: &SurfaceInfo,
    provenance: &Provenance,
    bases: &Bases,
    interpolation: InterpolationKind,
) -> Result<RomFile> {
    rom_from_basis(
        config.inputs.clone(),
        config.tolerance_mm,
        surface,
        provenance,
        bases.basis_for(interpolation).clone(),
        interpolation,
        |basis| bases.interpolation_data(basis, interpolation, config.inputs.len()),
    )
}

/// The ROM file of a POD `basis` (quantized, validation still to be filled in) with the
/// interpolation data `data` makes from it: the samples, the reduced coordinates there and the
/// slopes (empty without). Shared by both trainers.
pub(super) fn rom_from_basis(
    inputs: Vec<InputSpec>,
    tolerance_mm: f64,
    surface: &SurfaceInfo,
    provenance: &Provenance,
    basis: Pod,
    interpolation: InterpolationKind,
    data: impl FnOnce(&Pod) -> (Vec<f64>, Vec<f64>, Vec<f64>),
) -> Result<RomFile> {
    let (samples, coordinates, slopes) = data(&basis);
    let header = RomHeader {
        inputs,
        tolerance_mm,
        validation: ValidationReport::not_trained(),
        provenance: provenance.clone(),
        regions: surface.regions.clone(),
        landmarks: surface.landmarks.clone(),
        threads: surface.threads.clone(),
        modes: ModesInfo {
            count: 0,
            encoding: ModeEncoding::F32,
            quantization_bound_mm: 0.0,
            energy_captured: basis.energy_captured,
        },
        interpolation,
    };
    Ok(assemble(RomParts {
        header,
        skin: surface.skin.clone(),
        mean: basis.mean,
        modes: basis.modes,
        interpolation: InterpolationData {
            samples,
            coordinates,
            slopes,
        },
    })?)
}

/// The errors (mm) of a ROM on its held-out points: per point the largest over the skin, and per
/// point and skin vertex (point after point).
pub(crate) struct HeldOutErrors {
    pub(crate) per_point: Vec<f64>,
    pub(crate) per_node: Vec<f64>,
}

fn held_out_errors<F: SnapshotSource>(
    rom: &RomFile,
    points: &[Vec<f64>],
    held_out: &[usize],
    snapshots: &Snapshots<'_, F>,
) -> Result<HeldOutErrors> {
    errors_at(rom, held_out, |i| &points[i], |i| snapshots.get(i))
}

/// The ROM's errors at the points `held_out` (indices): `input(i)` is the point's input values,
/// `exact(i)` its full solve's skin displacement (`3n`, mm). Shared by both trainers.
pub(crate) fn errors_at<'a>(
    rom: &RomFile,
    held_out: &[usize],
    input: impl Fn(usize) -> &'a [f64],
    exact: impl Fn(usize) -> &'a [f64],
) -> Result<HeldOutErrors> {
    let mut evaluator = Evaluator::new(rom)?;
    let n = rom.vertex_count();
    let mut out = vec![0.0f32; 3 * n];
    let mut per_point = Vec::with_capacity(held_out.len());
    let mut per_node = Vec::with_capacity(held_out.len() * n);
    for &i in held_out {
        evaluator.evaluate(input(i), &mut out)?;
        per_point.push(push_node_errors(&out, exact(i), &mut per_node));
    }
    Ok(HeldOutErrors {
        per_point,
        per_node,
    })
}

/// The `q`-quantile (nearest rank) of `values`.
pub(crate) fn percentile(mut values: Vec<f64>, q: f64) -> f64 {
    if values.is_empty() {
        return 0.0;
    }
    values.sort_by(f64::total_cmp);
    let rank = ((q * values.len() as f64).ceil() as usize).clamp(1, values.len());
    values[rank - 1]
}

/// The current time, ISO 8601 UTC (for `Provenance::created_utc`).
pub fn now_utc() -> String {
    let seconds = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs()) as i64;
    let (days, rest) = (seconds.div_euclid(86_400), seconds.rem_euclid(86_400));
    // Civil date from days since 1970-01-01 (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "{year:04}-{month:02}-{day:02}T{:02}:{:02}:{:02}Z",
        rest / 3600,
        rest % 3600 / 60,
        rest % 60
    )
}
