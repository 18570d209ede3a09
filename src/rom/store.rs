//! The work directory of a training: every finished full solve (and derivative) kept on disk,
//! one file each, written atomically, so that a stopped training resumes where it was; and the
//! merge of the shards' directories (`facetwin rom merge`). Native only.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::format::{InputSpec, Provenance};
use crate::files::write_atomically as write_atomic;
use crate::{Error, Result};

/// What a store's snapshots were solved for; a store made for another set-up is refused.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct Manifest {
    inputs: Vec<(String, String, f64, f64)>,
    model: String,
    scenario: String,
}

impl Manifest {
    fn new(inputs: &[InputSpec], provenance: &Provenance) -> Self {
        Manifest {
            inputs: inputs
                .iter()
                .map(|i| (i.name.clone(), i.unit.clone(), i.min, i.max))
                .collect(),
            model: provenance.model.clone(),
            scenario: provenance.scenario.clone(),
        }
    }
}

/// A work directory of finished snapshots, one file per input point, written atomically.
#[derive(Clone, Debug)]
pub struct SnapshotStore {
    dir: PathBuf,
}

const SNAPSHOT_MAGIC: [u8; 8] = *b"FTSNAP01";
/// The folder of the derivative snapshots (same file format, derivatives for values).
const SLOPES: &str = "slopes";

impl SnapshotStore {
    /// Opens (or creates) the work directory `dir` for this set-up.
    pub fn open(dir: &Path, inputs: &[InputSpec], provenance: &Provenance) -> Result<Self> {
        std::fs::create_dir_all(dir.join("snapshots")).map_err(|e| Error::io(dir, e))?;
        let manifest_path = dir.join("manifest.json");
        let manifest = Manifest::new(inputs, provenance);
        if manifest_path.exists() {
            let text = std::fs::read(&manifest_path).map_err(|e| Error::io(&manifest_path, e))?;
            let found: Manifest = serde_json::from_slice(&text).map_err(|e| {
                Error::Invalid(format!(
                    "{}: not a training manifest: {e}",
                    manifest_path.display()
                ))
            })?;
            if found != manifest {
                return Err(Error::Invalid(format!(
                    "{} was made for another training set-up (inputs, model or scenario differ): use a new work directory",
                    dir.display()
                )));
            }
        } else {
            let text = serde_json::to_vec_pretty(&manifest)
                .map_err(|e| Error::Invalid(format!("cannot write the manifest: {e}")))?;
            write_atomic(&manifest_path, &text)?;
        }
        Ok(SnapshotStore {
            dir: dir.to_path_buf(),
        })
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The file of the snapshot at `x`: the inputs' f64 bit patterns, so equal points share it.
    pub fn path_for(&self, x: &[f64]) -> PathBuf {
        let key: Vec<String> = x.iter().map(|v| format!("{:016x}", v.to_bits())).collect();
        self.dir
            .join("snapshots")
            .join(format!("{}.snap", key.join("_")))
    }

    /// The stored snapshot at `x`, if any.
    pub fn load(&self, x: &[f64]) -> Result<Option<Vec<f64>>> {
        let path = self.path_for(x);
        match std::fs::read(&path) {
            Ok(bytes) => decode_snapshot(&bytes, x).map(Some).map_err(|why| {
                Error::Invalid(format!(
                    "{}: {why}; delete it to solve again",
                    path.display()
                ))
            }),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
            Err(e) => Err(Error::io(path, e)),
        }
    }

    /// Stores the snapshot at `x` (temp file, then rename).
    pub fn save(&self, x: &[f64], values: &[f64]) -> Result<()> {
        write_atomic(&self.path_for(x), &encode_snapshot(x, values))
    }

    /// The stored derivative `du/dx` (mm per input unit, skin) at `x`, if any.
    pub fn load_slope(&self, x: &[f64]) -> Result<Option<Vec<f64>>> {
        let path = self.slope_path_for(x);
        match std::fs::read(&path) {
            Ok(bytes) => decode_snapshot(&bytes, x).map(Some).map_err(|why| {
                Error::Invalid(format!(
                    "{}: {why}; delete it to compute it again",
                    path.display()
                ))
            }),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
            Err(e) => Err(Error::io(path, e)),
        }
    }

    /// Stores the derivative at `x` (temp file, then rename), beside the snapshots.
    pub fn save_slope(&self, x: &[f64], values: &[f64]) -> Result<()> {
        let path = self.slope_path_for(x);
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        }
        write_atomic(&path, &encode_snapshot(x, values))
    }

