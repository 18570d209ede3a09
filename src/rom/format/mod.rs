//! The `.ftr` file: one reduced order model of the face's skin, read by the native binary and by
//! the browser (this module has no native-only dependency).
//!
//! # Layout, format version 1
//!
//! All integers and floats little-endian. Offsets in bytes from the start of the file.
//!
//! ```text
//! offset   size        field
//! 0        8           magic  89 'F' 'T' 'R' 0D 0A 1A 0A   (PNG style: catches text-mode mangling)
//! 8        4           format version, u32 (= 1)
//! 12       4           flags, u32 (= 0, reserved)
//! 16       8           file length in bytes, u64, including the checksum
//! 24       4           H = header length in bytes, u32
//! 28       4           S = number of sections, u32
//! 32       H           header: UTF-8 JSON of `RomHeader` (inputs, tolerance, validation, provenance,
//!                      names of regions, landmarks and threads, mode encoding and its error bound,
//!                      interpolation kind)
//! D        24 * S      section directory, D = 32 + H rounded up to a multiple of 8; per entry:
//!                        0  4  tag, 4 ASCII bytes
//!                        4  4  element size in bytes, u32
//!                        8  8  offset of the section from the start of the file, u64 (multiple of 8)
//!                        16 8  length of the section in bytes, u64 (multiple of the element size)
//! ...                  sections, each at its offset, zero padding between them
//! L - 4    4           CRC-32 (IEEE, crc32fast) of bytes [0, L - 4)
//! ```
//!
//! Sections (n skin vertices, t triangles, k modes, s interpolation samples, d inputs):
//!
//! ```text
//! tag   type  count            content
//! NODE  u64   n                the model's node number of each skin vertex
//! VPOS  f32   3n               rest positions, mm, x y z per vertex
//! TRIS  u32   3t               triangles, 0-based vertex indices, counter-clockwise from outside
//! REGN  u16   n                region label per vertex, an index into header.regions
//! UVS0  f32   2n               texture coordinates, one per vertex (optional)
//! UVCI  u32   3t               per triangle corner, an index into UVCT (optional, with UVCT
//!                              and UVS0: a texture atlas with seams)
//! UVCT  f32   2u               the corners' texture coordinates, u pairs (optional, with UVCI)
//! TJPG  u8    any              texture image, the JPEG file's bytes unchanged (optional)
//! LMRK  u32   landmarks        vertex index of each landmark named in header.landmarks
//! THRO  u32   threads + 1      start of each thread's points in THRP, then the total (optional)
//! THRP  f32   3 * points       thread paths (polylines), rest positions, mm (optional)
//! MEAN  f32   3n               mean displacement, mm
//! MSCL  f32   k                per-mode scale: mode value = scale * stored integer (1 for f32)
//! MODE  i8 / i16 / f32  k*3n   modes, mode after mode, x y z per vertex (header.modes.encoding)
//! IKNT  f64   s*d              interpolation samples in input units, sample after sample
//! ICOF  f64   s*k              reduced coordinates at each sample, sample after sample
//! ISLP  f64   s*d*k            their derivatives per unit of each input (Hermite kinds only)
//! ```
//!
//! Texture seams: one UV per vertex cannot show a texture atlas whose charts meet along an edge
//! (a triangle across it would interpolate across the whole atlas), so a textured ROM may give
//! each triangle corner its own UV (UVCI, UVCT). The displacement stays per vertex (MEAN, MODE):
//! a renderer splits each vertex into one copy per distinct corner UV and gives every copy its
//! vertex's displacement ([`Skin::render_mesh`]). UVS0 stays the per-vertex UVs, for readers
//! that predate the corner UVs (they ignore the unknown tags and draw the seam smeared).
//!
//! A reader ignores sections with unknown tags (later minor additions); any change to the meaning
//! of a known field bumps the format version. The displacement at inputs x is
//! `mean + sum_k a_k(x) * scale_k * MODE_k`, with `a_k` interpolated from `ICOF` over `IKNT`.
//!
//! Decoding never panics: a short, corrupted or inconsistent file is a [`RomError`].

use serde::{Deserialize, Serialize};

use super::RomError;

mod codec;
mod validate;

pub use codec::{decode, encode, read_preamble, Preamble};

#[cfg(target_endian = "big")]
compile_error!(
    "the .ftr arrays are read as little-endian memory: big-endian hosts are not supported"
);

/// The first 8 bytes of every `.ftr` file.
pub const MAGIC: [u8; 8] = [0x89, b'F', b'T', b'R', 0x0D, 0x0A, 0x1A, 0x0A];
/// The format version this build writes and reads.
pub const FORMAT_VERSION: u32 = 1;

