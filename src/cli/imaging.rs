//! `facetwin surface`: surfaces from volumes and checks of surface files.

use std::path::PathBuf;

use clap::{Args, Subcommand};

use crate::imaging::{self, components, decimate, smooth, surface_io, Units};

#[derive(Args, Debug)]
pub struct SurfaceArgs {
    #[command(subcommand)]
    pub command: SurfaceCommand,
}

#[derive(Subcommand, Debug)]
pub enum SurfaceCommand {
    /// Extract an iso-surface (skin or bone) from a CT/MR volume (NIfTI file or DICOM folder)
    /// in RAS mm, keep the largest connected piece (drops the head-rest), optionally smooth and
    /// decimate, and write it (.stl, .obj or .ply by the extension).
    Extract {
        /// A CT: a .nii / .nii.gz file, or a DICOM folder (read recursively), DICOMDIR or .zip.
        #[arg(long)]
        input: PathBuf,
        /// Iso value in the image's units (CT in HU: skin about -300, bone about +300).
        #[arg(long, allow_hyphen_values = true, default_value_t = -300.0)]
        iso: f64,
        /// The output surface (.stl, .obj, .ply).
        #[arg(long)]
        output: PathBuf,
        /// Keep every connected piece, not only the largest.
        #[arg(long)]
        keep_all: bool,
        /// Taubin smoothing passes (0 = none; 10-20 removes the voxel staircase).
        #[arg(long, default_value_t = 0)]
        smooth: usize,
        /// Decimate (quadric edge collapse, keeps the surface manifold) to this many vertices.
        #[arg(long)]
        target_vertices: Option<usize>,
        #[arg(long)]
        json: bool,
    },
    /// Read a surface (.obj, .stl, .ply) and report its size, extent and defects (degenerate
    /// triangles, non-manifold and boundary edges, unit sanity).
    Check {
        #[arg(long)]
        input: PathBuf,
        /// The file's length unit: mm (default), cm (the MediaPipe canonical face), m or um.
        #[arg(long)]
        units: Option<Units>,
        #[arg(long)]
        json: bool,
    },
}

pub fn run(args: SurfaceArgs) -> crate::Result<()> {
    match args.command {
        SurfaceCommand::Extract {
            input,
            iso,
            output,
            keep_all,
            smooth,
            target_vertices,
            json,
        } => extract(input, iso, output, keep_all, smooth, target_vertices, json),
        SurfaceCommand::Check { input, units, json } => check(input, units, json),
    }
}

fn extract(
    input: PathBuf,
    iso: f64,
    output: PathBuf,
    keep_all: bool,
    smooth_passes: usize,
    target: Option<usize>,
    json: bool,
) -> crate::Result<()> {
    let t0 = std::time::Instant::now();
    let volume = imaging::read_volume(&input)?;
    let t_read = t0.elapsed().as_secs_f64();
    let mut surface = imaging::extract_isosurface(&volume, iso)?;
    let raw = (surface.positions.len(), surface.triangles.len());
    let t_extract = t0.elapsed().as_secs_f64() - t_read;
    let (_, sizes) = components::triangle_components(&surface);
    if !keep_all {
        surface = components::largest_component(&surface).0;
    }
    if smooth_passes > 0 {
        smooth::taubin_smooth(&mut surface, smooth_passes);
    }
    if let Some(n) = target {
        surface = decimate::quadric_decimate(&surface, n);
    }
    let report = surface_io::check_surface(&surface);
    imaging::write_surface(&output, &surface)?;
    let seconds = t0.elapsed().as_secs_f64();
    if json {
        println!(
            "{}",
            serde_json::json!({
                "input": input, "output": output, "iso": iso,
                "raw_vertices": raw.0, "raw_triangles": raw.1,
                "components": sizes.len(), "largest_component_triangles": sizes.first(),
                "vertices": report.vertices, "triangles": report.triangles,
                "extent_mm": report.extent, "warnings": report.warnings,
                "seconds": {"read": t_read, "extract": t_extract, "total": seconds},
            })
        );
    } else {
        println!(
            "iso {iso}: {} vertices, {} triangles in {} piece(s) (largest {} triangles), extracted in {t_extract:.2} s",
            raw.0, raw.1, sizes.len(), sizes.first().copied().unwrap_or(0)
        );
        println!(
            "wrote {}: {} vertices, {} triangles, extent {:.1} x {:.1} x {:.1} mm ({seconds:.2} s in all)",
            output.display(), report.vertices, report.triangles, report.extent[0], report.extent[1], report.extent[2]
        );
        for w in &report.warnings {
            println!("warning: {w}");
        }
    }
    Ok(())
}

fn check(input: PathBuf, units: Option<Units>, json: bool) -> crate::Result<()> {
    let (_, report) = imaging::read_scan(&input, units)?;
    if json {
        println!("{}", serde_json::to_string(&report).unwrap_or_default());
    } else {
        let [x, y, z] = report.extent;
        println!(
            "{}: {} vertices, {} triangles, extent {x:.1} x {y:.1} x {z:.1} mm; {} boundary edge(s), {} non-manifold edge(s), {} degenerate triangle(s)",
            input.display(), report.vertices, report.triangles, report.boundary_edges, report.non_manifold_edges, report.degenerate_triangles
        );
        for w in &report.warnings {
            println!("warning: {w}");
        }
    }
    Ok(())
}
