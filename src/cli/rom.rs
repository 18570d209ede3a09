//! `facetwin rom`: train a reduced order model (`.ftr`) from full solves of a scenario, merge
//! shards, validate it against fresh solves, look into it, evaluate it, export it as glTF.

use std::path::{Path, PathBuf};

use clap::{Args, Subcommand};

mod gltf;
mod texture;
mod train;
mod validate;

use crate::rom::{decode, encode, fixture, Evaluator, RomFile};
use crate::{Error, Result};
use gltf::run_gltf;
pub use gltf::GltfArgs;
use texture::run_texture;
pub use texture::TextureArgs;
use train::{run_merge, run_train};
pub use train::{MergeArgs, TrainArgs, TrainSetupArgs};
use validate::run_validate;
pub use validate::ValidateArgs;

/// Reduced order model files (.ftr): train from full solves, merge shards, validate, describe,
/// evaluate, export as glTF, write a synthetic test file.
#[derive(Args, Debug)]
pub struct RomArgs {
    #[command(subcommand)]
    pub command: RomCommand,
}

#[derive(Subcommand, Debug)]
pub enum RomCommand {
    Train(TrainArgs),
    Merge(MergeArgs),
    Validate(ValidateArgs),
    Gltf(GltfArgs),
    Texture(TextureArgs),
    /// Describe a ROM: inputs (name, unit, range), modes, training solves, validation errors
    /// (mm) and file size.
    Info {
        /// The .ftr file.
        file: PathBuf,
        /// Print one JSON object instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Evaluate a ROM: the displacement (mm) of every skin node for given inputs. Inputs not set
    /// take their defaults; values outside the trained range are clamped and reported.
    Eval {
        /// The .ftr file.
        file: PathBuf,
        /// An input value in the input's unit (see `rom info`), e.g. --set thread_tension=4.5.
        /// Repeat for several inputs.
        #[arg(long = "set", value_name = "NAME=VALUE")]
        set: Vec<String>,
        /// Write the displacements as CSV (`node,ux,uy,uz`, mm, the model's node numbers).
        #[arg(long, value_name = "FILE.csv")]
        out: Option<PathBuf>,
        /// Print one JSON object: inputs used, clamping, landmark displacements (mm).
        #[arg(long)]
        json: bool,
    },
    /// Write the synthetic fixture ROM (a made-up half-ellipsoid face, not mechanics) for tests.
    Fixture {
        /// Where to write the .ftr file.
        #[arg(long, value_name = "FILE.ftr")]
        out: PathBuf,
        /// About how many skin vertices.
        #[arg(long, default_value_t = 400)]
        vertices: usize,
        /// Number of inputs, 1 to 3 (1: cubic spline, more: radial basis functions).
        #[arg(long, default_value_t = 1)]
        inputs: usize,
    },
}

/// Runs a `rom` subcommand.
pub fn run(args: RomArgs) -> Result<()> {
    match args.command {
        RomCommand::Train(a) => run_train(&a),
        RomCommand::Merge(a) => run_merge(&a),
        RomCommand::Validate(a) => run_validate(&a),
        RomCommand::Gltf(a) => run_gltf(&a),
        RomCommand::Texture(a) => run_texture(&a),
        RomCommand::Info { file, json } => info(&file, json),
        RomCommand::Eval {
            file,
            set,
            out,
            json,
        } => eval(&file, &set, out.as_deref(), json),
        RomCommand::Fixture {
            out,
            vertices,
            inputs,
        } => write_fixture(&out, vertices, inputs),
    }
}

/// Reads and decodes a ROM file, naming the file in any error.
pub fn read_rom(path: &Path) -> Result<(RomFile, u64)> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let rom = decode(&bytes).map_err(|e| Error::Invalid(format!("{}: {e}", path.display())))?;
    Ok((rom, bytes.len() as u64))
}

use crate::files::write_atomically as write_atomic;

