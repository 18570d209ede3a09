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
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ValidationReport {
    /// Largest displacement error (Euclidean, per node) over all held-out samples and skin nodes, mm.
    pub max_error_mm: f64,
    /// 95th percentile of the per-node errors pooled over all held-out samples, mm.
    pub p95_error_mm: f64,
    /// Number of held-out samples the errors are measured on.
    pub held_out_samples: u32,
    /// Full-order solves used in training (training and held-out together).
    pub training_solves: u32,
    pub stop_reason: StopReason,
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
        validate_header(&self.header)?;
        validate_skin(&self.header, &self.skin)?;
        validate_reduced(self)
    }
}

fn inconsistent(message: impl Into<String>) -> RomError {
    RomError::Inconsistent(message.into())
}

fn validate_header(header: &RomHeader) -> Result<(), RomError> {
    if header.inputs.is_empty() {
        return Err(inconsistent("the header lists no inputs"));
    }
    for (i, input) in header.inputs.iter().enumerate() {
        let ordered = input.min.is_finite() && input.max.is_finite() && input.min < input.max;
        if !ordered {
            return Err(inconsistent(format!(
                "input {i} ({}) has range [{}, {}]: min must be finite and below max",
                input.name, input.min, input.max
            )));
        }
        if !(input.min <= input.default && input.default <= input.max) {
            return Err(inconsistent(format!(
                "input {i} ({}) has default {} outside its range [{}, {}]",
                input.name, input.default, input.min, input.max
            )));
        }
        if header.inputs[..i].iter().any(|o| o.name == input.name) {
            return Err(inconsistent(format!(
                "input name {} appears twice",
                input.name
            )));
        }
    }
    let one_input = !header.interpolation.is_rbf();
    if header.inputs.len() > 1 && one_input {
        return Err(inconsistent(format!(
            "the cubic spline interpolates one input, the header lists {}",
            header.inputs.len()
        )));
    }
    if let InterpolationKind::CubicSplineLogWarped { scale }
    | InterpolationKind::CubicHermiteLogWarped { scale }
    | InterpolationKind::RbfCubicLinearLogWarped { scale }
    | InterpolationKind::RbfCubicHermiteLogWarped { scale } = header.interpolation
    {
        if !(scale.is_finite() && scale > 0.0) {
            return Err(inconsistent(format!(
                "the log warp's scale is {scale}: it must be positive"
            )));
        }
    }
    let tolerance = header.tolerance_mm;
    if !(tolerance.is_finite() && tolerance > 0.0) {
        return Err(inconsistent(format!(
            "tolerance_mm is {tolerance}: it must be positive"
        )));
    }
    Ok(())
}

fn validate_skin(header: &RomHeader, skin: &Skin) -> Result<(), RomError> {
    let n = skin.positions.len();
    if n == 0 {
        return Err(inconsistent("the skin has no vertices"));
    }
    if u32::try_from(n).is_err() {
        return Err(inconsistent(format!(
            "the skin has {n} vertices, more than u32 indices allow"
        )));
    }
    check_len("node numbers (NODE)", skin.node_ids.len(), n)?;
    check_len("region labels (REGN)", skin.region_labels.len(), n)?;
    if let Some(uvs) = &skin.uvs {
        check_len("texture coordinates (UVS0)", uvs.len(), n)?;
        check_finite("texture coordinates (UVS0)", uvs.as_flattened())?;
    }
    if let Some(corners) = &skin.corner_uvs {
        validate_corner_uvs(skin, corners)?;
    }
    check_finite("vertex positions (VPOS)", skin.positions.as_flattened())?;
    if let Some(t) = skin
        .triangles
        .iter()
        .position(|t| t.iter().any(|&v| v as usize >= n))
    {
        return Err(inconsistent(format!(
            "triangle {t} refers to vertex {:?}, the skin has {n} vertices",
            skin.triangles[t]
        )));
    }
    let regions = header.regions.len();
    if let Some(v) = skin
        .region_labels
        .iter()
        .position(|&r| r as usize >= regions)
    {
        return Err(inconsistent(format!(
            "vertex {v} has region label {}, the header names {regions} regions",
            skin.region_labels[v]
        )));
    }
    check_len(
        "landmark vertices (LMRK)",
        skin.landmark_vertices.len(),
        header.landmarks.len(),
    )?;
    if let Some(l) = skin.landmark_vertices.iter().position(|&v| v as usize >= n) {
        return Err(inconsistent(format!(
            "landmark {} is at vertex {}, the skin has {n} vertices",
            header.landmarks[l], skin.landmark_vertices[l]
        )));
    }
    check_len(
        "thread paths (THRO)",
        skin.thread_paths.len(),
        header.threads.len(),
    )?;
    for (path, name) in skin.thread_paths.iter().zip(&header.threads) {
        check_finite(&format!("thread path {name} (THRP)"), path.as_flattened())?;
    }
    Ok(())
}

