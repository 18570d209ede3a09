//! `facetwin export inp MODEL --out FILE.inp`: a deck, or a scenario over its face model, as a
//! deck that CalculiX 2.20 runs.

use std::path::PathBuf;

use clap::{Args, Subcommand};

use crate::fem::inp::{read_inp, write_inp_file, WriteOptions};

/// What to export.
#[derive(Subcommand, Debug)]
pub enum ExportCommand {
    /// Write an Abaqus/CalculiX deck (mm, N, MPa, t/mm^3) that CalculiX 2.20 (`ccx -i NAME`)
    /// runs: nodes, C3D8 / C3D6 elements (or C3D20R / C3D15 with mid-side nodes), T3D2 trusses,
    /// sets, materials, *EQUATION ties, one static step with the boundary conditions, nodal
    /// forces and gravity, and `*NODE FILE` displacement output. What the deck cannot hold
    /// (muscle fibres and activation, tension-only cables) is printed as a warning.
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
    /// CalculiX type for the hexahedra: C3D8 (full integration, one per facetwin element; locks
    /// at the tissue's Poisson's ratio near 0.5, with a warning), C3D8I (incompatible modes),
    /// C3D8R (reduced integration), or the quadratic C3D20R / C3D20 (a mid-side node on every
    /// edge, wedges as C3D15): C3D20R is CalculiX's reference for the tissue. CalculiX 2.20 has
    /// no C3D8H.
    #[arg(long, default_value = "C3D8")]
    pub hex_type: String,
    /// The step's initial increment in CalculiX (a fraction of the load, in (0, 1]). Default:
    /// 0.05 for a scenario (`SCENARIO_INITIAL_INCREMENT`; CalculiX's Newton has no line search and does not start a face
    /// under a thread at the full load), the deck's own for an .inp model.
    #[arg(long)]
    pub initial_increment: Option<f64>,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

pub fn run(command: ExportCommand) -> crate::Result<()> {
    match command {
        ExportCommand::Inp(args) => export_inp(&args),
    }
}

fn is_scenario(args: &ExportInpArgs) -> bool {
    args.model
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("json"))
}

/// The problem of `args.model`: read from the deck, or built from the scenario.
fn load_problem(args: &ExportInpArgs) -> crate::Result<crate::fem::Problem> {
    if !is_scenario(args) {
        if !args.set.is_empty() {
            return Err(crate::Error::Invalid(
                "--set applies to scenarios (.json), not to .inp decks".into(),
            ));
        }
        return read_inp(&args.model);
    }
    let mut case = crate::scenario::Case::open(&args.model)?;
    case.set_all(&super::sets::parse_sets(&args.set)?)?;
    let built = crate::scenario::build::build(&case.scenario, &case.model)?;
    for warning in &built.warnings {
        eprintln!("warning: {warning}");
    }
    Ok(built.problem)
}

fn export_inp(args: &ExportInpArgs) -> crate::Result<()> {
    let problem = load_problem(args)?;
    let initial_increment = args
        .initial_increment
        .or(is_scenario(args).then_some(crate::fem::inp::SCENARIO_INITIAL_INCREMENT));
    let options = WriteOptions {
        initial_increment,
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
            "hex_type": args.hex_type.to_uppercase(),
            "mid_side_nodes": report.mid_side_nodes,
            "warnings": report.warnings,
        });
        println!("{info}");
    } else {
        for warning in &report.warnings {
            eprintln!("warning: {warning}");
        }
        println!(
            "wrote {} ({} nodes and {} mid-side nodes, {} elements as {}, {} trusses, {} \
             equations; mm, N, MPa, t/mm^3, s)",
            args.out.display(),
            problem.mesh.node_count(),
            report.mid_side_nodes,
            problem.mesh.element_count(),
            args.hex_type.to_uppercase(),
            problem.trusses.len(),
            problem.constraints.len()
        );
    }
    Ok(())
}