fn info(path: &Path, json: bool) -> Result<()> {
    let (rom, size) = read_rom(path)?;
    let h = &rom.header;
    let summary = serde_json::json!({
        "file": path.display().to_string(),
        "file_size_bytes": size,
        "format_version": crate::rom::FORMAT_VERSION,
        "inputs": h.inputs,
        "tolerance_mm": h.tolerance_mm,
        "modes": h.modes,
        "interpolation": h.interpolation,
        "interpolation_samples": rom.interpolation.sample_count(rom.input_count()),
        "interpolation_slopes": !rom.interpolation.slopes.is_empty(),
        "training_solves": h.validation.training_solves,
        "validation": h.validation,
        "skin": {
            "vertices": rom.vertex_count(),
            "triangles": rom.skin.triangles.len(),
            "regions": h.regions,
            "landmarks": h.landmarks,
            "threads": h.threads,
            "texture": rom.skin.texture_jpeg.is_some(),
            // Render vertices the texture seams add (0 without corner UVs).
            "seam_split_vertices": rom.skin.render_mesh().split_count(rom.vertex_count()),
        },
        "provenance": h.provenance,
    });
    if json {
        println!("{summary}");
        return Ok(());
    }
    println!(
        "{}: {size} bytes, format version {}",
        path.display(),
        crate::rom::FORMAT_VERSION
    );
    println!("inputs:");
    for i in &h.inputs {
        println!(
            "  {} [{}]: {} .. {} (default {})",
            i.name, i.unit, i.min, i.max, i.default
        );
    }
    println!(
        "skin: {} vertices, {} triangles; {} modes ({:?}, quantization adds <= {:.2e} mm)",
        rom.vertex_count(),
        rom.skin.triangles.len(),
        h.modes.count,
        h.modes.encoding,
        h.modes.quantization_bound_mm
    );
    println!(
        "interpolation: {:?} over {} samples{}",
        h.interpolation,
        rom.interpolation.sample_count(rom.input_count()),
        if rom.interpolation.slopes.is_empty() {
            ""
        } else {
            ", with the slopes (derivative snapshots) at each"
        }
    );
    let v = &h.validation;
    println!(
        "training: {} solves, stop: {:?}; {}",
        v.training_solves,
        v.stop_reason,
        validation_summary(v, h.tolerance_mm)
    );
    println!(
        "provenance: model {}, scenario {}, facetwin {}, created {}",
        h.provenance.model,
        h.provenance.scenario,
        h.provenance.tool_version,
        h.provenance.created_utc
    );
    Ok(())
}

/// What a ROM's stated errors are and what they rest on, as one line of text.
fn validation_summary(v: &crate::rom::ValidationReport, tolerance_mm: f64) -> String {
    use crate::rom::format::ValidationKind;
    match v.kind {
        ValidationKind::LatinHypercube => format!(
            "max error {:.5} mm, p95 {:.5} mm over every skin node on {} random inputs (Latin hypercube, seed {}; tolerance {tolerance_mm} mm); {:.5} mm on the {} held-out points training chose from",
            v.max_error_mm,
            v.p95_error_mm,
            v.samples,
            v.seed.map_or_else(|| "?".into(), |s| s.to_string()),
            v.held_out_max_error_mm.unwrap_or(f64::NAN),
            v.held_out_samples
        ),
        ValidationKind::PlanHeldOut => format!(
            "max error {:.5} mm, p95 {:.5} mm over every skin node on {} held-out points of the training plan (chosen among by the training, not random inputs; tolerance {tolerance_mm} mm)",
            v.max_error_mm, v.p95_error_mm, v.held_out_samples
        ),
    }
}

