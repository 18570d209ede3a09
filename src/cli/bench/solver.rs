//! `facetwin bench solver`: facetwin's FE solver against CalculiX on the same deck, with a
//! converged reference (CalculiX C3D20R, quadratic, on a series of meshes) to say which is more
//! accurate.
//!
//! The slab: 100 x 100 x 20 mm, `nx x ny x nz` C3D8, Yeoh C10 = 2.5e-3, C20 = 1.175e-3 MPa,
//! D1 = 8 /MPa, clamped at z = 0, 2 N total in -z on the central 20 x 20 mm patch of the top face
//! (a 5 kPa pressure, given as the consistent nodal forces of each mesh so that the load is the
//! same on every mesh and the reference converges), NLGEOM.

use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use clap::{Args, ValueEnum};
use serde::Serialize;

use crate::fem::inp::ccx::{find_ccx, run_ccx, run_measured, CcxRun};
use crate::fem::inp::{write_inp, WriteOptions};
use crate::fem::material::MaterialModel;
use crate::fem::problem::{Boundary, NamedMaterial, NodalForce, Problem, Section, Step};
use crate::mesh::VolumeMesh;
use crate::{Error, Result};

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Reference {
    /// CalculiX C3D20R (quadratic) on the meshes of `--reference-cells`.
    C3d20r,
    /// No reference (times and memory only).
    None,
}

#[derive(Args, Debug)]
pub struct BenchSolverArgs {
    /// Cells along x, y, z of the 100 x 100 x 20 mm slab.
    #[arg(long, default_value = "46,46,8", value_parser = parse_cells)]
    pub cells: [usize; 3],
    /// Working directory for the decks and results.
    #[arg(long, default_value = "bench-solver")]
    pub out: PathBuf,
    /// Threads for ccx (OMP_NUM_THREADS) and for facetwin (RAYON_NUM_THREADS); default: all.
    #[arg(long)]
    pub threads: Option<usize>,
    /// The converged reference.
    #[arg(long, value_enum, default_value = "c3d20r")]
    pub reference: Reference,
    /// Meshes of the C3D20R reference series, coarse to fine (repeat the flag; even cell counts
    /// so that the top centre is a node). The finest is the reference; the change from the one
    /// before it estimates the reference's own discretisation error.
    #[arg(long = "reference-cells", value_parser = parse_cells,
          default_values = ["12,12,2", "24,24,4", "36,36,6"])]
    pub reference_cells: Vec<[usize; 3]>,
}

fn parse_cells(text: &str) -> std::result::Result<[usize; 3], String> {
    let parts: Vec<usize> = text
        .split(',')
        .map(|p| p.trim().parse::<usize>())
        .collect::<std::result::Result<_, _>>()
        .map_err(|_| format!("expected three cell counts like 46,46,8, found '{text}'"))?;
    match parts.as_slice() {
        &[x, y, z] if x >= 2 && y >= 2 && z >= 1 && x % 2 == 0 && y % 2 == 0 => Ok([x, y, z]),
        _ => Err(format!(
            "expected three cell counts nx,ny,nz (nx and ny even, so that a node sits at the \
             patch centre), found '{text}'"
        )),
    }
}

const SIZE: [f64; 3] = [100.0, 100.0, 20.0];
const PATCH: [f64; 2] = [40.0, 60.0];
const TOTAL_FORCE: f64 = 2.0;

fn slab_material() -> MaterialModel {
    MaterialModel::Yeoh {
        c10: 2.5e-3,
        c20: 1.175e-3,
        c30: 0.0,
        d1: 8.0,
        d2: 0.0,
        d3: 0.0,
    }
}

fn slab_step() -> Step {
    Step {
        nlgeom: true,
        initial_increment: 0.25,
        min_increment: 1e-4,
        max_increment: 0.5,
    }
}

/// The doubled-grid position of grid point (I, J, K): coordinates in units of half a cell.
fn position(cells: [usize; 3], point: [usize; 3]) -> [f64; 3] {
    [0, 1, 2].map(|a| SIZE[a] * point[a] as f64 / (2 * cells[a]) as f64)
}

