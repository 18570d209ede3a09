//! `facetwin model fit`: fits the generic face model to a patient's skin surface (3D scan) or CT
//! (the command line over `app::fit`).

use std::path::PathBuf;
use std::time::Instant;

use clap::Args;

use crate::app::fit::{fit_face, FitRequest, PatientData};
use crate::imaging::{read_landmarks, Units};
use crate::mesh::{FaceModel, Landmarks};
use crate::register::fit::checks::FitStatus;
use crate::register::fit::{FitMethod, FitParams};
use crate::register::image_fit::ImageFitParams;
use crate::register::qa::{write_atomic, write_vtu};

/// Fit the generic model to a patient: landmark TPS (or an orientation search + ICP), elastic skin (and
/// CT bone) registration, inner nodes along their columns, element repair, quality report (mm).
/// `--json` prints the report: `status` (`ok`, `doubtful`, `failed`) and `status_reasons`,
/// `patient_skin_to_model.distance_mm` {mean, p95, max} (the patient's skin to the model over
/// the face, which the fit did not project onto), `anatomy_checks`, `skin_distance_mm`,
/// `within_2mm_percent`, `repaired_elements`, `min_scaled_jacobian`, `stage_seconds`, `seconds`.
/// A `failed` fit still writes its outputs, then exits with code 3.
#[derive(Args, Debug)]
pub struct FitArgs {
    /// The generic face model (facetwin JSON, from `facetwin model build`).
    #[arg(long)]
    pub model: PathBuf,
    /// The patient's skin surface (OBJ, STL or PLY; mm).
    #[arg(long, conflicts_with = "ct", required_unless_present = "ct")]
    pub skin: Option<PathBuf>,
    /// The patient's CT (HU): NIfTI, or a DICOM folder (read recursively), DICOMDIR or .zip.
    /// Skin at -300 HU and bone at +300 HU are extracted.
    #[arg(long)]
    pub ct: Option<PathBuf>,
    /// With a DICOM --ct holding several series: the SeriesInstanceUID to read (default: the
    /// CT series with the most slices).
    #[arg(long, requires = "ct")]
    pub series: Option<String>,
    /// The patient's landmarks (Slicer .mrk.json or menpo .ljson, named ibug_01..ibug_68).
    #[arg(long)]
    pub landmarks: Option<PathBuf>,
    /// Writes the automatic landmarks found on the patient's skin (nasion, pronasale, ... each with
    /// its confidence in the point's description) as a 3D Slicer point list (.mrk.json; LPS mm,
    /// `coordinateSystem` stated), from the start without landmarks.
    #[arg(long)]
    pub landmarks_out: Option<PathBuf>,
    /// The length unit of the patient's data (m, cm, mm or um): a surface's numbers (default mm);
    /// a volume's voxel sizes and origin as its header gives them (for a header that states no
    /// unit, or a wrong one). A patient whose size is implausible for a head in mm (30 to 1500 mm)
    /// is an error that names the unit to give.
    #[arg(long)]
    pub units: Option<Units>,
    /// Landmarks of the model, replacing those stored in the model file.
    #[arg(long)]
    pub model_landmarks: Option<PathBuf>,
    /// Elements below this scaled Jacobian (at a corner or Gauss point) are repaired.
    #[arg(long, default_value_t = 0.05)]
    pub min_scaled_jacobian: f64,
    /// `surface`: elastic skin registration and, with a CT, bone pairing along the columns.
    /// `image` (with --ct only): the model voxelised into CT-like values (HU per layer, bone
    /// behind its bone surface) and registered to the CT as an image (cubic B-spline, 16 mm
    /// final grid, 3 levels, Mattes mutual information); every node moves by the field.
    /// `image-then-surface` (with --ct only): the image fit, then the surface fit from it (more
    /// bone-attached nodes on the bone, but the image fit's optimiser makes it depend on small
    /// changes of the input). `auto` (default): `surface`.
    #[arg(long, value_enum, default_value_t = Method::Auto)]
    pub method: Method,
    /// Final B-spline control point spacing of `--method image` (mm).
    #[arg(long, default_value_t = 16.0)]
    pub image_grid_spacing: f64,
    /// The fitted model (facetwin JSON).
    #[arg(long)]
    pub out: PathBuf,
    /// The quality report (JSON); a VTU for ParaView is written beside it (same name, .vtu) with
    /// per node the distance to the patient's skin (`skin_distance_mm`), and for each column's
    /// deepest node its distance to the bone (`bone_distance_mm`) and how it was paired
    /// (`bone_pairing`); NaN or -1 where not measured.
    #[arg(long)]
    pub report: Option<PathBuf>,
    #[arg(long)]
    pub json: bool,
}

