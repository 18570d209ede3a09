//! The ROM's evaluation speed and file size, the page's benchmark ROM, and the page benchmark's
//! figures beside the native evaluator's on the same file.
//!
//! The peer of `Evaluator::evaluate` (f32, modes dequantized once) is `reconstruct_f64` (f64,
//! dequantizing every mode value on every call, vertex after vertex), in the same process on the
//! same synthetic skin (`fixture::with_modes`: made-up smooth modes, POD-like coordinate decay).

use super::report::Figure;
use crate::rom::eval::reconstruct_f64;
use crate::rom::interp::Interpolant;
use crate::rom::{decode, encode, fixture, Evaluator, RomFile};
use crate::{Error, Result};
use std::path::{Path, PathBuf};
use std::time::Instant;
/// Input changes per timed round, as the page's `timeUpdate(200)`.
pub const CHANGES: usize = 200;
/// Timed rounds of [`CHANGES`] input changes; the median is kept.
pub const ROUNDS: usize = 51;
/// The bound on one evaluation of a ~5,000-vertex, ~10-mode skin (µs).
const EVALUATION_TARGET_US: f64 = 200.0;
/// The bound on a one-input ROM of the default skin (bytes).
const FILE_SIZE_TARGET_BYTES: f64 = 2e6;

/// What `bench rom` measures, for its report.
pub const ABOUT: &str = "ROM evaluation of the whole skin against the naive f64 reconstruction \
    (same process, same synthetic skin), file sizes, and one input change on each ROM file given";

/// The figures of `bench rom` and the measurements behind them.
pub fn rom_figures(files: &[PathBuf]) -> Result<(Vec<Figure>, serde_json::Value)> {
    let one_input = fixture::with_modes(5000, 1, 10);
    let three_inputs = fixture::with_modes(5000, 3, 25);
    let size_one = encode(&one_input)?.len() as f64;
    let size_three = encode(&three_inputs)?.len() as f64;
    let timing = time_evaluation(&one_input)?;
    let mut figures = vec![
        Figure::against(
            "evaluation of the whole skin, Evaluator::evaluate (4,928 vertices, 10 modes)",
            "us",
            Some(timing.evaluator_us),
            "naive reconstruct_f64, same run",
            Some(timing.naive_us),
        ),
        Figure::against(
            "evaluation of the whole skin, Evaluator::evaluate",
            "us",
            Some(timing.evaluator_us),
            "target",
            Some(EVALUATION_TARGET_US),
        ),
        Figure::against(
            "file size, 4,928 vertices, 1 input, 10 modes (i16)",
            "bytes",
            Some(size_one),
            "target",
            Some(FILE_SIZE_TARGET_BYTES),
        ),
        Figure::alone(
            "file size, 4,928 vertices, 3 inputs, 25 modes (i16)",
            "bytes",
            Some(size_three),
        ),
    ];
    let mut changes = Vec::new();
    for path in files {
        let change = time_input_change(path)?;
        figures.push(Figure::alone(
            &format!(
                "one input change, {} ({} vertices, {} modes), median of {ROUNDS} x {CHANGES}",
                path.display(),
                change.vertices,
                change.modes
            ),
            "ms",
            Some(change.ms_per_change_median),
        ));
        changes.push(change);
    }
    let details = serde_json::json!({
        "evaluation": {
            "vertices": one_input.vertex_count(), "modes": one_input.mode_count(),
            "evaluator_us_median": timing.evaluator_us, "naive_us_median": timing.naive_us,
            "largest_difference_mm": timing.largest_difference_mm,
        },
        "file_sizes_bytes": {"vertices_4928_inputs_1_modes_10": size_one,
                             "vertices_4928_inputs_3_modes_25": size_three},
        "input_changes": changes,
    });
    Ok((figures, details))
}

