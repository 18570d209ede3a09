//! `build`: the generic layered hexahedral face model from the MediaPipe canonical face.
//!
//! 1. Read the canonical face and scale cm -> mm ([`super::canonical`]).
//! 2. Resample it to a structured quad grid with the eyes, the nostrils and the mouth slit open
//!    ([`super::grid`]); spacing [`BASE_SPACING`] / resolution.
//! 3. Smooth the surface normals over the grid (a diffusion over [`NORMAL_SMOOTHING_LENGTH`]).
//! 4. Extrude inwards along the smoothed normals to the bone at the regional soft-tissue depth
//!    ([`super::depth`]), split into four tissue layers ([`super::layers`]), the hypodermis into
//!    [`GenericOptions::hypodermis_layers`] hexahedra: with the default 2, six node layers and
//!    five layers of hexahedra.
//! 5. Check every element's Jacobian at corners and Gauss points ([`crate::mesh::quality`]);
//!    where an element is inverted or its scaled Jacobian is below [`MIN_SCALED_JACOBIAN`], shorten
//!    the depth of its columns by [`DEPTH_REDUCTION`] (a depth limit at creases and openings),
//!    spread the limit to the neighbouring columns so the bone surface stays smooth, and repeat;
//!    never below [`MIN_DEPTH_SCALE`] of the tabled depth. Skin quads too skewed for any depth
//!    (at the tips of the openings) are dropped by the grid.
//! 6. Muscles and fibres ([`super::muscles`]), attachments ([`super::attachments`]) and landmarks
//!    ([`super::landmarks`]).
//!
//! The frame is the canonical face's, scaled to mm: x toward the subject's left, y up (superior),
//! z out of the face (anterior); right-handed; origin that of the MediaPipe canonical model (inside
//! the head, about the level of the nose root).

use std::collections::BTreeMap;
use std::path::Path;

use sha2::{Digest, Sha256};

use crate::mesh::face_model::{
    FaceModel, ModelFrame, ModelLandmark, Provenance, FACE_MODEL_FORMAT, FACE_MODEL_VERSION,
};
use crate::mesh::quality::{element_qualities, summarise, QualityReport};
use crate::mesh::{Element, TriSurface, Vec3, VolumeMesh};
use crate::{Error, Result};

use super::attachments::{Attachment, AttachmentRules};
use super::canonical::parse_canonical_face;
use super::depth::DepthField;
use super::grid::{add, build_grid, cross, distance, normalize, scale, sub, FaceGrid};
use super::landmarks::landmark_targets;
use super::layers::{
    default_layer_materials, element_layers, layer_thicknesses, DEFAULT_HYPODERMIS_LAYERS, LAYERS,
};
use super::muscles::{assign_muscles, muscle_infos, muscle_names, MuscleSite};

/// Grid spacing at resolution 1 (mm).
pub const BASE_SPACING: f64 = 3.0;
/// Normals are smoothed by a diffusion over about this length (mm).
pub const NORMAL_SMOOTHING_LENGTH: f64 = 8.0;
/// The construction shortens the depth where an element's scaled Jacobian is below this.
pub const MIN_SCALED_JACOBIAN: f64 = 0.25;
/// Factor applied to the depth of a bad column per repair pass.
pub const DEPTH_REDUCTION: f64 = 0.9;
/// A column is never shortened below this fraction of its tabled depth.
pub const MIN_DEPTH_SCALE: f64 = 0.5;
/// Largest step of the depth scale between neighbouring columns after a repair.
const DEPTH_SLOPE: f64 = 0.05;
/// At most this many repair passes.
const MAX_REPAIR_PASSES: usize = 40;
/// The scaled Jacobian threshold of the quality summary (elements counted below it).
pub const QUALITY_THRESHOLD: f64 = 0.3;

/// How to build the generic model.
#[derive(Clone, Debug)]
pub struct GenericOptions {
    /// Scales the number of grid lines in each surface direction (1 = default).
    pub resolution: f64,
    /// Hexahedra through the hypodermis (the other layers have one each).
    pub hypodermis_layers: usize,
}

