//! PLY, ASCII and binary in (vertex positions, faces fan-triangulated), binary little-endian out.

use std::path::Path;

use super::{check_indices, read_bytes};
use crate::mesh::TriSurface;
use crate::{Error, Result};

#[derive(Clone, Copy, Debug, PartialEq)]
enum PlyFormat {
    Ascii,
    Little,
    Big,
}

#[derive(Clone, Debug)]
struct PlyProperty {
    name: String,
    /// Scalar type, or the item type of a list.
    ty: String,
    /// Count type when a list.
    list: Option<String>,
}

#[derive(Clone, Debug)]
struct PlyElement {
    name: String,
    count: usize,
    props: Vec<PlyProperty>,
}

fn ply_type_size(ty: &str) -> Option<usize> {
    Some(match ty {
        "char" | "uchar" | "int8" | "uint8" => 1,
        "short" | "ushort" | "int16" | "uint16" => 2,
        "int" | "uint" | "float" | "int32" | "uint32" | "float32" => 4,
        "double" | "float64" => 8,
        _ => return None,
    })
}

/// Reads ASCII or binary PLY: `vertex` x, y, z (and s/t, u/v or texture_u/texture_v as UVs),
/// `face` vertex_indices (or vertex_index) lists, polygons fan-triangulated; other elements and
/// properties are skipped.
pub fn read_ply(path: &Path) -> Result<TriSurface> {
    let bytes = read_bytes(path)?;
    parse_ply(&bytes, &path.display().to_string())
}

pub fn parse_ply(bytes: &[u8], file: &str) -> Result<TriSurface> {
    let (format, elements, body_start) = parse_ply_header(bytes, file)?;
    let mut reader = PlyReader {
        bytes,
        at: body_start,
        format,
        text_words: Vec::new(),
        file,
    };
    if format == PlyFormat::Ascii {
        let body = String::from_utf8_lossy(&bytes[body_start..]);
        reader.text_words = body.split_whitespace().rev().map(str::to_owned).collect();
    }
    let mut surface = TriSurface::default();
    let mut uvs: Vec<[f32; 2]> = Vec::new();
    for el in &elements {
        let find = |names: &[&str]| {
            el.props
                .iter()
                .position(|p| names.contains(&p.name.as_str()))
        };
        let xyz = [find(&["x"]), find(&["y"]), find(&["z"])];
        let uv = [
            find(&["s", "u", "texture_u"]),
            find(&["t", "v", "texture_v"]),
        ];
        let face_list = find(&["vertex_indices", "vertex_index"]);
        for _ in 0..el.count {
            let mut scalars = vec![0.0f64; el.props.len()];
            let mut list: Vec<u32> = Vec::new();
            for (k, p) in el.props.iter().enumerate() {
                match &p.list {
                    Some(count_ty) => {
                        let n = reader.scalar(count_ty)? as usize;
                        let mut items = Vec::with_capacity(n);
                        for _ in 0..n {
                            items.push(reader.scalar(&p.ty)?);
                        }
                        if Some(k) == face_list {
                            list = items.into_iter().map(|v| v as u32).collect();
                        }
                    }
                    None => scalars[k] = reader.scalar(&p.ty)?,
                }
            }
            if el.name == "vertex" {
                let get = |o: Option<usize>| o.map(|k| scalars[k]).unwrap_or(0.0);
                surface
                    .positions
                    .push([get(xyz[0]), get(xyz[1]), get(xyz[2])]);
                if uv[0].is_some() && uv[1].is_some() {
                    uvs.push([get(uv[0]) as f32, get(uv[1]) as f32]);
                }
            } else if el.name == "face" && list.len() >= 3 {
                for k in 1..list.len() - 1 {
                    surface.triangles.push([list[0], list[k], list[k + 1]]);
                }
            }
        }
    }
    if !uvs.is_empty() && uvs.len() == surface.positions.len() {
        surface.uvs = Some(uvs);
    }
    check_indices(Path::new(file), &surface)?;
    Ok(surface)
}