    fn slope_path_for(&self, x: &[f64]) -> PathBuf {
        let snapshot = self.path_for(x);
        let name = snapshot.file_name().unwrap_or_default().to_owned();
        self.dir.join(SLOPES).join(name)
    }

    /// The snapshot files in the store.
    pub fn snapshot_files(&self) -> Result<Vec<PathBuf>> {
        let dir = self.dir.join("snapshots");
        let mut files = Vec::new();
        for entry in std::fs::read_dir(&dir).map_err(|e| Error::io(&dir, e))? {
            let path = entry.map_err(|e| Error::io(&dir, e))?.path();
            if path.extension().is_some_and(|e| e == "snap") {
                files.push(path);
            }
        }
        files.sort();
        Ok(files)
    }
}

fn encode_snapshot(x: &[f64], values: &[f64]) -> Vec<u8> {
    let mut out = Vec::with_capacity(24 + 8 * (x.len() + values.len()) + 4);
    out.extend_from_slice(&SNAPSHOT_MAGIC);
    out.extend_from_slice(&(x.len() as u64).to_le_bytes());
    out.extend_from_slice(&(values.len() as u64).to_le_bytes());
    for v in x.iter().chain(values) {
        out.extend_from_slice(&v.to_le_bytes());
    }
    let crc = crc32fast::hash(&out);
    out.extend_from_slice(&crc.to_le_bytes());
    out
}

fn decode_snapshot(bytes: &[u8], x: &[f64]) -> std::result::Result<Vec<f64>, String> {
    if bytes.len() < 28 || bytes[..8] != SNAPSHOT_MAGIC {
        return Err("not a facetwin snapshot file".into());
    }
    let body = bytes.len() - 4;
    let crc = u32::from_le_bytes([
        bytes[body],
        bytes[body + 1],
        bytes[body + 2],
        bytes[body + 3],
    ]);
    if crc != crc32fast::hash(&bytes[..body]) {
        return Err("checksum mismatch (damaged file)".into());
    }
    let word = |i: usize| {
        let mut b = [0u8; 8];
        b.copy_from_slice(&bytes[i..i + 8]);
        b
    };
    let inputs = u64::from_le_bytes(word(8)) as usize;
    let values = u64::from_le_bytes(word(16)) as usize;
    let expected = inputs
        .checked_add(values)
        .and_then(|c| c.checked_mul(8))
        .and_then(|c| c.checked_add(28));
    if expected != Some(bytes.len()) {
        return Err("length does not match its counts".into());
    }
    let floats: Vec<f64> = (0..inputs + values)
        .map(|i| f64::from_le_bytes(word(24 + 8 * i)))
        .collect();
    if inputs != x.len()
        || floats[..inputs]
            .iter()
            .zip(x)
            .any(|(a, b)| a.to_bits() != b.to_bits())
    {
        return Err("solved for other inputs than its name says".into());
    }
    Ok(floats[inputs..].to_vec())
}

/// Copies into `target` every snapshot of the `shards` work directories it lacks (each checked
/// on the way). Returns the number copied.
pub fn merge_stores(target: &SnapshotStore, shards: &[PathBuf]) -> Result<usize> {
    let mut copied = 0;
    for dir in shards {
        copied += merge_folder(dir, &target.dir, "snapshots", true)?;
        copied += merge_folder(dir, &target.dir, SLOPES, false)?;
    }
    Ok(copied)
}

/// Copies the `.snap` files of `shard/folder` that `target/folder` lacks; a missing folder is
/// an error only when `required`.
fn merge_folder(shard: &Path, target: &Path, folder: &str, required: bool) -> Result<usize> {
    let from = shard.join(folder);
    if !required && !from.is_dir() {
        return Ok(0);
    }
    let to = target.join(folder);
    std::fs::create_dir_all(&to).map_err(|e| Error::io(&to, e))?;
    let mut copied = 0;
    let entries = std::fs::read_dir(&from).map_err(|e| Error::io(&from, e))?;
    for entry in entries {
        let path = entry.map_err(|e| Error::io(&from, e))?.path();
        if path.extension().is_none_or(|e| e != "snap") {
            continue;
        }
        let Some(name) = path.file_name() else {
            continue;
        };
        let destination = to.join(name);
        if destination.exists() {
            continue;
        }
        let bytes = std::fs::read(&path).map_err(|e| Error::io(&path, e))?;
        if bytes.len() < 28 || bytes[..8] != SNAPSHOT_MAGIC {
            return Err(Error::Invalid(format!(
                "{}: not a facetwin snapshot file",
                path.display()
            )));
        }
        write_atomic(&destination, &bytes)?;
        copied += 1;
    }
    Ok(copied)
}
