//! Triangulated surfaces: Wavefront OBJ (with UVs and the `.mtl` texture), STL (binary and ASCII)
//! and PLY (ASCII and binary) in; OBJ, binary STL and binary little-endian PLY out. Polygons are
//! fan-triangulated; STL triangle soups get their coincident vertices merged.
//!
//! Units: files carry none. [`read_surface`] keeps the numbers as they are (mm assumed);
//! [`read_scan`] converts from given [`Units`] and checks that the result looks like a head in mm,
//! with an error naming the extent found and the `--units` to pass otherwise.
//!
//! One file per format (`obj.rs`, `stl.rs`, `ply.rs`); this one dispatches by extension, converts
//! units and checks a surface.

use std::collections::HashMap;
use std::path::Path;

use crate::mesh::vec3::{bounds, cross, sub};
use crate::mesh::TriSurface;
use crate::{Error, Result};

mod obj;
mod ply;
mod stl;

pub use obj::{parse_obj, read_obj, write_obj};
pub use ply::{parse_ply, read_ply, write_ply};
pub use stl::{parse_stl, read_stl, write_stl};

/// The length unit of a surface file's numbers.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub enum Units {
    #[default]
    Mm,
    Cm,
    M,
    Um,
}

impl Units {
    /// Millimetres per unit.
    pub fn to_mm(self) -> f64 {
        match self {
            Units::Mm => 1.0,
            Units::Cm => 10.0,
            Units::M => 1000.0,
            Units::Um => 0.001,
        }
    }

    /// The spelling of `--units`.
    pub fn name(self) -> &'static str {
        match self {
            Units::Mm => "mm",
            Units::Cm => "cm",
            Units::M => "m",
            Units::Um => "um",
        }
    }
}

impl std::str::FromStr for Units {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "mm" => Ok(Units::Mm),
            "cm" => Ok(Units::Cm),
            "m" => Ok(Units::M),
            "um" | "µm" | "micron" => Ok(Units::Um),
            other => Err(format!("unknown unit '{other}' (use mm, cm, m or um)")),
        }
    }
}

/// What a check of a surface found.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct SurfaceReport {
    pub vertices: usize,
    pub triangles: usize,
    /// Bounding-box size along x, y, z (mm once converted).
    pub extent: [f64; 3],
    /// Triangles with (near) zero area or a repeated vertex.
    pub degenerate_triangles: usize,
    /// Edges used by more than two triangles.
    pub non_manifold_edges: usize,
    /// Edges used by one triangle (the rim of an open scan).
    pub boundary_edges: usize,
    /// Edges used twice in the same direction (neighbours with opposite orientation).
    pub inconsistently_oriented_edges: usize,
    pub warnings: Vec<String>,
}

/// Reads an OBJ, STL or PLY surface (chosen by the extension), numbers kept as they are.
/// An empty surface or an index out of range is an error.
pub fn read_surface(path: impl AsRef<Path>) -> Result<TriSurface> {
    let path = path.as_ref();
    let ext = extension(path);
    let surface = match ext.as_str() {
        "obj" => read_obj(path)?,
        "stl" => read_stl(path)?,
        "ply" => read_ply(path)?,
        _ => {
            return Err(Error::Invalid(format!(
                "{}: unknown surface format '.{ext}' (facetwin reads .obj, .stl and .ply)",
                path.display()
            )))
        }
    };
    if surface.positions.is_empty() || surface.triangles.is_empty() {
        return Err(Error::Invalid(format!(
            "{}: empty surface ({} vertices, {} triangles)",
            path.display(),
            surface.positions.len(),
            surface.triangles.len()
        )));
    }
    Ok(surface)
}

/// Reads a patient scan: converts `units` (mm when `None`) to mm, checks it (see
/// [`check_surface`]) and that its extent looks like a face or head in mm (30 mm to 1.5 m);
/// otherwise an error names the extent found and the `--units` that would fit.
pub fn read_scan(
    path: impl AsRef<Path>,
    units: Option<Units>,
) -> Result<(TriSurface, SurfaceReport)> {
    let path = path.as_ref();
    let mut surface = read_surface(path)?;
    let scale = units.unwrap_or_default().to_mm();
    if scale != 1.0 {
        for p in &mut surface.positions {
            for x in p.iter_mut() {
                *x *= scale;
            }
        }
    }
    let report = check_surface(&surface);
    check_head_extent(path, "surface", report.extent, units)?;
    Ok((surface, report))
}

/// The extent (mm) a face or head scan can have: from a face alone to a head with the neck and
/// shoulders.
pub const HEAD_EXTENT_MM: std::ops::RangeInclusive<f64> = 30.0..=1500.0;

