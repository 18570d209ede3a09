//! Wavefront OBJ: `v`, `vt`, `f` in (polygons fan-triangulated, the `.mtl` texture followed),
//! positions, UVs and triangles out.

use std::path::{Path, PathBuf};

use super::{parse_floats, read_bytes};
use crate::mesh::{Texture, TriSurface, Vec3};
use crate::{Error, Result};

/// Reads a Wavefront OBJ: `v`, `vt`, `f` (forms `v`, `v/vt`, `v/vt/vn`, `v//vn`, negative
/// indices), polygons fan-triangulated, `mtllib` followed for the first `map_Kd`.
pub fn read_obj(path: &Path) -> Result<TriSurface> {
    let text = String::from_utf8_lossy(&read_bytes(path)?).into_owned();
    parse_obj(&text, &path.display().to_string(), Some(path))
}

/// Parses OBJ text; `obj_path` resolves `mtllib` (no texture lookup when `None`).
pub fn parse_obj(text: &str, file: &str, obj_path: Option<&Path>) -> Result<TriSurface> {
    let mut positions: Vec<Vec3> = Vec::new();
    let mut coords: Vec<[f32; 2]> = Vec::new();
    let mut triangles: Vec<[u32; 3]> = Vec::new();
    let mut uv_triangles: Vec<[u32; 3]> = Vec::new();
    let mut corners_without_uv = 0usize;
    let mut mtllibs: Vec<String> = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let line_no = n + 1;
        let line = line.split('#').next().unwrap_or("").trim();
        let mut words = line.split_whitespace();
        let Some(key) = words.next() else { continue };
        let bad = |m: String| Error::parse(file, line_no, m);
        match key {
            "v" => {
                let xyz = parse_floats::<3>(&mut words)
                    .ok_or_else(|| bad(format!("'v' needs three numbers: '{line}'")))?;
                positions.push(xyz);
            }
            "vt" => {
                let mut w = words.clone();
                let u = w.next().and_then(|s| s.parse::<f32>().ok());
                let v = w.next().and_then(|s| s.parse::<f32>().ok()).unwrap_or(0.0);
                let u = u.ok_or_else(|| bad(format!("'vt' needs a number: '{line}'")))?;
                coords.push([u, v]);
            }
            "f" => {
                let mut verts = Vec::with_capacity(4);
                let mut uvs = Vec::with_capacity(4);
                for corner in words {
                    let mut parts = corner.split('/');
                    let v = resolve_index(parts.next(), positions.len()).ok_or_else(|| {
                        bad(format!(
                            "bad vertex index in '{corner}' (there are {} vertices so far)",
                            positions.len()
                        ))
                    })?;
                    verts.push(v);
                    match parts.next().filter(|s| !s.is_empty()) {
                        Some(t) => {
                            uvs.push(resolve_index(Some(t), coords.len()).ok_or_else(|| {
                                bad(format!(
                                    "bad texture index in '{corner}' (there are {} vt so far)",
                                    coords.len()
                                ))
                            })?)
                        }
                        None => corners_without_uv += 1,
                    }
                }
                if verts.len() < 3 {
                    return Err(bad(format!("a face needs at least 3 vertices: '{line}'")));
                }
                let has_uv = uvs.len() == verts.len();
                for k in 1..verts.len() - 1 {
                    triangles.push([verts[0], verts[k], verts[k + 1]]);
                    if has_uv {
                        uv_triangles.push([uvs[0], uvs[k], uvs[k + 1]]);
                    }
                }
            }
            "mtllib" => mtllibs.push(words.collect::<Vec<_>>().join(" ")),
            _ => {}
        }
    }
    let mut surface = TriSurface {
        positions,
        triangles,
        ..Default::default()
    };
    if !coords.is_empty()
        && corners_without_uv == 0
        && uv_triangles.len() == surface.triangles.len()
    {
        let image = obj_path.and_then(|p| texture_from_mtllibs(p, &mtllibs));
        surface.uvs = per_position_uvs(
            &surface.triangles,
            &uv_triangles,
            &coords,
            surface.positions.len(),
        );
        surface.texture = Some(Texture {
            coords,
            triangles: uv_triangles,
            image,
        });
    }
    Ok(surface)
}

/// OBJ indices: 1-based, or negative counting back from the last one defined.
fn resolve_index(s: Option<&str>, count: usize) -> Option<u32> {
    let i: i64 = s?.parse().ok()?;
    let idx = if i > 0 { i - 1 } else { count as i64 + i };
    (0..count as i64).contains(&idx).then_some(idx as u32)
}

/// Per-position UVs when every position has one UV only (no seams); else `None`.
fn per_position_uvs(
    triangles: &[[u32; 3]],
    uv_triangles: &[[u32; 3]],
    coords: &[[f32; 2]],
    n: usize,
) -> Option<Vec<[f32; 2]>> {
    let mut uv: Vec<Option<[f32; 2]>> = vec![None; n];
    for (t, tu) in triangles.iter().zip(uv_triangles) {
        for k in 0..3 {
            let c = coords[tu[k] as usize];
            match &mut uv[t[k] as usize] {
                slot @ None => *slot = Some(c),
                Some(existing) if *existing != c => return None,
                _ => {}
            }
        }
    }
    Some(uv.into_iter().map(|c| c.unwrap_or([0.0, 0.0])).collect())
}

