//! STL, binary and ASCII in (coincident corners merged into shared vertices), binary out.

use std::collections::HashMap;
use std::path::Path;

use super::{parse_floats, read_bytes};
use crate::mesh::vec3::{cross, sub};
use crate::mesh::{TriSurface, Vec3};
use crate::{Error, Result};

/// Reads binary or ASCII STL; coincident corners are merged into shared vertices.
pub fn read_stl(path: &Path) -> Result<TriSurface> {
    let bytes = read_bytes(path)?;
    parse_stl(&bytes, &path.display().to_string())
}

pub fn parse_stl(bytes: &[u8], file: &str) -> Result<TriSurface> {
    let binary_len = (bytes.len() >= 84)
        .then(|| 84 + 50 * u32::from_le_bytes(bytes[80..84].try_into().unwrap()) as usize);
    let corners = if binary_len == Some(bytes.len()) {
        let n = (bytes.len() - 84) / 50;
        let mut corners = Vec::with_capacity(n * 3);
        for t in 0..n {
            let rec = &bytes[84 + 50 * t..];
            for k in 0..3 {
                let at = 12 + 12 * k;
                let f = |o: usize| {
                    f32::from_le_bytes(rec[at + o..at + o + 4].try_into().unwrap()) as f64
                };
                corners.push([f(0), f(4), f(8)]);
            }
        }
        corners
    } else if bytes.trim_ascii_start().starts_with(b"solid") {
        parse_ascii_stl(&String::from_utf8_lossy(bytes), file)?
    } else {
        return Err(Error::Invalid(format!(
            "{file}: neither a binary STL (size {} != 84 + 50 x triangle count) nor an ASCII STL (does not start with 'solid')",
            bytes.len()
        )));
    };
    Ok(weld(&corners))
}

fn parse_ascii_stl(text: &str, file: &str) -> Result<Vec<Vec3>> {
    let mut corners = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let mut w = line.split_whitespace();
        if w.next() == Some("vertex") {
            let p = parse_floats::<3>(&mut w).ok_or_else(|| {
                Error::parse(
                    file,
                    n + 1,
                    format!("'vertex' needs three numbers: '{}'", line.trim()),
                )
            })?;
            corners.push(p);
        }
    }
    if corners.len() % 3 != 0 {
        return Err(Error::Invalid(format!(
            "{file}: {} vertices is not a whole number of triangles",
            corners.len()
        )));
    }
    Ok(corners)
}

/// Triangle soup (three corners per triangle) -> shared vertices, by exact coordinates.
fn weld(corners: &[Vec3]) -> TriSurface {
    let mut index: HashMap<[u64; 3], u32> = HashMap::with_capacity(corners.len() / 2);
    let mut positions = Vec::new();
    let ids: Vec<u32> = corners
        .iter()
        .map(|p| {
            let key = p.map(|x| (x + 0.0).to_bits());
            *index.entry(key).or_insert_with(|| {
                positions.push(*p);
                (positions.len() - 1) as u32
            })
        })
        .collect();
    let triangles = ids.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
    TriSurface {
        positions,
        triangles,
        ..Default::default()
    }
}

/// Writes a binary STL (float32, normals from the corner order).
pub fn write_stl(path: &Path, surface: &TriSurface) -> Result<()> {
    let mut out = Vec::with_capacity(84 + 50 * surface.triangles.len());
    let mut header = [0u8; 80];
    let title = format!("facetwin {} binary STL, mm", env!("CARGO_PKG_VERSION"));
    header[..title.len()].copy_from_slice(title.as_bytes());
    out.extend_from_slice(&header);
    out.extend_from_slice(&(surface.triangles.len() as u32).to_le_bytes());
    for t in &surface.triangles {
        let [a, b, c] = t.map(|i| surface.positions[i as usize]);
        let n = cross(sub(b, a), sub(c, a));
        let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt().max(1e-300);
        for v in [n.map(|x| x / len), a, b, c] {
            for x in v {
                out.extend_from_slice(&(x as f32).to_le_bytes());
            }
        }
        out.extend_from_slice(&[0, 0]);
    }
    crate::imaging::write_atomic(path, &out)
}
