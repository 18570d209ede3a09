//! Training of a one-input ROM from one continuation sweep (native only).
//!
//! A sweep over a uniform grid of the input's range solves every state for about the cost of a
//! few separate solves (each state starts from the extrapolation of the last ones), so the
//! whole grid is solved first, in the same sweep as the random validation inputs
//! ([`RandomValidation`]), and the greedy loop only *chooses* among the grid's states: the ends
//! first, then the held-out grid state with the largest error over all skin nodes, until the
//! error over the validation inputs is within the tolerance or `max_training` states are used.
//! The greedy choice never sees the validation inputs; the file states their errors. With
//! slopes (Hermite), the derivative `du/dx` of each chosen state comes from one load
//! sensitivity solve of the full model (`fem::sensitivity`), lazily, only for the states chosen.
//!
//! Every state and every derivative goes to the [`SnapshotStore`] as soon as it is known, so a
//! stopped training resumes without solving them again; `--shard I/N` solves one contiguous
//! slice of the sweep's states ([`sweep_shard`]).

use super::format::{InputSpec, InterpolationKind, Provenance, RomFile, StopReason};
use super::pod::{pod_with_directions, Truncation};
use super::train::{
    errors_at, interpolation_candidates, progress, record_step, rom_from_basis, GreedyStep,
    HeldOutErrors, RandomValidation, Shard, ShardReport, SnapshotStore, StatedValidation,
    SurfaceInfo, TrainOutcome, ValidationSolves,
};
use crate::{Error, Result};

/// The full model seen by the sweep trainer (input units; skin displacements in mm, `3n`).
pub trait SweepSource {
    /// Solves the states at `values` (increasing) by continuation, handing each to `on_state`
    /// as soon as it is solved.
    fn sweep(
        &mut self,
        values: &[f64],
        on_state: &mut dyn FnMut(usize, Vec<f64>) -> Result<()>,
    ) -> Result<()>;
    /// `du/dx` of the skin (mm per input unit) at the state `value` (solving it again when it
    /// is not held, e.g. after a resume).
    fn slope(&mut self, value: f64) -> Result<Vec<f64>>;
}

/// The sweep trainer's settings.
#[derive(Clone, Debug)]
pub struct SweepConfig {
    pub input: InputSpec,
    /// States of the uniform grid over the input's range, both ends included.
    pub points: usize,
    /// Most states used for training (the others are held out).
    pub max_training: usize,
    /// Target max displacement error per node over the random validation inputs, mm.
    pub tolerance_mm: f64,
    /// Compare the Hermite kinds (with slopes) as well as the value-only splines.
    pub slopes: bool,
    /// The random validation inputs (solved in the same sweep as the grid) the training stops
    /// on and the file states.
    pub validation: RandomValidation,
}

impl SweepConfig {
    /// The set-up: 26 states, at most 7 for training, 0.01 mm, with slopes; the
    /// validation set of [`RandomValidation::new`].
    pub fn new(input: InputSpec) -> Self {
        SweepConfig {
            input,
            points: 26,
            max_training: 7,
            tolerance_mm: 0.01,
            slopes: true,
            validation: RandomValidation::new(),
        }
    }

    /// The grid, input units (the same values as `facetwin sweep --param NAME=FROM:TO:COUNT`).
    pub fn grid(&self) -> Vec<f64> {
        let (a, b) = (self.input.min, self.input.max);
        let n = self.points;
        (0..n)
            .map(|i| a + (b - a) * i as f64 / (n - 1) as f64)
            .collect()
    }

    /// The validation inputs (input units), in the order drawn.
    pub fn validation_values(&self) -> Vec<f64> {
        self.validation
            .points(std::slice::from_ref(&self.input))
            .into_iter()
            .map(|p| p[0])
            .collect()
    }

    /// Every state the sweep solves, increasing: the grid and the validation inputs.
    pub fn sweep_values(&self) -> Vec<f64> {
        let mut values = self.grid();
        values.extend(self.validation_values());
        values.sort_by(f64::total_cmp);
        values.dedup();
        values
    }