const FIXED_HEADER_LEN: usize = 32;
const DIRECTORY_ENTRY_LEN: usize = 24;
const CHECKSUM_LEN: usize = 4;

/// One input (slider) of the model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct InputSpec {
    /// Identifier used on the command line (`--set NAME=VALUE`) and in the page.
    pub name: String,
    /// Unit of the values, e.g. "N" or "mm".
    pub unit: String,
    /// Lower end of the trained range.
    pub min: f64,
    /// Upper end of the trained range.
    pub max: f64,
    /// The value the page starts with.
    pub default: f64,
}

/// Why training stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    /// The max error over all held-out samples and skin nodes is below the tolerance.
    ToleranceMet,
    /// The budget of full-order solves is spent before the tolerance was met.
    BudgetSpent,
    /// Not trained by the greedy loop (a synthetic fixture, say).
    NotTrained,
}

/// How well the ROM reproduces full-order solves it was not built from.
///
/// A trained ROM (`kind` [`ValidationKind::LatinHypercube`]) states its errors on a seeded
/// random set of inputs (`samples` of them, a Latin hypercube over the input ranges drawn from
/// `seed`) that the greedy choice of training points never sees: the training stops on them
/// and the file states them. Files without `kind` state them on the held-out points of the
/// training plan, which the greedy loop chose among ([`ValidationKind::PlanHeldOut`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ValidationReport {
    /// Largest displacement error (Euclidean, per node) over all validation samples and skin
    /// nodes, mm: the ROM's stated error. The largest of `samples` random inputs: a fresh input
    /// exceeds it with a probability of about 1 / (samples + 1).
    pub max_error_mm: f64,
    /// 95th percentile of the per-node errors pooled over all validation samples, mm.
    pub p95_error_mm: f64,
    /// Held-out points of the training plan the greedy loop chose the next training point from
    /// (with `kind` plan_held_out, also the points the errors above are measured on).
    pub held_out_samples: u32,
    /// Full-order solves used in training (training and held-out together; the random
    /// validation set's solves are counted in `samples`).
    pub training_solves: u32,
    pub stop_reason: StopReason,
    /// Which inputs the errors above are measured on. Default (files without it): the
    /// training plan's held-out points.
    #[serde(default, skip_serializing_if = "ValidationKind::is_plan_held_out")]
    pub kind: ValidationKind,
    /// Random validation inputs the errors above rest on (0 with `kind` plan_held_out).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub samples: u32,
    /// Seed of the random validation inputs (the same seed, inputs and count give the same
    /// inputs); none with `kind` plan_held_out.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    /// Largest error on the plan's held-out points at the end of training, mm: what steered the
    /// greedy choice, not an estimate of the error elsewhere (biased low: the worst held-out
    /// points were moved into training). None with `kind` plan_held_out (it is `max_error_mm`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub held_out_max_error_mm: Option<f64>,
}

impl ValidationReport {
    /// The report of a ROM not trained by the greedy loop (a synthetic fixture, say): no
    /// errors measured.
    pub fn not_trained() -> Self {
        ValidationReport {
            max_error_mm: 0.0,
            p95_error_mm: 0.0,
            held_out_samples: 0,
            training_solves: 0,
            stop_reason: StopReason::NotTrained,
            kind: ValidationKind::PlanHeldOut,
            samples: 0,
            seed: None,
            held_out_max_error_mm: None,
        }
    }
}

fn is_zero(n: &u32) -> bool {
    *n == 0
}

/// The inputs a [`ValidationReport`] measures its errors on.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ValidationKind {
    /// The held-out points of the training plan (the greedy loop chose among them).
    #[default]
    PlanHeldOut,
    /// A seeded Latin hypercube over the input ranges (one sample in each of `samples` slices
    /// of equal probability of every input; a thread force's density crowded towards 0 N as
    /// the training plan's, other inputs uniform), independent of the training's choices.
    LatinHypercube,
}

impl ValidationKind {
    fn is_plan_held_out(&self) -> bool {
        *self == ValidationKind::PlanHeldOut
    }
}

/// Where the ROM comes from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    /// The face model (name or file and its checksum).
    pub model: String,
    /// The clinical scenario the inputs drive.
    pub scenario: String,
    /// The facetwin version that wrote the file.
    pub tool_version: String,
    /// Creation time, ISO 8601 UTC.
    pub created_utc: String,
    /// Only when the user asked for it: the file leaves the hospital with the page.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub patient: Option<String>,
}

/// How the modes are stored.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ModeEncoding {
    /// 8-bit integers times a per-mode scale.
    I8,
    /// 16-bit integers times a per-mode scale.
    I16,
    /// Plain f32 (scale 1).
    F32,
}

