//! One entry point for every CT the commands and the server take: a NIfTI file, or a DICOM
//! folder, DICOMDIR, zip or multi-frame file. The volume is in HU (as stored in NIfTI; rescaled
//! for DICOM) and RAS mm (NIfTI's sform/qform; DICOM's LPS converted).

use std::path::Path;

use crate::mesh::ImageVolume;
use crate::Result;

/// Reads the volume at `path`; for DICOM, the CT series with the most slices. Warnings (several
/// series, a SliceThickness that disagrees with the positions) go to stderr, naming the path.
pub fn read_volume(path: impl AsRef<Path>) -> Result<ImageVolume> {
    read_volume_series(path, None)
}

/// [`read_volume`] with the DICOM series given by its SeriesInstanceUID (`None`: the CT with
/// the most slices); ignored for a NIfTI file.
pub fn read_volume_series(path: impl AsRef<Path>, series: Option<&str>) -> Result<ImageVolume> {
    let path = path.as_ref();
    if is_nifti(path) {
        return super::read_nifti_volume(path);
    }
    let read = super::dicom::read_dicom(path, series)?;
    for w in &read.warnings {
        eprintln!("warning: {}: {w}", path.display());
    }
    Ok(read.volume)
}

/// A file named `.nii`/`.nii.gz`/`.hdr`/`.img`, or any file that is neither a zip nor a DICOM
/// Part 10 file (the NIfTI reader then says what it found).
fn is_nifti(path: &Path) -> bool {
    let name = path.to_string_lossy().to_ascii_lowercase();
    if [".nii", ".nii.gz", ".hdr", ".img"]
        .iter()
        .any(|e| name.ends_with(e))
    {
        return true;
    }
    if path.is_dir() {
        return false;
    }
    let mut head = [0u8; 132];
    let n = std::fs::File::open(path)
        .and_then(|mut f| std::io::Read::read(&mut f, &mut head))
        .unwrap_or(0);
    let zip = n >= 4 && &head[..4] == b"PK\x03\x04";
    let dicom = n == 132 && &head[128..132] == b"DICM";
    !(zip || dicom)
}