/// How the model is fitted after the global start (see `--method`).
#[derive(clap::ValueEnum, Clone, Copy, Debug)]
pub enum Method {
    Auto,
    Surface,
    Image,
    ImageThenSurface,
}

fn patient_data(args: &FitArgs) -> crate::Result<PatientData> {
    if let Some(path) = &args.skin {
        return PatientData::from_scan(path, args.units);
    }
    let path = args.ct.as_ref().ok_or_else(|| {
        crate::Error::Invalid("give the patient as --skin SURFACE or --ct VOLUME".into())
    })?;
    PatientData::from_ct(path, args.units, args.series.as_deref())
}

/// A spinner on stderr naming the fit's current stage (hidden when stderr is not a terminal).
fn stage_spinner() -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new_spinner();
    bar.set_style(
        indicatif::ProgressStyle::with_template("{elapsed_precise} {spinner} {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_spinner()),
    );
    bar.enable_steady_tick(std::time::Duration::from_millis(200));
    bar
}

fn fit_params(args: &FitArgs) -> FitParams {
    FitParams {
        min_scaled_jacobian: args.min_scaled_jacobian,
        method: match args.method {
            Method::Auto => FitMethod::Auto,
            Method::Surface => FitMethod::Surface,
            Method::Image => FitMethod::Image,
            Method::ImageThenSurface => FitMethod::ImageThenSurface,
        },
        image: {
            let mut image = ImageFitParams::default();
            image.registration.grid_spacing = args.image_grid_spacing;
            image
        },
        ..FitParams::default()
    }
}

pub fn run(args: &FitArgs) -> crate::Result<()> {
    if matches!(args.method, Method::Image | Method::ImageThenSurface) && args.ct.is_none() {
        return Err(crate::Error::Invalid(
            "--method image registers the model to a CT as an image: give the patient as --ct VOLUME".into(),
        ));
    }
    let clock = Instant::now();
    let model = FaceModel::load(&args.model)?;
    let model_landmarks: Landmarks = match &args.model_landmarks {
        Some(p) => read_landmarks(p)?,
        None => model.landmark_set(),
    };
    let patient_landmarks = args.landmarks.as_ref().map(read_landmarks).transpose()?;
    let data = patient_data(args)?;
    let request = FitRequest {
        model: &model,
        model_landmarks: &model_landmarks,
        patient: &data,
        patient_landmarks: patient_landmarks.as_ref(),
        params: &fit_params(args),
    };
    let bar = stage_spinner();
    let fitted = fit_face(&request, &|stage| bar.set_message(stage.to_string()))?;
    bar.finish_and_clear();
    fitted.model.save(&args.out)?;
    let result = fitted.fit;
    if let Some(path) = &args.landmarks_out {
        let auto = result.report.automatic_landmarks.as_ref().ok_or_else(|| {
            crate::Error::Invalid(
                "--landmarks-out: no automatic landmarks (they are found only when no --landmarks are given, on a model with landmarks)".into(),
            )
        })?;
        auto.write_markups(path)?;
    }
    let mut report = result.report;
    report.seconds = clock.elapsed().as_secs_f64();
    let json = serde_json::to_value(&report)
        .map_err(|e| crate::Error::Invalid(format!("cannot encode the report: {e}")))?;
    if let Some(path) = &args.report {
        write_atomic(
            path,
            serde_json::to_string_pretty(&json)
                .unwrap_or_default()
                .as_bytes(),
        )?;
        write_vtu(
            &path.with_extension("vtu"),
            &fitted.model.mesh,
            &result.node_distance,
            &result.node_bone_distance,
            &result.bone_pairings,
        )?;
    }
    if args.json {
        println!("{json}");
    } else {
        print_summary(&report);
    }
    match report.status {
        FitStatus::Failed => Err(crate::Error::FitFailed(format!(
            "{}; the fitted model and report are written for inspection: fit with landmarks (--landmarks)",
            report.status_reasons.join("; ")
        ))),
        FitStatus::Ok | FitStatus::Doubtful => Ok(()),
    }
}