fn validate_corner_uvs(skin: &Skin, corners: &CornerUvs) -> Result<(), RomError> {
    // The per-vertex UVs are what older readers (and the glTF export) use: keep them required.
    if skin.uvs.is_none() {
        return Err(inconsistent(
            "corner texture coordinates (UVCI, UVCT) without per-vertex ones (UVS0)",
        ));
    }
    check_len(
        "corner texture coordinate indices (UVCI), triangles",
        corners.indices.len(),
        skin.triangles.len(),
    )?;
    check_finite(
        "corner texture coordinates (UVCT)",
        corners.table.as_flattened(),
    )?;
    let u = corners.table.len();
    if let Some(t) = corners
        .indices
        .iter()
        .position(|c| c.iter().any(|&i| i as usize >= u))
    {
        return Err(inconsistent(format!(
            "corner texture coordinate indices (UVCI) of triangle {t} are {:?}, the table (UVCT) has {u} coordinates",
            corners.indices[t]
        )));
    }
    Ok(())
}

fn validate_reduced(rom: &RomFile) -> Result<(), RomError> {
    let header = &rom.header;
    let n3 = 3 * rom.skin.positions.len();
    let k = rom.modes.scales.len();
    let d = header.inputs.len();
    check_len("mean displacement (MEAN)", rom.mean.len(), n3)?;
    check_finite("mean displacement (MEAN)", &rom.mean)?;
    check_len("header modes.count", header.modes.count as usize, k)?;
    if header.modes.encoding != rom.modes.data.encoding() {
        return Err(inconsistent(format!(
            "the header says the modes are {:?}, the data are {:?}",
            header.modes.encoding,
            rom.modes.data.encoding()
        )));
    }
    check_finite("mode scales (MSCL)", &rom.modes.scales)?;
    let expected = k
        .checked_mul(n3)
        .ok_or_else(|| inconsistent("mode count overflows"))?;
    check_len("modes (MODE)", rom.modes.data.len(), expected)?;
    if let ModeData::F32(values) = &rom.modes.data {
        check_finite("modes (MODE)", values)?;
    }
    let samples = &rom.interpolation.samples;
    if samples.is_empty() || samples.len() % d != 0 {
        return Err(inconsistent(format!(
            "{} interpolation sample values (IKNT) is not a positive multiple of {d} inputs",
            samples.len()
        )));
    }
    check_finite("interpolation samples (IKNT)", samples)?;
    let s = samples.len() / d;
    let coefficients = s
        .checked_mul(k)
        .ok_or_else(|| inconsistent("sample count overflows"))?;
    check_len(
        "reduced coordinates (ICOF)",
        rom.interpolation.coordinates.len(),
        coefficients,
    )?;
    check_finite("reduced coordinates (ICOF)", &rom.interpolation.coordinates)?;
    let slopes = &rom.interpolation.slopes;
    if header.interpolation.has_slopes() {
        // One derivative per input at every sample.
        let derivatives = coefficients
            .checked_mul(d)
            .ok_or_else(|| inconsistent("slope count overflows"))?;
        check_len(
            "slopes of the reduced coordinates (ISLP)",
            slopes.len(),
            derivatives,
        )?;
        check_finite("slopes of the reduced coordinates (ISLP)", slopes)?;
    } else if !slopes.is_empty() {
        return Err(inconsistent(format!(
            "slopes (ISLP) given for the {:?} interpolation, which uses none",
            header.interpolation
        )));
    }
    let bound = header.modes.quantization_bound_mm;
    if !(bound.is_finite() && bound >= 0.0) {
        return Err(inconsistent(format!("quantization_bound_mm is {bound}")));
    }
    Ok(())
}

