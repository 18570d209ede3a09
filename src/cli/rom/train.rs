//! `facetwin rom train | merge`: the ROM from real full solves of a scenario, on one machine or
//! in shards merged afterwards.

use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::Args;

use crate::cli::scenario::parse_sets;
use crate::files::write_atomically as write_atomic;
use crate::rom::fe_source::{self, ScenarioSnapshots};
use crate::rom::train::{
    merge_stores, solve_shard, train_from_store, train_observed, GreedyStep, Shard, SnapshotSource,
    SnapshotStore, TrainConfig, TrainOutcome,
};
use crate::rom::train_sweep::{sweep_shard, train_sweep, SweepConfig, SweepStep};
use crate::rom::{encode, InputSpec};
use crate::scenario::{Case, Scenario};
use crate::{Error, Result};

/// What the ROM is trained over: the scenario, its inputs and the greedy loop's settings. The
/// shards and the merge of one training must be given the same.
#[derive(Args, Debug, Clone)]
pub struct TrainSetup {
    /// The scenario (JSON; see the README). Its `rom` block declares the inputs, the tolerance
    /// and the budget unless the options below replace them.
    pub scenario: PathBuf,
    /// An input of the ROM and its trained range, NAME=FROM:TO in the input's unit, e.g.
    /// --input thread1.force=0:20 (N). NAME is a dotted scenario number: THREAD.force (N),
    /// muscles.MUSCLE (activation, 0..1), BONE_MOVE.amplitude (1 = the move as given).
    /// Repeat for several inputs. Default: the scenario's `rom.inputs`.
    #[arg(long = "input", value_name = "NAME=FROM:TO")]
    pub input: Vec<String>,
    /// Other scenario numbers fixed for the whole training, NAME=VALUE (repeatable).
    #[arg(long = "set", value_name = "NAME=VALUE")]
    pub set: Vec<String>,
    /// Target: the largest displacement error over every skin node on the random validation
    /// inputs, mm. Default: the scenario's `rom.tolerance`, else 0.01 mm.
    #[arg(long, value_name = "MM")]
    pub tolerance: Option<f64>,
    /// Most full solves, training and held-out together (the validation inputs' solves come on
    /// top). Default: the scenario's `rom.budget`, else 40 for one input, 60 per input for more.
    #[arg(long, value_name = "SOLVES")]
    pub budget: Option<usize>,
    /// Held-out solves the next training point is chosen from (kept at this number; each one
    /// moved into training is replaced by a new one). Default: 8 for one input, 10 per input
    /// for more.
    #[arg(long, value_name = "SOLVES")]
    pub held_out: Option<usize>,
    /// Random validation inputs (a Latin hypercube over the input ranges, thread forces crowded
    /// towards 0 N; one full solve each) that the training stops on and the ROM file states its
    /// error on; the choice of training points never sees them. Default 50.
    #[arg(long, value_name = "SOLVES")]
    pub validation_samples: Option<usize>,
    /// Seed of the random validation inputs (recorded in the file). Default 1.
    #[arg(long, value_name = "SEED")]
    pub validation_seed: Option<u64>,
    /// One input: the states of the continuation sweep over a uniform grid of its range, both
    /// ends included (all solved, the ones not chosen for training are held out). Default 26,
    /// or the budget when that is smaller.
    #[arg(long = "sweep", value_name = "STATES")]
    pub sweep_points: Option<usize>,
    /// One input: most sweep states used for training (default 7; fewer when --held-out asks
    /// for more held-out states than the sweep leaves).
    #[arg(long, value_name = "STATES")]
    pub max_training: Option<usize>,
    /// Value-only interpolation, no derivative (Hermite) snapshots. By default every training
    /// point of thread forces also gets its load sensitivities (one factorization, about 2 s)
    /// and the Hermite interpolants are compared with the value-only ones; other inputs
    /// (activations, bone moves) always train on values only.
    #[arg(long)]
    pub no_slopes: bool,
    /// Train with the fixed plan of separate solves even for one input (the multi-input
    /// trainer; each point its own solve from the nearest solved state).
    #[arg(long)]
    pub plan: bool,
}