impl ModeEncoding {
    fn element_size(self) -> usize {
        match self {
            ModeEncoding::I8 => 1,
            ModeEncoding::I16 => 2,
            ModeEncoding::F32 => 4,
        }
    }
}

/// The header's description of the modes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModesInfo {
    pub count: u32,
    pub encoding: ModeEncoding,
    /// Upper bound of the displacement error (per node, Euclidean, mm) that storing the modes
    /// quantized adds, over the trained input range. Kept below a tenth of the tolerance.
    pub quantization_bound_mm: f64,
    /// Fraction of the snapshots' variance (POD energy) the kept modes capture (1 if unknown).
    pub energy_captured: f64,
}

/// How the reduced coordinates are interpolated over the inputs.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InterpolationKind {
    /// One input: cubic spline with not-a-knot ends (a parabola for 3 samples, a line for 2).
    CubicSplineNotAKnot,
    /// One input: the same spline over `w = ln(1 + s / scale) / ln(1 + 1 / scale)`, `s` the
    /// input scaled to [0, 1]: for a response that stiffens (soft tissue pulled by a thread
    /// moves less and less per newton), which is close to linear in `w`. The trainer picks
    /// `scale` on its held-out solves. JSON: `{"cubic_spline_log_warped": {"scale": 0.05}}`.
    CubicSplineLogWarped { scale: f64 },
    /// One input: piecewise cubic Hermite through the values and the slopes at the samples
    /// (section `ISLP`, derivatives of the reduced coordinates per unit of input, from load
    /// sensitivities of the full model). Fourth-order accurate between samples with half the
    /// samples a value-only spline needs. JSON: `"cubic_hermite"`.
    CubicHermite,
    /// The Hermite cubic over the log-warped input of [`Self::CubicSplineLogWarped`] (slopes
    /// carried through the warp by the chain rule). JSON:
    /// `{"cubic_hermite_log_warped": {"scale": 0.05}}`.
    CubicHermiteLogWarped { scale: f64 },
    /// Any number of inputs: polyharmonic cubic radial basis functions `r^3` with a linear
    /// polynomial tail, on inputs scaled to [0, 1].
    RbfCubicLinear,
    /// The same RBF over every input log-warped as in [`Self::CubicSplineLogWarped`] (one
    /// `scale` for all): thread forces each stiffen the tissue, so the response is closer to
    /// linear in the warped forces. JSON: `{"rbf_cubic_linear_log_warped": {"scale": 0.1}}`.
    RbfCubicLinearLogWarped { scale: f64 },
    /// Any number of inputs: the cubic RBF of [`Self::RbfCubicLinear`] through the values and
    /// the gradients at the samples (section `ISLP`: per sample, input after input, the
    /// derivatives of the reduced coordinates per unit of that input, from load sensitivities of
    /// the full model). JSON: `"rbf_cubic_hermite"`.
    RbfCubicHermite,
    /// The Hermite RBF over the log-warped inputs of [`Self::RbfCubicLinearLogWarped`]. JSON:
    /// `{"rbf_cubic_hermite_log_warped": {"scale": 0.1}}`.
    RbfCubicHermiteLogWarped { scale: f64 },
}

impl InterpolationKind {
    /// Whether the kind is a radial basis function interpolant (any number of inputs).
    pub fn is_rbf(self) -> bool {
        matches!(
            self,
            InterpolationKind::RbfCubicLinear
                | InterpolationKind::RbfCubicLinearLogWarped { .. }
                | InterpolationKind::RbfCubicHermite
                | InterpolationKind::RbfCubicHermiteLogWarped { .. }
        )
    }

    /// Whether the kind interpolates slopes as well as values (section `ISLP`).
    pub fn has_slopes(self) -> bool {
        matches!(
            self,
            InterpolationKind::CubicHermite
                | InterpolationKind::CubicHermiteLogWarped { .. }
                | InterpolationKind::RbfCubicHermite
                | InterpolationKind::RbfCubicHermiteLogWarped { .. }
        )
    }
}

/// The JSON header.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RomHeader {
    pub inputs: Vec<InputSpec>,
    /// The accuracy the ROM was trained for (max displacement error per node), mm.
    pub tolerance_mm: f64,
    pub validation: ValidationReport,
    pub provenance: Provenance,
    /// Region names; `Skin::region_labels` index into this list.
    pub regions: Vec<String>,
    /// Landmark names; `Skin::landmark_vertices` gives their vertices in the same order.
    pub landmarks: Vec<String>,
    /// Thread names; `Skin::thread_paths` gives their polylines in the same order.
    pub threads: Vec<String>,
    pub modes: ModesInfo,
    pub interpolation: InterpolationKind,
}

