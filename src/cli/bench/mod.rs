//! `facetwin bench`: the project's benchmarks, each figure beside its peer's from the
//! same run (another tool on the same input, or the target where no tool compares).
//!
//! `facetwin bench` (or `bench all`) runs every native benchmark one after the other and writes
//! one JSON file per benchmark and `summary.json` into `--out` (default `out/bench`); the
//! subcommands run one benchmark each. Figures are in the units their names give (s, MiB, mm).

use clap::{Args, Subcommand};

use std::path::PathBuf;

use crate::app::bench::report::{summarise, this_command};
use crate::Result;

pub mod all;
pub mod rom;
pub mod solver;

/// `facetwin bench [SUBCOMMAND]`; no subcommand runs them all, as `bench all`.
#[derive(Args, Debug)]
#[command(args_conflicts_with_subcommands = true)]
pub struct BenchArgs {
    #[command(subcommand)]
    pub command: Option<BenchCommand>,
    #[command(flatten)]
    pub all: all::AllArgs,
}

#[derive(Subcommand, Debug)]
pub enum BenchCommand {
    /// Every benchmark below that runs natively, one after the other (the default), with
    /// progress on stderr: one JSON file per benchmark and summary.json in --out.
    All(all::AllArgs),
    /// The FE solver against CalculiX (ccx) on the Yeoh slab: wall time and peak memory of both,
    /// and both errors against a converged reference (ccx C3D20R on a series of meshes, the
    /// finest being the reference). Prints one JSON object and writes it to OUT/bench.json.
    Solver(solver::BenchSolverArgs),
    /// Registration of a known synthetic warp of the real CT, facetwin vs elastix.
    Register(super::register::BenchRegisterArgs),
    /// ROM evaluation of the whole skin against the naive f64 reconstruction, in one process,
    /// and the size of the files; with ROM files, one input change on each as the page sweeps it.
    Rom(rom::RomBenchArgs),
    /// Writes the page's benchmark ROM (the synthetic face, at least 5,000 skin vertices,
    /// 3 inputs, 10 modes) that the page and `bench rom` time on the same file.
    PageRom(rom::PageRomArgs),
    /// Turns the page benchmark's JSON (`tests/e2e/e2e.mjs --bench-rom`, OUT/e2e-bench.json)
    /// into a benchmark report beside the others.
    ImportPage(rom::ImportPageArgs),
    /// Rebuilds summary.json from the benchmark reports in a folder (after the page and server
    /// benchmarks of scripts/bench.sh added theirs).
    Summary(SummaryArgs),
}

pub fn run(args: BenchArgs) -> Result<()> {
    match args.command {
        None => all::run(&args.all),
        Some(BenchCommand::All(all)) => all::run(&all),
        Some(BenchCommand::Solver(solver)) => solver::bench_solver(&solver),
        Some(BenchCommand::Register(register)) => super::register::run_bench(&register),
        Some(BenchCommand::Rom(rom)) => rom::run_rom_bench(&rom),
        Some(BenchCommand::PageRom(page)) => rom::write_page_rom(&page),
        Some(BenchCommand::ImportPage(import)) => rom::import_page(&import),
        Some(BenchCommand::Summary(summary)) => write_summary(&summary),
    }
}

#[derive(Args, Debug)]
pub struct SummaryArgs {
    /// The benchmark folder.
    #[arg(long, default_value = "out/bench")]
    pub out: PathBuf,
    /// The command that produced the folder, for the record (default: this one).
    #[arg(long)]
    pub command: Option<String>,
}

pub fn write_summary(args: &SummaryArgs) -> Result<()> {
    let command = args.command.clone().unwrap_or_else(this_command);
    let path = summarise(&args.out, &command)?;
    println!("{}", path.display());
    Ok(())
}