fn check_len(what: &str, found: usize, expected: usize) -> Result<(), RomError> {
    if found == expected {
        Ok(())
    } else {
        Err(inconsistent(format!(
            "{what}: {found} values where {expected} are expected"
        )))
    }
}

fn check_finite<T: Into<f64> + Copy>(what: &str, values: &[T]) -> Result<(), RomError> {
    match values.iter().position(|v| !(*v).into().is_finite()) {
        None => Ok(()),
        Some(i) => Err(inconsistent(format!("{what}: value {i} is not finite"))),
    }
}

// ---------------------------------------------------------------------------------------------
// Encoding

struct Section<'a> {
    tag: [u8; 4],
    element_size: usize,
    bytes: std::borrow::Cow<'a, [u8]>,
}

impl<'a> Section<'a> {
    fn borrowed<T: bytemuck::Pod>(tag: &[u8; 4], values: &'a [T]) -> Self {
        Section {
            tag: *tag,
            element_size: std::mem::size_of::<T>(),
            bytes: std::borrow::Cow::Borrowed(bytemuck::cast_slice(values)),
        }
    }

    fn owned<T: bytemuck::Pod>(tag: &[u8; 4], values: Vec<T>) -> Section<'static> {
        Section {
            tag: *tag,
            element_size: std::mem::size_of::<T>(),
            bytes: std::borrow::Cow::Owned(bytemuck::cast_slice(&values).to_vec()),
        }
    }
}

fn sections(rom: &RomFile) -> Vec<Section<'_>> {
    let skin = &rom.skin;
    let mut out = vec![
        Section::borrowed(b"NODE", &skin.node_ids),
        Section::borrowed(b"VPOS", skin.positions.as_flattened()),
        Section::borrowed(b"TRIS", skin.triangles.as_flattened()),
        Section::borrowed(b"REGN", &skin.region_labels),
    ];
    if let Some(uvs) = &skin.uvs {
        out.push(Section::borrowed(b"UVS0", uvs.as_flattened()));
    }
    if let Some(corners) = &skin.corner_uvs {
        out.push(Section::borrowed(b"UVCI", corners.indices.as_flattened()));
        out.push(Section::borrowed(b"UVCT", corners.table.as_flattened()));
    }
    if let Some(jpeg) = &skin.texture_jpeg {
        out.push(Section::borrowed(b"TJPG", jpeg));
    }
    out.push(Section::borrowed(b"LMRK", &skin.landmark_vertices));
    if !skin.thread_paths.is_empty() {
        let mut offsets = vec![0u32];
        let mut points = Vec::new();
        for path in &skin.thread_paths {
            points.extend_from_slice(path.as_flattened());
            offsets.push((points.len() / 3) as u32);
        }
        out.push(Section::owned(b"THRO", offsets));
        out.push(Section::owned(b"THRP", points));
    }
    out.push(Section::borrowed(b"MEAN", &rom.mean));
    out.push(Section::borrowed(b"MSCL", &rom.modes.scales));
    out.push(Section {
        tag: *b"MODE",
        element_size: rom.modes.data.encoding().element_size(),
        bytes: std::borrow::Cow::Borrowed(rom.modes.data.as_bytes()),
    });
    out.push(Section::borrowed(b"IKNT", &rom.interpolation.samples));
    out.push(Section::borrowed(b"ICOF", &rom.interpolation.coordinates));
    if !rom.interpolation.slopes.is_empty() {
        out.push(Section::borrowed(b"ISLP", &rom.interpolation.slopes));
    }
    out
}

fn align8(offset: usize) -> usize {
    offset.div_ceil(8) * 8
}

