//! Where the DICOM files come from: a folder (read recursively), a DICOMDIR (its image records),
//! a `.zip` (its entries, in memory) or one file.
//!
//! Only Part 10 files are taken (128-byte preamble then `DICM`); other files are skipped and
//! counted, so a folder may hold notes, thumbnails or a DICOMDIR beside the images.

use std::io::{Cursor, Read};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use dicom_dictionary_std::tags;
use dicom_object::file::ReadPreamble;
use dicom_object::{DefaultDicomObject, OpenFileOptions};

use crate::{Error, Result};

/// One DICOM file to read: on disk, or an entry of a zip held in memory.
#[derive(Clone, Debug)]
pub enum Source {
    File(PathBuf),
    Zipped {
        archive: PathBuf,
        entry: String,
        bytes: Arc<Vec<u8>>,
    },
}

impl Source {
    /// The name errors give: the path, or `archive.zip!entry`.
    pub fn name(&self) -> String {
        match self {
            Source::File(p) => p.display().to_string(),
            Source::Zipped { archive, entry, .. } => format!("{}!{entry}", archive.display()),
        }
    }

    /// Parses the file; `header_only` stops before the pixel data.
    pub fn open(&self, header_only: bool) -> Result<DefaultDicomObject> {
        // Reading stops at the pixel data: what follows it is not needed.
        let options = || {
            if header_only {
                OpenFileOptions::new().read_until(tags::PIXEL_DATA)
            } else {
                OpenFileOptions::new().read_to(tags::PIXEL_DATA)
            }
        };
        let parsed = match self {
            Source::File(p) => options().open_file(p),
            Source::Zipped { bytes, .. } => options()
                .read_preamble(ReadPreamble::Always)
                .from_reader(Cursor::new(bytes.as_slice())),
        };
        let error = match parsed {
            Ok(object) => return Ok(object),
            Err(e) => e,
        };
        // Some real files carry padding after the pixel data (megabytes of zeros) that the
        // parser takes for elements: read again without it.
        if !header_only {
            let bytes = match self {
                Source::File(p) => std::fs::read(p).map_err(|e| Error::io(p, e))?,
                Source::Zipped { bytes, .. } => bytes.as_ref().clone(),
            };
            if let Some(end) = end_of_pixel_data(&bytes) {
                if let Ok(object) = options()
                    .read_preamble(ReadPreamble::Always)
                    .from_reader(Cursor::new(&bytes[..end]))
                {
                    return Ok(object);
                }
            }
        }
        Err(Error::Invalid(format!(
            "{}: not a readable DICOM file ({error}); check that the file is complete, convert an unknown transfer syntax with `gdcmconv --raw IN OUT` (GDCM), or leave the file out",
            self.name()
        )))
    }
}

/// The end of the last Pixel Data element of defined length (little endian, explicit or
/// implicit VR) that fits in the file, when data follow it.
fn end_of_pixel_data(bytes: &[u8]) -> Option<usize> {
    let tag = [0xE0, 0x7F, 0x10, 0x00];
    let u32_at = |o: usize| {
        bytes
            .get(o..o + 4)
            .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize)
    };
    let ends = bytes.windows(4).enumerate().filter(|(_, w)| *w == tag);
    let ends = ends.filter_map(|(at, _)| {
        let explicit = matches!(bytes.get(at + 4..at + 6), Some(b"OW" | b"OB"));
        let (len, start) = if explicit {
            (u32_at(at + 8)?, at + 12)
        } else {
            (u32_at(at + 4)?, at + 8)
        };
        (len != 0xFFFF_FFFF && start + len < bytes.len()).then_some(start + len)
    });
    ends.max()
}