/// Prints each figure on a line, beside its peer's and their ratio.
pub fn print_figures(figures: &[Figure]) {
    for f in figures {
        let value = f.value.map_or("-".into(), |v| format!("{v:.4}"));
        match (&f.peer, f.peer_value) {
            (Some(peer), Some(p)) => println!(
                "{}: {value} {} ({peer}: {p:.4}; ratio {:.3})",
                f.name,
                f.unit,
                f.ratio.unwrap_or(f64::NAN)
            ),
            _ => println!("{}: {value} {}", f.name, f.unit),
        }
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Median time per call in microseconds over `rounds` rounds of `calls` calls.
fn time_per_call(rounds: usize, calls: usize, mut f: impl FnMut(usize)) -> f64 {
    let samples = (0..rounds)
        .map(|r| {
            let start = Instant::now();
            for c in 0..calls {
                f(r * calls + c);
            }
            start.elapsed().as_secs_f64() * 1e6 / calls as f64
        })
        .collect();
    median(samples)
}

struct EvaluationTiming {
    evaluator_us: f64,
    naive_us: f64,
    /// Between the two at the same input (mm), to show they compute the same field.
    largest_difference_mm: f64,
}

/// `Evaluator::evaluate` against `reconstruct_f64` on a one-input ROM, at the same inputs.
fn time_evaluation(rom: &RomFile) -> Result<EvaluationTiming> {
    let mut evaluator = Evaluator::new(rom)?;
    let interpolant = Interpolant::new(
        rom.header.interpolation,
        &rom.header.inputs,
        &rom.interpolation.samples,
        &rom.interpolation.coordinates,
        rom.mode_count(),
    )?;
    let spec = rom.header.inputs[0].clone();
    let x = |i: usize| spec.min + (spec.max - spec.min) * ((i * 37 % 1000) as f64 / 1000.0);
    let n3 = 3 * rom.vertex_count();
    let mut fast = vec![0.0f32; n3];
    let mut peer = vec![0.0f64; n3];
    let mut sink = 0.0f64;
    let evaluator_us = time_per_call(31, 200, |i| {
        if evaluator.evaluate(&[x(i)], &mut fast).is_ok() {
            sink += f64::from(fast[i % n3]);
        }
    });
    let naive_us = time_per_call(31, 20, |i| {
        reconstruct_f64(rom, &interpolant, &[x(i)], &mut peer);
        sink += peer[i % n3];
    });
    std::hint::black_box(sink);
    evaluator.evaluate(&[x(1)], &mut fast)?;
    reconstruct_f64(rom, &interpolant, &[x(1)], &mut peer);
    let largest_difference_mm = fast
        .iter()
        .zip(&peer)
        .map(|(a, b)| (f64::from(*a) - b).abs())
        .fold(0.0, f64::max);
    Ok(EvaluationTiming {
        evaluator_us,
        naive_us,
        largest_difference_mm,
    })
}

/// One input change on a ROM file, timed as the page's `timeUpdate(n)` sweeps it.
#[derive(Debug, serde::Serialize)]
pub struct InputChange {
    pub file: String,
    pub vertices: usize,
    pub modes: usize,
    pub inputs: usize,
    pub changes: usize,
    pub rounds: usize,
    pub ms_per_change_median: f64,
}

/// Change k sets input k mod d to the point (k + 0.5) / n of its range and re-evaluates the
/// whole skin: the evaluation work of the page's `timeEvaluate(n)` on the same file.
pub fn time_input_change(path: &Path) -> Result<InputChange> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let rom = decode(&bytes).map_err(|e| Error::Invalid(format!("{}: {e}", path.display())))?;
    let mut evaluator = Evaluator::new(&rom)?;
    let inputs = rom.header.inputs.clone();
    let mut values = evaluator.defaults();
    let mut out = vec![0.0f32; 3 * rom.vertex_count()];
    let mut sink = 0.0f64;
    let micros = time_per_call(ROUNDS, CHANGES, |call| {
        let k = call % CHANGES;
        let spec = &inputs[k % inputs.len()];
        let t = (k as f64 + 0.5) / CHANGES as f64;
        values[k % inputs.len()] = spec.min + t * (spec.max - spec.min);
        if evaluator.evaluate(&values, &mut out).is_ok() {
            sink += f64::from(out[k % out.len()]);
        }
    });
    std::hint::black_box(sink);
    Ok(InputChange {
        file: path.display().to_string(),
        vertices: rom.vertex_count(),
        modes: rom.mode_count(),
        inputs: rom.input_count(),
        changes: CHANGES,
        rounds: ROUNDS,
        ms_per_change_median: micros / 1000.0,
    })
}

/// The page's bound on the CPU work of one slider move (ms) and the frame rate asked for.
pub const PAGE_CHANGE_TARGET_MS: f64 = 1.0;

pub const FRAME_RATE_TARGET: f64 = 60.0;
pub fn page_figures(page: &serde_json::Value) -> Vec<Figure> {
    let at = |pointer: &str| page.pointer(pointer).and_then(serde_json::Value::as_f64);
    vec![
        Figure::against(
            "page: ROM evaluation per input change (wasm, timeEvaluate(200), median of 5)",
            "ms",
            at("/evaluate_ms_per_change_median_of_5"),
            "native Evaluator, same file, same run",
            at("/native/ms_per_change_median"),
        ),
        Figure::against(
            "page: all CPU work per input change (timeUpdate(200), median of 5)",
            "ms",
            at("/ms_per_change_median_of_5"),
            "target",
            Some(PAGE_CHANGE_TARGET_MS),
        ),
        Figure::against(
            "page: frames drawn per s while dragging a slider (software rendering)",
            "1/s",
            at("/drag/frames_drawn_per_s"),
            "target",
            Some(FRAME_RATE_TARGET),
        ),
    ]
}