/// Consistent nodal forces of the patch pressure on the top face: for each top face (cell
/// (i, j)), integrates the face's shape functions over its overlap with the patch (3 x 3 Gauss,
/// exact for the bilinear and the serendipity quadratic face). Keys are doubled-grid (I, J).
fn patch_loads(cells: [usize; 3], quadratic: bool) -> HashMap<(usize, usize), f64> {
    let pressure = TOTAL_FORCE / ((PATCH[1] - PATCH[0]) * (PATCH[1] - PATCH[0]));
    let h = [SIZE[0] / cells[0] as f64, SIZE[1] / cells[1] as f64];
    let gauss = [
        (-(0.6f64).sqrt(), 5.0 / 9.0),
        (0.0, 8.0 / 9.0),
        ((0.6f64).sqrt(), 5.0 / 9.0),
    ];
    // (xi, eta) of the face's nodes and their doubled-grid offsets.
    let mut face_nodes: Vec<([f64; 2], [usize; 2])> = vec![
        ([-1.0, -1.0], [0, 0]),
        ([1.0, -1.0], [2, 0]),
        ([1.0, 1.0], [2, 2]),
        ([-1.0, 1.0], [0, 2]),
    ];
    if quadratic {
        face_nodes.extend([
            ([0.0, -1.0], [1, 0]),
            ([1.0, 0.0], [2, 1]),
            ([0.0, 1.0], [1, 2]),
            ([-1.0, 0.0], [0, 1]),
        ]);
    }
    let shape = |node: [f64; 2], xi: f64, eta: f64| -> f64 {
        let [a, b] = node;
        if !quadratic {
            0.25 * (1.0 + a * xi) * (1.0 + b * eta)
        } else if a == 0.0 {
            0.5 * (1.0 - xi * xi) * (1.0 + b * eta)
        } else if b == 0.0 {
            0.5 * (1.0 + a * xi) * (1.0 - eta * eta)
        } else {
            0.25 * (1.0 + a * xi) * (1.0 + b * eta) * (a * xi + b * eta - 1.0)
        }
    };
    let mut loads = HashMap::new();
    for j in 0..cells[1] {
        for i in 0..cells[0] {
            let x = [i as f64 * h[0], (i + 1) as f64 * h[0]];
            let y = [j as f64 * h[1], (j + 1) as f64 * h[1]];
            let (x0, x1) = (x[0].max(PATCH[0]), x[1].min(PATCH[1]));
            let (y0, y1) = (y[0].max(PATCH[0]), y[1].min(PATCH[1]));
            if x1 <= x0 || y1 <= y0 {
                continue;
            }
            let weight_scale = pressure * (x1 - x0) * (y1 - y0) / 4.0;
            for &(gx, wx) in &gauss {
                for &(gy, wy) in &gauss {
                    let px = 0.5 * (x0 + x1) + 0.5 * (x1 - x0) * gx;
                    let py = 0.5 * (y0 + y1) + 0.5 * (y1 - y0) * gy;
                    let xi = 2.0 * (px - x[0]) / h[0] - 1.0;
                    let eta = 2.0 * (py - y[0]) / h[1] - 1.0;
                    for &(node, offset) in &face_nodes {
                        let value = shape(node, xi, eta) * wx * wy * weight_scale;
                        *loads
                            .entry((2 * i + offset[0], 2 * j + offset[1]))
                            .or_insert(0.0) += value;
                    }
                }
            }
        }
    }
    loads
}

/// The slab as a facetwin problem (C3D8 mesh).
pub fn slab_problem(cells: [usize; 3]) -> Problem {
    let mut mesh = VolumeMesh::block(SIZE, cells);
    let grid = |p: [f64; 3]| -> [usize; 3] {
        [0, 1, 2].map(|a| (p[a] / SIZE[a] * (2 * cells[a]) as f64).round() as usize)
    };
    let index: HashMap<[usize; 3], u32> = mesh
        .positions
        .iter()
        .enumerate()
        .map(|(i, &p)| (grid(p), i as u32))
        .collect();
    let bottom: Vec<u32> = (0..mesh.node_count() as u32)
        .filter(|&i| mesh.positions[i as usize][2] == 0.0)
        .collect();
    mesh.element_sets
        .insert("SLAB".into(), (0..mesh.element_count() as u32).collect());
    mesh.element_sets.remove("ALL");
    mesh.node_sets.insert("BOTTOM".into(), bottom.clone());
    let top = 2 * cells[2];
    let mut forces: Vec<NodalForce> = patch_loads(cells, false)
        .into_iter()
        .map(|((i, j), value)| NodalForce {
            node: index[&[i, j, top]],
            dof: 2,
            value: -value,
        })
        .collect();
    forces.sort_by_key(|f| f.node);
    let boundaries = bottom
        .iter()
        .flat_map(|&node| {
            (0..3).map(move |dof| Boundary {
                node,
                dof,
                value: 0.0,
            })
        })
        .collect();
    Problem {
        mesh,
        materials: vec![NamedMaterial {
            name: "YEOH_SLAB".into(),
            model: slab_material(),
            density: 0.0,
        }],
        sections: vec![Section {
            element_set: "SLAB".into(),
            material: "YEOH_SLAB".into(),
        }],
        boundaries,
        forces,
        step: slab_step(),
        ..Problem::default()
    }
}