/// The skin surface the ROM predicts.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Skin {
    /// The model's node number of each vertex.
    pub node_ids: Vec<u64>,
    /// Rest positions, mm.
    pub positions: Vec<[f32; 3]>,
    pub triangles: Vec<[u32; 3]>,
    /// Region label per vertex (index into `RomHeader::regions`).
    pub region_labels: Vec<u16>,
    pub uvs: Option<Vec<[f32; 2]>>,
    /// Texture coordinates per triangle corner, where the atlas has seams (needs `uvs`).
    pub corner_uvs: Option<CornerUvs>,
    /// The texture as the JPEG file's bytes.
    pub texture_jpeg: Option<Vec<u8>>,
    /// Vertex of each landmark (names in `RomHeader::landmarks`).
    pub landmark_vertices: Vec<u32>,
    /// Rest polylines of the threads, mm (names in `RomHeader::threads`).
    pub thread_paths: Vec<Vec<[f32; 3]>>,
}

impl Skin {
    pub fn vertex_count(&self) -> usize {
        self.positions.len()
    }
}

/// Texture coordinates per triangle corner: `table[indices[t][c]]` is the UV of corner `c` of
/// triangle `t` (same convention as `Skin::uvs`: v runs down from the image's top row).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CornerUvs {
    pub indices: Vec<[u32; 3]>,
    pub table: Vec<[f32; 2]>,
}

/// The stored modes: `value = scales[k] * data[k * 3n + j]`.
#[derive(Clone, Debug, PartialEq)]
pub enum ModeData {
    I8(Vec<i8>),
    I16(Vec<i16>),
    F32(Vec<f32>),
}

impl ModeData {
    pub fn encoding(&self) -> ModeEncoding {
        match self {
            ModeData::I8(_) => ModeEncoding::I8,
            ModeData::I16(_) => ModeEncoding::I16,
            ModeData::F32(_) => ModeEncoding::F32,
        }
    }

    pub fn len(&self) -> usize {
        match self {
            ModeData::I8(v) => v.len(),
            ModeData::I16(v) => v.len(),
            ModeData::F32(v) => v.len(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The stored value at `index` without its scale.
    pub fn raw(&self, index: usize) -> f32 {
        match self {
            ModeData::I8(v) => v[index] as f32,
            ModeData::I16(v) => v[index] as f32,
            ModeData::F32(v) => v[index],
        }
    }

    fn as_bytes(&self) -> &[u8] {
        match self {
            ModeData::I8(v) => bytemuck::cast_slice(v),
            ModeData::I16(v) => bytemuck::cast_slice(v),
            ModeData::F32(v) => bytemuck::cast_slice(v),
        }
    }
}

/// The modes and their scales.
#[derive(Clone, Debug, PartialEq)]
pub struct Modes {
    /// One scale per mode.
    pub scales: Vec<f32>,
    /// `count * 3n` values, mode after mode.
    pub data: ModeData,
}

impl Modes {
    pub fn count(&self) -> usize {
        self.scales.len()
    }

    /// Mode `k` at flat index `j` (vertex `j / 3`, component `j % 3`), dequantized.
    pub fn value(&self, k: usize, j: usize, vertex_count: usize) -> f32 {
        self.scales[k] * self.data.raw(k * 3 * vertex_count + j)
    }
}

/// The samples the reduced coordinates are interpolated from.
#[derive(Clone, Debug, PartialEq)]
pub struct InterpolationData {
    /// `samples * inputs` input values (input units), sample after sample.
    pub samples: Vec<f64>,
    /// `samples * modes` reduced coordinates, sample after sample.
    pub coordinates: Vec<f64>,
    /// Hermite kinds only (else empty): `samples * modes` derivatives of the reduced
    /// coordinates per unit of the input (per N for a force), sample after sample.
    pub slopes: Vec<f64>,
}

impl InterpolationData {
    pub fn sample_count(&self, input_count: usize) -> usize {
        self.samples.len().checked_div(input_count).unwrap_or(0)
    }
}

/// A whole `.ftr` file in memory.
#[derive(Clone, Debug, PartialEq)]
pub struct RomFile {
    pub header: RomHeader,
    pub skin: Skin,
    /// Mean displacement, mm, x y z per vertex.
    pub mean: Vec<f32>,
    pub modes: Modes,
    pub interpolation: InterpolationData,
}

impl RomFile {
    pub fn vertex_count(&self) -> usize {
        self.skin.vertex_count()
    }

    pub fn input_count(&self) -> usize {
        self.header.inputs.len()
    }

    pub fn mode_count(&self) -> usize {
        self.modes.count()
    }

    /// Checks every count, index and value that the evaluator and the page rely on.
    pub fn validate(&self) -> Result<(), RomError> {
        validate::validate_header(&self.header)?;
        validate::validate_skin(&self.header, &self.skin)?;
        validate::validate_reduced(self)
    }
}