    fn check(&self) -> Result<()> {
        if self.validation.samples == 0 {
            return Err(Error::Invalid(
                "training needs at least one random validation input to measure its error: give --validation-samples 1 or more".into(),
            ));
        }
        if self.points < 3 || self.max_training < 2 || self.max_training >= self.points {
            return Err(Error::Invalid(format!(
                "a sweep of {} states with at most {} for training: give at least 3 states and between 2 and states - 1 training states",
                self.points, self.max_training
            )));
        }
        Ok(())
    }
}

/// Solves the states `values[i]` (`i` in `indices`, increasing) the store lacks, by continuation
/// over each run of missing states.
fn solve_missing(
    values: &[f64],
    indices: &[usize],
    store: &SnapshotStore,
    source: &mut dyn SweepSource,
    bar: &indicatif::ProgressBar,
) -> Result<usize> {
    let mut missing = Vec::new();
    for &i in indices {
        if store.load(&[values[i]])?.is_none() {
            missing.push(i);
        } else {
            bar.inc(1);
        }
    }
    // Contiguous runs: each is one sweep (a resumed run continues where it stopped).
    let mut solved = 0;
    for run in missing.chunk_by(|a, b| b == &(a + 1)) {
        let run_values: Vec<f64> = run.iter().map(|&i| values[i]).collect();
        source.sweep(&run_values, &mut |k, state| {
            store.save(&[run_values[k]], &state)?;
            solved += 1;
            bar.inc(1);
            Ok(())
        })?;
    }
    Ok(solved)
}

/// Solves this shard's contiguous slice of the sweep's states (grid and validation inputs) into
/// `store`.
pub fn sweep_shard(
    config: &SweepConfig,
    store: &SnapshotStore,
    shard: Shard,
    source: &mut dyn SweepSource,
) -> Result<ShardReport> {
    config.check()?;
    let grid = config.sweep_values();
    let n = grid.len();
    let from = n * (shard.index - 1) / shard.count;
    let to = n * shard.index / shard.count;
    let mine: Vec<usize> = (from..to).collect();
    let bar = progress(mine.len(), "sweep states");
    let solved = solve_missing(&grid, &mine, store, source, &bar)?;
    bar.finish_and_clear();
    Ok(ShardReport {
        assigned: mine.len(),
        solved,
        reused: mine.len() - solved,
    })
}

/// The grid's states and the slopes fetched so far.
struct States<'a> {
    grid: Vec<f64>,
    values: Vec<Vec<f64>>,
    slopes: Vec<Option<Vec<f64>>>,
    store: &'a SnapshotStore,
    fresh_slopes: usize,
}

impl States<'_> {
    fn slope(&mut self, i: usize, source: &mut dyn SweepSource) -> Result<&[f64]> {
        if self.slopes[i].is_none() {
            let x = [self.grid[i]];
            let slope = match self.store.load_slope(&x)? {
                Some(s) => s,
                None => {
                    let s = source.slope(x[0])?;
                    self.store.save_slope(&x, &s)?;
                    self.fresh_slopes += 1;
                    s
                }
            };
            if slope.len() != self.values[i].len() || slope.iter().any(|v| !v.is_finite()) {
                return Err(Error::Invalid(format!(
                    "the derivative at {} has {} values (or a non-finite one), {} expected",
                    x[0],
                    slope.len(),
                    self.values[i].len()
                )));
            }
            self.slopes[i] = Some(slope);
        }
        Ok(self.slopes[i].as_deref().unwrap_or(&[]))
    }
}

/// One greedy step of the sweep trainer: the interpolation kept and the state added after it.
#[derive(Clone, Debug, PartialEq)]
pub struct SweepStep {
    pub interpolation: InterpolationKind,
    /// Largest error over the random validation inputs, mm.
    pub max_error_mm: f64,
    /// Largest error over the held-out grid states, mm (what the kind was chosen on).
    pub held_out_max_error_mm: f64,
    /// Where the held-out error was largest (the next training state, unless the loop stops).
    pub worst_input: f64,
}

/// What the sweep trainer did besides the ROM.
#[derive(Clone, Debug)]
pub struct SweepOutcome {
    pub outcome: TrainOutcome,
    /// Derivative solves done now (not taken from the store).
    pub fresh_slopes: usize,
    /// Per greedy step (as `outcome.history`), the kind kept and the worst held-out state.
    pub steps: Vec<SweepStep>,
}