/// The same slab with C3D20R elements (corner, edge-midpoint nodes of the doubled grid).
/// Returns the deck and each node's doubled-grid point by node id.
fn slab_c3d20r_deck(cells: [usize; 3]) -> (String, HashMap<u64, [usize; 3]>) {
    let [nx, ny, nz] = cells;
    let mut ids: HashMap<[usize; 3], u64> = HashMap::new();
    let mut points: HashMap<u64, [usize; 3]> = HashMap::new();
    let mut deck = String::from(
        "*HEADING\nfacetwin bench: the slab with C3D20R (reference; mm, N, MPa)\n*NODE\n",
    );
    for k in 0..=2 * nz {
        for j in 0..=2 * ny {
            for i in 0..=2 * nx {
                let odd = (i % 2) + (j % 2) + (k % 2);
                if odd > 1 {
                    continue;
                }
                let id = ids.len() as u64 + 1;
                ids.insert([i, j, k], id);
                points.insert(id, [i, j, k]);
                let p = position(cells, [i, j, k]);
                let _ = writeln!(deck, "{id}, {:?}, {:?}, {:?}", p[0], p[1], p[2]);
            }
        }
    }
    deck.push_str("*ELEMENT, TYPE=C3D20R, ELSET=SLAB\n");
    let mut element = 1;
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                let (i, j, k) = (2 * i, 2 * j, 2 * k);
                let corner = [
                    [i, j, k],
                    [i + 2, j, k],
                    [i + 2, j + 2, k],
                    [i, j + 2, k],
                    [i, j, k + 2],
                    [i + 2, j, k + 2],
                    [i + 2, j + 2, k + 2],
                    [i, j + 2, k + 2],
                ];
                let mid = [
                    [i + 1, j, k],
                    [i + 2, j + 1, k],
                    [i + 1, j + 2, k],
                    [i, j + 1, k],
                    [i + 1, j, k + 2],
                    [i + 2, j + 1, k + 2],
                    [i + 1, j + 2, k + 2],
                    [i, j + 1, k + 2],
                    [i, j, k + 1],
                    [i + 2, j, k + 1],
                    [i + 2, j + 2, k + 1],
                    [i, j + 2, k + 1],
                ];
                let nodes: Vec<String> = corner
                    .iter()
                    .chain(&mid)
                    .map(|p| ids[p].to_string())
                    .collect();
                let _ = writeln!(
                    deck,
                    "{element}, {},\n{}",
                    nodes[..15].join(", "),
                    nodes[15..].join(", ")
                );
                element += 1;
            }
        }
    }
    let (initial, min, max) = {
        let s = slab_step();
        (s.initial_increment, s.min_increment, s.max_increment)
    };
    let MaterialModel::Yeoh { c10, c20, d1, .. } = slab_material() else {
        unreachable!("the slab is Yeoh")
    };
    let _ = write!(
        deck,
        "*MATERIAL, NAME=YEOH_SLAB\n*HYPERELASTIC, YEOH\n{c10:?}, {c20:?}, 0.0, {d1:?}, 1e30, \
         1e30\n*SOLID SECTION, ELSET=SLAB, MATERIAL=YEOH_SLAB\n*STEP, NLGEOM, INC=10000\n\
         *STATIC\n{initial:?}, 1.0, {min:?}, {max:?}\n*BOUNDARY\n"
    );
    let mut bottom: Vec<u64> = ids
        .iter()
        .filter(|(p, _)| p[2] == 0)
        .map(|(_, &id)| id)
        .collect();
    bottom.sort_unstable();
    for id in bottom {
        let _ = writeln!(deck, "{id}, 1, 3, 0.0");
    }
    deck.push_str("*CLOAD\n");
    let mut loads: Vec<(u64, f64)> = patch_loads(cells, true)
        .into_iter()
        .map(|((i, j), v)| (ids[&[i, j, 2 * nz]], v))
        .collect();
    loads.sort_by_key(|l| l.0);
    for (id, value) in loads {
        let _ = writeln!(deck, "{id}, 3, {:?}", -value);
    }
    deck.push_str("*NODE FILE\nU\n*END STEP\n");
    (deck, points)
}

