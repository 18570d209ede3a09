//! `facetwin rom validate`: re-solves random inputs of a ROM with the full model and measures
//! the ROM's error over every skin node (mm).

use std::path::PathBuf;
use std::time::Instant;

use clap::Args;

use crate::cli::sets::parse_sets;
use crate::rom::fe_source::ScenarioSnapshots;
use crate::rom::train::{percentile, SnapshotStore, XorShift};
use crate::rom::{Evaluator, InputSpec};
use crate::scenario::Case;
use crate::{Error, Result};

/// Re-solve random inputs of a ROM with the full model and print the maximum and 95th
/// percentile displacement errors over every skin node (mm).
#[derive(Args, Debug)]
pub struct ValidateArgs {
    /// The ROM (.ftr).
    pub file: PathBuf,
    /// The scenario it was trained over.
    pub scenario: PathBuf,
    /// Number of random inputs (uniform over the trained ranges) to solve.
    #[arg(long, default_value_t = 20)]
    pub samples: usize,
    /// Seed of the random inputs (the same seed gives the same inputs).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Scenario numbers fixed during training, NAME=VALUE (repeatable).
    #[arg(long = "set", value_name = "NAME=VALUE")]
    pub set: Vec<String>,
    /// Keep every validation solve in DIR (one file per sample, written atomically) and reuse
    /// the ones already there: a stopped validation resumes where it was, and another ROM of the
    /// same scenario and inputs is checked against the same solves without solving again.
    #[arg(long, value_name = "DIR")]
    pub work: Option<PathBuf>,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

pub fn run_validate(args: &ValidateArgs) -> Result<()> {
    let clock = Instant::now();
    let (rom, _) = super::read_rom(&args.file)?;
    if args.samples == 0 {
        return Err(Error::Invalid(
            "--samples 0: give at least one sample".into(),
        ));
    }
    let mut case = Case::open(&args.scenario)?;
    case.set_all(&parse_sets(&args.set)?)?;
    let inputs = rom.header.inputs.clone();
    let mut source =
        ScenarioSnapshots::new(case, inputs.clone(), crate::scenario::solver_options())?;
    let skin_nodes = source.case().model.mesh.node_set("skin_surface")?.len();
    if skin_nodes != rom.vertex_count() {
        return Err(Error::Invalid(format!(
            "{} has {} skin vertices, the model of {} has {skin_nodes} skin nodes: not the model it was trained on",
            args.file.display(),
            rom.vertex_count(),
            args.scenario.display()
        )));
    }
    let mut evaluator = Evaluator::new(&rom)
        .map_err(|e| Error::Invalid(format!("{}: {e}", args.file.display())))?;
    let mut random = XorShift::new(args.seed);
    let drawn: Vec<Vec<f64>> = (0..args.samples)
        .map(|_| {
            inputs
                .iter()
                .map(|i| i.min + random.uniform() * (i.max - i.min))
                .collect()
        })
        .collect();
    let bar = indicatif::ProgressBar::new(args.samples as u64);
    let mut per_node = Vec::new();
    let mut samples = Vec::new();
    let mut rom_u = vec![0.0f32; 3 * rom.vertex_count()];
    let store = match &args.work {
        Some(dir) => Some(SnapshotStore::open(dir, &inputs, &rom.header.provenance)?),
        None => None,
    };
    let order = solving_order(&drawn, &inputs);
    let stored =
        |x: &[f64]| -> Result<Option<Vec<f64>>> { store.as_ref().map_or(Ok(None), |s| s.load(x)) };
    let all_stored = order
        .iter()
        .map(|x| stored(x).map(|s| s.is_some()))
        .collect::<Result<Vec<bool>>>()?
        .into_iter()
        .all(|s| s);
    if inputs.len() > 1 && !all_stored {
        // The lower corner (no pull, no activation) ramps from rest cheaply; every sample then
        // continues from the solved state nearest to it.
        let lower: Vec<f64> = inputs.iter().map(|i| i.min).collect();
        source.solve(&lower)?;
    }
    for x in order {
        let exact = match stored(&x)? {
            Some(values) => values,
            None => {
                let values = source.solve(&x)?;
                if let Some(store) = &store {
                    store.save(&x, &values)?;
                }
                values
            }
        };
        if exact.len() != rom_u.len() {
            return Err(Error::Invalid(format!(
                "a stored validation solve has {} values, this ROM's skin {}: use another --work directory",
                exact.len(),
                rom_u.len()
            )));
        }
        evaluator.evaluate(&x, &mut rom_u)?;
        let errors: Vec<f64> = rom_u
            .chunks_exact(3)
            .zip(exact.chunks_exact(3))
            .map(|(a, b)| {
                (0..3)
                    .map(|c| (a[c] as f64 - b[c]).powi(2))
                    .sum::<f64>()
                    .sqrt()
            })
            .collect();
        let worst = errors.iter().copied().fold(0.0, f64::max);
        bar.set_message(format!(
            "max error so far {:.5} mm",
            worst.max(max_of(&samples))
        ));
        samples.push((x, worst));
        per_node.extend(errors);
        bar.inc(1);
    }
    bar.finish_and_clear();
    let max = max_of(&samples);
    let p95 = percentile(per_node, 0.95);
    let stated = &rom.header.validation;
    let fresh = source.solve_seconds.len();
    let mean_solve = if fresh == 0 {
        0.0
    } else {
        source.solve_seconds.iter().sum::<f64>() / fresh as f64
    };
    if args.json {
        let list: Vec<_> = samples
            .iter()
            .map(|(x, e)| serde_json::json!({"inputs": x, "max_error_mm": e}))
            .collect();
        println!(
            "{}",
            serde_json::json!({
                "file": args.file.display().to_string(), "samples": args.samples, "seed": args.seed,
                "max_error_mm": max, "p95_error_mm": p95, "tolerance_mm": rom.header.tolerance_mm,
                "stated_max_error_mm": stated.max_error_mm,
                "stated_validation": stated,
                "ratio_to_stated": max / stated.max_error_mm,
                "mean_solve_seconds": mean_solve, "fresh_solves": fresh,
                "seconds": clock.elapsed().as_secs_f64(),
                "per_sample": list,
            })
        );
        return Ok(());
    }
    for (x, e) in &samples {
        println!("  {}: max error {e:.5} mm", source.describe(x));
    }
    println!(
        "{} random inputs (seed {}): max error {max:.5} mm, p95 {p95:.5} mm over every skin node (ROM tolerance {} mm); {:.1} s per solve, {:.1} s in all",
        args.samples,
        args.seed,
        rom.header.tolerance_mm,
        mean_solve,
        clock.elapsed().as_secs_f64()
    );
    println!(
        "the ROM states max error {:.5} mm ({}): these inputs give {:.2} times that",
        stated.max_error_mm,
        stated_basis(stated),
        max / stated.max_error_mm
    );
    Ok(())
}

/// The drawn samples in the order they are solved: for several inputs a nearest-neighbour
/// chain from the lower corner of the box (distances in units of each input's range), so that
/// each solve continues from a state close to it; a random order made every solve a long
/// continuation across the box. One input keeps the drawn order.
fn solving_order(drawn: &[Vec<f64>], inputs: &[InputSpec]) -> Vec<Vec<f64>> {
    if inputs.len() < 2 {
        return drawn.to_vec();
    }
    let unit = |x: &[f64]| -> Vec<f64> {
        x.iter()
            .zip(inputs)
            .map(|(v, i)| (v - i.min) / (i.max - i.min))
            .collect()
    };
    let mut left: Vec<Vec<f64>> = drawn.iter().map(|x| unit(x)).collect();
    let mut order = Vec::with_capacity(drawn.len());
    let mut at = vec![0.0; inputs.len()];
    let mut index: Vec<usize> = (0..drawn.len()).collect();
    while !left.is_empty() {
        let distance = |p: &[f64]| -> f64 { p.iter().zip(&at).map(|(a, b)| (a - b).powi(2)).sum() };
        let next = (0..left.len())
            .min_by(|&a, &b| distance(&left[a]).total_cmp(&distance(&left[b])))
            .expect("not empty");
        at = left.swap_remove(next);
        order.push(drawn[index.swap_remove(next)].clone());
    }
    order
}

/// What a ROM's stated error rests on, in words.
fn stated_basis(v: &crate::rom::ValidationReport) -> String {
    match v.kind {
        crate::rom::format::ValidationKind::LatinHypercube => format!(
            "on {} random inputs drawn in its training, seed {}",
            v.samples,
            v.seed.unwrap_or_default()
        ),
        crate::rom::format::ValidationKind::PlanHeldOut => {
            format!(
                "on {} held-out points of its training plan",
                v.held_out_samples
            )
        }
    }
}

fn max_of(samples: &[(Vec<f64>, f64)]) -> f64 {
    samples.iter().map(|s| s.1).fold(0.0, f64::max)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn inputs(count: usize) -> Vec<InputSpec> {
        (0..count)
            .map(|k| InputSpec {
                name: format!("thread{k}.force"),
                unit: "N".into(),
                min: 0.0,
                max: 20.0,
                default: 0.0,
            })
            .collect()
    }

    #[test]
    fn several_inputs_are_solved_as_a_chain_from_the_lower_corner() {
        let drawn = vec![
            vec![20.0, 20.0],
            vec![2.0, 1.0],
            vec![11.0, 9.0],
            vec![18.0, 19.0],
            vec![0.5, 0.5],
        ];
        let order = solving_order(&drawn, &inputs(2));
        let expected = vec![
            vec![0.5, 0.5],
            vec![2.0, 1.0],
            vec![11.0, 9.0],
            vec![18.0, 19.0],
            vec![20.0, 20.0],
        ];
        assert_eq!(order, expected);
        let one = vec![vec![5.0], vec![1.0], vec![3.0]];
        assert_eq!(
            solving_order(&one, &inputs(1)),
            one,
            "one input keeps its order"
        );
    }
}
