//! The image-based alternative to the surface fit: the model, placed by the global start, is
//! voxelised into CT-like values ([`super::reference`]) and registered to the patient's CT as an
//! image (cubic B-spline free-form deformation, Mattes mutual information, multi-resolution;
//! [`super::bspline`]); every node then moves by the field at its position. This is the route of
//! the atlas-based face models (a voxelised model registered to the CT, the field applied to the
//! mesh); the surface fit (elastic skin registration and bone pairing along the columns) is the
//! default because it puts the skin and bone nodes on the patient's surfaces exactly, where an
//! image registration leaves them within its own accuracy. Units: mm, HU.

use rayon::prelude::*;

use crate::mesh::{ImageVolume, VolumeMesh};

use super::bspline::{self, Image, Metric, Params};
use super::reference::{boundary, flags, layer_hu, reference_volume, AIR_HU};
use super::surface::{edge_key, edge_uses};

/// Settings of the image-based fit.
#[derive(Clone, Debug)]
pub struct ImageFitParams {
    /// Voxel size of the reference volume (mm): the grid over the placed model's bounding box.
    pub voxel_mm: f64,
    /// Margin of that box around the model (mm): air in front, the skull behind.
    pub margin_mm: f64,
    /// How deep behind the model's bone-attached surface the reference volume is bone (mm).
    pub bone_depth_mm: f64,
    /// The registration (metric, final grid spacing, levels, iterations, samples).
    pub registration: Params,
}

impl Default for ImageFitParams {
    fn default() -> Self {
        ImageFitParams {
            voxel_mm: 2.0,
            margin_mm: 10.0,
            bone_depth_mm: 6.0,
            registration: Params {
                metric: Metric::MattesMutualInformation,
                ..Params::default()
            },
        }
    }
}

/// What the image registration did, for the report.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ImageFitOutcome {
    /// The reference volume's grid (voxels) and voxel size (mm).
    pub reference_dims: [usize; 3],
    pub voxel_mm: f64,
    pub registration: bspline::Outcome,
    /// The skin distance (model to the patient's skin, inside the scanned region) after the
    /// global start, before the registration (mm), for comparison with `skin_distance_mm`.
    pub skin_distance_before_mm: Option<super::qa::DistanceStats>,
    /// The largest and mean node move by the field (mm).
    pub largest_move_mm: f64,
    pub mean_move_mm: f64,
}

/// Moves every node of `mesh` (placed in the CT's frame by the global start) by the B-spline
/// field that registers the model's reference volume to `ct`; `skin_nodes` and `bone_nodes`
/// bound the model for the voxelisation.
pub fn fit_to_ct_image(
    mesh: &mut VolumeMesh,
    skin_nodes: &[u32],
    bone_nodes: &[u32],
    ct: &ImageVolume,
    params: &ImageFitParams,
) -> crate::Result<ImageFitOutcome> {
    let grid = reference_grid(mesh, params)?;
    let mut reference = reference_volume(
        mesh,
        &element_values(mesh),
        skin_nodes,
        bone_nodes,
        &grid,
        params.bone_depth_mm,
    )?;
    leave_out_beyond_the_model(&mut reference, mesh, skin_nodes, bone_nodes)?;
    let patient = Image::from_volume(ct)?;
    let (field, registration) =
        bspline::register(&reference, &patient, &params.registration, |_, _| {})?;
    let moves: Vec<f64> = mesh
        .positions
        .par_iter_mut()
        .map(|p| {
            let u = field.displacement(*p);
            *p = [p[0] + u[0], p[1] + u[1], p[2] + u[2]];
            (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt()
        })
        .collect();
    Ok(ImageFitOutcome {
        reference_dims: grid.dims,
        voxel_mm: params.voxel_mm,
        registration,
        skin_distance_before_mm: None,
        largest_move_mm: moves.iter().copied().fold(0.0, f64::max),
        mean_move_mm: moves.iter().sum::<f64>() / moves.len().max(1) as f64,
    })
}

/// Marks as unknown (NaN: not sampled by the registration) the reference's air voxels that the
/// model does not describe: those nearer its bone surface than its skin (behind the skull's
/// bone layer: brain, sinuses) and those whose closest skin point lies on a triangle at the
/// skin's border (beside the model's outline, where the patient's head goes on, and in front of
/// the eye and nostril openings and the mouth slit). Without it the model's edges, air all round, were
/// pulled onto the patient's continuing tissue (on a synthetic cap the skin ended 6.5 mm off,
/// from 2 mm at the start).
fn leave_out_beyond_the_model(
    reference: &mut Image,
    mesh: &VolumeMesh,
    skin_nodes: &[u32],
    bone_nodes: &[u32],
) -> crate::Result<()> {
    let n = mesh.node_count();
    let (skin, skin_triangles) = boundary(mesh, &flags(n, skin_nodes))?;
    let (bone, _) = boundary(mesh, &flags(n, bone_nodes))?;
    let border = border_triangles(&skin_triangles);
    let [nx, ny, _] = reference.dims;
    let grid = reference.clone();
    reference
        .data
        .par_iter_mut()
        .enumerate()
        .filter(|(_, v)| **v == AIR_HU)
        .for_each(|(flat, v)| {
            let q = [flat % nx, (flat / nx) % ny, flat / (nx * ny)].map(|i| i as f64);
            let p = grid.index_to_ras(q);
            let near_skin = skin.closest(p);
            if bone.closest(p).distance < near_skin.distance || border[near_skin.triangle as usize]
            {
                *v = f32::NAN;
            }
        });
    Ok(())
}

/// Whether each triangle has an edge no other triangle shares (the surface's border).
fn border_triangles(triangles: &[[u32; 3]]) -> Vec<bool> {
    let uses = edge_uses(triangles);
    triangles
        .iter()
        .map(|t| (0..3).any(|k| uses[&edge_key(t[k], t[(k + 1) % 3])] == 1))
        .collect()
}

/// Each element's CT-like value from the layer (element set) it belongs to; 40 HU (soft
/// tissue) for an element of no layer.
fn element_values(mesh: &VolumeMesh) -> Vec<f32> {
    let mut values = vec![40.0f32; mesh.element_count()];
    for layer in ["skin", "dermis", "hypodermis", "muscle"] {
        let hu = layer_hu(layer);
        for &e in mesh
            .element_sets
            .get(layer)
            .map(Vec::as_slice)
            .unwrap_or(&[])
        {
            if let Some(v) = values.get_mut(e as usize) {
                *v = hu;
            }
        }
    }
    values
}

/// An axis-aligned RAS grid of `voxel_mm` over the mesh's bounding box plus the margin.
fn reference_grid(mesh: &VolumeMesh, params: &ImageFitParams) -> crate::Result<Image> {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for p in &mesh.positions {
        for a in 0..3 {
            lo[a] = lo[a].min(p[a] - params.margin_mm);
            hi[a] = hi[a].max(p[a] + params.margin_mm);
        }
    }
    let h = params.voxel_mm;
    if h.is_nan() || h <= 0.0 || lo.iter().chain(&hi).any(|v| !v.is_finite()) {
        return Err(crate::Error::Invalid(
            "image fit: the model has no finite positions or the voxel size is not positive".into(),
        ));
    }
    let dims = [0, 1, 2].map(|a| ((hi[a] - lo[a]) / h).ceil() as usize + 1);
    let affine = [
        [h, 0.0, 0.0, lo[0]],
        [0.0, h, 0.0, lo[1]],
        [0.0, 0.0, h, lo[2]],
    ];
    Image::new(dims, affine, vec![0.0; dims.iter().product()])
}