/// The first `map_Kd` of the material libraries. Renamed copies are common (the sample scan's OBJ
/// says `./james.obj.mtl` and `james.jpg` but the files are `menpo3d_james.obj.mtl` and
/// `menpo3d_james.jpg`), so a missing library falls back to `<obj name>.mtl` or `<obj stem>.mtl`
/// and a missing image to `<obj stem>.<image extension>`, with a warning.
fn texture_from_mtllibs(obj_path: &Path, mtllibs: &[String]) -> Option<PathBuf> {
    let dir = obj_path.parent().unwrap_or(Path::new("."));
    let obj_name = obj_path.file_name()?.to_string_lossy().to_string();
    let stem = obj_path.file_stem()?.to_string_lossy().to_string();
    for lib in mtllibs {
        let named = dir.join(lib);
        let candidates = [
            named.clone(),
            dir.join(format!("{obj_name}.mtl")),
            dir.join(format!("{stem}.mtl")),
        ];
        let Some((mtl_path, text)) = candidates
            .iter()
            .find_map(|p| std::fs::read_to_string(p).ok().map(|t| (p.clone(), t)))
        else {
            eprintln!(
                "warning: {}: material library not found; the texture image is unknown",
                named.display()
            );
            continue;
        };
        if mtl_path != named {
            eprintln!(
                "warning: {}: not found; using {}",
                named.display(),
                mtl_path.display()
            );
        }
        for line in text.lines() {
            let line = line.trim();
            if let Some(rest) = line.strip_prefix("map_Kd") {
                // Options like `-s 1 1 1` may precede the file name; the name is the last word.
                let Some(name) = rest.split_whitespace().last() else {
                    continue;
                };
                let base = mtl_path.parent().unwrap_or(dir);
                let image = base.join(name);
                if image.is_file() {
                    return Some(image);
                }
                let ext = Path::new(name)
                    .extension()
                    .map(|e| e.to_string_lossy().to_string())
                    .unwrap_or_default();
                let renamed = dir.join(format!("{stem}.{ext}"));
                if renamed.is_file() {
                    eprintln!(
                        "warning: {}: not found; using {}",
                        image.display(),
                        renamed.display()
                    );
                    return Some(renamed);
                }
                eprintln!("warning: {}: texture image not found", image.display());
                return Some(image);
            }
        }
    }
    None
}

/// Writes an OBJ with `vt` (from the texture, else per-position UVs) and, when the texture names
/// an image, a `.mtl` beside it.
pub fn write_obj(path: &Path, surface: &TriSurface) -> Result<()> {
    use std::fmt::Write;
    let mut out =
        String::with_capacity(surface.positions.len() * 40 + surface.triangles.len() * 30);
    let _ = writeln!(
        out,
        "# facetwin {}: {} vertices, {} triangles, mm",
        env!("CARGO_PKG_VERSION"),
        surface.positions.len(),
        surface.triangles.len()
    );
    let image = surface.texture.as_ref().and_then(|t| t.image.clone());
    let mtl_path = path.with_extension("mtl");
    if image.is_some() {
        let name = mtl_path.file_name().unwrap_or_default().to_string_lossy();
        let _ = writeln!(out, "mtllib {name}\nusemtl material_0");
    }
    for p in &surface.positions {
        let _ = writeln!(out, "v {} {} {}", p[0], p[1], p[2]);
    }
    let uv_index: Option<Vec<[u32; 3]>> = if let Some(t) = &surface.texture {
        for c in &t.coords {
            let _ = writeln!(out, "vt {} {}", c[0], c[1]);
        }
        Some(t.triangles.clone())
    } else if let Some(uvs) = &surface.uvs {
        for c in uvs {
            let _ = writeln!(out, "vt {} {}", c[0], c[1]);
        }
        Some(surface.triangles.clone())
    } else {
        None
    };
    for (i, t) in surface.triangles.iter().enumerate() {
        match &uv_index {
            Some(u) => {
                let u = u[i];
                let _ = writeln!(
                    out,
                    "f {}/{} {}/{} {}/{}",
                    t[0] + 1,
                    u[0] + 1,
                    t[1] + 1,
                    u[1] + 1,
                    t[2] + 1,
                    u[2] + 1
                );
            }
            None => {
                let _ = writeln!(out, "f {} {} {}", t[0] + 1, t[1] + 1, t[2] + 1);
            }
        }
    }
    if let Some(image) = image {
        let dir = path.parent().unwrap_or(Path::new("."));
        let shown = image
            .strip_prefix(dir)
            .unwrap_or(&image)
            .display()
            .to_string();
        let mtl = format!("newmtl material_0\nKa 0.2 0.2 0.2\nKd 0.8 0.8 0.8\nmap_Kd {shown}\n");
        crate::imaging::write_atomic(&mtl_path, mtl.as_bytes())?;
    }
    crate::imaging::write_atomic(path, out.as_bytes())
}
