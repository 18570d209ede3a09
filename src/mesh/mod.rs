//! Shared geometric types, passed from stage to stage: the volume mesh of the face (hexahedra and
//! wedges with named node and element sets), triangulated surfaces and named landmarks.
//!
//! Conventions: positions in millimetres, in the patient's RAS frame once fitted (the generic model
//! states its own frame). Indices are 0-based `u32` into the arrays; the ids are the external
//! numbers (of an `.inp` file, say) kept so that outputs speak the user's numbering.

mod image;
mod region;
mod surface;
pub mod vec3;
mod volume;

pub use image::{ImageVolume, VoxelData};
pub use region::ScannedRegion;
pub use surface::{Landmarks, Texture, TriSurface};
pub use volume::{Element, ElementKind, VolumeMesh, MAX_ELEMENT_NODES};

/// A point or vector in millimetres.
pub type Vec3 = [f64; 3];

#[cfg(not(target_arch = "wasm32"))]
pub mod face_model;
pub mod material;
pub mod quality;

#[cfg(not(target_arch = "wasm32"))]
pub use face_model::FaceModel;
pub use quality::{ElementQuality, QualityReport};
