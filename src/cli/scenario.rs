//! `facetwin sweep SCENARIO.json --param NAME=FROM:TO:COUNT`: the command line over
//! `app::solve::sweep`.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::time::Instant;

use clap::Args;

use super::sets::parse_sets;
use super::solve::parse_tangent;
use crate::app::solve::{sweep, SweepRequest};
use crate::fem::{SolverOptions, TangentTreatment};
use crate::scenario::parse_range;
use crate::{Error, Result};

#[derive(Args, Debug)]
pub struct SweepArgs {
    /// The scenario (JSON; see the README for its fields and units).
    pub scenario: PathBuf,
    /// The input to sweep and its values, NAME=FROM:TO:COUNT (e.g. thread1.force=0:20:26, N).
    #[arg(long)]
    pub param: String,
    /// Other inputs fixed for the whole sweep, NAME=VALUE (repeatable).
    #[arg(long = "set", value_name = "NAME=VALUE")]
    pub set: Vec<String>,
    /// Directory for the states (state_000/, state_001/, ... each with displacements.csv and
    /// result.vtu) and summary.json (landmark displacements per value, mm).
    #[arg(long)]
    pub out: PathBuf,
    /// Print the summary as one JSON object.
    #[arg(long)]
    pub json: bool,
    /// The element tangent: `projected` (the default for scenarios) or `exact` (see
    /// `facetwin solve --help`).
    #[arg(long, value_parser = parse_tangent)]
    pub tangent: Option<TangentTreatment>,
}

/// The scenario solver settings with `--tangent` when given (as `facetwin solve` does).
fn sweep_options(tangent: Option<TangentTreatment>) -> SolverOptions {
    let mut options = crate::scenario::solver_options();
    options.tangent = tangent.unwrap_or(options.tangent);
    options
}

/// Solves the sweep by continuation; every state is written as soon as it is solved, so a
/// stopped sweep keeps what it finished.
pub fn run_sweep(args: &SweepArgs) -> Result<()> {
    let start = Instant::now();
    let (name, range) = args.param.split_once('=').ok_or_else(|| {
        Error::Invalid(format!(
            "--param {}: expected NAME=FROM:TO:COUNT",
            args.param
        ))
    })?;
    let values = parse_range(range).map_err(|m| Error::Invalid(format!("--param: {m}")))?;
    let set = parse_sets(&args.set)?;
    let bar = (!args.json && std::io::stderr().is_terminal())
        .then(|| indicatif::ProgressBar::new(values.len() as u64));
    let written = |value: f64| {
        if let Some(bar) = &bar {
            bar.set_message(format!("{name} = {value}"));
            bar.inc(1);
        }
    };
    let request = SweepRequest {
        scenario: &args.scenario,
        name,
        values: &values,
        set: &set,
        out: &args.out,
        options: &sweep_options(args.tangent),
    };
    let summary = sweep(&request, &written)?;
    if let Some(bar) = &bar {
        bar.finish_and_clear();
    }
    if args.json {
        println!("{summary}");
    } else {
        println!(
            "swept {name} over {} values in {:.1} s; wrote {}",
            values.len(),
            start.elapsed().as_secs_f64(),
            args.out.join("summary.json").display()
        );
    }
    Ok(())
}
