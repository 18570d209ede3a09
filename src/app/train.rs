//! Training a ROM from real full solves of a scenario, on one machine or in shards merged
//! afterwards: `facetwin rom train | merge` and the server's training jobs run these.

use std::path::{Path, PathBuf};

use crate::files::write_atomically as write_atomic;
use crate::rom::fe_source::{self, ScenarioSnapshots};
use crate::rom::train::{
    merge_stores, solve_shard, train_from_store, train_observed, GreedyStep, Shard, ShardReport,
    SnapshotSource, SnapshotStore, TrainConfig, TrainOutcome,
};
use crate::rom::train_sweep::{sweep_shard, train_sweep, SweepConfig, SweepStep};
use crate::rom::{encode, InputSpec};
use crate::scenario::{Case, Scenario};
use crate::{Error, Result};

/// What the ROM is trained over: the scenario, its inputs and the greedy loop's settings. The
/// shards and the merge of one training must be given the same. `None` takes the scenario's
/// `rom` block, else the trainer's default (see `facetwin rom train --help` for each).
#[derive(Debug, Clone, Default)]
pub struct TrainSetup {
    /// The scenario (JSON; see the README).
    pub scenario: PathBuf,
    /// The ROM's inputs and their trained ranges (in each input's unit); empty: the scenario's
    /// `rom.inputs`.
    pub inputs: Vec<InputRange>,
    /// Other scenario numbers fixed for the whole training, by dotted name.
    pub set: Vec<(String, f64)>,
    /// The largest displacement error over every skin node on the validation inputs, mm.
    pub tolerance: Option<f64>,
    /// Most full solves, training and held-out together.
    pub budget: Option<usize>,
    /// Held-out solves the next training point is chosen from.
    pub held_out: Option<usize>,
    /// Random validation inputs (one full solve each).
    pub validation_samples: Option<usize>,
    /// Seed of the random validation inputs.
    pub validation_seed: Option<u64>,
    /// One input: the states of the continuation sweep over its range.
    pub sweep_points: Option<usize>,
    /// One input: most sweep states used for training.
    pub max_training: Option<usize>,
    /// Value-only interpolation, no derivative (Hermite) snapshots.
    pub no_slopes: bool,
    /// The fixed plan of separate solves even for one input.
    pub plan: bool,
}

/// One input of a ROM and its trained range, `FROM < TO`, in the input's unit.
#[derive(Debug, Clone, PartialEq)]
pub struct InputRange {
    pub name: String,
    pub from: f64,
    pub to: f64,
}

impl std::fmt::Display for InputRange {
    /// `NAME=FROM:TO`, the numbers in Rust's shortest round-trip form (as `--input` takes them).
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}={}:{}", self.name, self.from, self.to)
    }
}

impl TrainSetup {
    /// Whether this training takes its snapshots from one sweep.
    fn sweeps(&self, inputs: &[InputSpec]) -> bool {
        inputs.len() == 1 && !self.plan
    }
}

// ---------------------------------------------------------------------------------------------
// train and merge

/// A scenario opened for training, with the inputs and the loop's settings resolved.
pub struct Prepared {
    pub case: Case,
    pub inputs: Vec<InputSpec>,
    pub config: TrainConfig,
    /// One input, not `--plan`: the sweep trainer's settings.
    pub sweep: Option<SweepConfig>,
    pub provenance: crate::rom::Provenance,
}

