//! Stage 3: fitting the generic model to a patient (landmarks, thin-plate splines, surface and
//! image registration), mesh repair and the quality report.
//!
//! * [`tps`]: thin-plate spline warps from landmark pairs.
//! * [`align`]: similarity fits, principal axes and trimmed ICP with scaling.
//! * [`orientation`]: the start without landmarks: the face's orientation searched and scored.
//! * [`landmarks`]: automatic facial landmarks on the patient's skin, each with a confidence.
//! * [`surface`]: elastic surface registration and the harmonic extension to the inner nodes.
//! * [`bone`]: bone-attached nodes paired with the bone along their own column (ray casts).
//! * [`fascia`]: the deep fascia along a column, the CT's fat-to-muscle rise (`fascia_held`).
//! * [`bspline`]: cubic B-spline free-form image registration (mean squares or Mattes MI).
//! * [`repair`]: Jacobians at corners and Gauss points, untangling of bad elements.
//! * [`qa`]: the fit's quality report and its VTU.
//! * [`reference`](mod@reference): the model voxelised into HU-like values (model-to-CT image registration).
//! * [`image_fit`]: the image-based alternative: the reference volume registered to the CT.
//! * [`fit`]: the entry, `fit::fit`.
//! * [`closest`]: closest points and first ray crossings on triangulated surfaces (a bounding volume
//!   hierarchy).
//!
//! Units: mm throughout.

pub mod align;
pub mod bone;
pub mod bspline;
pub mod closest;
pub mod fascia;
pub mod fit;
pub mod image_fit;
pub mod landmarks;
pub mod orientation;
pub mod qa;
pub mod reference;
pub mod repair;
pub mod surface;
pub mod tps;
mod vec;

#[cfg(test)]
mod test_support;
