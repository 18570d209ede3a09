//! `facetwin rom texture`: puts the patient's own skin into a ROM. Each skin vertex takes the
//! texture coordinate of its closest point on the textured scan the model was fitted to
//! (barycentric interpolation of that triangle's corner UVs); triangles across the atlas's seams
//! get corner UVs from one chart (`seam.rs`); the scan's JPEG goes into the file unchanged.
//!
//! Frames: the ROM's skin is in patient RAS, the scan (and the model fitted to it) in the scan's
//! own frame. The vertices are therefore looked up by their node numbers in the fitted model,
//! whose positions are in the scan's frame; the ROM's rest positions must be those nodes up to
//! an axis permutation with signs (what `rom train` applies), which is checked, so a ROM of
//! another model is refused rather than textured wrongly.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use clap::Args;

use crate::files::write_atomically as write_atomic;
use crate::imaging::read_surface;
use crate::mesh::{FaceModel, TriSurface, Vec3};
use crate::register::closest::SurfaceIndex;
use crate::rom::{encode, RomFile};

use crate::rom::seam::{skin_texture, SeamReport};
use crate::{Error, Result};

/// Give a ROM the patient's texture: UVs for its skin vertices from the closest points on the
/// textured scan (OBJ + MTL + JPEG) the model was fitted to, and the JPEG, unchanged.
#[derive(Args, Debug)]
pub struct TextureArgs {
    /// The ROM (.ftr) trained over the fitted model.
    pub file: PathBuf,
    /// The textured scan the model was fitted to: an OBJ with `vt` coordinates whose `.mtl`
    /// names a JPEG (`map_Kd`).
    #[arg(long, value_name = "SCAN.obj")]
    pub scan: PathBuf,
    /// The fitted model (`facetwin model fit --out`) the ROM was trained over: its node
    /// positions are in the scan's frame.
    #[arg(long, value_name = "FIT.json")]
    pub model: PathBuf,
    /// The texture image instead of the one the `.mtl` names (a JPEG).
    #[arg(long, value_name = "IMAGE.jpg")]
    pub image: Option<PathBuf>,
    /// Skin vertices farther than this from the scan (mm) are reported: their colour is the
    /// scan's nearest edge, stretched.
    #[arg(long, value_name = "MM", default_value_t = 3.0)]
    pub max_distance: f64,
    /// Where to write the textured ROM (.ftr), atomically; may be FILE itself.
    #[arg(long, value_name = "FILE.ftr")]
    pub out: PathBuf,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

/// How far the skin vertices are from the scan, mm.
#[derive(Debug, serde::Serialize)]
struct DistanceSummary {
    mean: f64,
    p95: f64,
    max: f64,
    beyond_max_distance: usize,
}

pub fn run_texture(args: &TextureArgs) -> Result<()> {
    let (mut rom, _) = super::read_rom(&args.file)?;
    let model = FaceModel::load(&args.model)?;
    let scan = read_surface(&args.scan)?;
    let jpeg = read_jpeg(args.image.as_deref(), &scan, &args.scan)?;
    let points = scan_frame_positions(&rom, &model, &args.file, &args.model)?;
    let index = SurfaceIndex::new(&scan)?;
    let texture = skin_texture(&scan, &index, &points, &rom.skin.triangles)
        .ok_or_else(|| no_uvs_error(&args.scan))?;
    let summary = summarise(&texture.distances, args.max_distance);
    rom.skin.uvs = Some(texture.uvs);
    rom.skin.corner_uvs = texture.corner_uvs;
    rom.skin.texture_jpeg = Some(jpeg);
    let bytes = encode(&rom).map_err(|e| Error::Invalid(format!("{}: {e}", args.out.display())))?;
    write_atomic(&args.out, &bytes)?;
    report(args, &rom, &summary, &texture.seams, bytes.len());
    Ok(())
}

fn report(
    args: &TextureArgs,
    rom: &RomFile,
    summary: &DistanceSummary,
    seams: &SeamReport,
    size: usize,
) {
    let jpeg_bytes = rom.skin.texture_jpeg.as_ref().map_or(0, Vec::len);
    if args.json {
        println!(
            "{}",
            serde_json::json!({
                "out": args.out.display().to_string(),
                "file_size_bytes": size,
                "vertices": rom.vertex_count(),
                "jpeg_bytes": jpeg_bytes,
                "distance_to_scan_mm": summary,
                "seams": seams,
            })
        );
        return;
    }
    println!(
        "wrote {} ({size} bytes): UVs for {} skin vertices, texture JPEG {jpeg_bytes} bytes; distance to the scan mean {:.2} mm, p95 {:.2} mm, max {:.2} mm",
        args.out.display(),
        rom.vertex_count(),
        summary.mean,
        summary.p95,
        summary.max
    );
    println!(
        "texture seams: {} charts in the scan's atlas, {} skin triangles across a seam given one chart's UVs ({} corner UVs split); largest UV span of a triangle {:.3} -> {:.3} atlas widths",
        seams.charts,
        seams.seam_triangles,
        seams.split_corners,
        seams.max_span_per_vertex,
        seams.max_span_per_corner
    );
    if summary.beyond_max_distance > 0 {
        println!(
            "warning: {} skin vertices are more than {} mm from the scan (the fit extrapolated there); they take the colour of the scan's nearest point",
            summary.beyond_max_distance, args.max_distance
        );
    }
}

fn no_uvs_error(scan: &Path) -> Error {
    Error::Invalid(format!(
        "{}: the scan has no texture coordinates (`vt` lines); export it with its texture",
        scan.display()
    ))
}

/// The JPEG's bytes, from `--image` or the scan's `.mtl`; anything but a JPEG is refused (the
/// page decodes the bytes as `image/jpeg`).
fn read_jpeg(image: Option<&Path>, scan: &TriSurface, scan_path: &Path) -> Result<Vec<u8>> {
    let path = match image {
        Some(p) => p.to_path_buf(),
        None => scan
            .texture
            .as_ref()
            .and_then(|t| t.image.clone())
            .ok_or_else(|| {
                Error::Invalid(format!(
                    "{}: no texture image: the OBJ names no .mtl with a `map_Kd` image; give one with --image",
                    scan_path.display()
                ))
            })?,
    };
    let bytes = std::fs::read(&path).map_err(|e| Error::io(&path, e))?;
    if !bytes.starts_with(&[0xFF, 0xD8, 0xFF]) {
        return Err(Error::Invalid(format!(
            "{}: not a JPEG file (the first bytes are not FF D8 FF); convert the texture to JPEG",
            path.display()
        )));
    }
    Ok(bytes)
}

/// The ROM's skin vertices in the scan's frame: the fitted model's positions of their nodes,
/// after checking that the ROM's rest positions are those up to a signed axis permutation.
fn scan_frame_positions(
    rom: &RomFile,
    model: &FaceModel,
    rom_path: &Path,
    model_path: &Path,
) -> Result<Vec<Vec3>> {
    let index_of: HashMap<u64, usize> = model
        .mesh
        .node_ids
        .iter()
        .enumerate()
        .map(|(i, &id)| (id, i))
        .collect();
    let points = rom
        .skin
        .node_ids
        .iter()
        .enumerate()
        .map(|(v, id)| {
            index_of
                .get(id)
                .map(|&i| model.mesh.positions[i])
                .ok_or_else(|| {
                    Error::Invalid(format!(
                        "{}: skin vertex {v} is node {id}, which {} does not have: give the model the ROM was trained over",
                        rom_path.display(),
                        model_path.display()
                    ))
                })
        })
        .collect::<Result<Vec<_>>>()?;
    let (_, deviation) = best_axis_map(&points, &rom.skin.positions);
    // f32 storage of positions up to ~200 mm rounds to ~1e-5 mm; a fit differs by millimetres.
    if deviation > 1e-3 {
        return Err(Error::Invalid(format!(
            "{}: the ROM's skin is not {}'s (its rest positions differ from the model's nodes by {deviation:.3} mm at best, under any axis permutation): give the model the ROM was trained over",
            rom_path.display(),
            model_path.display()
        )));
    }
    Ok(points)
}

/// The signed axis permutation (ROM axis k = sign * model axis) that maps `model` onto `rom`
/// best, and the largest remaining distance (mm).
fn best_axis_map(model: &[Vec3], rom: &[[f32; 3]]) -> ([(usize, f64); 3], f64) {
    const PERMUTATIONS: [[usize; 3]; 6] = [
        [0, 1, 2],
        [0, 2, 1],
        [1, 0, 2],
        [1, 2, 0],
        [2, 0, 1],
        [2, 1, 0],
    ];
    let mut best = ([(0, 1.0); 3], f64::INFINITY);
    for permutation in PERMUTATIONS {
        for signs in 0..8u32 {
            let axes = [0, 1, 2].map(|k| {
                let sign = if signs & (1 << k) == 0 { 1.0 } else { -1.0 };
                (permutation[k], sign)
            });
            let deviation = model
                .iter()
                .zip(rom)
                .map(|(m, r)| {
                    (0..3)
                        .map(|k| {
                            let (axis, sign) = axes[k];
                            let d = sign * m[axis] - f64::from(r[k]);
                            d * d
                        })
                        .sum::<f64>()
                        .sqrt()
                })
                .fold(0.0, f64::max);
            if deviation < best.1 {
                best = (axes, deviation);
            }
        }
    }
    best
}

fn summarise(distances: &[f64], max_distance: f64) -> DistanceSummary {
    let mut sorted = distances.to_vec();
    sorted.sort_by(f64::total_cmp);
    let n = sorted.len().max(1);
    DistanceSummary {
        mean: sorted.iter().sum::<f64>() / n as f64,
        p95: sorted
            .get(((n as f64 * 0.95).ceil() as usize).saturating_sub(1))
            .copied()
            .unwrap_or(0.0),
        max: sorted.last().copied().unwrap_or(0.0),
        beyond_max_distance: sorted.iter().filter(|&&d| d > max_distance).count(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_axis_map_of_a_mirrored_rotation_is_found() {
        let model: Vec<Vec3> = vec![[1.0, 2.0, 3.0], [-4.0, 5.0, 0.5], [7.0, -1.0, 2.0]];
        // ROM x = -model x, y = model z, z = model y (the generic model to RAS).
        let rom: Vec<[f32; 3]> = model
            .iter()
            .map(|p| [-p[0] as f32, p[2] as f32, p[1] as f32])
            .collect();
        let (axes, deviation) = best_axis_map(&model, &rom);
        assert!(deviation < 1e-6);
        assert_eq!(axes, [(0, -1.0), (2, 1.0), (1, 1.0)]);
        let moved: Vec<[f32; 3]> = rom.iter().map(|p| [p[0] + 0.5, p[1], p[2]]).collect();
        assert!(best_axis_map(&model, &moved).1 > 0.4);
    }

    #[test]
    fn summary_counts_far_vertices() {
        let s = summarise(&[0.1, 0.2, 5.0, 0.3], 3.0);
        assert_eq!(s.beyond_max_distance, 1);
        assert!((s.max - 5.0).abs() < 1e-12);
        assert!((s.p95 - 5.0).abs() < 1e-12);
    }
}