impl TrainSetup {
    /// Whether this training takes its snapshots from one sweep.
    fn sweeps(&self, inputs: &[InputSpec]) -> bool {
        inputs.len() == 1 && !self.plan
    }
}

/// Train a ROM from full FE solves of a scenario: greedy selection of the next training input
/// where the held-out error is largest, until the error on random validation inputs (which the
/// selection never sees) is within the tolerance or the budget is spent; the file states that
/// error and the number of inputs it rests on. Every finished solve is kept in the work
/// directory, so a stopped run resumes where it was.
#[derive(Args, Debug)]
pub struct TrainArgs {
    #[command(flatten)]
    pub setup: TrainSetup,
    /// Where to write the ROM (.ftr), atomically. Needed unless --shard.
    #[arg(long, value_name = "FILE.ftr")]
    pub out: Option<PathBuf>,
    /// Work directory of the finished solves (one file each). Default: FILE.ftr.work next to
    /// --out.
    #[arg(long, value_name = "DIR")]
    pub work: Option<PathBuf>,
    /// Solve only slice I of N of the fixed plan of solves into --work and stop (no ROM); run
    /// `facetwin rom merge` over the shards' work directories afterwards. E.g. --shard 2/4.
    #[arg(long, value_name = "I/N")]
    pub shard: Option<String>,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

/// Build the ROM from the work directories of `rom train --shard I/N` runs (same scenario and
/// options as the shards): the result equals a one-machine training with the same budget.
#[derive(Args, Debug)]
pub struct MergeArgs {
    #[command(flatten)]
    pub setup: TrainSetup,
    /// The shards' work directories.
    #[arg(long = "shards", value_name = "DIR", num_args = 1.., required = true)]
    pub shards: Vec<PathBuf>,
    /// Where to write the ROM (.ftr), atomically.
    #[arg(long, value_name = "FILE.ftr")]
    pub out: PathBuf,
    /// The merged work directory. Default: FILE.ftr.work next to --out.
    #[arg(long, value_name = "DIR")]
    pub work: Option<PathBuf>,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

// ---------------------------------------------------------------------------------------------
// train and merge

/// A scenario opened for training, with the inputs and the loop's settings resolved.
struct Prepared {
    case: Case,
    inputs: Vec<InputSpec>,
    config: TrainConfig,
    /// One input, not `--plan`: the sweep trainer's settings.
    sweep: Option<SweepConfig>,
    provenance: crate::rom::Provenance,
}

fn prepare(setup: &TrainSetup) -> Result<Prepared> {
    let mut case = Case::open(&setup.scenario)?;
    case.set_all(&parse_sets(&setup.set)?)?;
    let inputs = resolve_inputs(&case.scenario, &setup.input)?;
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
fn scenario_label(path: &Path, sets: &[String]) -> String {
    let name = path.file_name().map_or_else(
        || path.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    if sets.is_empty() {
        name
    } else {
        format!("{name} with {}", sets.join(", "))
    }
}

/// The inputs from `--input NAME=FROM:TO`, or the scenario's `rom.inputs` without any.
fn resolve_inputs(scenario: &Scenario, given: &[String]) -> Result<Vec<InputSpec>> {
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
        .map(|text| {
            let bad = |why: &str| {
                Error::Invalid(format!(
                    "--input {text}: {why}; expected NAME=FROM:TO, e.g. thread1.force=0:20"
                ))
            };
            let (name, range) = text.split_once('=').ok_or_else(|| bad("no '='"))?;
            let (from, to) = range.split_once(':').ok_or_else(|| bad("no ':'"))?;
            let number = |s: &str| {
                s.trim()
                    .parse::<f64>()
                    .map_err(|_| bad(&format!("'{s}' is not a number")))
            };
            let (from, to) = (number(from)?, number(to)?);
            if from >= to || !from.is_finite() || !to.is_finite() {
                return Err(bad("FROM must be below TO, both finite"));
            }
            let name = name.trim();
            let unit = declared
                .iter()
                .find(|d| d.name == name)
                .map_or(fe_source::default_unit(name), |d| d.unit.as_str())
                .to_string();
            fe_source::input_spec(scenario, name, &unit, from, to)
        })
        .collect()
}

fn work_dir(work: &Option<PathBuf>, out: Option<&Path>) -> Result<PathBuf> {
    match (work, out) {
        (Some(dir), _) => Ok(dir.clone()),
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

pub fn run_train(args: &TrainArgs) -> Result<()> {
    let clock = Instant::now();
    let work = work_dir(&args.work, args.out.as_deref())?;
    if let Some(shard) = &args.shard {
        return run_shard(&args.setup, &work, shard, args.json);
    }
    let out = args.out.as_deref().ok_or_else(|| {
        Error::Invalid("--out FILE.ftr is needed (or --shard I/N with --work DIR)".into())
    })?;
    let trained = train_to_file(
        &args.setup,
        &work,
        out,
        crate::scenario::solver_options(),
        TrainObserver::default(),
    )?;
    report_training(
        out,
        &work,
        &trained.config,
        &trained.outcome,
        trained.size,
        &trained.solve_seconds,
        clock.elapsed().as_secs_f64(),
        args.json,
        slope_summary(&trained),
    );
    if !args.json {
        report_slopes(&trained);
    }
    Ok(())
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

fn run_shard(setup: &TrainSetup, work: &Path, shard: &str, json: bool) -> Result<()> {
    let clock = Instant::now();
    let prepared = prepare(setup)?;
    let store = SnapshotStore::open(work, &prepared.inputs, &prepared.provenance)?;
    let mut source = ScenarioSnapshots::new(
        prepared.case,
        prepared.inputs,
        crate::scenario::solver_options(),
    )?;
    let shard: Shard = shard.parse()?;
    let report = match &prepared.sweep {
        Some(sweep) => sweep_shard(sweep, &store, shard, &mut source)?,
        None => {
            let observed = ObservedSource {
                source: &mut source,
                solving: &mut None,
            };
            solve_shard(&prepared.config, &store, shard, observed)?
        }
    };
    let summary = serde_json::json!({
        "shard": format!("{}/{}", shard.index, shard.count),
        "work": work.display().to_string(),
        "assigned": report.assigned, "solved": report.solved, "reused": report.reused,
        "seconds": clock.elapsed().as_secs_f64(),
    });
    if json {
        println!("{summary}");
    } else {
        println!(
            "shard {}/{}: {} solves assigned, {} solved now, {} already in {}; {:.1} s",
            shard.index,
            shard.count,
            report.assigned,
            report.solved,
            report.reused,
            work.display(),
            clock.elapsed().as_secs_f64()
        );
    }
    Ok(())
}

pub fn run_merge(args: &MergeArgs) -> Result<()> {
    let clock = Instant::now();
    let prepared = prepare(&args.setup)?;
    let work = work_dir(&args.work, Some(&args.out))?;
    let store = SnapshotStore::open(&work, &prepared.inputs, &prepared.provenance)?;
    for shard in &args.shards {
        if !shard.join("manifest.json").is_file() {
            return Err(Error::Invalid(format!(
                "--shards {}: not a training work directory (no manifest.json): give the --work DIR of a `rom train --shard I/N` run",
                shard.display()
            )));
        }
        // Each shard must have been solved for the same set-up: its manifest is checked.
        SnapshotStore::open(shard, &prepared.inputs, &prepared.provenance)?;
    }
    let copied = merge_stores(&store, &args.shards)?;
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
    let size = write_rom(&args.out, &outcome)?;
    if !args.json {
        println!(
            "merged {copied} solves from {} shard(s) into {}",
            args.shards.len(),
            work.display()
        );
    }
    report_training(
        &args.out,
        &work,
        &prepared.config,
        &outcome,
        size,
        &[],
        clock.elapsed().as_secs_f64(),
        args.json,
        serde_json::json!({"interpolation": outcome.rom.header.interpolation}),
    );
    Ok(())
}

/// The interpolation chosen and the derivative solves, for the JSON report.
fn slope_summary(trained: &TrainedRom) -> serde_json::Value {
    let steps: Vec<_> = trained
        .sweep_steps
        .iter()
        .map(|s| serde_json::json!({"interpolation": s.interpolation, "max_error_mm": s.max_error_mm, "held_out_max_error_mm": s.held_out_max_error_mm, "worst_input": s.worst_input}))
        .collect();
    serde_json::json!({
        "sweep_steps": steps,
        "slope_solves_now": trained.slope_seconds.len(), "slope_seconds": trained.slope_seconds,
        "indefinite_tangent_at": trained.indefinite_slopes,
        "interpolation": trained.outcome.rom.header.interpolation,
        "continuation_states": trained.continuation_states,
    })
}

/// The derivative solves of a sweep training, as text.
fn report_slopes(trained: &TrainedRom) {
    let seconds = &trained.slope_seconds;
    let indefinite = &trained.indefinite_slopes;
    println!(
        "  interpolation {:?}; {} derivative solves now ({:.1} s in all)",
        trained.outcome.rom.header.interpolation,
        seconds.len(),
        seconds.iter().sum::<f64>()
    );
    if !indefinite.is_empty() {
        println!("  the exact tangent was indefinite at {indefinite:?}: those derivatives were solved by LDLT");
    }
}

fn write_rom(out: &Path, outcome: &TrainOutcome) -> Result<usize> {
    let bytes = encode(&outcome.rom)?;
    write_atomic(out, &bytes)?;
    Ok(bytes.len())
}

#[allow(clippy::too_many_arguments)]
fn report_training(
    out: &Path,
    work: &Path,
    config: &TrainConfig,
    outcome: &TrainOutcome,
    size: usize,
    solve_seconds: &[f64],
    seconds: f64,
    json: bool,
    extra: serde_json::Value,
) {
    let v = &outcome.rom.header.validation;
    let mean_solve = if solve_seconds.is_empty() {
        0.0
    } else {
        solve_seconds.iter().sum::<f64>() / solve_seconds.len() as f64
    };
    if json {
        let history: Vec<_> = outcome
            .history
            .iter()
            .map(|s| serde_json::json!({"training_points": s.training_points, "modes": s.modes, "max_error_mm": s.max_error_mm, "held_out_max_error_mm": s.held_out_max_error_mm}))
            .collect();
        let mut report = serde_json::json!({
                "out": out.display().to_string(), "work": work.display().to_string(),
                "file_size_bytes": size, "stop_reason": v.stop_reason,
                "tolerance_mm": config.tolerance_mm, "budget": config.max_solves,
                "training_points": outcome.training_points, "held_out_points": outcome.held_out_points,
                "validation_points": outcome.validation_points, "validation": v,
                "max_error_mm": v.max_error_mm, "p95_error_mm": v.p95_error_mm,
                "modes": outcome.rom.mode_count(),
                "solves_total": v.training_solves as usize + outcome.validation_points.len(),
                "training_solves": v.training_solves,
                "validation_solves": outcome.validation_points.len(),
                "solves_now": outcome.fresh_solves, "mean_solve_seconds": mean_solve,
                "seconds": seconds, "history": history,
        });
        if let (Some(report), serde_json::Value::Object(extra)) = (report.as_object_mut(), extra) {
            report.extend(extra);
        }
        println!("{report}");
        return;
    }
    let stop = match v.stop_reason {
        crate::rom::StopReason::ToleranceMet => "tolerance met",
        crate::rom::StopReason::BudgetSpent => "budget of solves spent, tolerance NOT met",
        crate::rom::StopReason::NotTrained => "not trained",
    };
    println!(
        "wrote {} ({size} bytes, {} modes): {stop}",
        out.display(),
        outcome.rom.mode_count()
    );
    println!(
        "  {} training solves + {} held-out + {} random validation inputs = {} full solves ({} now, {:.1} s each on average; the rest from {})",
        outcome.training_points.len(),
        outcome.held_out_points.len(),
        outcome.validation_points.len(),
        v.training_solves as usize + outcome.validation_points.len(),
        outcome.fresh_solves,
        mean_solve,
        work.display()
    );
    println!(
        "  {}; {:.1} s in all",
        super::validation_summary(v, config.tolerance_mm),
        seconds
    );
}
