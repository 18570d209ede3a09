//! Benchmark driver of the FE solver: a 100 x 100 x 20 mm slab of hexahedra (Yeoh tissue,
//! C10 = 2.5e-3, C20 = 1.175e-3 MPa, D1 = 8 1/MPa), clamped at z = 0, with 2 N pointing down (-z)
//! spread over the central 20 x 20 mm patch of the top face (tributary-area weights), NLGEOM.
//!
//! ```text
//! cargo run --release --example slab -- [--cells 46,46,8] [--strategy direct|pcg|pcg32|bfgs|modified]
//!     [--bfgs-updates 15] [--refactor-ratio 0.5] [--parallel-factor]
//!     [--precision double|single] [--reuse] [--ordering nd|amd] [--tolerance 1e-8]
//!     [--initial-increment 1] [--max-increment 1]
//! ```
//!
//! Prints one JSON object: the solver statistics, the displacement under the patch centre (mm)
//! and the peak memory (VmHWM, MiB).

use facetwin::fem::material::MaterialModel;
use facetwin::fem::problem::{Boundary, NamedMaterial, NodalForce, Section, Step};
use facetwin::fem::{solve, LinearStrategy, OrderingChoice, Precision, Problem, SolverOptions};
use facetwin::mesh::VolumeMesh;

const SIZE: [f64; 3] = [100.0, 100.0, 20.0];
const PATCH: f64 = 20.0;
const TOTAL_FORCE: f64 = 2.0;

fn main() {
    if let Err(message) = run() {
        eprintln!("error: {message}");
        std::process::exit(1);
    }
}

fn run() -> Result<(), String> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let value = |name: &str| {
        args.iter()
            .position(|a| a == name)
            .and_then(|i| args.get(i + 1).cloned())
    };
    let cells: Vec<usize> = value("--cells")
        .unwrap_or_else(|| "46,46,8".into())
        .split(',')
        .map(|s| {
            s.trim()
                .parse::<usize>()
                .map_err(|e| format!("--cells: {e}"))
        })
        .collect::<Result<_, _>>()?;
    let cells: [usize; 3] = cells
        .try_into()
        .map_err(|_| "--cells takes three numbers, e.g. 46,46,8".to_string())?;
    let strategy = value("--strategy").unwrap_or_else(|| "direct".into());
    let linear = match strategy.as_str() {
        "direct" => LinearStrategy::Direct,
        "pcg" => LinearStrategy::reused_factorization(Precision::Double),
        "pcg32" => LinearStrategy::reused_factorization(Precision::Single),
        "bfgs" | "modified" => LinearStrategy::QuasiNewton {
            bfgs_updates: match value("--bfgs-updates") {
                Some(v) => v.parse().map_err(|e| format!("--bfgs-updates: {e}"))?,
                None if strategy == "bfgs" => 15,
                None => 0,
            },
            refactor_ratio: match value("--refactor-ratio") {
                Some(v) => v.parse().map_err(|e| format!("--refactor-ratio: {e}"))?,
                None => 0.5,
            },
            precision: match value("--precision").as_deref().unwrap_or("double") {
                "double" => Precision::Double,
                "single" => Precision::Single,
                other => return Err(format!("unknown --precision {other} (double, single)")),
            },
            reuse_across_increments: args.iter().any(|a| a == "--reuse"),
        },
        other => {
            return Err(format!(
                "unknown --strategy {other} (direct, pcg, pcg32, bfgs, modified)"
            ))
        }
    };
    let ordering = match value("--ordering").as_deref().unwrap_or("nd") {
        "amd" => OrderingChoice::Amd,
        "nd" => OrderingChoice::NestedDissection,
        other => return Err(format!("unknown --ordering {other} (amd, nd)")),
    };
    let parse = |name: &str, default: f64| -> Result<f64, String> {
        value(name)
            .map(|v| v.parse::<f64>().map_err(|e| format!("{name}: {e}")))
            .unwrap_or(Ok(default))
    };
    let options = SolverOptions {
        linear,
        ordering,
        residual_tolerance: parse("--tolerance", 1e-8)?,
        parallel_factorization: args.iter().any(|a| a == "--parallel-factor"),
        ..SolverOptions::default()
    };
    let mut problem = slab(cells, parse("--initial-increment", 1.0)?);
    problem.step.max_increment = parse("--max-increment", 1.0)?;
    let solution = solve(&problem, &options).map_err(|e| e.to_string())?;
    let centre = problem
        .mesh
        .positions
        .iter()
        .enumerate()
        .filter(|(_, p)| (p[2] - SIZE[2]).abs() < 1e-9)
        .min_by(|a, b| distance_to_centre(a.1).total_cmp(&distance_to_centre(b.1)))
        .map(|(k, _)| solution.displacement[k])
        .unwrap_or_default();
    let report = serde_json::json!({
        "problem": {
            "cells": cells,
            "size_mm": SIZE,
            "material": "Yeoh C10=2.5e-3 C20=1.175e-3 MPa D1=8 1/MPa",
            "load": "2 N (-z) on the central 20x20 mm of the top face, base clamped, NLGEOM",
        },
        "strategy": strategy,
        "ordering": format!("{ordering:?}"),
        "linear": format!("{:?}", options.linear),
        "parallel_factorization": options.parallel_factorization,
        "residual_tolerance": options.residual_tolerance,
        "centre_top_displacement_mm": centre,
        "peak_memory_mib": peak_memory_mib(),
        "stats": solution.stats,
    });
    println!(
        "{}",
        serde_json::to_string_pretty(&report).map_err(|e| e.to_string())?
    );
    Ok(())
}

