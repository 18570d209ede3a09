//! The header fields of one DICOM instance that place its frames in space and turn stored values
//! into HU: single-frame (the attributes at the top level) and multi-frame enhanced images (the
//! shared and per-frame functional groups, a per-frame value taking precedence).

use dicom_dictionary_std::tags;
use dicom_object::InMemDicomObject;
use dicom_object::Tag;

use crate::mesh::Vec3;
use crate::{Error, Result};

/// One frame (slice) of an instance.
#[derive(Clone, Debug)]
pub struct Frame {
    /// Index of the instance in the list read.
    pub instance: usize,
    /// Frame number inside the instance (0 for single-frame images).
    pub frame: u32,
    /// LPS mm of the centre of the first transmitted pixel (ImagePositionPatient).
    pub position: Vec3,
    /// Row direction (increasing column index) then column direction, LPS unit vectors.
    pub orientation: [f64; 6],
    /// Spacing between rows, then between columns (mm).
    pub pixel_spacing: Option<[f64; 2]>,
    /// HU = stored value x slope + intercept.
    pub slope: f64,
    pub intercept: f64,
}

/// The fields of one instance that the volume needs.
#[derive(Clone, Debug)]
pub struct Instance {
    pub name: String,
    pub series_uid: String,
    pub modality: String,
    pub transfer_syntax: String,
    pub rows: usize,
    pub columns: usize,
    pub samples_per_pixel: u16,
    pub slice_thickness: Option<f64>,
    pub frames: Vec<Frame>,
}

/// Reads an instance's fields (`index` is its place in the list read). An instance without
/// pixel data (a DICOMDIR, a structured report) gives `None`.
pub fn parse_instance(
    object: &InMemDicomObject,
    name: &str,
    transfer_syntax: &str,
    index: usize,
) -> Result<Option<Instance>> {
    if object.get(tags::ROWS).is_none() || object.get(tags::COLUMNS).is_none() {
        return Ok(None);
    }
    let bad = |m: String| Error::Invalid(format!("{name}: {m}"));
    let rows = int(object, tags::ROWS).ok_or_else(|| bad("Rows is not a number".into()))?;
    let columns =
        int(object, tags::COLUMNS).ok_or_else(|| bad("Columns is not a number".into()))?;
    let frame_count = int(object, tags::NUMBER_OF_FRAMES).unwrap_or(1).max(1);
    let shared = first_item(object, tags::SHARED_FUNCTIONAL_GROUPS_SEQUENCE);
    let per_frame = object
        .get(tags::PER_FRAME_FUNCTIONAL_GROUPS_SEQUENCE)
        .and_then(|e| e.items())
        .unwrap_or(&[]);
    if frame_count > 1 && per_frame.len() != frame_count && shared.is_none() {
        return Err(bad(format!(
            "a multi-frame image ({frame_count} frames) without per-frame functional groups: its frames cannot be placed in space; export the series as single-frame slices"
        )));
    }
    let mut frames = Vec::with_capacity(frame_count);
    for f in 0..frame_count {
        let groups = [per_frame.get(f), shared];
        let geometry = FrameGeometry::of(object, &groups);
        let position = geometry.position.ok_or_else(|| {
            bad(format!(
                "frame {}: no ImagePositionPatient: the slice cannot be placed in space",
                f + 1
            ))
        })?;
        let orientation = geometry.orientation.ok_or_else(|| {
            bad(format!(
                "frame {}: no ImageOrientationPatient: the slice cannot be placed in space",
                f + 1
            ))
        })?;
        frames.push(Frame {
            instance: index,
            frame: f as u32,
            position,
            orientation,
            pixel_spacing: geometry.pixel_spacing,
            slope: geometry.slope.unwrap_or(1.0),
            intercept: geometry.intercept.unwrap_or(0.0),
        });
    }
    Ok(Some(Instance {
        name: name.to_string(),
        series_uid: text(object, tags::SERIES_INSTANCE_UID).unwrap_or_default(),
        modality: text(object, tags::MODALITY).unwrap_or_default(),
        transfer_syntax: transfer_syntax.to_string(),
        rows,
        columns,
        samples_per_pixel: int(object, tags::SAMPLES_PER_PIXEL).unwrap_or(1) as u16,
        slice_thickness: floats(object, tags::SLICE_THICKNESS)
            .and_then(|v| v.first().copied())
            .or_else(|| {
                nested(
                    &[shared],
                    tags::PIXEL_MEASURES_SEQUENCE,
                    tags::SLICE_THICKNESS,
                )
                .and_then(|v| v.first().copied())
            }),
        frames,
    }))
}

#[derive(Default)]
struct FrameGeometry {
    position: Option<Vec3>,
    orientation: Option<[f64; 6]>,
    pixel_spacing: Option<[f64; 2]>,
    slope: Option<f64>,
    intercept: Option<f64>,
}

impl FrameGeometry {
    /// The functional groups first (per-frame, then shared), the top level last.
    fn of(object: &InMemDicomObject, groups: &[Option<&InMemDicomObject>]) -> Self {
        let pick =
            |sequence: Tag, tag: Tag| nested(groups, sequence, tag).or_else(|| floats(object, tag));
        FrameGeometry {
            position: pick(tags::PLANE_POSITION_SEQUENCE, tags::IMAGE_POSITION_PATIENT)
                .and_then(|v| v.try_into().ok()),
            orientation: pick(
                tags::PLANE_ORIENTATION_SEQUENCE,
                tags::IMAGE_ORIENTATION_PATIENT,
            )
            .and_then(|v| v.try_into().ok()),
            pixel_spacing: pick(tags::PIXEL_MEASURES_SEQUENCE, tags::PIXEL_SPACING)
                .and_then(|v| v.try_into().ok()),
            slope: pick(
                tags::PIXEL_VALUE_TRANSFORMATION_SEQUENCE,
                tags::RESCALE_SLOPE,
            )
            .and_then(|v| v.first().copied()),
            intercept: pick(
                tags::PIXEL_VALUE_TRANSFORMATION_SEQUENCE,
                tags::RESCALE_INTERCEPT,
            )
            .and_then(|v| v.first().copied()),
        }
    }
}

/// `tag` inside the first item of `sequence` of the first group that has it.
fn nested(groups: &[Option<&InMemDicomObject>], sequence: Tag, tag: Tag) -> Option<Vec<f64>> {
    groups
        .iter()
        .flatten()
        .filter_map(|g| first_item(g, sequence))
        .find_map(|item| floats(item, tag))
}

fn first_item(object: &InMemDicomObject, sequence: Tag) -> Option<&InMemDicomObject> {
    object
        .get(sequence)
        .and_then(|e| e.items())
        .and_then(|items| items.first())
}

fn floats(object: &InMemDicomObject, tag: Tag) -> Option<Vec<f64>> {
    object
        .get(tag)
        .and_then(|e| e.to_multi_float64().ok())
        .filter(|v| !v.is_empty())
}

fn int(object: &InMemDicomObject, tag: Tag) -> Option<usize> {
    object
        .get(tag)
        .and_then(|e| e.to_int::<i64>().ok())
        .and_then(|v| usize::try_from(v).ok())
}

fn text(object: &InMemDicomObject, tag: Tag) -> Option<String> {
    object.get(tag).and_then(|e| e.to_str().ok()).map(|s| {
        s.trim_matches(|c: char| c == '\0' || c.is_whitespace())
            .to_string()
    })
}
