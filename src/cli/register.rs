//! `facetwin register image`: deformable B-spline registration of two volumes, and
//! `facetwin bench register`: its verification against a known warp of the real CT, side by side
//! with elastix.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use clap::{Args, Subcommand, ValueEnum};

use crate::imaging::{read_nifti_volume, read_volume, write_nifti};
use crate::mesh::{ImageVolume, Vec3, VoxelData};
use crate::register::bspline::{self, field_error, Image, Metric, Params};
use crate::register::qa::sorted_quantile;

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

/// Converts a scalar volume for the registration.
pub fn to_image(volume: &ImageVolume, path: &Path) -> crate::Result<Image> {
    Image::from_volume(volume)
        .map_err(|e| crate::Error::Invalid(format!("{}: {e}", path.display())))
}

fn from_image(image: &Image) -> crate::Result<ImageVolume> {
    ImageVolume::new(
        image.dims,
        affine4(image),
        VoxelData::F32(image.data.clone()),
    )
}

fn affine4(image: &Image) -> [[f64; 4]; 4] {
    [
        image.affine[0],
        image.affine[1],
        image.affine[2],
        [0.0, 0.0, 0.0, 1.0],
    ]
}

/// A vector field volume (components stored one after the other, as NIfTI does).
pub fn field_volume(fixed: &Image, field: &[[f32; 3]]) -> crate::Result<ImageVolume> {
    let mut data = Vec::with_capacity(3 * field.len());
    for c in 0..3 {
        data.extend(field.iter().map(|u| u[c]));
    }
    ImageVolume::with_components(fixed.dims, affine4(fixed), 3, VoxelData::F32(data))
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

/// The known smooth warp of the benchmark: three Gaussian bumps (sigma 45 mm) about the head's
/// centre, scaled so that the largest displacement is about `amplitude` mm.
pub fn synthetic_warp(center: Vec3, amplitude: f64) -> impl Fn(Vec3) -> Vec3 + Sync + Copy {
    let bumps: [(Vec3, Vec3); 3] = [
        ([20.0, 10.0, 5.0], [0.75, -0.5, 0.35]),
        ([-25.0, -5.0, -10.0], [-0.5, 0.6, -0.25]),
        ([0.0, -25.0, 20.0], [0.35, 0.25, 0.6]),
    ];
    move |x: Vec3| {
        let mut u = [0.0; 3];
        for (offset, dir) in bumps {
            let d2: f64 = (0..3).map(|a| (x[a] - center[a] - offset[a]).powi(2)).sum();
            let g = amplitude * (-d2 / (2.0 * 45.0 * 45.0)).exp();
            for a in 0..3 {
                u[a] += g * dir[a];
            }
        }
        u
    }
}

/// The benchmark pair: the moving image is the (downsampled) CT, the fixed one is it warped by
/// the known field, so that fixed x matches moving x + u(x) exactly.
pub struct BenchPair {
    pub fixed: Image,
    pub moving: Image,
    pub truth: Vec<[f32; 3]>,
    /// Voxels inside the head (fixed image above -300 HU).
    pub mask: Vec<bool>,
}

pub fn bench_pair(ct: &Path, halvings: usize, amplitude: f64) -> crate::Result<BenchPair> {
    let mut moving = to_image(&read_volume(ct)?, ct)?;
    for _ in 0..halvings {
        moving = moving.downsample2();
    }
    let center = moving.index_to_ras(moving.dims.map(|d| (d - 1) as f64 / 2.0));
    let warp = synthetic_warp(center, amplitude);
    let fixed = moving.warped(&moving, warp);
    let [nx, ny, _] = fixed.dims;
    let truth: Vec<[f32; 3]> = (0..fixed.data.len())
        .map(|f| {
            let q = [
                (f % nx) as f64,
                ((f / nx) % ny) as f64,
                (f / (nx * ny)) as f64,
            ];
            warp(fixed.index_to_ras(q)).map(|v| v as f32)
        })
        .collect();
    let mask = fixed.data.iter().map(|&v| v > -300.0).collect();
    Ok(BenchPair {
        fixed,
        moving,
        truth,
        mask,
    })
}

/// One tool's result on the benchmark pair.
#[derive(Debug, serde::Serialize)]
pub struct BenchResult {
    pub tool: String,
    pub mean_error_mm: f64,
    pub max_error_mm: f64,
    /// 95th and 99th percentile of the error over the head (mm).
    pub p95_p99_error_mm: [f64; 2],
    /// Where the largest error is (RAS mm) and the fixed image's value there (HU).
    pub max_error_at_ras: Vec3,
    pub max_error_at_hu: f64,
    pub seconds: f64,
}

/// The error's tail: 95th and 99th percentile over the mask and where the largest one lies
/// (RAS mm, with the fixed image's value there).
fn error_tail(field: &[[f32; 3]], pair: &BenchPair) -> ([f64; 2], Vec3, f64) {
    let mut errors: Vec<(f64, usize)> = field
        .iter()
        .zip(&pair.truth)
        .enumerate()
        .filter(|(i, _)| pair.mask[*i])
        .map(|(i, (u, v))| {
            let d = (0..3).map(|a| (u[a] - v[a]).powi(2)).sum::<f32>().sqrt();
            (d as f64, i)
        })
        .collect();
    errors.sort_by(|a, b| a.0.total_cmp(&b.0));
    let Some(&(_, worst)) = errors.last() else {
        return ([f64::NAN; 2], [f64::NAN; 3], f64::NAN);
    };
    let sorted: Vec<f64> = errors.iter().map(|e| e.0).collect();
    let at = |q: f64| sorted_quantile(&sorted, q);
    let [nx, ny, _] = pair.fixed.dims;
    let index = [worst % nx, (worst / nx) % ny, worst / (nx * ny)].map(|i| i as f64);
    (
        [at(0.95), at(0.99)],
        pair.fixed.index_to_ras(index),
        pair.fixed.data[worst] as f64,
    )
}

/// facetwin's own registration of the pair.
pub fn bench_facetwin(pair: &BenchPair, params: &Params) -> crate::Result<BenchResult> {
    let clock = Instant::now();
    let (field, _) = bspline::register(&pair.fixed, &pair.moving, params, |_, _| {})?;
    let dense = field.dense(&pair.fixed);
    let seconds = clock.elapsed().as_secs_f64();
    let (mean, max, _) = field_error(&dense, &pair.truth, &pair.mask);
    let (tail, at, hu) = error_tail(&dense, pair);
    Ok(BenchResult {
        tool: "facetwin".into(),
        mean_error_mm: mean,
        max_error_mm: max,
        p95_p99_error_mm: tail,
        max_error_at_ras: at,
        max_error_at_hu: hu,
        seconds,
    })
}

/// The elastix parameter file of the comparison: the same B-spline grid, metric and levels.
pub fn elastix_parameters(grid_spacing: f64) -> String {
    format!(
        r#"(FixedInternalImagePixelType "float")
(MovingInternalImagePixelType "float")
(FixedImageDimension 3)
(MovingImageDimension 3)
(UseDirectionCosines "true")
(Registration "MultiResolutionRegistration")
(Interpolator "BSplineInterpolator")
(ResampleInterpolator "FinalBSplineInterpolator")
(Resampler "DefaultResampler")
(FixedImagePyramid "FixedSmoothingImagePyramid")
(MovingImagePyramid "MovingSmoothingImagePyramid")
(Optimizer "AdaptiveStochasticGradientDescent")
(Transform "BSplineTransform")
(Metric "AdvancedMeanSquares")
(FinalGridSpacingInPhysicalUnits {grid_spacing})
(GridSpacingSchedule 4 2 1)
(NumberOfResolutions 3)
(HowToCombineTransforms "Compose")
(AutomaticTransformInitialization "false")
(MaximumNumberOfIterations 500)
(NumberOfSpatialSamples 4096)
(NewSamplesEveryIteration "true")
(ImageSampler "RandomCoordinate")
(BSplineInterpolationOrder 1)
(FinalBSplineInterpolationOrder 3)
(DefaultPixelValue -1000)
(WriteResultImage "false")
(ResultImageFormat "nii")
"#
    )
}

/// elastix 5 on the same pair, or why it could not run.
pub fn bench_elastix(
    pair: &BenchPair,
    grid_spacing: f64,
    dir: &Path,
) -> Result<BenchResult, String> {
    let which = Command::new("elastix").arg("--version").output();
    if !which.map(|o| o.status.success()).unwrap_or(false) {
        return Err("elastix is not installed (Debian package elastix)".into());
    }
    let fail = |e: crate::Error| e.to_string();
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let fixed_path = dir.join("fixed.nii");
    let moving_path = dir.join("moving.nii");
    write_nifti(&fixed_path, &from_image(&pair.fixed).map_err(fail)?).map_err(fail)?;
    write_nifti(&moving_path, &from_image(&pair.moving).map_err(fail)?).map_err(fail)?;
    let params_path = dir.join("bspline.txt");
    std::fs::write(&params_path, elastix_parameters(grid_spacing)).map_err(|e| e.to_string())?;
    let out = dir.join("elastix");
    let def = dir.join("transformix");
    for d in [&out, &def] {
        let _ = std::fs::remove_dir_all(d);
        std::fs::create_dir_all(d).map_err(|e| e.to_string())?;
    }
    let clock = Instant::now();
    run_tool(
        Command::new("elastix")
            .arg("-f")
            .arg(&fixed_path)
            .arg("-m")
            .arg(&moving_path)
            .arg("-p")
            .arg(&params_path)
            .arg("-out")
            .arg(&out),
    )?;
    let seconds = clock.elapsed().as_secs_f64();
    run_tool(
        Command::new("transformix")
            .arg("-def")
            .arg("all")
            .arg("-tp")
            .arg(out.join("TransformParameters.0.txt"))
            .arg("-out")
            .arg(&def),
    )?;
    let field_path = std::fs::read_dir(&def)
        .map_err(|e| e.to_string())?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .find(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("deformationField"))
        })
        .ok_or_else(|| format!("transformix wrote no deformationField in {}", def.display()))?;
    let volume = read_nifti_volume(&field_path).map_err(fail)?;
    if volume.components != 3 || volume.voxel_count() != pair.fixed.data.len() {
        return Err(format!(
            "{}: not a 3-component field on the fixed grid",
            field_path.display()
        ));
    }
    let n = volume.voxel_count();
    // ITK works in LPS: its vectors' x and y point the other way from RAS.
    let field: Vec<[f32; 3]> = (0..n)
        .map(|i| {
            [
                -volume.data.get(i),
                -volume.data.get(n + i),
                volume.data.get(2 * n + i),
            ]
        })
        .collect();
    let (mean, max, _) = field_error(&field, &pair.truth, &pair.mask);
    let (tail, at, hu) = error_tail(&field, pair);
    Ok(BenchResult {
        tool: "elastix 5.0.1".into(),
        mean_error_mm: mean,
        max_error_mm: max,
        p95_p99_error_mm: tail,
        max_error_at_ras: at,
        max_error_at_hu: hu,
        seconds,
    })
}

fn run_tool(command: &mut Command) -> Result<(), String> {
    let output = command.output().map_err(|e| format!("{command:?}: {e}"))?;
    if !output.status.success() {
        return Err(format!(
            "{command:?} failed: {}",
            String::from_utf8_lossy(&output.stderr)
                .lines()
                .last()
                .unwrap_or("")
        ));
    }
    Ok(())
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