/// Writes a ROM to bytes (after checking it with [`RomFile::validate`]).
pub fn encode(rom: &RomFile) -> Result<Vec<u8>, RomError> {
    rom.validate()?;
    let header = serde_json::to_vec(&rom.header)
        .map_err(|e| RomError::Header(format!("cannot write the header: {e}")))?;
    let sections = sections(rom);
    let directory_offset = align8(FIXED_HEADER_LEN + header.len());
    let mut offset = align8(directory_offset + DIRECTORY_ENTRY_LEN * sections.len());
    let mut placed = Vec::with_capacity(sections.len());
    for section in &sections {
        placed.push(offset);
        offset = align8(offset + section.bytes.len());
    }
    let file_len = offset + CHECKSUM_LEN;

    let mut out = Vec::with_capacity(file_len);
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    out.extend_from_slice(&0u32.to_le_bytes());
    out.extend_from_slice(&(file_len as u64).to_le_bytes());
    out.extend_from_slice(&(header.len() as u32).to_le_bytes());
    out.extend_from_slice(&(sections.len() as u32).to_le_bytes());
    out.extend_from_slice(&header);
    out.resize(directory_offset, 0);
    for (section, &at) in sections.iter().zip(&placed) {
        out.extend_from_slice(&section.tag);
        out.extend_from_slice(&(section.element_size as u32).to_le_bytes());
        out.extend_from_slice(&(at as u64).to_le_bytes());
        out.extend_from_slice(&(section.bytes.len() as u64).to_le_bytes());
    }
    for (section, &at) in sections.iter().zip(&placed) {
        out.resize(at, 0);
        out.extend_from_slice(&section.bytes);
    }
    out.resize(offset, 0);
    let checksum = crc32fast::hash(&out);
    out.extend_from_slice(&checksum.to_le_bytes());
    debug_assert_eq!(out.len(), file_len);
    Ok(out)
}

// ---------------------------------------------------------------------------------------------
// Decoding

fn read_u32(bytes: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([bytes[at], bytes[at + 1], bytes[at + 2], bytes[at + 3]])
}

fn read_u64(bytes: &[u8], at: usize) -> u64 {
    let mut b = [0u8; 8];
    b.copy_from_slice(&bytes[at..at + 8]);
    u64::from_le_bytes(b)
}

/// The fixed part of a file, readable without decoding the rest (for `rom info` on a damaged file).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Preamble {
    pub version: u32,
    pub file_len: u64,
    pub header_len: u32,
    pub section_count: u32,
}

/// Checks magic, version, length and checksum.
pub fn read_preamble(bytes: &[u8]) -> Result<Preamble, RomError> {
    if bytes.len() < MAGIC.len() || bytes[..MAGIC.len()] != MAGIC {
        return Err(RomError::BadMagic);
    }
    let minimum = FIXED_HEADER_LEN + CHECKSUM_LEN;
    if bytes.len() < minimum {
        return Err(RomError::Truncated {
            expected: minimum as u64,
            actual: bytes.len() as u64,
        });
    }
    let version = read_u32(bytes, 8);
    if version != FORMAT_VERSION {
        return Err(RomError::UnsupportedVersion {
            found: version,
            supported: FORMAT_VERSION,
        });
    }
    let file_len = read_u64(bytes, 16);
    if file_len != bytes.len() as u64 {
        return Err(if file_len > bytes.len() as u64 {
            RomError::Truncated {
                expected: file_len,
                actual: bytes.len() as u64,
            }
        } else {
            RomError::TrailingBytes {
                expected: file_len,
                actual: bytes.len() as u64,
            }
        });
    }
    let body = bytes.len() - CHECKSUM_LEN;
    let stored = read_u32(bytes, body);
    let computed = crc32fast::hash(&bytes[..body]);
    if stored != computed {
        return Err(RomError::Checksum { stored, computed });
    }
    Ok(Preamble {
        version,
        file_len,
        header_len: read_u32(bytes, 24),
        section_count: read_u32(bytes, 28),
    })
}

struct Directory<'a> {
    bytes: &'a [u8],
    entries: Vec<([u8; 4], usize, usize, usize)>,
}