/// Trains over the sweep's states, solving whatever `store` lacks with `source`.
pub fn train_sweep(
    config: &SweepConfig,
    surface: &SurfaceInfo,
    provenance: &Provenance,
    store: &SnapshotStore,
    source: &mut dyn SweepSource,
    mut on_step: impl FnMut(&GreedyStep),
) -> Result<SweepOutcome> {
    config.check()?;
    let grid = config.grid();
    let n = grid.len();
    let extra = if config.slopes {
        config.max_training
    } else {
        0
    };
    let all = config.sweep_values();
    let bar = progress(all.len() + extra, "sweep states and derivatives");
    let solved = solve_missing(
        &all,
        &(0..all.len()).collect::<Vec<_>>(),
        store,
        source,
        &bar,
    )?;
    let expected = 3 * surface.skin.vertex_count();
    let values = load_states(&grid, store, expected)?;
    let validation_values = config.validation_values();
    let validation = ValidationSolves {
        exact: load_states(&validation_values, store, expected)?,
        points: validation_values.iter().map(|&x| vec![x]).collect(),
    };
    let mut states = States {
        grid,
        values,
        slopes: vec![None; n],
        store,
        fresh_slopes: 0,
    };
    let mut training = vec![0, n - 1];
    let mut history = Vec::new();
    let mut steps = Vec::new();
    loop {
        if config.slopes {
            for &i in &training {
                states.slope(i, source)?;
                bar.inc(1);
            }
        }
        let held_out = complement(n, &training);
        let candidate = best_rom(config, surface, provenance, &states, &training, &held_out)?;
        let checked = validation.errors(&candidate.0)?;
        let (worst, held_out_max) = record_step(
            &candidate.1.per_point,
            &checked.per_point,
            training.len(),
            &candidate.0,
            &bar,
            &mut history,
        );
        let max_error = max_of(&checked.per_point);
        on_step(&history[history.len() - 1]);
        steps.push(SweepStep {
            interpolation: candidate.0.header.interpolation,
            max_error_mm: max_error,
            held_out_max_error_mm: held_out_max,
            worst_input: states.grid[held_out[worst]],
        });
        let met = max_error <= config.tolerance_mm;
        if met || training.len() >= config.max_training {
            let before = history.len();
            let (candidate, checked) = if met {
                (candidate, checked)
            } else {
                let mut run = Exchange {
                    config,
                    surface,
                    provenance,
                    validation: &validation,
                    bar: &bar,
                    history: &mut history,
                    steps: &mut steps,
                };
                run.exchange(&mut states, source, &mut training, candidate, checked)?
            };
            let held_out = complement(n, &training);
            let stop_reason = if max_of(&checked.per_point) <= config.tolerance_mm {
                StopReason::ToleranceMet
            } else {
                StopReason::BudgetSpent
            };
            for step in &history[before..] {
                on_step(step);
            }
            bar.finish_and_clear();
            let mut rom = candidate.0;
            rom.header.validation = StatedValidation {
                checked,
                set: config.validation,
                held_out_max_error_mm: candidate.2,
                held_out_samples: held_out.len(),
                training_solves: n,
                stop_reason,
            }
            .report();
            rom.validate()?;
            let point = |&i: &usize| vec![states.grid[i]];
            return Ok(SweepOutcome {
                outcome: TrainOutcome {
                    rom,
                    training_points: training.iter().map(point).collect(),
                    held_out_points: held_out.iter().map(point).collect(),
                    validation_points: validation.points,
                    history,
                    fresh_solves: solved,
                },
                fresh_slopes: states.fresh_slopes,
                steps,
            });
        }
        training.push(held_out[worst]);
        training.sort_unstable();
    }
}

/// The grid states not in `training` (the held-out ones), in order.
fn complement(n: usize, training: &[usize]) -> Vec<usize> {
    (0..n).filter(|i| !training.contains(i)).collect()
}