/// The text output: the status and its reasons first, then what the fit did not optimise (the
/// patient's skin to the model), then the rest.
fn print_summary(report: &crate::register::qa::QaReport) {
    let status = serde_json::to_value(report.status).unwrap_or_default();
    println!(
        "status: {} ({} start, {:.1} s)",
        status.as_str().unwrap_or("?"),
        report.start,
        report.seconds
    );
    for reason in &report.status_reasons {
        println!("  because {reason}");
    }
    if let Some(reverse) = &report.patient_skin_to_model {
        let d = &reverse.distance_mm;
        println!(
            "patient skin to model over the face: mean {:.2} mm, p95 {:.2} mm, max {:.2} mm ({} vertices)",
            d.mean, d.p95, d.max, d.count
        );
    }
    let s = &report.skin_distance_mm;
    println!(
        "model skin to patient (what the fit projected onto): mean {:.2} mm, p95 {:.2} mm, max {:.2} mm; {} elements repaired, min scaled Jacobian {:.3}",
        s.mean, s.p95, s.max, report.repaired_elements, report.min_scaled_jacobian
    );
    if let Some(line) = bone_line(report) {
        println!("{line}");
    }
    for w in &report.warnings {
        println!("warning: {w}");
    }
}

/// The bone figures of a fit with a bone surface, for the text output: the covered
/// bone-attached nodes within 2 mm of the bone, and the share counting those where the CT
/// shows no bone (over a defect of the skull, an air cavity, soft tissue).
fn bone_line(report: &crate::register::qa::QaReport) -> Option<String> {
    let covered = report.bone_within_2mm_percent?;
    let stats = report.bone_distance_mm.as_ref()?;
    let mut line = format!(
        "bone: {covered:.2}% of the {} covered bone-attached nodes within 2 mm of the bone (p95 {:.2} mm, max {:.2} mm)",
        stats.count, stats.p95, stats.max
    );
    if let Some(all) = report.bone_within_2mm_percent_counting_no_bone_shown {
        line.push_str(&format!(
            "; {all:.2}% counting those where the CT shows no bone"
        ));
    }
    Some(line)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::register::qa::{DistanceStats, QaReport};

    /// The text output's bone line: only with a bone surface, with both shares when the CT
    /// shows no bone under some nodes.
    #[test]
    fn the_bone_line_gives_both_shares() {
        assert_eq!(bone_line(&QaReport::default()), None);
        let report = QaReport {
            bone_distance_mm: Some(DistanceStats {
                count: 1503,
                mean: 0.01,
                p95: 0.0,
                max: 5.26,
            }),
            bone_within_2mm_percent: Some(99.867),
            bone_within_2mm_percent_counting_no_bone_shown: Some(96.1),
            ..QaReport::default()
        };
        assert_eq!(
            bone_line(&report).unwrap(),
            "bone: 99.87% of the 1503 covered bone-attached nodes within 2 mm of the bone (p95 0.00 mm, max 5.26 mm); 96.10% counting those where the CT shows no bone"
        );
    }
}