/// Opens the scenario with the fixed numbers set and resolves the inputs and settings.
pub fn prepare(setup: &TrainSetup) -> Result<Prepared> {
    let mut case = Case::open(&setup.scenario)?;
    case.set_all(&setup.set)?;
    let inputs = resolve_inputs(&case.scenario, &setup.inputs)?;
    let mut config = TrainConfig::new(inputs.clone());
    let rom_block = case.scenario.rom.as_ref();
    if let Some(t) = setup.tolerance.or(rom_block.map(|r| r.tolerance)) {
        if !(t.is_finite() && t > 0.0) {
            return Err(Error::Invalid(format!(
                "tolerance {t} mm: give a positive number of mm, e.g. --tolerance 0.01"
            )));
        }
        config.tolerance_mm = t;
    }
    if let Some(b) = setup.budget.or(rom_block.map(|r| r.budget)) {
        config.max_solves = b;
    }
    if let Some(h) = setup.held_out {
        config.held_out = h;
    }
    if let Some(samples) = setup.validation_samples {
        config.validation.samples = samples;
    }
    if let Some(seed) = setup.validation_seed {
        config.validation.seed = seed;
    }
    // Derivatives (Hermite RBFs) come from load sensitivities: thread forces only. One input
    // (`--plan`) compares splines, which take none; its sweep trainer has its own Hermite cubic.
    config.slopes =
        !setup.no_slopes && inputs.len() > 1 && inputs.iter().all(|i| i.name.ends_with(".force"));
    let budget = setup.budget.or(rom_block.map(|r| r.budget));
    let sweep = if setup.sweeps(&inputs) {
        let sweep = sweep_config(setup, &mut config, budget)?;
        Some(sweep)
    } else {
        None
    };
    let label = scenario_label(&setup.scenario, &setup.set);
    let provenance = fe_source::provenance(&case, &label);
    Ok(Prepared {
        case,
        inputs,
        config,
        sweep,
        provenance,
    })
}

/// The sweep trainer's settings from the options; `config` is made to describe the same
/// training (its budget the sweep's states, its held-out count the most that remain).
fn sweep_config(
    setup: &TrainSetup,
    config: &mut TrainConfig,
    budget: Option<usize>,
) -> Result<SweepConfig> {
    let mut sweep = SweepConfig::new(config.inputs[0].clone());
    sweep.tolerance_mm = config.tolerance_mm;
    sweep.validation = config.validation;
    sweep.slopes = !setup.no_slopes;
    sweep.points = match (setup.sweep_points, budget) {
        (Some(points), Some(b)) if b < points => {
            return Err(Error::Invalid(format!(
                "--sweep {points} solves {points} states, more than the budget of {b} full solves: raise --budget or lower --sweep"
            )))
        }
        (Some(points), _) => points,
        (None, Some(b)) => sweep.points.min(b),
        (None, None) => sweep.points,
    };
    sweep.max_training = setup.max_training.unwrap_or(sweep.max_training);
    if let Some(held_out) = setup.held_out {
        sweep.max_training = sweep
            .max_training
            .min(sweep.points.saturating_sub(held_out));
    }
    config.max_solves = sweep.points;
    config.held_out = sweep.points.saturating_sub(sweep.max_training);
    Ok(sweep)
}

/// The scenario's file name and the numbers fixed by --set: what the ROM is of.
fn scenario_label(path: &Path, sets: &[(String, f64)]) -> String {
    let name = path.file_name().map_or_else(
        || path.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    if sets.is_empty() {
        name
    } else {
        let sets: Vec<String> = sets.iter().map(|(n, v)| format!("{n}={v}")).collect();
        format!("{name} with {}", sets.join(", "))
    }
}

/// The inputs given, or the scenario's `rom.inputs` without any.
fn resolve_inputs(scenario: &Scenario, given: &[InputRange]) -> Result<Vec<InputSpec>> {
    if given.is_empty() {
        let inputs = fe_source::scenario_inputs(scenario)?;
        if inputs.is_empty() {
            return Err(Error::Invalid(
                "no inputs: give --input NAME=FROM:TO (e.g. --input thread1.force=0:20) or declare them in the scenario's \"rom\": {\"inputs\": [...]}".into(),
            ));
        }
        return Ok(inputs);
    }
    let declared = fe_source::scenario_inputs(scenario)?;
    given
        .iter()
        .map(|input| {
            let InputRange { name, from, to } = input;
            if from >= to || !from.is_finite() || !to.is_finite() {
                return Err(Error::Invalid(format!(
                    "--input {input}: FROM must be below TO, both finite; expected NAME=FROM:TO, e.g. thread1.force=0:20"
                )));
            }
            let name = name.trim();
            let unit = declared
                .iter()
                .find(|d| d.name == name)
                .map_or(fe_source::default_unit(name), |d| d.unit.as_str())
                .to_string();
            fe_source::input_spec(scenario, name, &unit, *from, *to)
        })
        .collect()
}

/// The work directory of a training: `work`, else `OUT.work` next to the ROM file.
pub fn work_dir(work: Option<&Path>, out: Option<&Path>) -> Result<PathBuf> {
    match (work, out) {
        (Some(dir), _) => Ok(dir.to_path_buf()),
        (None, Some(out)) => {
            let mut name = out.as_os_str().to_owned();
            name.push(".work");
            Ok(PathBuf::from(name))
        }
        (None, None) => Err(Error::Invalid(
            "--shard needs --work DIR: the directory this shard's solves go to".into(),
        )),
    }
}

/// What a training tells its caller as it goes: its resolved settings, each full solve before it starts (with the
/// inputs described, `thread1.force = 2.5 N`) and each greedy step's held-out error. The CLI
/// shows the library's progress bar instead; the server streams these to the page.
#[derive(Default)]
pub struct TrainObserver<'a> {
    /// Once the set-up is resolved (budget, tolerance), before any solve.
    pub started: Option<Callback<'a, TrainConfig>>,
    pub solving: Option<Callback<'a, str>>,
    pub step: Option<Callback<'a, GreedyStep>>,
}