impl Default for GenericOptions {
    fn default() -> Self {
        GenericOptions {
            resolution: 1.0,
            hypodermis_layers: DEFAULT_HYPODERMIS_LAYERS,
        }
    }
}

/// Figures of a build.
#[derive(Clone, Debug)]
pub struct BuildReport {
    pub quality: QualityReport,
    /// Skin grid spacing (mm).
    pub spacing: f64,
    /// Columns whose depth was shortened to keep the elements valid.
    pub depth_limited_columns: usize,
    pub repair_passes: usize,
}

/// Builds the generic model from the canonical face OBJ file.
pub fn build(canonical_face: &Path, options: &GenericOptions) -> Result<(FaceModel, BuildReport)> {
    let bytes = std::fs::read(canonical_face).map_err(|e| Error::io(canonical_face, e))?;
    let text = String::from_utf8(bytes.clone()).map_err(|_| {
        Error::Invalid(format!("{}: not a text OBJ file", canonical_face.display()))
    })?;
    let name = canonical_face.display().to_string();
    let surface = parse_canonical_face(&text, &name)?;
    let sha = format!("{:x}", Sha256::digest(&bytes));
    let file_name = canonical_face
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or(name);
    build_from_surface(&surface, &file_name, &sha, options)
}

/// Builds the generic model from the canonical face surface (mm, MediaPipe topology).
pub fn build_from_surface(
    surface: &TriSurface,
    source: &str,
    source_sha256: &str,
    options: &GenericOptions,
) -> Result<(FaceModel, BuildReport)> {
    let r = options.resolution;
    if !(r.is_finite() && (0.2..=4.0).contains(&r)) {
        return Err(Error::Invalid(format!(
            "resolution {r}: use a value from 0.2 to 4 (1 = default, {BASE_SPACING} mm grid)"
        )));
    }
    let h = options.hypodermis_layers;
    if !(1..=8).contains(&h) {
        return Err(Error::Invalid(format!(
            "hypodermis layers {h}: use 1 to 8 hexahedra through the fat (default {DEFAULT_HYPODERMIS_LAYERS})"
        )));
    }
    let layers = element_layers(h);
    let spacing = BASE_SPACING / r;
    let grid = build_grid(surface, spacing)?;
    let normals = smooth_normals(&grid, NORMAL_SMOOTHING_LENGTH);
    let field = DepthField::new(&surface.positions);
    let thickness: Vec<[f64; 4]> = grid
        .positions
        .iter()
        .map(|&p| layer_thicknesses(field.at(p)))
        .collect();

    let (mesh, depth_scale, passes, quality) =
        extrude_with_repair(&grid, &normals, &thickness, &layers)?;
    let mut mesh = mesh;
    let limited = depth_scale.iter().filter(|&&s| s < 1.0).count();

    let fibres = add_muscles(&mut mesh, &grid, &surface.positions, layers.len() - 1);
    add_node_sets(&mut mesh, &grid, &surface.positions, layers.len());
    // Where the depth had to be shortened the model deviates from the depth table: say where.
    mesh.node_sets.insert(
        "depth_limited".into(),
        (0..grid.positions.len() as u32)
            .filter(|&n| depth_scale[n as usize] < 1.0)
            .collect(),
    );
    let landmarks = place_landmarks(&mesh, &grid, &surface.positions);

    let mut parameters = BTreeMap::new();
    parameters.insert("resolution".into(), r);
    parameters.insert("grid_spacing_mm".into(), spacing);
    parameters.insert("hypodermis_layers".into(), h as f64);
    parameters.insert("normal_smoothing_mm".into(), NORMAL_SMOOTHING_LENGTH);
    parameters.insert("min_scaled_jacobian_target".into(), MIN_SCALED_JACOBIAN);
    parameters.insert("depth_limited_columns".into(), limited as f64);
    let model = FaceModel {
        format: FACE_MODEL_FORMAT.into(),
        version: FACE_MODEL_VERSION,
        frame: ModelFrame {
            units: "mm".into(),
            x: "toward the subject's left".into(),
            y: "up (superior)".into(),
            z: "out of the face (anterior)".into(),
            origin: "the MediaPipe canonical face model's origin (inside the head), scaled from cm to mm".into(),
        },
        mesh,
        fibres,
        layers: LAYERS.iter().map(|s| s.to_string()).collect(),
        muscles: muscle_infos(&surface.positions),
        landmarks,
        materials: default_layer_materials(),
        provenance: Provenance {
            generator: format!("facetwin {} model generic", env!("CARGO_PKG_VERSION")),
            source: source.into(),
            source_sha256: source_sha256.into(),
            parameters,
            references: references(),
        },
    };
    model.check()?;
    let report = BuildReport {
        quality,
        spacing,
        depth_limited_columns: limited,
        repair_passes: passes,
    };
    Ok((model, report))
}

