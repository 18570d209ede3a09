//! `facetwin model generic`: build the generic layered face model.

use std::path::PathBuf;
use std::time::Instant;

use clap::{Args, Subcommand};

use crate::imaging::samples;
use crate::model::export::write_vtu;
use crate::model::generic::{build, GenericOptions, BASE_SPACING, QUALITY_THRESHOLD};
use crate::{Error, Result};

/// Face models.
#[derive(Args, Debug)]
pub struct ModelArgs {
    #[command(subcommand)]
    pub command: ModelCommand,
}

#[derive(Subcommand, Debug)]
pub enum ModelCommand {
    /// Build the generic layered hexahedral face model from the MediaPipe canonical face.
    ///
    /// Four layers of hexahedra (skin, dermis, hypodermis, muscle) extruded inwards from the
    /// canonical face to the bone at published facial soft-tissue depths (De Greef et al. 2006),
    /// muscles with fibre directions, bone attachments (node sets) and named landmarks (incl.
    /// iBUG-68). Units: mm; x toward the subject's left, y up, z out of the face. Default
    /// materials in MPa.
    Generic(GenericArgs),
    /// Fit a face model to a patient's 3D scan or CT: landmark thin-plate spline (or principal
    /// axes and ICP), elastic skin registration, mesh repair and a quality report.
    Fit(super::fit::FitArgs),
}

#[derive(Args, Debug)]
pub struct GenericArgs {
    /// Where to write the model (JSON, the facetwin face model format).
    #[arg(long)]
    pub out: PathBuf,
    /// Grid refinement: 1 is a 3 mm skin grid (23,580 nodes, 18,650 hexahedra with two
    /// through the fat); 2 halves the spacing (4x the elements). From 0.2 to 4.
    #[arg(long, default_value_t = 1.0)]
    pub resolution: f64,
    /// Hexahedra through the hypodermis (fat, up to 16 mm thick in the cheek); skin, dermis and
    /// muscle have one each. From 1 to 8; each adds 3,930 nodes and 3,730 hexahedra at
    /// resolution 1. Default 2: see `model::layers::DEFAULT_HYPODERMIS_LAYERS` for why.
    #[arg(long, default_value_t = crate::model::layers::DEFAULT_HYPODERMIS_LAYERS)]
    pub hypodermis_layers: usize,
    /// The MediaPipe canonical face OBJ (cm). Default: mediapipe_canonical_face_468.obj in
    /// $FACETWIN_DATA, else ../shared/data, else data/ beside the project (`facetwin data where`
    /// shows which; `facetwin data fetch` fills data/).
    #[arg(long)]
    pub canonical_face: Option<PathBuf>,
    /// Also write the model for ParaView (.vtu: layer, muscle, fibre, scaled Jacobian per cell).
    #[arg(long)]
    pub vtu: Option<PathBuf>,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

/// Runs `facetwin model ...`.
pub fn run(args: ModelArgs) -> Result<()> {
    match args.command {
        ModelCommand::Generic(g) => generic(g),
        ModelCommand::Fit(f) => super::fit::run(&f),
    }
}

fn generic(args: GenericArgs) -> Result<()> {
    let canonical_face = match &args.canonical_face {
        Some(path) if !path.exists() => {
            return Err(Error::Invalid(format!(
                "{}: no such file; pass the MediaPipe canonical face OBJ, or leave --canonical-face out to use the sample data (`facetwin data fetch`)",
                path.display()
            )))
        }
        Some(path) => path.clone(),
        None => samples::require(samples::MEDIAPIPE_OBJ)?,
    };
    let start = Instant::now();
    let options = GenericOptions {
        resolution: args.resolution,
        hypodermis_layers: args.hypodermis_layers,
    };
    let (model, report) = build(&canonical_face, &options)?;
    let build_seconds = start.elapsed().as_secs_f64();
    model.save(&args.out)?;
    if let Some(vtu) = &args.vtu {
        write_vtu(&model, vtu)?;
    }
    let q = &report.quality;
    if args.json {
        let out = serde_json::json!({
            "out": args.out.display().to_string(),
            "vtu": args.vtu.as_ref().map(|p| p.display().to_string()),
            "units": "mm",
            "resolution": args.resolution,
            "grid_spacing_mm": report.spacing,
            "hypodermis_layers": args.hypodermis_layers,
            "nodes": model.mesh.node_count(),
            "elements": model.mesh.element_count(),
            "element_sets": model.mesh.element_sets.keys().collect::<Vec<_>>(),
            "node_sets": model.mesh.node_sets.keys().collect::<Vec<_>>(),
            "landmarks": model.landmarks.keys().collect::<Vec<_>>(),
            "min_scaled_jacobian": q.min_scaled_jacobian,
            "mean_scaled_jacobian": q.mean_scaled_jacobian,
            "min_corner_jacobian_mm3": q.min_corner_jacobian,
            "min_gauss_jacobian_mm3": q.min_gauss_jacobian,
            "inverted_elements": q.inverted,
            "scaled_jacobian_threshold": q.threshold,
            "elements_below_threshold": q.below_threshold,
            "depth_limited_columns": report.depth_limited_columns,
            "build_seconds": build_seconds,
        });
        println!("{out}");
    } else {
        println!(
            "generic face model -> {} ({:.2} s)",
            args.out.display(),
            build_seconds
        );
        println!(
            "  grid {:.2} mm (resolution {}; {BASE_SPACING} mm at 1): {} nodes, {} hexahedra in 4 tissue layers ({} through the fat)",
            report.spacing,
            args.resolution,
            model.mesh.node_count(),
            model.mesh.element_count(),
            args.hypodermis_layers
        );
        println!(
            "  Jacobian > 0 at all corners and Gauss points: {} (min corner {:.3e} mm^3, min Gauss {:.3e} mm^3)",
            if q.inverted == 0 { "yes" } else { "NO" },
            q.min_corner_jacobian,
            q.min_gauss_jacobian
        );
        println!(
            "  scaled Jacobian: min {:.3}, mean {:.3}, {} elements below {QUALITY_THRESHOLD}",
            q.min_scaled_jacobian, q.mean_scaled_jacobian, q.below_threshold
        );
        println!(
            "  depth limited in {} columns (near creases and openings)",
            report.depth_limited_columns
        );
        println!(
            "  element sets: {}",
            model
                .mesh
                .element_sets
                .keys()
                .cloned()
                .collect::<Vec<_>>()
                .join(", ")
        );
        println!(
            "  node sets: {}",
            model
                .mesh
                .node_sets
                .keys()
                .cloned()
                .collect::<Vec<_>>()
                .join(", ")
        );
        println!(
            "  landmarks: {} (incl. ibug_01..ibug_68)",
            model.landmarks.len()
        );
        if let Some(vtu) = &args.vtu {
            println!("  ParaView file: {}", vtu.display());
        }
    }
    Ok(())
}