/// Exchange rounds after the greedy loop spent its training budget with the validation inputs'
/// error above the tolerance, until it is within.
///
/// Greedy selection never takes a state back: on the cheek thread its 7th state (1.6 N, next to
/// three others) bought only 0.0123 -> 0.0114 mm while 4.0 and 15.2 N, in the two longest
/// intervals, stayed worst. Each round tries every swap of one interior training state for the
/// worst held-out one (Fedorov's exchange of optimal design; one new derivative solve per round)
/// and keeps the best swap when it lowers the maximum held-out error (the validation inputs
/// decide only when to stop). The training count stays the same, and so does the held-out count.
const MAX_EXCHANGES: usize = 4;

struct Exchange<'a> {
    config: &'a SweepConfig,
    surface: &'a SurfaceInfo,
    provenance: &'a Provenance,
    validation: &'a ValidationSolves,
    bar: &'a indicatif::ProgressBar,
    history: &'a mut Vec<GreedyStep>,
    steps: &'a mut Vec<SweepStep>,
}

/// A ROM, its errors on the held-out states and their maximum (mm).
type Candidate = (RomFile, HeldOutErrors, f64);

impl Exchange<'_> {
    fn exchange(
        &mut self,
        states: &mut States,
        source: &mut dyn SweepSource,
        training: &mut Vec<usize>,
        mut current: Candidate,
        mut checked: HeldOutErrors,
    ) -> Result<(Candidate, HeldOutErrors)> {
        let n = states.grid.len();
        for _ in 0..MAX_EXCHANGES {
            if max_of(&checked.per_point) <= self.config.tolerance_mm {
                break;
            }
            let held_out = complement(n, training);
            let worst = held_out[argmax(&current.1.per_point)];
            if self.config.slopes {
                self.bar.inc_length(1);
                states.slope(worst, source)?;
                self.bar.inc(1);
            }
            let Some((swapped, candidate)) = self.best_swap(states, training, worst, current.2)?
            else {
                break;
            };
            *training = swapped;
            current = candidate;
            checked = self.validation.errors(&current.0)?;
            let held_out = complement(n, training);
            let (worst, held_out_max) = record_step(
                &current.1.per_point,
                &checked.per_point,
                training.len(),
                &current.0,
                self.bar,
                self.history,
            );
            self.steps.push(SweepStep {
                interpolation: current.0.header.interpolation,
                max_error_mm: max_of(&checked.per_point),
                held_out_max_error_mm: held_out_max,
                worst_input: states.grid[held_out[worst]],
            });
        }
        Ok((current, checked))
    }

    /// The swap of one interior training state for `added` with the lowest maximum held-out
    /// error, if that is below `to_beat`.
    fn best_swap(
        &self,
        states: &States,
        training: &[usize],
        added: usize,
        to_beat: f64,
    ) -> Result<Option<(Vec<usize>, Candidate)>> {
        let n = states.grid.len();
        let mut best: Option<(Vec<usize>, Candidate)> = None;
        for &removed in &training[1..training.len() - 1] {
            let mut swapped: Vec<usize> =
                training.iter().copied().filter(|&i| i != removed).collect();
            swapped.push(added);
            swapped.sort_unstable();
            let held_out = complement(n, &swapped);
            let candidate = best_rom(
                self.config,
                self.surface,
                self.provenance,
                states,
                &swapped,
                &held_out,
            )?;
            if candidate.2 < best.as_ref().map_or(to_beat, |b| b.1 .2) {
                best = Some((swapped, candidate));
            }
        }
        Ok(best)
    }
}

fn argmax(values: &[f64]) -> usize {
    values
        .iter()
        .enumerate()
        .fold(
            (0, f64::NEG_INFINITY),
            |b, (i, &v)| if v > b.1 { (i, v) } else { b },
        )
        .0
}

/// Every grid state from the store (all solved by now), each checked.
fn load_states(grid: &[f64], store: &SnapshotStore, expected: usize) -> Result<Vec<Vec<f64>>> {
    grid.iter()
        .map(|&x| {
            let state = store.load(&[x])?.ok_or_else(|| {
                Error::Invalid(format!(
                    "the state at {x} is missing from {}",
                    store.dir().display()
                ))
            })?;
            check_state(x, &state, expected)?;
            Ok(state)
        })
        .collect()
}

