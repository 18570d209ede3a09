//! DICOM series into an [`ImageVolume`], through the dicom-rs crates (`dicom-object`,
//! `dicom-pixeldata`).
//!
//! Input: a folder (read recursively), a DICOMDIR, a `.zip` of a series, or one multi-frame file.
//! Only Part 10 files (`DICM` at byte 128) are read; other files are skipped. Transfer syntaxes:
//! implicit and explicit VR little endian, explicit big endian, deflated, JPEG baseline,
//! extended and lossless, JPEG 2000 (lossless and lossy), RLE lossless; JPEG-LS is an error
//! naming the file and the `gdcmconv --raw` that converts it.
//!
//! Several series in one place: the CT with the most slices is read (the others named in a
//! warning), or the one given by its SeriesInstanceUID. Single-frame slices and multi-frame
//! enhanced images (per-frame and shared functional groups) alike; stored values are rescaled to
//! HU with RescaleSlope/RescaleIntercept (per frame where the functional groups say so).
//!
//! Geometry: ImageOrientationPatient gives the row and column directions (oblique included),
//! ImagePositionPatient each slice's place; slices are sorted along the normal (row x column),
//! so head-first and feet-first series give the same world positions. The slice step is taken
//! from the positions, not SliceThickness, and every position must lie on one uniform step
//! (within 5 % of the step, so a missing slice is caught; a warning above 1e-3 mm), else an
//! error names the file. DICOM's patient frame is LPS
//! (x to the patient's left, y posterior); facetwin's volumes are RAS mm, so the affine's x and
//! y rows are negated exactly: RAS = diag(-1, -1, 1) LPS.

mod assemble;
mod header;
mod sources;
mod write;

use std::path::Path;

pub use assemble::syntax_name;
pub use write::write_dicom_series;

use crate::mesh::ImageVolume;
use crate::{Error, Result};

/// A DICOM series read as a volume, with what was noticed.
#[derive(Clone, Debug)]
pub struct DicomSeries {
    /// HU, RAS mm.
    pub volume: ImageVolume,
    pub series_uid: String,
    /// Slices (frames) in the volume.
    pub slices: usize,
    /// The transfer syntaxes met in the series (UIDs).
    pub transfer_syntaxes: Vec<String>,
    pub warnings: Vec<String>,
}

/// Reads the CT series at `path` (a folder, DICOMDIR, zip or file); see the module's doc.
pub fn read_dicom_series(path: impl AsRef<Path>) -> Result<DicomSeries> {
    read_dicom(path.as_ref(), None)
}

/// Reads one series at `path`: `series` (a SeriesInstanceUID) or, when `None`, the CT with the
/// most slices.
pub fn read_dicom(path: &Path, series: Option<&str>) -> Result<DicomSeries> {
    let (all_sources, looked) = sources::gather(path)?;
    let mut instances = Vec::new();
    let mut kept = Vec::new();
    for source in all_sources {
        let object = source.open(true)?;
        let syntax = object.meta().transfer_syntax().to_string();
        let index = instances.len();
        if let Some(i) = header::parse_instance(&object, &source.name(), &syntax, index)? {
            instances.push(i);
            kept.push(source);
        }
    }
    if instances.is_empty() {
        return Err(Error::Invalid(format!(
            "{}: no DICOM images found ({looked} files looked at; only DICOM Part 10 files with `DICM` at byte 128 are read)",
            path.display()
        )));
    }
    let place = path.display().to_string();
    let (uid, note) = assemble::choose_series(&instances, series, &place)?;
    let mut warnings: Vec<String> = note.into_iter().collect();
    let (chosen, chosen_sources): (Vec<_>, Vec<_>) = instances
        .into_iter()
        .zip(kept)
        .filter(|(i, _)| i.series_uid == uid)
        .unzip();
    let chosen: Vec<header::Instance> = chosen
        .into_iter()
        .enumerate()
        .map(|(index, mut i)| {
            i.frames.iter_mut().for_each(|f| f.instance = index);
            i
        })
        .collect();
    let mut transfer_syntaxes: Vec<String> =
        chosen.iter().map(|i| i.transfer_syntax.clone()).collect();
    transfer_syntaxes.sort();
    transfer_syntaxes.dedup();
    let volume = assemble::assemble(&chosen, &chosen_sources, &mut warnings)?;
    Ok(DicomSeries {
        slices: volume.dims[2],
        volume,
        series_uid: uid,
        transfer_syntaxes,
        warnings,
    })
}
