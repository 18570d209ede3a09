//! The verification of the B-spline image registration (`facetwin bench register`, the
//! registration tests): a known smooth warp of the real CT, registered back by facetwin and,
//! side by side, by elastix; and the conversions between volumes and registration images.

use std::path::Path;
use std::process::Command;
use std::time::Instant;

use crate::imaging::{read_nifti_volume, read_volume, write_nifti};
use crate::mesh::{ImageVolume, Vec3, VoxelData};
use crate::register::bspline::{self, field_error, Image, Params};
use crate::register::qa::sorted_quantile;

/// Converts a scalar volume for the registration.
pub fn to_image(volume: &ImageVolume, path: &Path) -> crate::Result<Image> {
    Image::from_volume(volume)
        .map_err(|e| crate::Error::Invalid(format!("{}: {e}", path.display())))
}

pub fn from_image(image: &Image) -> crate::Result<ImageVolume> {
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
