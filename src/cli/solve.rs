//! `facetwin solve MODEL.inp --out DIR [--json]`: reads a deck, solves it and writes
//! `DIR/displacements.csv` (mm), `DIR/result.vtu` (ParaView) and `DIR/stats.json`.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use clap::Args;

use super::sets::parse_sets;
use crate::app::solve::{solve_deck, solve_scenario, write_json};
use crate::fem::{self, SolverOptions, TangentTreatment};
use crate::{Error, Result};

#[derive(Args, Debug)]
pub struct SolveArgs {
    /// What to solve: an Abaqus/CalculiX .inp deck (units mm, N, MPa, t/mm^3, s) or a scenario
    /// (.json over a face model; see the README). A scenario's JSON adds `landmarks` (name ->
    /// displacement vector and norm, mm) and the lip-commissure asymmetry.
    pub model: PathBuf,
    /// Scenario inputs by dotted name, NAME=VALUE (repeatable), e.g. --set thread1.force=5 (N).
    #[arg(long = "set", value_name = "NAME=VALUE")]
    pub set: Vec<String>,
    /// The directory for the results: displacements.csv (node,ux,uy,uz in mm, the deck's node
    /// numbers), result.vtu (displacement in mm, von Mises stress in MPa and the smallest
    /// element Jacobian det F) and stats.json. Created if missing.
    #[arg(long)]
    pub out: PathBuf,
    /// Print one JSON object (the solver's statistics, or the error) on stdout instead of text.
    #[arg(long)]
    pub json: bool,
    /// The element tangent Newton uses: `exact` (the default for .inp decks) or `projected`
    /// (the default for scenarios: each indefinite element tangent clamped to positive
    /// semi-definite, robust on soft tissue pulled by threads). The answer is the same either
    /// way (the residual is exact); only the iterations differ. To see why a solve does not
    /// converge, set the environment variable FACETWIN_NEWTON_LOG=1: every Newton iteration
    /// (relative residual, line-search step) and every failed increment (which element
    /// inverted) goes to stderr.
    #[arg(long, value_parser = parse_tangent)]
    pub tangent: Option<TangentTreatment>,
}

/// `--tangent exact|projected`.
pub fn parse_tangent(text: &str) -> std::result::Result<TangentTreatment, String> {
    match text {
        "exact" => Ok(TangentTreatment::Exact),
        "projected" => Ok(TangentTreatment::Projected),
        _ => Err(format!("'{text}': expected exact or projected")),
    }
}

pub fn run(args: &SolveArgs) -> Result<()> {
    let is_scenario = args
        .model
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("json"));
    if !is_scenario && !args.set.is_empty() {
        return Err(Error::Invalid(
            "--set applies to scenarios (.json), not to .inp decks".into(),
        ));
    }
    let outcome = if is_scenario {
        let mut options = crate::scenario::solver_options();
        options.tangent = args.tangent.unwrap_or(options.tangent);
        scenario_and_stats(&args.model, &args.set, &args.out, &options)
    } else {
        solve_and_write(args)
    };
    if args.json {
        let value = match &outcome {
            Ok(report) => report.clone(),
            Err(error) => error_json(error),
        };
        println!("{value}");
    }
    let report = outcome?;
    if !args.json {
        print_summary(&report, &args.out);
    }
    Ok(())
}

fn error_json(error: &Error) -> serde_json::Value {
    let mut value = serde_json::json!({ "error": error.to_string() });
    if let Error::Solve(solve_error) = error {
        value["solve_error"] = serde_json::to_value(solve_error).unwrap_or_default();
    }
    if let Error::Parse { file, line, .. } = error {
        value["file"] = file.clone().into();
        value["line"] = (*line).into();
    }
    value
}

fn print_summary(report: &serde_json::Value, out: &Path) {
    let get = |key: &str| report.get(key).cloned().unwrap_or_default();
    println!(
        "solved: {} nodes, {} elements, {} dofs, {} load steps, {} Newton iterations, {} \
         factorizations, {:.3} s; max displacement {:.4} mm",
        get("nodes"),
        get("elements"),
        get("dofs"),
        get("load_steps"),
        get("newton_iterations"),
        get("factorizations"),
        get("seconds")["total"].as_f64().unwrap_or(0.0),
        get("max_displacement_mm").as_f64().unwrap_or(0.0),
    );
    if let Some(warnings) = report["warnings"].as_array() {
        for warning in warnings {
            eprintln!("warning: {}", warning.as_str().unwrap_or_default());
        }
    }
    println!(
        "wrote {}, {} and {}",
        out.join("displacements.csv").display(),
        out.join("result.vtu").display(),
        out.join("stats.json").display()
    );
}

/// Solves a scenario and writes its results like `solve MODEL.inp` does, plus the landmarks;
/// `stats.json` names the scenario and its model.
fn scenario_and_stats(
    scenario: &Path,
    sets: &[String],
    out: &Path,
    options: &SolverOptions,
) -> Result<serde_json::Value> {
    let start = Instant::now();
    let solved = solve_scenario(scenario, &parse_sets(sets)?, out, options)?;
    let mut report = solved.report;
    report["scenario"] = scenario.display().to_string().into();
    report["model"] = solved.model_path.display().to_string().into();
    report["wall_seconds"] = start.elapsed().as_secs_f64().into();
    write_json(&out.join("stats.json"), &report)?;
    Ok(report)
}

/// A deck solved with a progress bar on a terminal.
fn solve_and_write(args: &SolveArgs) -> Result<serde_json::Value> {
    let show_progress = !args.json && std::io::stderr().is_terminal();
    let bar = show_progress.then(progress_bar);
    let mut options = SolverOptions::default();
    options.tangent = args.tangent.unwrap_or(options.tangent);
    if let Some(bar) = &bar {
        let bar = bar.clone();
        options.progress = Some(Arc::new(move |p: &fem::Progress| {
            bar.set_position((p.load_fraction * 1000.0).round() as u64);
            bar.set_message(format!(
                "load {:.3}, Newton iteration {}, residual {:.2e}",
                p.load_fraction, p.iteration, p.residual
            ));
        }));
    }
    let report = solve_deck(&args.model, &args.out, &options);
    if let Some(bar) = &bar {
        bar.finish_and_clear();
    }
    report
}

fn progress_bar() -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(1000);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    bar
}
