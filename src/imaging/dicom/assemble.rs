//! One series' frames into a volume: the series chosen, the frames sorted along the slice normal,
//! the step checked uniform, the LPS geometry turned into a RAS affine, the pixels decoded (any
//! transfer syntax dicom-rs decodes natively) and rescaled to HU.

use std::collections::BTreeMap;

use dicom_pixeldata::{ConvertOptions, ModalityLutOption, PixelDecoder};

use super::header::{Frame, Instance};
use super::sources::Source;
use crate::mesh::vec3::{cross, dot, norm, sub};
use crate::mesh::{ImageVolume, Vec3, VoxelData};
use crate::{Error, Result};

/// A position further than this fraction of the step from the uniform line refuses the series
/// (a missing slice is off by half a step or more); real series jitter by about 1 %.
const POSITION_ERROR_FRACTION: f64 = 0.05;

/// A position further than this (mm) from the uniform line is reported in a warning: scanners
/// write positions rounded to 1e-3 mm or finer.
const POSITION_WARNING_MM: f64 = 1e-3;

/// Orientations of one stack agree to this (direction cosines).
const ORIENTATION_TOLERANCE: f64 = 1e-4;

/// The series to read: `wanted` when given, else the CT with the most frames (else the series
/// with the most frames). Returns its UID and a warning naming the others.
pub fn choose_series(
    instances: &[Instance],
    wanted: Option<&str>,
    place: &str,
) -> Result<(String, Option<String>)> {
    let mut by_series: BTreeMap<&str, (usize, &str)> = BTreeMap::new();
    for i in instances {
        let entry = by_series.entry(&i.series_uid).or_insert((0, &i.modality));
        entry.0 += i.frames.len();
    }
    let listing = || {
        by_series
            .iter()
            .map(|(uid, (n, m))| format!("{uid} ({m}, {n} slices)"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    if let Some(uid) = wanted {
        if !by_series.contains_key(uid) {
            return Err(Error::Invalid(format!(
                "{place}: no series {uid}; the series there are: {}",
                listing()
            )));
        }
        return Ok((uid.to_string(), None));
    }
    let best = by_series
        .iter()
        .max_by_key(|(_, (n, m))| (*m == "CT", *n))
        .map(|(uid, _)| uid.to_string())
        .expect("at least one instance");
    let note = (by_series.len() > 1).then(|| {
        format!(
            "{} series here; reading {best} (the CT with the most slices; choose another with --series UID): {}",
            by_series.len(),
            listing()
        )
    });
    Ok((best, note))
}

/// The frames of one series as a volume: i along the rows (column index), j down the columns,
/// k along the slice normal (row direction x column direction), in increasing position.
pub fn assemble(
    instances: &[Instance],
    sources: &[Source],
    warnings: &mut Vec<String>,
) -> Result<ImageVolume> {
    let first = &instances[0];
    check_same_image_size(instances)?;
    let mut frames: Vec<&Frame> = instances.iter().flat_map(|i| &i.frames).collect();
    let o = frames[0].orientation;
    let row_dir = [o[0], o[1], o[2]];
    let col_dir = [o[3], o[4], o[5]];
    let normal = cross(row_dir, col_dir);
    for f in &frames {
        if f.orientation
            .iter()
            .zip(&o)
            .any(|(a, b)| (a - b).abs() > ORIENTATION_TOLERANCE)
        {
            return Err(Error::Invalid(format!(
                "{}: ImageOrientationPatient {:?} differs from {:?} of {}: not one stack of slices; read it with --series, or split the series",
                instances[f.instance].name, f.orientation, o, first.name
            )));
        }
    }
    frames.sort_by(|a, b| dot(a.position, normal).total_cmp(&dot(b.position, normal)));
    let step = slice_step(&frames, instances, first.slice_thickness, normal, warnings)?;
    let [row_spacing, column_spacing] = pixel_spacing(&frames, instances, warnings)?;
    let p0 = frames[0].position;
    // DICOM's patient frame is LPS; facetwin's is RAS: x and y change sign.
    let lps_to_ras = [-1.0, -1.0, 1.0];
    let mut affine = [[0.0; 4]; 4];
    for r in 0..3 {
        affine[r][0] = lps_to_ras[r] * row_dir[r] * column_spacing;
        affine[r][1] = lps_to_ras[r] * col_dir[r] * row_spacing;
        affine[r][2] = lps_to_ras[r] * step[r];
        affine[r][3] = lps_to_ras[r] * p0[r];
    }
    affine[3][3] = 1.0;
    let data = decode_voxels(&frames, instances, sources)?;
    ImageVolume::new([first.columns, first.rows, frames.len()], affine, data)
}

fn check_same_image_size(instances: &[Instance]) -> Result<()> {
    let first = &instances[0];
    for i in instances {
        if i.samples_per_pixel != 1 {
            return Err(Error::Invalid(format!(
                "{}: {} samples per pixel (colour); a CT is greyscale: choose the CT series with --series",
                i.name, i.samples_per_pixel
            )));
        }
        if (i.rows, i.columns) != (first.rows, first.columns) {
            return Err(Error::Invalid(format!(
                "{}: {} x {} pixels, but {} has {} x {}: not one stack; choose a series with --series",
                i.name, i.rows, i.columns, first.name, first.rows, first.columns
            )));
        }
    }
    Ok(())
}

/// The step between slices (LPS mm vector) from the first and last positions, every position
/// checked to lie on that uniform line.
fn slice_step(
    frames: &[&Frame],
    instances: &[Instance],
    thickness: Option<f64>,
    normal: Vec3,
    warnings: &mut Vec<String>,
) -> Result<Vec3> {
    let n = frames.len();
    let name = |f: &Frame| format!("{} (frame {})", instances[f.instance].name, f.frame + 1);
    if n == 1 {
        let t = thickness.unwrap_or(1.0);
        warnings.push(format!(
            "a single slice; its thickness {t} mm is used as the slice step"
        ));
        return Ok(normal.map(|x| x * t));
    }
    let p0 = frames[0].position;
    let step = sub(frames[n - 1].position, p0).map(|x| x / (n - 1) as f64);
    let step_mm = norm(step);
    for w in frames.windows(2) {
        if (dot(w[1].position, normal) - dot(w[0].position, normal)).abs() < 1e-4 {
            return Err(Error::Invalid(format!(
                "{} and {} are at the same position {:?} (LPS mm): duplicate slices, or two series under one SeriesInstanceUID; remove the duplicates",
                name(w[0]), name(w[1]), w[0].position
            )));
        }
    }
    let mut worst = (0.0, 0);
    for (k, f) in frames.iter().enumerate() {
        let expected: Vec3 = std::array::from_fn(|a| p0[a] + k as f64 * step[a]);
        let off = norm(sub(f.position, expected));
        if off > POSITION_ERROR_FRACTION * step_mm {
            return Err(Error::Invalid(format!(
                "{}: ImagePositionPatient {:?} (LPS mm) is {off:.4} mm from where a uniform step of {step_mm:.4} mm puts slice {} of {n}: missing slices or uneven spacing; export the complete series, or resample it to a uniform spacing",
                name(f), f.position, k + 1
            )));
        }
        if off > worst.0 {
            worst = (off, k);
        }
    }
    if worst.0 > POSITION_WARNING_MM {
        warnings.push(format!(
            "slice positions stray from a uniform step of {step_mm:.4} mm by up to {:.4} mm ({}); the volume assumes the uniform step",
            worst.0,
            name(frames[worst.1])
        ));
    }
    if let Some(t) = thickness {
        if (t - step_mm).abs() > 0.01 * step_mm {
            warnings.push(format!(
                "SliceThickness {t} mm differs from the step between slice positions {step_mm:.4} mm; the positions are used"
            ));
        }
    }
    Ok(step)
}

fn pixel_spacing(
    frames: &[&Frame],
    instances: &[Instance],
    warnings: &mut Vec<String>,
) -> Result<[f64; 2]> {
    let Some(spacing) = frames[0].pixel_spacing else {
        warnings.push("no PixelSpacing; 1 mm assumed".into());
        return Ok([1.0, 1.0]);
    };
    for f in frames {
        let s = f.pixel_spacing.unwrap_or([0.0; 2]);
        if (0..2).any(|a| (s[a] - spacing[a]).abs() > 1e-6 * spacing[a].abs()) {
            return Err(Error::Invalid(format!(
                "{}: PixelSpacing {s:?} mm differs from {spacing:?} mm of the first slice: not one stack",
                instances[f.instance].name
            )));
        }
    }
    Ok(spacing)
}

/// The pixels in HU (stored value x slope + intercept), slice after slice in `frames`' order:
/// int16 when every value is an integer in its range, else float32.
fn decode_voxels(
    frames: &[&Frame],
    instances: &[Instance],
    sources: &[Source],
) -> Result<VoxelData> {
    let per_slice = instances[0].rows * instances[0].columns;
    let mut values = vec![0.0f64; per_slice * frames.len()];
    let raw = ConvertOptions::new().with_modality_lut(ModalityLutOption::None);
    // Each instance is opened and decoded once; its frames go to their places in the stack.
    let mut slots: BTreeMap<usize, Vec<(usize, &Frame)>> = BTreeMap::new();
    for (k, f) in frames.iter().enumerate() {
        slots.entry(f.instance).or_default().push((k, f));
    }
    for (instance, slot) in slots {
        let info = &instances[instance];
        let object = sources[instance].open(false)?;
        let failed = |e: String| {
            Error::Invalid(format!(
                "{}: the pixel data under transfer syntax {} ({}) could not be decoded: {e}; convert it with `gdcmconv --raw IN OUT` (GDCM) or `dcmdjpeg`/`dcmdrle` (DCMTK)",
                info.name,
                info.transfer_syntax,
                syntax_name(&info.transfer_syntax)
            ))
        };
        let decoded = object
            .decode_pixel_data()
            .map_err(|e| failed(e.to_string()))?;
        for (k, f) in slot {
            let stored: Vec<f64> = decoded
                .to_vec_frame_with_options(f.frame, &raw)
                .map_err(|e| failed(e.to_string()))?;
            if stored.len() != per_slice {
                return Err(failed(format!(
                    "frame {} has {} values, {} x {} pixels need {per_slice}",
                    f.frame + 1,
                    stored.len(),
                    info.rows,
                    info.columns
                )));
            }
            let out = &mut values[k * per_slice..(k + 1) * per_slice];
            for (o, s) in out.iter_mut().zip(stored) {
                *o = s * f.slope + f.intercept;
            }
        }
    }
    let integral = values
        .iter()
        .all(|v| v.fract() == 0.0 && (i16::MIN as f64..=i16::MAX as f64).contains(v));
    Ok(if integral {
        VoxelData::I16(values.into_iter().map(|v| v as i16).collect())
    } else {
        VoxelData::F32(values.into_iter().map(|v| v as f32).collect())
    })
}

/// A transfer syntax's name, for errors.
pub fn syntax_name(uid: &str) -> &'static str {
    match uid {
        "1.2.840.10008.1.2" => "implicit VR little endian",
        "1.2.840.10008.1.2.1" => "explicit VR little endian",
        "1.2.840.10008.1.2.2" => "explicit VR big endian",
        "1.2.840.10008.1.2.1.99" => "deflated explicit VR little endian",
        "1.2.840.10008.1.2.4.50" => "JPEG baseline",
        "1.2.840.10008.1.2.4.51" => "JPEG extended",
        "1.2.840.10008.1.2.4.57" | "1.2.840.10008.1.2.4.70" => "JPEG lossless",
        "1.2.840.10008.1.2.4.80" | "1.2.840.10008.1.2.4.81" => {
            "JPEG-LS, which facetwin does not decode"
        }
        "1.2.840.10008.1.2.4.90" | "1.2.840.10008.1.2.4.91" => "JPEG 2000",
        "1.2.840.10008.1.2.5" => "RLE lossless",
        _ => "not one facetwin knows",
    }
}