impl<'a> Directory<'a> {
    fn read(bytes: &'a [u8], preamble: &Preamble) -> Result<Self, RomError> {
        let body = bytes.len() - CHECKSUM_LEN;
        let header_end = FIXED_HEADER_LEN as u64 + preamble.header_len as u64;
        let directory_offset = header_end.div_ceil(8) * 8;
        let directory_end =
            directory_offset + DIRECTORY_ENTRY_LEN as u64 * preamble.section_count as u64;
        if directory_end > body as u64 {
            return Err(inconsistent(format!(
                "header ({} bytes) and section directory ({} sections) run past the end of the data ({body} bytes)",
                preamble.header_len, preamble.section_count
            )));
        }
        let mut entries: Vec<([u8; 4], usize, usize, usize)> = Vec::new();
        for i in 0..preamble.section_count as usize {
            let at = directory_offset as usize + i * DIRECTORY_ENTRY_LEN;
            let tag = [bytes[at], bytes[at + 1], bytes[at + 2], bytes[at + 3]];
            let element_size = read_u32(bytes, at + 4) as u64;
            let offset = read_u64(bytes, at + 8);
            let len = read_u64(bytes, at + 16);
            let name = tag_name(&tag);
            let end = offset.checked_add(len);
            if offset < directory_end || end.is_none_or(|e| e > body as u64) {
                return Err(inconsistent(format!(
                    "section {name} at bytes {offset}..+{len} lies outside the data area {directory_end}..{body}"
                )));
            }
            if offset % 8 != 0 || element_size == 0 || element_size > 8 || len % element_size != 0 {
                return Err(inconsistent(format!(
                    "section {name}: offset {offset}, element size {element_size}, length {len} are not aligned"
                )));
            }
            if entries.iter().any(|e| e.0 == tag) {
                return Err(inconsistent(format!("section {name} appears twice")));
            }
            entries.push((tag, element_size as usize, offset as usize, len as usize));
        }
        Ok(Directory { bytes, entries })
    }

    fn find(&self, tag: &[u8; 4]) -> Option<&([u8; 4], usize, usize, usize)> {
        self.entries.iter().find(|e| &e.0 == tag)
    }

    fn optional<T: bytemuck::Pod>(&self, tag: &[u8; 4]) -> Result<Option<Vec<T>>, RomError> {
        let Some(&(_, element_size, offset, len)) = self.find(tag) else {
            return Ok(None);
        };
        if element_size != std::mem::size_of::<T>() {
            return Err(inconsistent(format!(
                "section {} has elements of {element_size} bytes, {} expected",
                tag_name(tag),
                std::mem::size_of::<T>()
            )));
        }
        // The caller's buffer may have any alignment: copy rather than cast in place.
        let mut values = vec![T::zeroed(); len / element_size];
        bytemuck::cast_slice_mut::<T, u8>(&mut values)
            .copy_from_slice(&self.bytes[offset..offset + len]);
        Ok(Some(values))
    }

    fn required<T: bytemuck::Pod>(&self, tag: &[u8; 4]) -> Result<Vec<T>, RomError> {
        self.optional(tag)?.ok_or_else(|| {
            inconsistent(format!("the required section {} is missing", tag_name(tag)))
        })
    }

    fn element_size(&self, tag: &[u8; 4]) -> Option<usize> {
        self.find(tag).map(|e| e.1)
    }
}

fn tag_name(tag: &[u8; 4]) -> String {
    tag.iter()
        .map(|&b| {
            if b.is_ascii_graphic() || b == b' ' {
                b as char
            } else {
                '?'
            }
        })
        .collect()
}

fn triples<T: Copy + Default>(what: &str, flat: Vec<T>) -> Result<Vec<[T; 3]>, RomError> {
    if flat.len() % 3 != 0 {
        return Err(inconsistent(format!(
            "{what}: {} values is not a multiple of 3",
            flat.len()
        )));
    }
    Ok(flat.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect())
}

fn read_threads(directory: &Directory, names: usize) -> Result<Vec<Vec<[f32; 3]>>, RomError> {
    let offsets: Vec<u32> = directory.optional(b"THRO")?.unwrap_or_else(|| vec![0]);
    let points = triples(
        "thread points (THRP)",
        directory.optional::<f32>(b"THRP")?.unwrap_or_default(),
    )?;
    if offsets.len() != names + 1 {
        return Err(inconsistent(format!(
            "thread offsets (THRO): {} values for {names} threads, {} expected",
            offsets.len(),
            names + 1
        )));
    }
    let ordered = offsets.windows(2).all(|w| w[0] <= w[1]);
    if offsets[0] != 0 || !ordered || *offsets.last().unwrap_or(&0) as usize != points.len() {
        return Err(inconsistent(format!(
            "thread offsets (THRO) {offsets:?} do not split {} thread points",
            points.len()
        )));
    }
    Ok(offsets
        .windows(2)
        .map(|w| points[w[0] as usize..w[1] as usize].to_vec())
        .collect())
}

