//! Type checks of uploaded files: the extension says what the file claims to be and the first
//! bytes must agree, so that a page cannot drop an arbitrary program or a mislabelled file into a
//! patient's case.

use std::io::Read;
use std::path::Path;

/// The file types a case accepts, by name ending.
pub const ACCEPTED: &[&str] = &[
    ".nii", ".nii.gz", ".dcm", ".obj", ".mtl", ".stl", ".ply", ".json", ".ljson", ".ftr", ".png",
    ".jpg", ".jpeg", ".zip",
];

const FTR_MAGIC: &[u8] = &[0x89, b'F', b'T', b'R', 0x0D, 0x0A, 0x1A, 0x0A];
/// JSON files (scenarios, landmarks, models) are parsed whole; past this they are refused.
const MAX_JSON_BYTES: u64 = 256 << 20;

/// Checks the file at `path` (complete, `size` bytes) against what its `name` claims.
pub fn check_type(name: &str, path: &Path, size: u64) -> Result<(), String> {
    let lower = name.to_ascii_lowercase();
    let Some(kind) = ACCEPTED
        .iter()
        .filter(|e| lower.ends_with(**e))
        .max_by_key(|e| e.len())
    else {
        return Err(format!(
            "'{name}': not a file type a case takes (accepted: {})",
            ACCEPTED.join(", ")
        ));
    };
    let head = read_head(path, 512).map_err(|e| format!("cannot read the upload back: {e}"))?;
    let ok = match *kind {
        ".nii" => is_nifti1(&head),
        ".nii.gz" => head.starts_with(&[0x1f, 0x8b]),
        ".dcm" => head.get(128..132) == Some(b"DICM"),
        ".zip" => head.starts_with(b"PK\x03\x04"), // a zipped DICOM series, read as a CT
        ".obj" | ".mtl" => is_text(&head),
        ".stl" => head.starts_with(b"solid") && is_text(&head) || is_binary_stl(&head, size),
        ".ply" => head.starts_with(b"ply"),
        ".ftr" => head.starts_with(FTR_MAGIC),
        ".png" => head.starts_with(&[0x89, b'P', b'N', b'G']),
        ".jpg" | ".jpeg" => head.starts_with(&[0xff, 0xd8, 0xff]),
        _ => return check_json(name, path, size),
    };
    if ok {
        Ok(())
    } else {
        Err(format!(
            "'{name}': the content is not a {kind} file (its first bytes do not match)"
        ))
    }
}

fn read_head(path: &Path, length: usize) -> std::io::Result<Vec<u8>> {
    let mut head = Vec::with_capacity(length);
    std::fs::File::open(path)?
        .take(length as u64)
        .read_to_end(&mut head)?;
    Ok(head)
}

/// NIfTI-1 single file: header size 348 (either byte order) and magic `n+1\0` at byte 344.
fn is_nifti1(head: &[u8]) -> bool {
    let size = head.get(0..4);
    let sizes = [348u32.to_le_bytes(), 348u32.to_be_bytes()];
    size.is_some_and(|s| sizes.iter().any(|x| x == s)) && head.get(344..348) == Some(b"n+1\0")
}

fn is_text(head: &[u8]) -> bool {
    !head.contains(&0)
        && match std::str::from_utf8(head) {
            Ok(_) => true,
            // The head may cut a multi-byte character at its end.
            Err(e) => e.valid_up_to() + 4 > head.len(),
        }
}

/// A binary STL: 80-byte header, triangle count, 50 bytes per triangle, nothing else.
fn is_binary_stl(head: &[u8], size: u64) -> bool {
    let Some(count) = head.get(80..84) else {
        return false;
    };
    let count = u32::from_le_bytes([count[0], count[1], count[2], count[3]]) as u64;
    size == 84 + 50 * count
}

fn check_json(name: &str, path: &Path, size: u64) -> Result<(), String> {
    if size > MAX_JSON_BYTES {
        return Err(format!(
            "'{name}': {size} bytes is too large for a JSON file (at most {MAX_JSON_BYTES})"
        ));
    }
    let text = std::fs::read(path).map_err(|e| format!("cannot read the upload back: {e}"))?;
    serde_json::from_slice::<serde::de::IgnoredAny>(&text)
        .map(|_| ())
        .map_err(|e| format!("'{name}': not valid JSON: {e}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check(name: &str, bytes: &[u8]) -> Result<(), String> {
        let path =
            std::env::temp_dir().join(format!("facetwin-upload-{}-{name}", std::process::id()));
        std::fs::write(&path, bytes).unwrap();
        let outcome = check_type(name, &path, bytes.len() as u64);
        let _ = std::fs::remove_file(&path);
        outcome
    }

    #[test]
    fn content_must_match_the_name() {
        assert!(check("skin.obj", b"# scan\nv 0 0 0\n").is_ok());
        assert!(check("skin.obj", b"\x7fELF\0\0\0").is_err());
        assert!(check("landmarks.mrk.json", br#"{"markups": []}"#).is_ok());
        assert!(check("landmarks.mrk.json", b"{not json").is_err());
        assert!(check("program.exe", b"MZ").is_err());
        assert!(check("face.ply", b"ply\nformat ascii 1.0\n").is_ok());
        let mut stl = vec![0u8; 84 + 50];
        stl[80] = 1;
        assert!(check("face.stl", &stl).is_ok());
        assert!(check("face.stl", &stl[..100]).is_err());
        let mut nifti = vec![0u8; 352];
        nifti[0..4].copy_from_slice(&348u32.to_le_bytes());
        nifti[344..348].copy_from_slice(b"n+1\0");
        assert!(check("ct.nii", &nifti).is_ok());
        assert!(check("ct.nii", &[0u8; 352]).is_err());
        assert!(check("ct.nii.gz", &[0x1f, 0x8b, 8, 0]).is_ok());
        assert!(check("ct_series.zip", b"PK\x03\x04\x14\0").is_ok());
        assert!(check("ct_series.zip", b"MZ\0\0").is_err());
    }
}
