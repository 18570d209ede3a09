//! `facetwin register image`: deformable B-spline registration of two volumes, and
//! `facetwin bench register`: its verification against a known warp of the real CT, side by side
//! with elastix (the command line over `app::bench::register`).

use std::path::PathBuf;
use std::time::Instant;

use clap::{Args, Subcommand, ValueEnum};

use crate::app::bench::register::{
    bench_elastix, bench_facetwin, bench_pair, field_volume, from_image, to_image,
};
use crate::imaging::{read_volume, write_nifti};
use crate::register::bspline::{self, field_error, Image, Metric, Params};

#[derive(Subcommand, Debug)]
pub enum RegisterCommand {
    /// Deformable registration of two volumes (cubic B-spline free-form deformation).
    ///
    /// Writes OUT/displacement.nii.gz: a 3-component float32 vector field on the fixed image's
    /// grid, in mm in the RAS frame, u(x) such that the fixed image's point x corresponds to
    /// x + u(x) in the moving image (elastix's convention); and OUT/warped.nii.gz, the moving
    /// image resampled on the fixed grid.
    Image(ImageArgs),
}

#[derive(Args, Debug)]
pub struct ImageArgs {
    /// The fixed (reference) image: NIfTI (.nii or .nii.gz), or a DICOM folder, DICOMDIR or .zip.
    #[arg(long)]
    pub fixed: PathBuf,
    /// The moving image: NIfTI, or a DICOM folder, DICOMDIR or .zip.
    #[arg(long)]
    pub moving: PathBuf,
    /// Final control point spacing of the B-spline grid (mm).
    #[arg(long, default_value_t = 16.0)]
    pub grid_spacing: f64,
    /// Similarity metric: auto picks mean squares when both images are CT-calibrated (HU), else
    /// Mattes mutual information.
    #[arg(long, value_enum, default_value_t = MetricChoice::Auto)]
    pub metric: MetricChoice,
    /// Resolution levels (image pyramid and grid refinement by factors of 2).
    #[arg(long, default_value_t = 3)]
    pub levels: usize,
    /// L-BFGS iterations per level.
    #[arg(long, default_value_t = 120)]
    pub iterations: usize,
    /// Largest number of fixed-image samples per level.
    #[arg(long, default_value_t = Params::default().max_samples)]
    pub samples: usize,
    /// Weight of the bending energy penalty (dimensionless; see `register::bspline::Params`).
    #[arg(long, default_value_t = Params::default().bending_weight)]
    pub bending_weight: f64,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum MetricChoice {
    Auto,
    /// Mean of squared differences (same modality, same calibration).
    MeanSquares,
    /// Mattes mutual information (different intensities, e.g. model reference volume vs CT).
    Mi,
}

/// `facetwin bench register`.
#[derive(Args, Debug)]
pub struct BenchRegisterArgs {
    /// The CT to warp (int16 HU NIfTI). Default: the sample head CT,
    /// invesalius_cranium_ct_0051.nii.gz, found as `facetwin data where` shows.
    #[arg(long)]
    pub ct: Option<PathBuf>,
    /// Downsampling of the CT by 2^N before the test (time).
    #[arg(long, default_value_t = 1)]
    pub halvings: usize,
    /// Peak of the synthetic displacement (mm).
    #[arg(long, default_value_t = 4.0)]
    pub amplitude: f64,
    /// Final control point spacing (mm), the same for both tools.
    #[arg(long, default_value_t = 16.0)]
    pub grid_spacing: f64,
    /// facetwin's fixed-image samples per level (all voxels up to this many, else a random
    /// subset).
    #[arg(long, default_value_t = Params::default().max_samples)]
    pub samples: usize,
    /// facetwin's bending energy weight (dimensionless).
    #[arg(long, default_value_t = Params::default().bending_weight)]
    pub bending_weight: f64,
    /// Run facetwin only (to compare its own settings).
    #[arg(long)]
    pub skip_elastix: bool,
    /// Working folder for the images, elastix's parameters and outputs.
    #[arg(long, default_value = "target/bench-register")]
    pub out: PathBuf,
    #[arg(long)]
    pub json: bool,
}

pub fn run(command: RegisterCommand) -> crate::Result<()> {
    match command {
        RegisterCommand::Image(args) => run_image(&args),
    }
}

/// Both look like CT in Hounsfield units (air near -1000, bone above +500).
fn looks_like_ct(image: &Image) -> bool {
    let (lo, hi) = image
        .data
        .iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    (-3100.0..=-900.0).contains(&lo) && hi >= 500.0
}

fn choose_metric(choice: MetricChoice, fixed: &Image, moving: &Image) -> (Metric, &'static str) {
    match choice {
        MetricChoice::MeanSquares => (Metric::MeanSquares, "asked for"),
        MetricChoice::Mi => (Metric::MattesMutualInformation, "asked for"),
        MetricChoice::Auto if looks_like_ct(fixed) && looks_like_ct(moving) => (
            Metric::MeanSquares,
            "both images are CT in HU: same modality and calibration",
        ),
        MetricChoice::Auto => (
            Metric::MattesMutualInformation,
            "the images' intensities differ in kind (not both HU CT)",
        ),
    }
}

fn run_image(args: &ImageArgs) -> crate::Result<()> {
    let clock = Instant::now();
    let fixed = to_image(&read_volume(&args.fixed)?, &args.fixed)?;
    let moving = to_image(&read_volume(&args.moving)?, &args.moving)?;
    let (metric, why) = choose_metric(args.metric, &fixed, &moving);
    let params = Params {
        grid_spacing: args.grid_spacing,
        levels: args.levels,
        metric,
        max_iterations: args.iterations,
        max_samples: args.samples,
        bending_weight: args.bending_weight,
        ..Params::default()
    };
    let bar = progress_bar(args.levels, args.json);
    let (field, outcome) = bspline::register(&fixed, &moving, &params, |done, _| {
        bar.set_position(done as u64)
    })?;
    bar.finish_and_clear();
    std::fs::create_dir_all(&args.out).map_err(|e| crate::Error::io(&args.out, e))?;
    let dense = field.dense(&fixed);
    let displacement_path = args.out.join("displacement.nii.gz");
    write_nifti(&displacement_path, &field_volume(&fixed, &dense)?)?;
    let warped = moving.warped(&fixed, |x| field.displacement(x));
    let warped_path = args.out.join("warped.nii.gz");
    write_nifti(&warped_path, &from_image(&warped)?)?;
    let seconds = clock.elapsed().as_secs_f64();
    let report = serde_json::json!({
        "metric": outcome.metric,
        "metric_reason": why,
        "initial_similarity": outcome.initial_similarity,
        "final_similarity": outcome.final_similarity,
        "similarity_units": match metric { Metric::MeanSquares => "image units squared (HU^2 for CT)", Metric::MattesMutualInformation => "negated mutual information (nats)" },
        "iterations_per_level": outcome.iterations,
        "grid_spacing_mm": outcome.grid_spacing_mm,
        "control_points": outcome.control_points,
        "displacement": displacement_path,
        "warped": warped_path,
        "seconds": seconds,
    });
    if args.json {
        println!("{report}");
    } else {
        println!(
            "metric {:?} ({why}): {:.4} -> {:.4}; grid {} mm, {} control points; wrote {} and {} in {seconds:.1} s",
            outcome.metric,
            outcome.initial_similarity,
            outcome.final_similarity,
            outcome.grid_spacing_mm,
            outcome.control_points,
            displacement_path.display(),
            warped_path.display()
        );
    }
    Ok(())
}

fn progress_bar(levels: usize, quiet: bool) -> indicatif::ProgressBar {
    if quiet {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(levels as u64);
    bar.set_message("B-spline registration levels");
    bar
}

pub fn run_bench(args: &BenchRegisterArgs) -> crate::Result<()> {
    let ct = match &args.ct {
        Some(path) => path.clone(),
        None => crate::imaging::samples::require(crate::imaging::samples::CRANIUM_CT)?,
    };
    let pair = bench_pair(&ct, args.halvings, args.amplitude)?;
    let (before, _, voxels) =
        field_error(&vec![[0.0; 3]; pair.truth.len()], &pair.truth, &pair.mask);
    let params = Params {
        grid_spacing: args.grid_spacing,
        max_samples: args.samples,
        bending_weight: args.bending_weight,
        ..Params::default()
    };
    let ours = bench_facetwin(&pair, &params)?;
    let theirs = if args.skip_elastix {
        Err("--skip-elastix".to_string())
    } else {
        bench_elastix(&pair, args.grid_spacing, &args.out)
    };
    let report = serde_json::json!({
        "image": pair.fixed.dims,
        "spacing_mm": pair.fixed.spacing(),
        "head_voxels": voxels,
        "true_mean_displacement_mm": before,
        "grid_spacing_mm": args.grid_spacing,
        "facetwin": ours,
        "elastix": theirs.as_ref().ok(),
        "elastix_skipped": theirs.as_ref().err(),
        "time_ratio_elastix_over_facetwin": theirs.as_ref().ok().map(|t| t.seconds / ours.seconds),
    });
    if args.json {
        println!("{report}");
    } else {
        println!(
            "{}",
            serde_json::to_string_pretty(&report).unwrap_or_default()
        );
    }
    Ok(())
}
