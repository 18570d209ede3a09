//! The reduced order model: its file format (`.ftr`) and evaluator, compiled into both the native
//! binary and the WebAssembly app, and (native only) its training.
//!
//! * [`format`](mod@format): the `.ftr` layout, [`encode`] and [`decode`].
//! * [`eval`]: the [`Evaluator`] the page calls on every slider move.
//! * [`interp`]: interpolation of the reduced coordinates over the inputs.
//! * [`render_mesh`]: the skin as a renderer draws it, vertices split at texture seams.
//! * [`quantize`]: storing the modes in 8 or 16 bits with a proven error bound.
//! * [`fixture`]: a small synthetic ROM for tests of the page and the command line.
//! * `pod`, `train` (native only): POD by thin SVD and greedy training over a snapshot source;
//!   `train_sweep`: one input, greedy choice among the states of one continuation sweep;
//!   `plan`: the fixed plan of points the multi-input training solves;
//!   `store`: the work directory of finished solves, and the merge of shards.
//! * `fe_source` (native only): the snapshot source of real training, FE solves of a scenario.
//! * `gltf` (native only): the ROM's face as glTF 2.0 with the modes as morph targets.

pub mod eval;
pub mod fixture;
pub mod format;
pub mod interp;
pub mod quantize;
pub mod render_mesh;

#[cfg(not(target_arch = "wasm32"))]
pub mod fe_source;
#[cfg(not(target_arch = "wasm32"))]
pub mod gltf;
#[cfg(not(target_arch = "wasm32"))]
pub mod plan;
#[cfg(not(target_arch = "wasm32"))]
pub mod pod;
#[cfg(not(target_arch = "wasm32"))]
pub mod seam;
#[cfg(not(target_arch = "wasm32"))]
pub mod shard;
#[cfg(not(target_arch = "wasm32"))]
pub mod store;
#[cfg(not(target_arch = "wasm32"))]
pub mod train;
#[cfg(not(target_arch = "wasm32"))]
pub mod train_sweep;
pub use eval::{Clamp, EvalReport, Evaluator};
pub use format::{
    decode, encode, CornerUvs, InputSpec, InterpolationData, InterpolationKind, ModeData,
    ModeEncoding, Modes, ModesInfo, Provenance, RomFile, RomHeader, Skin, StopReason,
    ValidationReport, FORMAT_VERSION, MAGIC,
};

/// Why a ROM file cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RomError {
    /// Not a facetwin ROM file, a file cut short, a bad checksum, or a version this build cannot read.
    #[error("{0}")]
    Format(String),
    /// The first bytes are not the `.ftr` magic number.
    #[error("not a facetwin ROM file (.ftr): the first 8 bytes are not the .ftr magic number")]
    BadMagic,
    /// The file was written by another format version.
    #[error("ROM format version {found}, this facetwin reads version {supported}: use the facetwin that wrote it, or retrain")]
    UnsupportedVersion { found: u32, supported: u32 },
    /// The file is shorter than it says.
    #[error("ROM file truncated: {actual} bytes, {expected} expected (an interrupted download or copy?)")]
    Truncated { expected: u64, actual: u64 },
    /// The file is longer than it says.
    #[error(
        "ROM file has {actual} bytes, its header says {expected}: trailing bytes after the end"
    )]
    TrailingBytes { expected: u64, actual: u64 },
    /// The CRC-32 over the file does not match.
    #[error("ROM file corrupted: checksum {computed:08x}, the file says {stored:08x}")]
    Checksum { stored: u32, computed: u32 },
    /// The JSON header cannot be read or written.
    #[error("ROM header: {0}")]
    Header(String),
    /// Counts, indices or values that do not fit together.
    #[error("ROM file inconsistent: {0}")]
    Inconsistent(String),
    /// The interpolation samples cannot be interpolated (repeated or degenerate points).
    #[error("ROM interpolation: {0}")]
    Degenerate(String),
    /// A call with arguments that do not fit the ROM (wrong number of inputs, output too short).
    #[error("{0}")]
    Usage(String),
}
