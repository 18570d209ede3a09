//! The archives the registries serve: gzip streams and tar files (ustar), read and written with
//! no more than the fetch needs.

use super::*;

pub(super) fn gzip(bytes: &[u8]) -> Result<Vec<u8>> {
    use std::io::Write;
    let mut enc = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::new(6));
    enc.write_all(bytes)
        .and_then(|_| enc.finish())
        .map_err(|e| Error::Invalid(format!("gzip: {e}")))
}

/// Gunzips `bytes` (a .tgz, a .tar.gz, an .inv3).
pub fn gunzip(bytes: &[u8], what: &str) -> Result<Vec<u8>> {
    let mut out = Vec::new();
    flate2::read::MultiGzDecoder::new(bytes)
        .read_to_end(&mut out)
        .map_err(|e| Error::Invalid(format!("{what}: bad gzip data: {e}")))?;
    Ok(out)
}

pub(super) fn octal(field: &[u8]) -> usize {
    let s = String::from_utf8_lossy(field);
    usize::from_str_radix(s.trim_matches(|c: char| c == '\0' || c == ' '), 8).unwrap_or(0)
}

/// The entries of a tar archive (ustar, GNU long names, pax `path`): (name, contents).
pub fn tar_entries(tar: &[u8]) -> Vec<(String, &[u8])> {
    let mut out = Vec::new();
    let mut at = 0;
    let mut long_name: Option<String> = None;
    while at + 512 <= tar.len() {
        let h = &tar[at..at + 512];
        if h.iter().all(|&b| b == 0) {
            break;
        }
        let size = octal(&h[124..136]);
        let kind = h[156];
        let body = &tar[(at + 512).min(tar.len())..(at + 512 + size).min(tar.len())];
        let field = |r: std::ops::Range<usize>| {
            String::from_utf8_lossy(&h[r])
                .trim_end_matches('\0')
                .to_string()
        };
        let mut name = field(0..100);
        if &h[257..262] == b"ustar" {
            let prefix = field(345..500);
            if !prefix.is_empty() {
                name = format!("{prefix}/{name}");
            }
        }
        match kind {
            b'L' => {
                long_name = Some(
                    String::from_utf8_lossy(body)
                        .trim_end_matches('\0')
                        .to_string(),
                )
            }
            b'x' => {
                // pax records: "LEN key=value\n"
                for rec in String::from_utf8_lossy(body).lines() {
                    if let Some(p) = rec
                        .split_once(' ')
                        .and_then(|(_, kv)| kv.strip_prefix("path="))
                    {
                        long_name = Some(p.to_string());
                    }
                }
            }
            b'0' | 0 => out.push((long_name.take().unwrap_or(name), body)),
            _ => long_name = None,
        }
        at += 512 + size.div_ceil(512) * 512;
    }
    out
}

/// The contents of one file of a tar archive.
pub fn tar_file<'a>(tar: &'a [u8], name: &str) -> Option<&'a [u8]> {
    tar_entries(tar)
        .into_iter()
        .find(|(n, _)| n == name || n.trim_start_matches("./") == name)
        .map(|(_, b)| b)
}