fn parse_ply_header(bytes: &[u8], file: &str) -> Result<(PlyFormat, Vec<PlyElement>, usize)> {
    if !bytes.starts_with(b"ply") {
        return Err(Error::Invalid(format!(
            "{file}: not a PLY file (does not start with 'ply')"
        )));
    }
    let end = bytes
        .windows(10)
        .position(|w| w == b"end_header")
        .ok_or_else(|| Error::Invalid(format!("{file}: PLY header has no 'end_header'")))?;
    let mut body = end + 10;
    while body < bytes.len() && bytes[body] != b'\n' {
        body += 1;
    }
    body += 1;
    let header = String::from_utf8_lossy(&bytes[..end]);
    let mut format = None;
    let mut elements: Vec<PlyElement> = Vec::new();
    for (n, line) in header.lines().enumerate() {
        let w: Vec<&str> = line.split_whitespace().collect();
        let bad = |m: &str| Error::parse(file, n + 1, format!("{m}: '{}'", line.trim()));
        match w.first().copied() {
            Some("format") => {
                format = Some(match w.get(1).copied() {
                    Some("ascii") => PlyFormat::Ascii,
                    Some("binary_little_endian") => PlyFormat::Little,
                    Some("binary_big_endian") => PlyFormat::Big,
                    _ => return Err(bad("unknown PLY format")),
                })
            }
            Some("element") => {
                let count = w
                    .get(2)
                    .and_then(|c| c.parse().ok())
                    .ok_or_else(|| bad("bad element line"))?;
                elements.push(PlyElement {
                    name: w.get(1).unwrap_or(&"").to_string(),
                    count,
                    props: Vec::new(),
                });
            }
            Some("property") => {
                let el = elements
                    .last_mut()
                    .ok_or_else(|| bad("property before any element"))?;
                let prop = if w.get(1) == Some(&"list") {
                    if w.len() < 5 || ply_type_size(w[2]).is_none() || ply_type_size(w[3]).is_none()
                    {
                        return Err(bad("bad list property"));
                    }
                    PlyProperty {
                        name: w[4].into(),
                        ty: w[3].into(),
                        list: Some(w[2].into()),
                    }
                } else {
                    if w.len() < 3 || ply_type_size(w[1]).is_none() {
                        return Err(bad("bad property"));
                    }
                    PlyProperty {
                        name: w[2].into(),
                        ty: w[1].into(),
                        list: None,
                    }
                };
                el.props.push(prop);
            }
            _ => {}
        }
    }
    let format =
        format.ok_or_else(|| Error::Invalid(format!("{file}: PLY header has no 'format' line")))?;
    Ok((format, elements, body.min(bytes.len())))
}

struct PlyReader<'a> {
    bytes: &'a [u8],
    at: usize,
    format: PlyFormat,
    /// ASCII body words, reversed so that `pop` yields the next.
    text_words: Vec<String>,
    file: &'a str,
}

impl PlyReader<'_> {
    fn scalar(&mut self, ty: &str) -> Result<f64> {
        let truncated = || Error::Invalid(format!("{}: PLY data ends early", self.file));
        if self.format == PlyFormat::Ascii {
            let w = self.text_words.pop().ok_or_else(truncated)?;
            return w.parse::<f64>().map_err(|_| {
                Error::Invalid(format!(
                    "{}: '{w}' is not a number in the PLY data",
                    self.file
                ))
            });
        }
        let size = ply_type_size(ty).unwrap_or(4);
        if self.at + size > self.bytes.len() {
            return Err(truncated());
        }
        let mut w = [0u8; 8];
        w[..size].copy_from_slice(&self.bytes[self.at..self.at + size]);
        self.at += size;
        if self.format == PlyFormat::Big {
            w[..size].reverse();
        }
        Ok(match ty {
            "char" | "int8" => w[0] as i8 as f64,
            "uchar" | "uint8" => w[0] as f64,
            "short" | "int16" => i16::from_le_bytes([w[0], w[1]]) as f64,
            "ushort" | "uint16" => u16::from_le_bytes([w[0], w[1]]) as f64,
            "int" | "int32" => i32::from_le_bytes([w[0], w[1], w[2], w[3]]) as f64,
            "uint" | "uint32" => u32::from_le_bytes([w[0], w[1], w[2], w[3]]) as f64,
            "float" | "float32" => f32::from_le_bytes([w[0], w[1], w[2], w[3]]) as f64,
            _ => f64::from_le_bytes(w),
        })
    }
}

/// Writes a binary little-endian PLY (double x, y, z; float s, t when per-position UVs exist).
pub fn write_ply(path: &Path, surface: &TriSurface) -> Result<()> {
    let uvs = surface
        .uvs
        .as_ref()
        .filter(|u| u.len() == surface.positions.len());
    let mut header = format!(
        "ply\nformat binary_little_endian 1.0\ncomment facetwin {} units mm\nelement vertex {}\nproperty double x\nproperty double y\nproperty double z\n",
        env!("CARGO_PKG_VERSION"),
        surface.positions.len()
    );
    if uvs.is_some() {
        header.push_str("property float s\nproperty float t\n");
    }
    header.push_str(&format!(
        "element face {}\nproperty list uchar int vertex_indices\nend_header\n",
        surface.triangles.len()
    ));
    let mut out = header.into_bytes();
    for (i, p) in surface.positions.iter().enumerate() {
        for x in p {
            out.extend_from_slice(&x.to_le_bytes());
        }
        if let Some(uv) = uvs {
            out.extend_from_slice(&uv[i][0].to_le_bytes());
            out.extend_from_slice(&uv[i][1].to_le_bytes());
        }
    }
    for t in &surface.triangles {
        out.push(3);
        for v in t {
            out.extend_from_slice(&(*v as i32).to_le_bytes());
        }
    }
    crate::imaging::write_atomic(path, &out)
}
