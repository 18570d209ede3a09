//! `facetwin rom train | merge`: the command line over `app::train` (the ROM from real full
//! solves of a scenario, on one machine or in shards merged afterwards).

use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::Args;

use crate::app::train::{
    merge_shards, train_shard, train_to_file, work_dir, InputRange, TrainObserver, TrainSetup,
    TrainedRom,
};
use crate::cli::sets::parse_sets;
use crate::rom::train::{Shard, TrainConfig, TrainOutcome};
use crate::{Error, Result};

/// What the ROM is trained over: the scenario, its inputs and the greedy loop's settings. The
/// shards and the merge of one training must be given the same.
#[derive(Args, Debug, Clone)]
pub struct TrainSetupArgs {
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

impl TrainSetupArgs {
    /// The typed set-up: `--input NAME=FROM:TO` and `--set NAME=VALUE` parsed.
    pub fn to_setup(&self) -> Result<TrainSetup> {
        Ok(TrainSetup {
            scenario: self.scenario.clone(),
            inputs: self
                .input
                .iter()
                .map(|text| parse_input(text))
                .collect::<Result<_>>()?,
            set: parse_sets(&self.set)?,
            tolerance: self.tolerance,
            budget: self.budget,
            held_out: self.held_out,
            validation_samples: self.validation_samples,
            validation_seed: self.validation_seed,
            sweep_points: self.sweep_points,
            max_training: self.max_training,
            no_slopes: self.no_slopes,
            plan: self.plan,
        })
    }
}

/// `--input NAME=FROM:TO`.
fn parse_input(text: &str) -> Result<InputRange> {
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
    Ok(InputRange {
        name: name.trim().to_string(),
        from,
        to,
    })
}

/// Train a ROM from full FE solves of a scenario: greedy selection of the next training input
/// where the held-out error is largest, until the error on random validation inputs (which the
/// selection never sees) is within the tolerance or the budget is spent; the file states that
/// error and the number of inputs it rests on. Every finished solve is kept in the work
/// directory, so a stopped run resumes where it was.
#[derive(Args, Debug)]
pub struct TrainArgs {
    #[command(flatten)]
    pub setup: TrainSetupArgs,
    /// Where to write the ROM (.ftr), atomically. Needed unless --shard.
    #[arg(long, value_name = "FILE.ftr")]
    pub out: Option<PathBuf>,
    /// Work directory of the finished solves (one file each). Default: FILE.ftr.work next to
    /// --out.
    #[arg(long, value_name = "DIR")]
    pub work: Option<PathBuf>,
    /// Solve only slice I of N of the fixed plan of solves into --work and stop (no ROM); run
    /// `facetwin rom merge` over the shards' work directories afterwards. E.g. --shard 2/4.
    /// `auto`: the slice from a batch scheduler's array task (Slurm's SLURM_ARRAY_TASK_ID,
    /// a Kubernetes Indexed Job's JOB_COMPLETION_INDEX; see the README).
    #[arg(long, value_name = "I/N|auto")]
    pub shard: Option<String>,
    /// With `--shard auto`: the number of shards, where the environment does not give it
    /// (Kubernetes; default FACETWIN_SHARD_COUNT, or Slurm's SLURM_ARRAY_TASK_COUNT).
    #[arg(long, value_name = "N")]
    pub shard_count: Option<usize>,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

/// Build the ROM from the work directories of `rom train --shard I/N` runs (same scenario and
/// options as the shards): the result equals a one-machine training with the same budget.
#[derive(Args, Debug)]
pub struct MergeArgs {
    #[command(flatten)]
    pub setup: TrainSetupArgs,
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

pub fn run_train(args: &TrainArgs) -> Result<()> {
    let clock = Instant::now();
    let setup = args.setup.to_setup()?;
    let work = work_dir(args.work.as_deref(), args.out.as_deref())?;
    if let Some(shard) = &args.shard {
        let shard = match shard.as_str() {
            "auto" => Shard::from_environment(args.shard_count, |name| std::env::var(name).ok())?,
            text => text.parse()?,
        };
        return run_shard(&setup, &work, shard, args.json);
    }
    let out = args.out.as_deref().ok_or_else(|| {
        Error::Invalid("--out FILE.ftr is needed (or --shard I/N with --work DIR)".into())
    })?;
    let trained = train_to_file(
        &setup,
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

fn run_shard(setup: &TrainSetup, work: &Path, shard: Shard, json: bool) -> Result<()> {
    let clock = Instant::now();
    let report = train_shard(setup, work, shard)?;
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
    let setup = args.setup.to_setup()?;
    let work = work_dir(args.work.as_deref(), Some(&args.out))?;
    let merged = merge_shards(&setup, &args.shards, &work, &args.out)?;
    let outcome = &merged.outcome;
    if !args.json {
        println!(
            "merged {} solves from {} shard(s) into {}",
            merged.copied,
            args.shards.len(),
            work.display()
        );
    }
    report_training(
        &args.out,
        &work,
        &merged.config,
        outcome,
        merged.size,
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
