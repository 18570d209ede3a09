//! The `facetwin` command line. One file per subcommand; each prints human text by default and one
//! JSON object with `--json`. Exit code 0 on success, 1 on a reported error, 2 on bad usage.

use clap::{Parser, Subcommand};

pub mod bench;
pub mod data;
pub mod export;
pub mod fit;
pub mod imaging;
pub mod model;
pub mod register;
pub mod rom;
pub mod scenario;
pub mod serve;
pub mod sets;
pub mod solve;

/// facetwin: a patient-specific digital twin of the facial soft tissue.
///
/// Units: mm, N, MPa (N/mm^2; 1 kPa = 0.001 MPa), t/mm^3 for density, s.
#[derive(Parser, Debug)]
#[command(name = "facetwin", version, about, long_about = None)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Print the version and the build's features as JSON.
    Version,
    /// Face models: `facetwin model generic --out FILE` builds the generic layered model.
    Model(model::ModelArgs),
    /// The sample data: `facetwin data fetch [--dir data]`, `facetwin data where`.
    Data(data::DataArgs),
    /// Surfaces: `facetwin surface extract` (iso-surface of a CT), `facetwin surface check`.
    Surface(imaging::SurfaceArgs),
    /// Solve an Abaqus/CalculiX .inp deck (mm, N, MPa): writes displacements.csv (mm),
    /// result.vtu (ParaView: displacement, von Mises stress in MPa, element Jacobian) and
    /// stats.json to --out.
    Solve(solve::SolveArgs),
    /// Solve one scenario for a sequence of values of one input by continuation, e.g.
    /// --param thread1.force=0:20:26 (N); writes every state and a summary.
    Sweep(scenario::SweepArgs),
    /// Export a model to another program's format (an Abaqus/CalculiX .inp deck).
    #[command(subcommand)]
    Export(export::ExportCommand),
    /// Benchmarks against peer tools and the issues' targets (long): with no
    /// subcommand every native one, JSON reports in out/bench.
    Bench(bench::BenchArgs),
    /// Reduced order model files (.ftr): `rom info`, `rom eval`, `rom fixture`.
    Rom(rom::RomArgs),
    /// Image registration (B-spline free-form deformation); see `register image --help`.
    #[command(subcommand)]
    Register(register::RegisterCommand),
    /// Serve the browser app and ROM files on http://127.0.0.1:PORT/ (loopback only).
    Serve(serve::ServeArgs),
}

/// Parses the command line, runs the subcommand and returns the process exit code.
pub fn run() -> i32 {
    let cli = Cli::parse();
    let outcome = match cli.command {
        Command::Version => print_version(),
        Command::Model(args) => model::run(args),
        Command::Data(args) => data::run(args),
        Command::Surface(args) => imaging::run(args),
        Command::Solve(args) => solve::run(&args),
        Command::Sweep(args) => scenario::run_sweep(&args),
        Command::Export(command) => export::run(command),
        Command::Bench(args) => bench::run(args),
        Command::Rom(args) => rom::run(args),
        Command::Register(command) => register::run(command),
        Command::Serve(args) => serve::run(args),
    };
    match outcome {
        Ok(()) => 0,
        Err(error) => {
            eprintln!("error: {error}");
            match error {
                crate::Error::FitFailed(_) => crate::Error::FIT_FAILED_EXIT_CODE,
                _ => 1,
            }
        }
    }
}

fn print_version() -> crate::Result<()> {
    let info = serde_json::json!({
        "name": env!("CARGO_PKG_NAME"),
        "version": env!("CARGO_PKG_VERSION"),
        "units": {"length": "mm", "force": "N", "stress": "MPa", "density": "t/mm^3"},
    });
    println!("{info}");
    Ok(())
}