/// Fails unless the largest side of `extent_mm` (already converted from `units`, mm by default)
/// lies in [`HEAD_EXTENT_MM`]; the error gives the measured size in the file's numbers and the
/// `--units` that would make it a head, so that a file in metres, centimetres or micrometres is
/// not fitted as a tiny or huge object.
pub fn check_head_extent(
    path: &Path,
    what: &str,
    extent_mm: [f64; 3],
    units: Option<Units>,
) -> Result<()> {
    let size = extent_mm.iter().cloned().fold(0.0, f64::max);
    if HEAD_EXTENT_MM.contains(&size) {
        return Ok(());
    }
    let units = units.unwrap_or_default();
    let raw = size / units.to_mm();
    let hint = [Units::M, Units::Cm, Units::Mm, Units::Um]
        .into_iter()
        .find(|u| HEAD_EXTENT_MM.contains(&(raw * u.to_mm())))
        .map(|u| format!("; if the file is in {0}, pass --units {0}", u.name()))
        .unwrap_or_default();
    let [x, y, z] = extent_mm.map(|e| e / units.to_mm());
    Err(Error::Invalid(format!(
        "{}: the {what} spans {x:.4} x {y:.4} x {z:.4} {} (largest {raw:.4}), which does not look like a face or head in mm ({:.0}..{:.0} mm){hint}",
        path.display(),
        units.name(),
        HEAD_EXTENT_MM.start(),
        HEAD_EXTENT_MM.end(),
    )))
}

/// Counts degenerate triangles, non-manifold, boundary and inconsistently oriented edges and
/// measures the extent; warnings say what was found.
pub fn check_surface(surface: &TriSurface) -> SurfaceReport {
    let mut report = SurfaceReport {
        vertices: surface.positions.len(),
        triangles: surface.triangles.len(),
        ..Default::default()
    };
    if surface.positions.is_empty() {
        report.warnings.push("the surface is empty".into());
        return report;
    }
    let (lo, hi) = bounds(&surface.positions);
    report.extent = [hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]];
    let diag = report.extent.iter().map(|e| e * e).sum::<f64>().sqrt();
    let tiny_area = (diag * 1e-9).powi(2);
    // Directed edge -> count; undirected counts derive from both directions.
    let mut directed: HashMap<(u32, u32), u32> =
        HashMap::with_capacity(surface.triangles.len() * 3);
    for t in &surface.triangles {
        let [a, b, c] = *t;
        if a == b || b == c || a == c || triangle_area(surface, t) <= tiny_area {
            report.degenerate_triangles += 1;
        }
        for (u, v) in [(a, b), (b, c), (c, a)] {
            *directed.entry((u, v)).or_insert(0) += 1;
        }
    }
    for (&(u, v), &n) in &directed {
        if u == v {
            continue;
        }
        let back = directed.get(&(v, u)).copied().unwrap_or(0);
        if u < v || back == 0 {
            let total = n + if u < v { back } else { 0 };
            match total {
                1 => report.boundary_edges += 1,
                2 => {}
                _ => report.non_manifold_edges += 1,
            }
        }
        if n > 1 {
            report.inconsistently_oriented_edges += 1;
        }
    }
    if report.degenerate_triangles > 0 {
        report.warnings.push(format!(
            "{} degenerate triangle(s) (zero area or a repeated vertex)",
            report.degenerate_triangles
        ));
    }
    if report.non_manifold_edges > 0 {
        report.warnings.push(format!(
            "{} non-manifold edge(s) (shared by more than two triangles)",
            report.non_manifold_edges
        ));
    }
    if report.inconsistently_oriented_edges > 0 {
        report.warnings.push(format!(
            "{} edge(s) where neighbouring triangles have opposite orientation",
            report.inconsistently_oriented_edges
        ));
    }
    report
}

fn triangle_area(s: &TriSurface, t: &[u32; 3]) -> f64 {
    let [a, b, c] = t.map(|i| s.positions[i as usize]);
    let n = cross(sub(b, a), sub(c, a));
    0.5 * (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt()
}

fn extension(path: &Path) -> String {
    path.extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase()
}

fn parse_floats<const N: usize>(words: &mut std::str::SplitWhitespace) -> Option<[f64; N]> {
    let mut out = [0.0; N];
    for x in out.iter_mut() {
        *x = words
            .next()?
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())?;
    }
    Some(out)
}

fn read_bytes(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|e| Error::io(path, e))
}

fn check_indices(path: &Path, surface: &TriSurface) -> Result<()> {
    let n = surface.positions.len() as u32;
    if let Some((i, t)) = surface
        .triangles
        .iter()
        .enumerate()
        .find(|(_, t)| t.iter().any(|&v| v >= n))
    {
        return Err(Error::Invalid(format!(
            "{}: triangle {} refers to vertex {} but there are only {n} vertices (0-based)",
            path.display(),
            i,
            t.iter().max().unwrap()
        )));
    }
    Ok(())
}

/// Writes a surface in the format of the extension (`.obj`, `.stl` binary, `.ply` binary).
pub fn write_surface(path: impl AsRef<Path>, surface: &TriSurface) -> Result<()> {
    let path = path.as_ref();
    match extension(path).as_str() {
        "obj" => write_obj(path, surface),
        "stl" => write_stl(path, surface),
        "ply" => write_ply(path, surface),
        ext => Err(Error::Invalid(format!(
            "{}: unknown surface format '.{ext}' (facetwin writes .obj, .stl and .ply)",
            path.display()
        ))),
    }
}
