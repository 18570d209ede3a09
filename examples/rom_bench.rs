//! ROM evaluation speed and file size: the figures of `facetwin bench rom`, printed, for the page
//! benchmark (`tests/e2e/e2e.mjs --native-bench`) to run beside the browser.
//!
//! `cargo run --release --example rom_bench [-- ROM.ftr ...]`
//! `cargo run --release --example rom_bench -- --write BENCH.ftr [--vertices N]`
//!
//! Times `Evaluator::evaluate` (f32, modes dequantized once) against the naive peer
//! `reconstruct_f64` (f64, dequantizing every mode value on every call, vertex after vertex)
//! in the same run, on a synthetic skin of about 5,000 vertices with 10 modes and one input.
//!
//! With ROM files as arguments, also times one input change on each the way the page's
//! `timeUpdate(n)` sweeps them (change k sets input k mod d to the point (k + 0.5) / n of its
//! range and re-evaluates the whole skin), so the native and browser figures are of the same work
//! on the same file (the page's figure adds the normals, colours and overlays). Each file also
//! gives a line `NATIVE {json}` that `tests/e2e/e2e.mjs --native-bench` reads.
//!
//! `--write` writes the page's benchmark ROM instead (`rom::fixture::page_benchmark`, the same
//! file as `facetwin bench page-rom`): the synthetic face with at least N skin vertices (default
//! 5,000), 3 inputs and 10 modes, so the page and this program can be timed on the same file.

use std::path::PathBuf;

use facetwin::app::bench::rom::{print_figures, rom_figures, time_input_change};
use facetwin::rom::{encode, fixture};

fn write_bench_rom(path: &str, vertices: usize) {
    let rom = fixture::page_benchmark(vertices);
    let bytes = encode(&rom).expect("a valid ROM encodes");
    facetwin::files::write_atomically(std::path::Path::new(path), &bytes)
        .unwrap_or_else(|e| panic!("{path}: {e}"));
    println!(
        "wrote {path}: {} skin vertices, {} inputs, {} modes, {} bytes",
        rom.vertex_count(),
        rom.input_count(),
        rom.mode_count(),
        bytes.len()
    );
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.first().map(String::as_str) == Some("--write") {
        let path = args.get(1).expect("--write FILE.ftr [--vertices N]");
        let vertices = match args.get(2).map(String::as_str) {
            Some("--vertices") => args
                .get(3)
                .and_then(|v| v.parse().ok())
                .expect("--vertices N: a whole number"),
            _ => fixture::PAGE_BENCHMARK_VERTICES,
        };
        write_bench_rom(path, vertices);
        return;
    }
    for path in &args {
        let change = time_input_change(path.as_ref()).unwrap_or_else(|e| panic!("{path}: {e}"));
        println!(
            "`{path}`: {} vertices, {} modes, {} inputs: one input change {:.4} ms (median of {} x {})",
            change.vertices, change.modes, change.inputs, change.ms_per_change_median,
            change.rounds, change.changes
        );
        println!("NATIVE {}", serde_json::json!(change));
    }
    let (figures, details) = rom_figures(&[] as &[PathBuf]).expect("the synthetic ROMs evaluate");
    print_figures(&figures);
    println!(
        "largest difference between the two at the same input: {:.2e} mm",
        details["evaluation"]["largest_difference_mm"]
            .as_f64()
            .unwrap_or(f64::NAN)
    );
}