fn pairs(what: &str, flat: Vec<f32>) -> Result<Vec<[f32; 2]>, RomError> {
    if flat.len() % 2 != 0 {
        return Err(inconsistent(format!(
            "{what}: {} values is not a multiple of 2",
            flat.len()
        )));
    }
    Ok(flat.chunks_exact(2).map(|c| [c[0], c[1]]).collect())
}

fn read_uvs(directory: &Directory) -> Result<Option<Vec<[f32; 2]>>, RomError> {
    directory
        .optional::<f32>(b"UVS0")?
        .map(|flat| pairs("texture coordinates (UVS0)", flat))
        .transpose()
}

/// UVCI and UVCT come together; either alone is a damaged file, not an untextured one.
fn read_corner_uvs(directory: &Directory) -> Result<Option<CornerUvs>, RomError> {
    let indices = directory.optional::<u32>(b"UVCI")?;
    let table = directory.optional::<f32>(b"UVCT")?;
    match (indices, table) {
        (None, None) => Ok(None),
        (Some(indices), Some(table)) => Ok(Some(CornerUvs {
            indices: triples("corner texture coordinate indices (UVCI)", indices)?,
            table: pairs("corner texture coordinates (UVCT)", table)?,
        })),
        (Some(_), None) => Err(inconsistent(
            "section UVCI (corner texture coordinate indices) without its table UVCT",
        )),
        (None, Some(_)) => Err(inconsistent(
            "section UVCT (corner texture coordinates) without its indices UVCI",
        )),
    }
}

fn read_modes(directory: &Directory, encoding: ModeEncoding) -> Result<ModeData, RomError> {
    let found = directory.element_size(b"MODE");
    if found.is_some_and(|size| size != encoding.element_size()) {
        return Err(inconsistent(format!(
            "the header says the modes are {encoding:?}, section MODE has {}-byte elements",
            found.unwrap_or(0)
        )));
    }
    Ok(match encoding {
        ModeEncoding::I8 => ModeData::I8(directory.required(b"MODE")?),
        ModeEncoding::I16 => ModeData::I16(directory.required(b"MODE")?),
        ModeEncoding::F32 => ModeData::F32(directory.required(b"MODE")?),
    })
}

/// Reads a ROM from bytes. Never panics: every defect is a [`RomError`] that says what is wrong.
pub fn decode(bytes: &[u8]) -> Result<RomFile, RomError> {
    let preamble = read_preamble(bytes)?;
    let directory = Directory::read(bytes, &preamble)?;
    let header_bytes = &bytes[FIXED_HEADER_LEN..FIXED_HEADER_LEN + preamble.header_len as usize];
    let header: RomHeader = serde_json::from_slice(header_bytes)
        .map_err(|e| RomError::Header(format!("the JSON header cannot be read: {e}")))?;
    let skin = Skin {
        node_ids: directory.required(b"NODE")?,
        positions: triples("vertex positions (VPOS)", directory.required(b"VPOS")?)?,
        triangles: triples("triangles (TRIS)", directory.required(b"TRIS")?)?,
        region_labels: directory.required(b"REGN")?,
        uvs: read_uvs(&directory)?,
        corner_uvs: read_corner_uvs(&directory)?,
        texture_jpeg: directory.optional(b"TJPG")?,
        landmark_vertices: directory.required(b"LMRK")?,
        thread_paths: read_threads(&directory, header.threads.len())?,
    };
    let modes = Modes {
        scales: directory.required(b"MSCL")?,
        data: read_modes(&directory, header.modes.encoding)?,
    };
    let rom = RomFile {
        mean: directory.required(b"MEAN")?,
        modes,
        interpolation: InterpolationData {
            samples: directory.required(b"IKNT")?,
            coordinates: directory.required(b"ICOF")?,
            slopes: directory.optional(b"ISLP")?.unwrap_or_default(),
        },
        header,
        skin,
    };
    rom.validate()?;
    Ok(rom)
}