/// One of a [`TrainObserver`]'s callbacks.
pub type Callback<'a, T> = Box<dyn FnMut(&T) + 'a>;

/// A finished training: the ROM written, and what it took.
pub struct TrainedRom {
    pub config: TrainConfig,
    pub outcome: TrainOutcome,
    /// Bytes of the ROM file.
    pub size: usize,
    /// Wall time of each fresh solve (s; for a sweep, of each state).
    pub solve_seconds: Vec<f64>,
    /// Wall time of each fresh derivative (load sensitivity) solve (s).
    pub slope_seconds: Vec<f64>,
    /// Inputs where the exact tangent was indefinite and the derivative was solved by LDLT.
    pub indefinite_slopes: Vec<f64>,
    /// A sweep training's greedy steps (kind kept, worst held-out state); empty for the plan.
    pub sweep_steps: Vec<SweepStep>,
    /// Intermediate states the plan's solves passed through (continuation to far points).
    pub continuation_states: usize,
}

/// `rom train` without its printing: trains over `setup` with the finished solves kept in (and
/// reused from) `work`, and writes the ROM to `out` atomically. `facetwin rom train` and the
/// server's training jobs both run this.
pub fn train_to_file(
    setup: &TrainSetup,
    work: &Path,
    out: &Path,
    options: crate::fem::SolverOptions,
    mut observer: TrainObserver,
) -> Result<TrainedRom> {
    let prepared = prepare(setup)?;
    if let Some(started) = observer.started.as_mut() {
        started(&prepared.config);
    }
    let store = SnapshotStore::open(work, &prepared.inputs, &prepared.provenance)?;
    let mut source = ScenarioSnapshots::new(prepared.case, prepared.inputs, options)?;
    let surface = source.surface()?;
    if let Some(sweep) = &prepared.sweep {
        let trained = train_sweep(
            sweep,
            &surface,
            &prepared.provenance,
            &store,
            &mut source,
            |step| {
                if let Some(on_step) = observer.step.as_mut() {
                    on_step(step);
                }
            },
        )?;
        let size = write_rom(out, &trained.outcome)?;
        return Ok(TrainedRom {
            config: prepared.config,
            outcome: trained.outcome,
            size,
            solve_seconds: source.solve_seconds,
            slope_seconds: source.slope_seconds,
            indefinite_slopes: source.indefinite_slopes,
            sweep_steps: trained.steps,
            continuation_states: source.continuation_states,
        });
    }
    let observed = ObservedSource {
        source: &mut source,
        solving: &mut observer.solving,
    };
    let outcome = train_observed(
        &prepared.config,
        &surface,
        &prepared.provenance,
        Some(&store),
        observed,
        |step| {
            if let Some(on_step) = observer.step.as_mut() {
                on_step(step);
            }
        },
    )?;
    let size = write_rom(out, &outcome)?;
    Ok(TrainedRom {
        config: prepared.config,
        outcome,
        size,
        solve_seconds: source.solve_seconds,
        slope_seconds: source.slope_seconds,
        indefinite_slopes: Vec::new(),
        sweep_steps: Vec::new(),
        continuation_states: source.continuation_states,
    })
}