/// The largest of `values` (0 for none).
fn max_of(values: &[f64]) -> f64 {
    values.iter().fold(0.0f64, |a, &b| a.max(b))
}

fn check_state(x: f64, state: &[f64], expected: usize) -> Result<()> {
    if state.len() != expected {
        return Err(Error::Invalid(format!(
            "the state at {x} has {} values, {expected} expected (3 per skin vertex)",
            state.len()
        )));
    }
    if let Some(bad) = state.iter().position(|v| !v.is_finite()) {
        return Err(Error::Invalid(format!(
            "the state at {x} has a non-finite value at {bad}: the solve diverged"
        )));
    }
    Ok(())
}

/// The candidate interpolations built from the training states, the best on the held-out ones
/// (with its largest held-out error, mm):
/// the value-only splines of the plan trainer, and with slopes the Hermite cubic over the same
/// warps.
fn best_rom(
    config: &SweepConfig,
    surface: &SurfaceInfo,
    provenance: &Provenance,
    states: &States,
    training: &[usize],
    held_out: &[usize],
) -> Result<Candidate> {
    let mut kinds = interpolation_candidates(1, false);
    if config.slopes {
        kinds.extend(hermite_candidates());
    }
    let mut best: Option<Candidate> = None;
    for kind in kinds {
        let rom = build_rom(config, surface, provenance, states, training, kind)?;
        let errors = held_out_errors(&rom, states, held_out)?;
        let max = errors.per_point.iter().fold(0.0f64, |a, &b| a.max(b));
        if best.as_ref().is_none_or(|b| max < b.2) {
            best = Some((rom, errors, max));
        }
    }
    Ok(best.expect("at least one interpolation"))
}

/// The Hermite cubic in the input itself and over the plan trainer's log warps.
fn hermite_candidates() -> Vec<InterpolationKind> {
    let mut kinds = vec![InterpolationKind::CubicHermite];
    kinds.extend(
        [1.0, 0.3, 0.1, 0.05, 0.02, 0.01]
            .map(|scale| InterpolationKind::CubicHermiteLogWarped { scale }),
    );
    kinds
}

fn build_rom(
    config: &SweepConfig,
    surface: &SurfaceInfo,
    provenance: &Provenance,
    states: &States,
    training: &[usize],
    interpolation: InterpolationKind,
) -> Result<RomFile> {
    let fields: Vec<Vec<f64>> = training.iter().map(|&i| states.values[i].clone()).collect();
    let with_slopes = interpolation.has_slopes();
    let slopes: Vec<&[f64]> = if with_slopes {
        training
            .iter()
            .map(|&i| states.slopes[i].as_deref().unwrap_or(&[]))
            .collect()
    } else {
        Vec::new()
    };
    // The derivatives (mm per input unit) enter the SVD as the displacement change over one
    // mean training interval, so that their projection error counts in mm like the states'.
    let spacing = (config.input.max - config.input.min) / (training.len() - 1) as f64;
    let directions: Vec<Vec<f64>> = slopes
        .iter()
        .map(|s| s.iter().map(|v| v * spacing).collect())
        .collect();
    let truncation = Truncation::MaxErrorMm(config.tolerance_mm / 10.0);
    let basis = pod_with_directions(&fields, &directions, truncation)?;
    let samples: Vec<f64> = training.iter().map(|&i| states.grid[i]).collect();
    rom_from_basis(
        vec![config.input.clone()],
        config.tolerance_mm,
        surface,
        provenance,
        basis,
        interpolation,
        |basis| {
            let coordinates: Vec<f64> = fields.iter().flat_map(|f| basis.project(f)).collect();
            let slope_coordinates: Vec<f64> = slopes
                .iter()
                .flat_map(|s| basis.project_direction(s))
                .collect();
            (samples, coordinates, slope_coordinates)
        },
    )
}

fn held_out_errors(rom: &RomFile, states: &States, held_out: &[usize]) -> Result<HeldOutErrors> {
    errors_at(
        rom,
        held_out,
        |i| std::slice::from_ref(&states.grid[i]),
        |i| &states.values[i],
    )
}