fn references() -> Vec<String> {
    [
        "Kartynnik Y, Ablavatski A, Grishchenko I, Grundmann M. Real-time facial surface geometry from monocular video on mobile GPUs. CVPR Workshops 2019 (MediaPipe canonical face mesh)",
        "De Greef S et al. Large-scale in-vivo Caucasian facial soft tissue thickness database for craniofacial reconstruction. Forensic Sci Int 2006;159S:S126-S146",
        "Stephan CN, Simpson EK. Facial soft tissue depths in craniofacial identification (part I): an analytical review of the published adult data. J Forensic Sci 2008;53:1257-1272",
        "Chopra K et al. A comprehensive examination of topographic thickness of skin in the human face. Aesthet Surg J 2015;35:1007-1013",
        "Standring S (ed). Gray's Anatomy, 41st ed. Elsevier 2016 (mimetic muscle origins and insertions)",
        "Peizhi Yan. Mediapipe_2_Dlib_Landmarks, github.com/PeizhiYan/Mediapipe_2_Dlib_Landmarks (iBUG-68 from MediaPipe vertices)",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect()
}

/// Diffuses the normals over the grid graph: `(length / spacing)²` Jacobi passes of averaging
/// each normal with its edge neighbours, renormalised; midline normals keep x = 0.
fn smooth_normals(grid: &FaceGrid, length: f64) -> Vec<Vec3> {
    let passes = ((length / grid.spacing).powi(2)).round() as usize;
    let neighbours = grid.node_neighbours();
    let mut normals = grid.normals.clone();
    for _ in 0..passes {
        let next: Vec<Vec3> = (0..normals.len())
            .map(|n| {
                let mut sum = normals[n];
                for &m in &neighbours[n] {
                    sum = add(sum, normals[m as usize]);
                }
                if grid.on_midline(n as u32) {
                    sum[0] = 0.0;
                }
                normalize(sum)
            })
            .collect();
        normals = next;
    }
    normals
}

type Extruded = (VolumeMesh, Vec<f64>, usize, QualityReport);

/// Extrudes, then shortens bad columns until every element is valid with a scaled Jacobian of at
/// least [`MIN_SCALED_JACOBIAN`] (or the passes run out; then invalid elements are an error).
fn extrude_with_repair(
    grid: &FaceGrid,
    normals: &[Vec3],
    thickness: &[[f64; 4]],
    layers: &[usize],
) -> Result<Extruded> {
    let neighbours = grid.node_neighbours();
    let mut depth_scale = vec![1.0; grid.positions.len()];
    let mut passes = 0;
    let mut stalled = false;
    loop {
        let mesh = extrude(grid, normals, thickness, layers, &depth_scale);
        let qualities = element_qualities(&mesh);
        let report = summarise(&qualities, QUALITY_THRESHOLD);
        let cells = grid.cells.len();
        let mut bad_columns = vec![false; grid.positions.len()];
        let mut any = false;
        for (e, q) in qualities.iter().enumerate() {
            if !q.is_valid() || q.min_scaled_jacobian < MIN_SCALED_JACOBIAN {
                for &n in &grid.cells[e % cells] {
                    bad_columns[n as usize] = true;
                }
                any = true;
            }
        }
        if !any || stalled || passes == MAX_REPAIR_PASSES {
            if report.inverted > 0 {
                return Err(Error::Invalid(format!(
                    "the generic model has {} inverted elements after {passes} depth repairs (element id {}); try another --resolution",
                    report.inverted,
                    report.worst_element.map(|e| mesh.element_ids[e as usize]).unwrap_or(0)
                )));
            }
            return Ok((mesh, depth_scale, passes, report));
        }
        passes += 1;
        let mut reduced = false;
        for n in 0..depth_scale.len() {
            if bad_columns[n] && depth_scale[n] > MIN_DEPTH_SCALE {
                depth_scale[n] = (depth_scale[n] * DEPTH_REDUCTION).max(MIN_DEPTH_SCALE);
                reduced = true;
            }
        }
        if !reduced {
            // Every bad column is at its floor: shortening more would not help.
            stalled = true;
            continue;
        }
        // Spread: no column more than DEPTH_SLOPE deeper (in scale) than its shallowest
        // neighbour, so the limited bone surface stays smooth.
        let spread: Vec<f64> = (0..depth_scale.len())
            .map(|n| {
                let neighbour_min = neighbours[n]
                    .iter()
                    .map(|&m| depth_scale[m as usize])
                    .fold(1.0f64, f64::min);
                depth_scale[n].min(neighbour_min + DEPTH_SLOPE)
            })
            .collect();
        depth_scale = spread;
    }
}

/// Node layer k (0 = skin .. `layers.len()` = bone) of surface node s has index `k * S + s`;
/// element layer L (0 = skin .. `layers.len() - 1` = muscle; `layers[L]` its tissue) of cell c
/// has index `L * C + c`, its nodes 1-4 on node layer L + 1 (deeper) and 5-8 on node layer L,
/// counter-clockwise seen from outside. A tissue split into several element layers is split
/// into equal thicknesses.
fn extrude(
    grid: &FaceGrid,
    normals: &[Vec3],
    thickness: &[[f64; 4]],
    layers: &[usize],
    depth_scale: &[f64],
) -> VolumeMesh {
    let s = grid.positions.len();
    let splits: Vec<f64> = layers
        .iter()
        .map(|&t| layers.iter().filter(|&&u| u == t).count() as f64)
        .collect();
    let mut mesh = VolumeMesh::default();
    for k in 0..=layers.len() {
        for n in 0..s {
            let depth: f64 = (0..k).map(|l| thickness[n][layers[l]] / splits[l]).sum();
            let offset = depth * depth_scale[n];
            let mut p = sub(grid.positions[n], scale(normals[n], offset));
            if grid.on_midline(n as u32) {
                p[0] = 0.0;
            }
            mesh.positions.push(p);
        }
    }
    mesh.node_ids = (1..=mesh.positions.len() as u64).collect();
    for layer in 0..layers.len() {
        let (top, bottom) = ((layer * s) as u32, ((layer + 1) * s) as u32);
        for cell in &grid.cells {
            let b = cell.map(|n| n + bottom);
            let t = cell.map(|n| n + top);
            mesh.elements.push(Element::hex8([
                b[0], b[1], b[2], b[3], t[0], t[1], t[2], t[3],
            ]));
        }
    }
    mesh.element_ids = (1..=mesh.elements.len() as u64).collect();
    let cells = grid.cells.len() as u32;
    for (tissue, name) in LAYERS.iter().enumerate() {
        let set = (0..layers.len())
            .filter(|&l| layers[l] == tissue)
            .flat_map(|l| l as u32 * cells..(l as u32 + 1) * cells)
            .collect();
        mesh.element_sets.insert(name.to_string(), set);
    }
    mesh
}

/// Muscle element sets and the per-element fibres (zero outside the muscles) in the element
/// layer `muscle_layer`.
fn add_muscles(
    mesh: &mut VolumeMesh,
    grid: &FaceGrid,
    vertices: &[Vec3],
    muscle_layer: usize,
) -> Vec<Vec3> {
    let cells = grid.cells.len();
    let sites: Vec<MuscleSite> = (0..cells)
        .map(|c| {
            let e = mesh.elements[muscle_layer * cells + c];
            let centroid = |nodes: &[u32]| {
                let mut p = [0.0; 3];
                for &n in nodes {
                    p = add(p, scale(mesh.positions[n as usize], 0.25));
                }
                p
            };
            let (bottom, top) = (centroid(&e.nodes[..4]), centroid(&e.nodes[4..8]));
            let skin = {
                let mut p = [0.0; 3];
                for &n in &grid.cells[c] {
                    p = add(p, scale(grid.positions[n as usize], 0.25));
                }
                p
            };
            // The face normal of the element's top quad (diagonals' cross product), oriented
            // outward: robust where the column is short.
            let t = &e.nodes[4..];
            let diag = cross(
                sub(mesh.positions[t[2] as usize], mesh.positions[t[0] as usize]),
                sub(mesh.positions[t[3] as usize], mesh.positions[t[1] as usize]),
            );
            let column = sub(top, bottom);
            let normal = if distance(top, bottom) > 0.0 && super::grid::dot(diag, column) > 0.0 {
                normalize(add(normalize(diag), normalize(column)))
            } else {
                normalize(diag)
            };
            MuscleSite {
                skin_point: skin,
                normal,
            }
        })
        .collect();
    let assignment = assign_muscles(vertices, &sites);
    let names = muscle_names();
    let mut sets: Vec<Vec<u32>> = vec![Vec::new(); names.len()];
    let mut fibres = vec![[0.0; 3]; mesh.elements.len()];
    for (c, a) in assignment.iter().enumerate() {
        if let Some((muscle, fibre)) = a {
            let e = muscle_layer * cells + c;
            sets[*muscle].push(e as u32);
            fibres[e] = *fibre;
        }
    }
    for (name, set) in names.into_iter().zip(sets) {
        mesh.element_sets.insert(name, set);
    }
    fibres
}

/// `skin_surface`, `bone_attached`, `mandible_attached`, `maxilla_attached`, `orbit_held`,
/// `nasal_cartilage_held`, `fascia_held`, `free`; the bone is node layer `element_layers` (the deepest).
fn add_node_sets(mesh: &mut VolumeMesh, grid: &FaceGrid, vertices: &[Vec3], element_layers: usize) {
    let s = grid.positions.len() as u32;
    let deep = element_layers as u32 * s;
    let rules = AttachmentRules::new(vertices);
    let mut sets: BTreeMap<&str, Vec<u32>> = BTreeMap::new();
    sets.insert("skin_surface", (0..s).collect());
    for n in 0..s {
        let node = deep + n;
        match rules.classify(grid.positions[n as usize]) {
            Attachment::Free => sets.entry("free").or_default().push(node),
            Attachment::Orbit => sets.entry("orbit_held").or_default().push(node),
            Attachment::NasalCartilage => {
                sets.entry("nasal_cartilage_held").or_default().push(node)
            }
            Attachment::Fascia => sets.entry("fascia_held").or_default().push(node),
            kind => {
                sets.entry("bone_attached").or_default().push(node);
                match kind {
                    Attachment::Mandible => sets.entry("mandible_attached").or_default().push(node),
                    Attachment::Maxilla => sets.entry("maxilla_attached").or_default().push(node),
                    _ => {}
                }
            }
        }
    }
    for name in [
        "skin_surface",
        "bone_attached",
        "mandible_attached",
        "maxilla_attached",
        "orbit_held",
        "nasal_cartilage_held",
        "fascia_held",
        "free",
    ] {
        mesh.node_sets
            .insert(name.to_string(), sets.remove(name).unwrap_or_default());
    }
}

/// Each landmark on the nearest skin node (midline landmarks on the nearest midline node).
fn place_landmarks(
    mesh: &VolumeMesh,
    grid: &FaceGrid,
    vertices: &[Vec3],
) -> BTreeMap<String, ModelLandmark> {
    let mut out = BTreeMap::new();
    for target in landmark_targets(vertices) {
        let on_midline = target.position[0].abs() < 1e-9;
        let node = (0..grid.positions.len() as u32)
            .filter(|&n| !on_midline || grid.on_midline(n))
            .min_by(|&a, &b| {
                let da = distance(grid.positions[a as usize], target.position);
                let db = distance(grid.positions[b as usize], target.position);
                da.total_cmp(&db)
            })
            .expect("the grid has nodes");
        out.insert(
            target.name,
            ModelLandmark {
                node,
                position: mesh.positions[node as usize],
                source: target.source,
            },
        );
    }
    out
}
