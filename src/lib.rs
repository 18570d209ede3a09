//! facetwin: a patient-specific digital twin of the facial soft tissue.
//!
//! The modules follow the data flow (see `ARCHITECTURE.md`):
//!
//! ```text
//! imaging -> model -> register -> fem -> scenario -> rom -> web
//! ```
//!
//! * [`mesh`]: the shared geometric types (volume meshes, surfaces, landmarks) every stage passes on.
//! * `imaging`: reading patient data (NIfTI, DICOM, OBJ/STL/PLY, landmarks) and extracting surfaces.
//! * `model`: the generic layered hexahedral face model.
//! * `register`: fitting the generic model to a patient, mesh repair and quality reports.
//! * `fem`: the nonlinear finite element solver (materials, elements, Newton, linear algebra, `.inp`).
//! * `scenario`: clinical scenarios (threads, gravity, paralysis, bone moves, muscles) and sweeps.
//! * [`rom`]: the reduced order model; its file format and evaluator are shared with the browser.
//! * `server`: the local HTTP server of `facetwin serve` (page, API over a workspace, jobs).
//! * `web`: the WebAssembly page (wgpu renderer, sliders); compiled only for `wasm32`.
//!
//! Units everywhere: millimetres, newtons, megapascals (N/mm²), tonnes per mm³ for density and
//! seconds, a consistent set; user-facing text also gives kPa where that is the clinical habit.

pub mod error;
#[cfg(not(target_arch = "wasm32"))]
pub mod files;
pub mod mesh;
pub mod rom;

#[cfg(not(target_arch = "wasm32"))]
pub mod app;
#[cfg(not(target_arch = "wasm32"))]
pub mod cli;
#[cfg(not(target_arch = "wasm32"))]
pub mod fem;
#[cfg(not(target_arch = "wasm32"))]
pub mod imaging;
#[cfg(not(target_arch = "wasm32"))]
pub mod model;
#[cfg(not(target_arch = "wasm32"))]
pub mod register;
#[cfg(not(target_arch = "wasm32"))]
pub mod scenario;
#[cfg(not(target_arch = "wasm32"))]
pub mod server;

#[cfg(target_arch = "wasm32")]
pub mod web;

pub use error::{Error, Result};
