//! `facetwin export inp MODEL --out FILE.inp`: a deck, or a scenario over its face model, as a
//! deck that CalculiX 2.20 runs.

use std::path::PathBuf;

use clap::{Args, Subcommand};

use crate::fem::inp::{read_inp, write_inp_file, WriteOptions};

/// What to export.
#[derive(Subcommand, Debug)]
pub enum ExportCommand {
    /// Write an Abaqus/CalculiX deck (mm, N, MPa, t/mm^3) that `ccx -i NAME` runs: nodes, C3D8 /
    /// C3D6 elements, T3D2 trusses, sets, materials, *EQUATION ties, one static step with the
    /// boundary conditions, nodal forces and gravity, and `*NODE FILE` displacement output.
    Inp(ExportInpArgs),
}

#[derive(Args, Debug)]
pub struct ExportInpArgs {
    /// The model: an .inp deck, or a scenario (.json) whose problem (face model, threads as T3D2
    /// trusses tied by *EQUATION, gravity, bone moves) is built first.
    pub model: PathBuf,
    /// Scenario inputs by dotted name, NAME=VALUE (repeatable), e.g. --set thread1.force=5 (N).
    #[arg(long = "set", value_name = "NAME=VALUE")]
    pub set: Vec<String>,
    /// The deck to write (written atomically).
    #[arg(long)]
    pub out: PathBuf,
    /// CalculiX type for the 8-node hexahedra: C3D8 (full integration, closest to facetwin's
    /// element), C3D8I (incompatible modes), C3D8R (reduced integration) or C3D8H.
    #[arg(long, default_value = "C3D8")]
    pub hex_type: String,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

pub fn run(command: ExportCommand) -> crate::Result<()> {
    match command {
        ExportCommand::Inp(args) => export_inp(&args),
    }
}

/// The problem of `args.model`: read from the deck, or built from the scenario.
fn load_problem(args: &ExportInpArgs) -> crate::Result<crate::fem::Problem> {
    let is_scenario = args
        .model
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("json"));
    if !is_scenario {
        if !args.set.is_empty() {
            return Err(crate::Error::Invalid(
                "--set applies to scenarios (.json), not to .inp decks".into(),
            ));
        }
        return read_inp(&args.model);
    }
    let mut case = crate::scenario::Case::open(&args.model)?;
    case.set_all(&super::scenario::parse_sets(&args.set)?)?;
    let built = crate::scenario::build::build(&case.scenario, &case.model)?;
    for warning in &built.warnings {
        eprintln!("warning: {warning}");
    }
    Ok(built.problem)
}

fn export_inp(args: &ExportInpArgs) -> crate::Result<()> {
    let problem = load_problem(args)?;
    let options = WriteOptions {
        hex_type: args.hex_type.clone(),
        heading: format!(
            "facetwin export of {} (units: mm, N, MPa, t/mm^3, s)",
            args.model.display()
        ),
    };
    let report = write_inp_file(&problem, &args.out, &options)?;
    if args.json {
        let info = serde_json::json!({
            "out": args.out.display().to_string(),
            "nodes": problem.mesh.node_count(),
            "elements": problem.mesh.element_count(),
            "trusses": problem.trusses.len(),
            "constraints": problem.constraints.len(),
            "warnings": report.warnings,
        });
        println!("{info}");
    } else {
        for warning in &report.warnings {
            eprintln!("warning: {warning}");
        }
        println!(
            "wrote {} ({} nodes, {} elements, {} trusses, {} equations)",
            args.out.display(),
            problem.mesh.node_count(),
            problem.mesh.element_count(),
            problem.trusses.len(),
            problem.constraints.len()
        );
    }
    Ok(())
}
