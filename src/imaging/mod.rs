//! Stage 1: patient data in. Volumes (NIfTI, DICOM series), surfaces (OBJ, STL, PLY), landmarks
//! (3D Slicer `.mrk.json`, menpo `.ljson`) and surfaces extracted from volumes (marching cubes).

pub mod components;
pub mod decimate;
pub mod dicom;
pub mod landmarks_io;
pub mod marching_cubes;
pub mod nifti;
pub mod samples;
pub mod smooth;
pub mod surface_io;
pub mod volume;

pub use dicom::{read_dicom, read_dicom_series};
pub use landmarks_io::{read_landmarks, read_ljson, read_slicer_markups, write_slicer_markups};
pub use marching_cubes::extract_isosurface;
pub use nifti::{read_nifti, read_nifti_volume, write_nifti};
pub use surface_io::{check_surface, read_scan, read_surface, write_surface, SurfaceReport, Units};
pub use volume::{read_volume, read_volume_series};

pub use crate::files::write_atomically as write_atomic;

/// The skin's iso-value on a CT (HU): between air (-1000) and fat (-100), the usual choice for
/// the skin surface (soft tissue windows put the air-to-skin edge at -500 to -200).
pub const SKIN_HU: f64 = -300.0;

/// The bone's iso-value on a CT (HU): above muscle and blood (+40 to +80) and cartilage (about
/// +100), below cortical bone (+700 and more); thin bone shows lower (partial volume).
pub const BONE_HU: f64 = 300.0;