/// Displacements by doubled-grid point.
type Field = HashMap<[usize; 3], [f64; 3]>;

/// The figures compared across meshes (the reference is on other meshes, so nodes do not
/// coincide): the deflection of the top centre, the largest displacement and the work of the
/// load `sum F . u` (N mm), a global measure that converges like the energy.
#[derive(Clone, Copy, Debug, Serialize)]
struct Measures {
    centre_uz_mm: f64,
    max_displacement_mm: f64,
    load_work_nmm: f64,
}

fn measures(field: &Field, cells: [usize; 3], quadratic: bool) -> Measures {
    let norm = |u: &[f64; 3]| (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt();
    let top = 2 * cells[2];
    let load_work_nmm = patch_loads(cells, quadratic)
        .iter()
        .map(|(&(i, j), &f)| field.get(&[i, j, top]).map_or(f64::NAN, |u| -f * u[2]))
        .sum();
    Measures {
        centre_uz_mm: field
            .get(&[cells[0], cells[1], top])
            .map_or(f64::NAN, |u| u[2]),
        max_displacement_mm: field.values().map(norm).fold(0.0, f64::max),
        load_work_nmm,
    }
}

/// Relative errors of `m` against `reference`.
fn errors(m: &Measures, reference: &Measures) -> serde_json::Value {
    let rel = |a: f64, b: f64| (a - b) / b;
    serde_json::json!({
        "error_centre_uz": rel(m.centre_uz_mm, reference.centre_uz_mm),
        "error_max_displacement": rel(m.max_displacement_mm, reference.max_displacement_mm),
        "error_load_work": rel(m.load_work_nmm, reference.load_work_nmm),
    })
}

fn with_measures(
    mut json: serde_json::Value,
    m: &Measures,
    reference: Option<&Measures>,
) -> serde_json::Value {
    merge(&mut json, serde_json::to_value(m).unwrap_or_default());
    if let Some(r) = reference {
        merge(&mut json, errors(m, r));
    }
    json
}

/// One C3D20R run of the reference series.
struct ReferenceRun {
    cells: [usize; 3],
    run: CcxRun,
    measures: Measures,
}

fn run_reference_series(args: &BenchSolverArgs, threads: usize) -> Result<Vec<ReferenceRun>> {
    let mut series = Vec::new();
    for &cells in &args.reference_cells {
        if cells[0] % 2 == 1 || cells[1] % 2 == 1 {
            return Err(Error::Invalid(format!(
                "--reference-cells {cells:?}: use even cell counts along x and y so that the top centre is a node"
            )));
        }
        eprintln!("bench: reference ccx C3D20R on {cells:?} cells");
        let (deck20, points20) = slab_c3d20r_deck(cells);
        let dir = args
            .out
            .join(format!("reference-{}x{}x{}", cells[0], cells[1], cells[2]));
        let run = run_ccx(&deck20, &dir, "slab20", threads)?;
        let field: Field = run
            .displacements
            .iter()
            .filter_map(|(id, u)| points20.get(id).map(|p| (*p, *u)))
            .collect();
        let measures = measures(&field, cells, true);
        series.push(ReferenceRun {
            cells,
            run,
            measures,
        });
    }
    Ok(series)
}

fn reference_json(series: &[ReferenceRun]) -> serde_json::Value {
    let finest = series.last().map(|r| r.measures);
    let runs: Vec<serde_json::Value> = series
        .iter()
        .map(|r| {
            let mut v = with_measures(run_summary(&r.run), &r.measures, finest.as_ref());
            v["cells"] = serde_json::json!(r.cells);
            v
        })
        .collect();
    serde_json::json!({
        "kind": "ccx C3D20R (quadratic, reduced integration); the finest mesh is the reference",
        "series": runs,
    })
}

fn run_summary(run: &CcxRun) -> serde_json::Value {
    serde_json::json!({
        "wall_seconds": run.measured.wall_seconds,
        "peak_rss_mib": run.measured.peak_rss_kib as f64 / 1024.0,
    })
}

pub fn bench_solver(args: &BenchSolverArgs) -> Result<()> {
    if find_ccx().is_none() {
        return Err(Error::Invalid(
            "ccx (CalculiX) is not on the PATH; install calculix-ccx (./build.sh deps)".into(),
        ));
    }
    let threads = args
        .threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let cells = args.cells;
    std::fs::create_dir_all(&args.out).map_err(|e| Error::io(&args.out, e))?;
    let problem = slab_problem(cells);
    let (deck, _) = write_inp(
        &problem,
        &WriteOptions {
            heading: format!(
                "facetwin bench: Yeoh slab 100 x 100 x 20 mm, {} x {} x {} C3D8, 2 N on the \
                 central 20 x 20 mm patch (mm, N, MPa)",
                cells[0], cells[1], cells[2]
            ),
            ..WriteOptions::default()
        },
    )?;
    let deck_path = args.out.join("slab.inp");
    crate::fem::vtu::write_atomically(&deck_path, deck.as_bytes())?;
    let grid_of = |p: [f64; 3]| -> [usize; 3] {
        [0, 1, 2].map(|a| (p[a] / SIZE[a] * (2 * cells[a]) as f64).round() as usize)
    };
    let point_of_id: HashMap<u64, [usize; 3]> = problem
        .mesh
        .node_ids
        .iter()
        .zip(&problem.mesh.positions)
        .map(|(&id, &p)| (id, grid_of(p)))
        .collect();

    eprintln!(
        "bench: ccx on {} ({} threads)",
        deck_path.display(),
        threads
    );
    let ccx = run_ccx(&deck, &args.out.join("ccx"), "slab", threads)?;
    let ccx_field: Field = ccx
        .displacements
        .iter()
        .filter_map(|(id, u)| point_of_id.get(id).map(|p| (*p, *u)))
        .collect();

    eprintln!("bench: facetwin solve on {}", deck_path.display());
    // A failed facetwin run is reported in the JSON; the ccx figures are still worth having.
    let facetwin = run_facetwin(
        &deck_path,
        &args.out.join("facetwin"),
        threads,
        &point_of_id,
    );

    let series = match args.reference {
        Reference::None => Vec::new(),
        Reference::C3d20r => run_reference_series(args, threads)?,
    };
    let reference = series.last().map(|r| r.measures);
    let ccx_json = with_measures(
        run_summary(&ccx),
        &measures(&ccx_field, cells, false),
        reference.as_ref(),
    );
    let (facetwin_json, facetwin_seconds, facetwin_rss) = match &facetwin {
        Ok((measured, stats, field)) => {
            let json = serde_json::json!({
                "wall_seconds": measured.wall_seconds,
                "peak_rss_mib": measured.peak_rss_kib as f64 / 1024.0,
                "stats": stats,
            });
            let json = with_measures(json, &measures(field, cells, false), reference.as_ref());
            (json, measured.wall_seconds, measured.peak_rss_kib as f64)
        }
        Err(error) => (
            serde_json::json!({ "error": error.to_string() }),
            f64::NAN,
            f64::NAN,
        ),
    };
    let report = serde_json::json!({
        "benchmark": "solver",
        "command": std::env::args().collect::<Vec<_>>().join(" "),
        "machine": crate::app::bench::report::machine(),
        "threads": threads,
        "cells": cells,
        "nodes": problem.mesh.node_count(),
        "elements": problem.mesh.element_count(),
        "ccx": ccx_json,
        "facetwin": facetwin_json,
        "reference": (!series.is_empty()).then(|| reference_json(&series)),
        "time_ratio_ccx_over_facetwin": ccx.measured.wall_seconds / facetwin_seconds,
        "memory_ratio_ccx_over_facetwin": ccx.measured.peak_rss_kib as f64 / facetwin_rss,
    });
    let text = serde_json::to_string_pretty(&report).unwrap_or_default();
    crate::fem::vtu::write_atomically(&args.out.join("bench.json"), text.as_bytes())?;
    println!("{text}");
    facetwin.map(|_| ())
}

fn merge(into: &mut serde_json::Value, from: serde_json::Value) {
    if let (Some(a), serde_json::Value::Object(b)) = (into.as_object_mut(), from) {
        a.extend(b);
    }
}

/// Runs `facetwin solve` as a child (so that its peak memory is its own) and reads its results.
fn run_facetwin(
    deck: &Path,
    out: &Path,
    threads: usize,
    point_of_id: &HashMap<u64, [usize; 3]>,
) -> Result<(crate::fem::inp::ccx::Measured, serde_json::Value, Field)> {
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    let exe = std::env::current_exe().map_err(|e| Error::io("current executable", e))?;
    let stdout_path = out.join("solve.json");
    let stdout = std::fs::File::create(&stdout_path).map_err(|e| Error::io(&stdout_path, e))?;
    let measured = run_measured(
        Command::new(exe)
            .arg("solve")
            .arg(deck)
            .arg("--out")
            .arg(out)
            .arg("--json")
            .env("RAYON_NUM_THREADS", threads.to_string())
            .stdin(Stdio::null())
            .stdout(stdout)
            .stderr(Stdio::inherit()),
    )?;
    let text = std::fs::read_to_string(&stdout_path).map_err(|e| Error::io(&stdout_path, e))?;
    let stats: serde_json::Value = serde_json::from_str(text.trim()).unwrap_or_default();
    if !measured.success {
        return Err(Error::Invalid(format!(
            "facetwin solve failed (exit {:?}): {}",
            measured.exit_code,
            stats["error"]
                .as_str()
                .unwrap_or("no JSON on stdout; see the messages above")
        )));
    }
    let csv_path = out.join("displacements.csv");
    let csv = std::fs::read_to_string(&csv_path).map_err(|e| Error::io(&csv_path, e))?;
    let mut field = Field::new();
    for line in csv.lines().skip(1) {
        let values: Vec<f64> = line.split(',').filter_map(|v| v.parse().ok()).collect();
        if let [id, x, y, z] = values[..] {
            if let Some(p) = point_of_id.get(&(id as u64)) {
                field.insert(*p, [x, y, z]);
            }
        }
    }
    Ok((measured, stats, field))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn patch_loads_sum_to_the_total_force_on_both_meshes() {
        for quadratic in [false, true] {
            for cells in [[46, 46, 8], [10, 10, 2], [4, 4, 1]] {
                let total: f64 = patch_loads(cells, quadratic).values().sum();
                assert!((total - TOTAL_FORCE).abs() < 1e-12, "{cells:?}: {total}");
            }
        }
        // Aligned patch on a mesh of 5 mm cells: the bilinear loads are p A / 4 per corner.
        let loads = patch_loads([20, 20, 1], false);
        let corner = loads[&(16, 16)];
        assert!((corner - 0.005 * 25.0 / 4.0).abs() < 1e-15);
    }

    #[test]
    fn load_work_of_a_uniform_sink_is_force_times_depth() {
        for (cells, quadratic) in [([4, 4, 2], false), ([6, 6, 2], true)] {
            let field: Field = (0..=2 * cells[0])
                .flat_map(|i| {
                    (0..=2 * cells[1]).map(move |j| ([i, j, 2 * cells[2]], [0.0, 0.0, -0.5]))
                })
                .collect();
            let m = measures(&field, cells, quadratic);
            assert!((m.load_work_nmm - 0.5 * TOTAL_FORCE).abs() < 1e-12, "{m:?}");
            assert_eq!(m.centre_uz_mm, -0.5);
            let worse = Measures {
                load_work_nmm: 1.1 * m.load_work_nmm,
                ..m
            };
            let e = errors(&worse, &m);
            assert!((e["error_load_work"].as_f64().unwrap() - 0.1).abs() < 1e-12);
        }
    }

    #[test]
    fn the_slab_problem_is_the_benchmark() {
        let p = slab_problem([4, 4, 2]);
        assert_eq!(p.mesh.node_count(), 75);
        assert_eq!(p.boundaries.len(), 25 * 3);
        let total: f64 = p.forces.iter().map(|f| f.value).sum();
        assert!((total + TOTAL_FORCE).abs() < 1e-12);
        let (deck, points) = slab_c3d20r_deck([4, 4, 2]);
        // 9 x 9 x 5 doubled grid minus face and body centres.
        // Corners, then the midpoints of the x, y and z edges.
        assert_eq!(points.len(), 5 * 5 * 3 + 4 * 5 * 3 + 5 * 4 * 3 + 5 * 5 * 2);
        assert!(deck.contains("TYPE=C3D20R"));
    }
}