fn distance_to_centre(p: &[f64; 3]) -> f64 {
    (p[0] - SIZE[0] / 2.0).powi(2) + (p[1] - SIZE[1] / 2.0).powi(2)
}

/// The slab problem with `cells` hexahedra.
pub fn slab(cells: [usize; 3], initial_increment: f64) -> Problem {
    let mesh = VolumeMesh::block(SIZE, cells);
    let mut problem = Problem {
        materials: vec![NamedMaterial {
            name: "TISSUE".into(),
            model: MaterialModel::Yeoh {
                c10: 2.5e-3,
                c20: 1.175e-3,
                c30: 0.0,
                d1: 8.0,
                d2: 0.0,
                d3: 0.0,
            },
            density: 1e-9,
        }],
        sections: vec![Section {
            element_set: "ALL".into(),
            material: "TISSUE".into(),
        }],
        step: Step {
            nlgeom: true,
            initial_increment,
            min_increment: 1e-4,
            max_increment: 1.0,
        },
        ..Problem::default()
    };
    let spacing = [SIZE[0] / cells[0] as f64, SIZE[1] / cells[1] as f64];
    let (lo, hi) = ((SIZE[0] - PATCH) / 2.0, (SIZE[0] + PATCH) / 2.0);
    // Tributary length of a grid node inside [lo, hi] along one axis.
    let tributary = |x: f64, h: f64| -> f64 {
        let a = (x - h / 2.0).max(lo);
        let b = (x + h / 2.0).min(hi);
        (b - a).max(0.0)
    };
    let mut weights = Vec::new();
    for (k, p) in mesh.positions.iter().enumerate() {
        if p[2].abs() < 1e-9 {
            for dof in 0..3 {
                problem.boundaries.push(Boundary {
                    node: k as u32,
                    dof,
                    value: 0.0,
                });
            }
        }
        if (p[2] - SIZE[2]).abs() < 1e-9 {
            let w = tributary(p[0], spacing[0]) * tributary(p[1], spacing[1]);
            if w > 0.0 {
                weights.push((k as u32, w));
            }
        }
    }
    let total: f64 = weights.iter().map(|w| w.1).sum();
    for (node, w) in weights {
        problem.forces.push(NodalForce {
            node,
            dof: 2,
            value: -TOTAL_FORCE * w / total,
        });
    }
    problem.mesh = mesh;
    problem
}

/// Peak resident memory of this process (MiB), from /proc/self/status.
fn peak_memory_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}