/// The FE snapshots, telling the observer of each full solve before it starts.
struct ObservedSource<'s, 'o, 'a> {
    source: &'s mut ScenarioSnapshots,
    solving: &'o mut Option<Callback<'a, str>>,
}

impl SnapshotSource for ObservedSource<'_, '_, '_> {
    fn solve(&mut self, x: &[f64]) -> Result<Vec<f64>> {
        if let Some(solving) = self.solving.as_mut() {
            solving(&self.source.describe(x));
        }
        self.source.solve(x)
    }

    fn slopes(&mut self, x: &[f64]) -> Result<Option<Vec<f64>>> {
        self.source.gradient(x).map(Some)
    }
}

/// Solves slice `shard` of the fixed plan of solves into `work` (no ROM): the shards' work
/// directories are merged by [`merge_shards`] afterwards.
pub fn train_shard(setup: &TrainSetup, work: &Path, shard: Shard) -> Result<ShardReport> {
    let prepared = prepare(setup)?;
    let store = SnapshotStore::open(work, &prepared.inputs, &prepared.provenance)?;
    let mut source = ScenarioSnapshots::new(
        prepared.case,
        prepared.inputs,
        crate::scenario::solver_options(),
    )?;
    match &prepared.sweep {
        Some(sweep) => sweep_shard(sweep, &store, shard, &mut source),
        None => {
            let observed = ObservedSource {
                source: &mut source,
                solving: &mut None,
            };
            solve_shard(&prepared.config, &store, shard, observed)
        }
    }
}

/// A ROM built from the work directories of shards.
pub struct MergedRom {
    pub config: TrainConfig,
    pub outcome: TrainOutcome,
    /// Bytes of the ROM file.
    pub size: usize,
    /// Solves copied from the shards into the merged work directory.
    pub copied: usize,
}

/// Builds the ROM from the work directories of [`train_shard`] runs (the same `setup` as the
/// shards), merged into `work`, and writes it to `out` atomically: the result equals a
/// one-machine training with the same budget.
pub fn merge_shards(
    setup: &TrainSetup,
    shards: &[PathBuf],
    work: &Path,
    out: &Path,
) -> Result<MergedRom> {
    let prepared = prepare(setup)?;
    let store = SnapshotStore::open(work, &prepared.inputs, &prepared.provenance)?;
    for shard in shards {
        if !shard.join("manifest.json").is_file() {
            return Err(Error::Invalid(format!(
                "--shards {}: not a training work directory (no manifest.json): give the --work DIR of a `rom train --shard I/N` run",
                shard.display()
            )));
        }
        // Each shard must have been solved for the same set-up: its manifest is checked.
        SnapshotStore::open(shard, &prepared.inputs, &prepared.provenance)?;
    }
    let copied = merge_stores(&store, shards)?;
    let mut source = ScenarioSnapshots::new(
        prepared.case,
        prepared.inputs,
        crate::scenario::solver_options(),
    )?;
    let surface = source.surface()?;
    // A sweep's shards hold its states; the derivatives of the states the greedy loop chooses
    // are computed here (each state solved again first) unless a store already has them.
    let outcome = match &prepared.sweep {
        Some(sweep) => {
            train_sweep(
                sweep,
                &surface,
                &prepared.provenance,
                &store,
                &mut source,
                |_| {},
            )?
            .outcome
        }
        None => train_from_store(&prepared.config, &surface, &prepared.provenance, &store)?,
    };
    let size = write_rom(out, &outcome)?;
    Ok(MergedRom {
        config: prepared.config,
        outcome,
        size,
        copied,
    })
}

fn write_rom(out: &Path, outcome: &TrainOutcome) -> Result<usize> {
    let bytes = encode(&outcome.rom)?;
    write_atomic(out, &bytes)?;
    Ok(bytes.len())
}