/// Input values from `--set NAME=VALUE` (the defaults for the rest).
fn parse_settings(evaluator: &Evaluator, settings: &[String]) -> Result<Vec<f64>> {
    let mut values = evaluator.defaults();
    let names = || {
        let n: Vec<&str> = evaluator.inputs().iter().map(|i| i.name.as_str()).collect();
        n.join(", ")
    };
    for setting in settings {
        let (name, value) = setting.split_once('=').ok_or_else(|| {
            Error::Invalid(format!(
                "--set {setting}: expected NAME=VALUE, e.g. --set thread_tension=4.5"
            ))
        })?;
        let index = evaluator.input_index(name.trim()).ok_or_else(|| {
            Error::Invalid(format!(
                "--set {setting}: no input named {name}; the ROM has: {}",
                names()
            ))
        })?;
        values[index] = value
            .trim()
            .parse()
            .map_err(|_| Error::Invalid(format!("--set {setting}: {value} is not a number")))?;
    }
    Ok(values)
}

fn eval(path: &Path, settings: &[String], out: Option<&Path>, json: bool) -> Result<()> {
    let (rom, _) = read_rom(path)?;
    let mut evaluator =
        Evaluator::new(&rom).map_err(|e| Error::Invalid(format!("{}: {e}", path.display())))?;
    let inputs = parse_settings(&evaluator, settings)?;
    let mut displacement = vec![0.0f32; 3 * rom.vertex_count()];
    let report = evaluator.evaluate(&inputs, &mut displacement)?;
    if let Some(out) = out {
        let mut csv = String::with_capacity(40 * rom.vertex_count());
        csv.push_str("node,ux,uy,uz\n");
        for (node, u) in rom.skin.node_ids.iter().zip(displacement.chunks_exact(3)) {
            csv.push_str(&format!("{node},{},{},{}\n", u[0], u[1], u[2]));
        }
        write_atomic(out, csv.as_bytes())?;
    }
    let landmarks = evaluator.landmark_displacements(&displacement);
    if json {
        let used: serde_json::Map<String, serde_json::Value> = rom
            .header
            .inputs
            .iter()
            .zip(evaluator.used_inputs())
            .map(|(spec, &v)| (spec.name.clone(), serde_json::json!(v)))
            .collect();
        let clamped: Vec<_> = report
            .clamped
            .iter()
            .map(|c| serde_json::json!({"input": c.name, "requested": c.requested, "used": c.used}))
            .collect();
        let marks: Vec<_> = rom
            .header
            .landmarks
            .iter()
            .zip(&rom.skin.landmark_vertices)
            .zip(&landmarks)
            .map(|((name, &v), u)| {
                serde_json::json!({
                    "name": name, "vertex": v, "node": rom.skin.node_ids[v as usize],
                    "ux": u[0], "uy": u[1], "uz": u[2],
                })
            })
            .collect();
        let max = displacement
            .chunks_exact(3)
            .map(|u| (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt())
            .fold(0.0f32, f32::max);
        println!(
            "{}",
            serde_json::json!({
                "file": path.display().to_string(),
                "inputs_used": used,
                "clamped": clamped,
                "units": "mm",
                "max_displacement_mm": max,
                "landmarks": marks,
                "out": out.map(|p| p.display().to_string()),
            })
        );
        return Ok(());
    }
    for c in &report.clamped {
        eprintln!(
            "warning: {} = {} is outside the trained range, {} used",
            c.name, c.requested, c.used
        );
    }
    for ((name, _), u) in rom
        .header
        .landmarks
        .iter()
        .zip(&rom.skin.landmark_vertices)
        .zip(&landmarks)
    {
        println!("{name}: ux {:.4} uy {:.4} uz {:.4} mm", u[0], u[1], u[2]);
    }
    if let Some(out) = out {
        println!("wrote {} ({} nodes, mm)", out.display(), rom.vertex_count());
    }
    Ok(())
}

fn write_fixture(out: &Path, vertices: usize, inputs: usize) -> Result<()> {
    if !(1..=3).contains(&inputs) {
        return Err(Error::Invalid(format!(
            "--inputs {inputs}: the fixture has 1 to 3 inputs"
        )));
    }
    let rom = fixture::synthetic(vertices, inputs);
    let bytes = encode(&rom)?;
    write_atomic(out, &bytes)?;
    println!(
        "wrote {} ({} bytes, {} vertices, {inputs} input(s))",
        out.display(),
        bytes.len(),
        rom.vertex_count()
    );
    Ok(())
}