/// The DICOM files at `path`, and how many files were looked at.
pub fn gather(path: &Path) -> Result<(Vec<Source>, usize)> {
    if path.is_dir() {
        let mut files = Vec::new();
        walk(path, &mut files)?;
        files.sort();
        let looked = files.len();
        let mut sources = Vec::new();
        for f in files {
            if is_part10(&read_head(&f)?) {
                sources.push(Source::File(f));
            }
        }
        return Ok((sources, looked));
    }
    let head = read_head(path)?;
    if head.starts_with(b"PK\x03\x04") {
        return zip_entries(path);
    }
    if !is_part10(&head) {
        return Err(Error::Invalid(format!(
            "{}: neither a DICOM file (no `DICM` at byte 128), a DICOMDIR, a zip nor a folder; give a DICOM folder, DICOMDIR or zip, or a NIfTI file (.nii, .nii.gz)",
            path.display()
        )));
    }
    let object = Source::File(path.to_path_buf()).open(true)?;
    if object.get(tags::DIRECTORY_RECORD_SEQUENCE).is_some() {
        return dicomdir_files(path, &object);
    }
    Ok((vec![Source::File(path.to_path_buf())], 1))
}

fn walk(dir: &Path, out: &mut Vec<PathBuf>) -> Result<()> {
    for entry in std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))? {
        let p = entry.map_err(|e| Error::io(dir, e))?.path();
        if p.is_dir() {
            walk(&p, out)?;
        } else if p.is_file() {
            out.push(p);
        }
    }
    Ok(())
}

fn read_head(path: &Path) -> Result<Vec<u8>> {
    let mut head = Vec::with_capacity(132);
    std::fs::File::open(path)
        .and_then(|f| f.take(132).read_to_end(&mut head))
        .map_err(|e| Error::io(path, e))?;
    Ok(head)
}

fn is_part10(head: &[u8]) -> bool {
    head.len() >= 132 && &head[128..132] == b"DICM"
}

/// The image files a DICOMDIR names (ReferencedFileID, relative to the DICOMDIR's folder).
fn dicomdir_files(path: &Path, dir: &DefaultDicomObject) -> Result<(Vec<Source>, usize)> {
    let base = path.parent().unwrap_or(Path::new("."));
    let records = dir
        .get(tags::DIRECTORY_RECORD_SEQUENCE)
        .and_then(|e| e.items())
        .unwrap_or(&[]);
    let mut sources = Vec::new();
    for record in records {
        let Some(id) = record.get(tags::REFERENCED_FILE_ID) else {
            continue;
        };
        let parts = id.to_multi_str().map_err(|e| {
            Error::Invalid(format!(
                "{}: a ReferencedFileID that is not text ({e})",
                path.display()
            ))
        })?;
        let mut file = base.to_path_buf();
        for part in parts.iter() {
            file.push(part.trim());
        }
        if !file.is_file() {
            return Err(Error::Invalid(format!(
                "{}: names {} which does not exist; copy the whole medium (the DICOMDIR and its folders)",
                path.display(),
                file.display()
            )));
        }
        sources.push(Source::File(file));
    }
    let looked = sources.len();
    Ok((sources, looked))
}

/// The Part 10 entries of a zip, read into memory (folders inside the archive included).
fn zip_entries(path: &Path) -> Result<(Vec<Source>, usize)> {
    let bad = |e: String| {
        Error::Invalid(format!(
            "{}: not a readable zip ({e}); zip the DICOM folder again (`zip -r series.zip DIR`)",
            path.display()
        ))
    };
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let mut archive = zip::ZipArchive::new(file).map_err(|e| bad(e.to_string()))?;
    let archive_path = Arc::new(path.to_path_buf());
    let mut sources = Vec::new();
    let mut looked = 0;
    for i in 0..archive.len() {
        let mut entry = archive.by_index(i).map_err(|e| bad(e.to_string()))?;
        if !entry.is_file() {
            continue;
        }
        looked += 1;
        let name = entry.name().to_string();
        let mut bytes = Vec::with_capacity(entry.size() as usize);
        entry
            .read_to_end(&mut bytes)
            .map_err(|e| bad(format!("entry {name}: {e}")))?;
        if is_part10(&bytes) {
            sources.push(Source::Zipped {
                archive: archive_path.as_ref().clone(),
                entry: name,
                bytes: Arc::new(bytes),
            });
        }
    }
    sources.sort_by_key(|s| s.name());
    Ok((sources, looked))
}
