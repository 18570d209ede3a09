//! `facetwin bench rom | page-rom | import-page`: the command line over `app::bench::rom`.

use std::path::PathBuf;
use std::time::Instant;

use clap::Args;

use crate::app::bench::report::{commit, this_command, BenchmarkReport};
use crate::app::bench::rom::{page_figures, print_figures, rom_figures, ABOUT};
use crate::rom::{encode, fixture};
use crate::{Error, Result};

#[derive(Args, Debug)]
pub struct RomBenchArgs {
    /// ROM files to time one input change on, as the page sweeps them (`timeUpdate`).
    pub files: Vec<PathBuf>,
    /// Folder of the report (`rom.json`).
    #[arg(long, default_value = "out/bench")]
    pub out: PathBuf,
}

#[derive(Args, Debug)]
pub struct PageRomArgs {
    /// The ROM file to write.
    #[arg(long, default_value = "out/bench/page-rom.ftr")]
    pub out: PathBuf,
    /// Skin vertices at least.
    #[arg(long, default_value_t = fixture::PAGE_BENCHMARK_VERTICES)]
    pub vertices: usize,
}

#[derive(Args, Debug)]
pub struct ImportPageArgs {
    /// The page benchmark's JSON (`tests/e2e/e2e.mjs --bench-rom ... --out DIR` writes
    /// DIR/e2e-bench.json).
    pub file: PathBuf,
    /// The benchmark folder; the report is `page-<backend>.json` there.
    #[arg(long, default_value = "out/bench")]
    pub out: PathBuf,
    /// The command that produced FILE, for the record.
    #[arg(
        long,
        default_value = "node tests/e2e/e2e.mjs --bench-rom ROM --native-bench BIN"
    )]
    pub command: String,
}

pub fn run_rom_bench(args: &RomBenchArgs) -> Result<()> {
    let started = crate::rom::train::now_utc();
    let clock = Instant::now();
    let (figures, details) = rom_figures(&args.files)?;
    let report = BenchmarkReport {
        benchmark: "rom".into(),
        about: ABOUT.into(),
        commands: vec![this_command()],
        commit: commit(),
        started_utc: started,
        wall_seconds: clock.elapsed().as_secs_f64(),
        error: None,
        figures,
        details,
    };
    std::fs::create_dir_all(&args.out).map_err(|e| Error::io(&args.out, e))?;
    let path = report.write(&args.out)?;
    print_figures(&report.figures);
    eprintln!("wrote {}", path.display());
    Ok(())
}

pub fn write_page_rom(args: &PageRomArgs) -> Result<()> {
    let rom = fixture::page_benchmark(args.vertices);
    let bytes = encode(&rom)?;
    if let Some(parent) = args.out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(|e| Error::io(parent, e))?;
    }
    crate::files::write_atomically(&args.out, &bytes)?;
    println!(
        "wrote {}: {} skin vertices, {} inputs, {} modes, {} bytes",
        args.out.display(),
        rom.vertex_count(),
        rom.input_count(),
        rom.mode_count(),
        bytes.len()
    );
    Ok(())
}

pub fn import_page(args: &ImportPageArgs) -> Result<()> {
    let text = std::fs::read_to_string(&args.file).map_err(|e| Error::io(&args.file, e))?;
    let page: serde_json::Value = serde_json::from_str(&text)
        .map_err(|e| Error::Invalid(format!("{}: not JSON: {e}", args.file.display())))?;
    let backend = page["backend"].as_str().ok_or_else(|| {
        Error::Invalid(format!(
            "{}: no \"backend\": is it the e2e-bench.json of tests/e2e/e2e.mjs --bench-rom?",
            args.file.display()
        ))
    })?;
    let report = BenchmarkReport {
        benchmark: format!("page-{}", backend.to_lowercase()),
        about: format!(
            "the page in headless Chromium ({backend}, SwiftShader: no GPU) on the page's \
             benchmark ROM, beside the native evaluator on the same file in the same run"
        ),
        commands: vec![args.command.clone()],
        commit: commit(),
        started_utc: crate::rom::train::now_utc(),
        wall_seconds: 0.0,
        error: None,
        figures: page_figures(&page),
        details: page,
    };
    std::fs::create_dir_all(&args.out).map_err(|e| Error::io(&args.out, e))?;
    let path = report.write(&args.out)?;
    println!("{}", path.display());
    Ok(())
}
