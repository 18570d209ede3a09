//! Tests of the bone pairing: synthetic shells and CTs with known answers. The shared shapes
//! (the radial cap of columns, shells with holes, CTs around the cap's axis) are here; the
//! tests of the pairing along the columns and from the neighbours (`mod.rs`, `neighbours.rs`)
//! in `columns.rs`, those of what the CT shows beneath them (`beneath.rs`) in `beneath.rs`.

use super::*;
use crate::register::test_support::sphere;

mod beneath;
mod columns;

/// The bone surface alone (no CT, no scanned region).
fn surface(index: &SurfaceIndex) -> PatientBone<'_> {
    PatientBone {
        surface: index,
        ct: None,
        region: None,
    }
}

/// The angular radius (rad) of the opening of [`shell_with_opening`].
const OPENING: f64 = 0.25;

/// The angle of `p` from the +z axis (rad).
fn polar_angle(p: Vec3) -> f64 {
    (p[2] / norm(p)).clamp(-1.0, 1.0).acos()
}

/// A CT around the cap's axis (+z): 0.5 mm voxels, x and y from -32 to +32 mm, `slices` of them
/// from z = `z_from` up, each voxel's value (HU) `value(its centre)`.
fn cap_ct(z_from: f64, slices: usize, value: impl Fn(Vec3) -> f32) -> ImageVolume {
    let h = 0.5;
    let (lo, n) = ([-32.0, -32.0, z_from], [129, 129, slices]);
    let mut data = Vec::with_capacity(n[0] * n[1] * n[2]);
    for k in 0..n[2] {
        for j in 0..n[1] {
            for i in 0..n[0] {
                data.push(value([
                    lo[0] + i as f64 * h,
                    lo[1] + j as f64 * h,
                    lo[2] + k as f64 * h,
                ]));
            }
        }
    }
    ImageVolume::new(
        n,
        ImageVolume::axis_aligned_affine([h; 3], lo),
        crate::mesh::VoxelData::F32(data),
    )
    .unwrap()
}

/// A bone shell (r = 40) with a round opening of [`OPENING`] about +z.
fn shell_with_opening() -> crate::mesh::TriSurface {
    shell_with_hole(OPENING)
}

/// A bone shell (r = 40) with a round opening of angular radius `hole` (rad) about +z.
fn shell_with_hole(hole: f64) -> crate::mesh::TriSurface {
    sphere_where(40.0, |angle| angle > hole)
}

/// The triangles of a sphere of radius `r` whose centroid's polar angle (rad, from +z) is
/// kept by `keep`.
fn sphere_where(r: f64, keep: impl Fn(f64) -> bool) -> crate::mesh::TriSurface {
    let mut shell = sphere(r, 96);
    let positions = shell.positions.clone();
    shell.triangles.retain(|t| {
        let centroid = t
            .iter()
            .fold([0.0; 3], |acc, &v| add(acc, positions[v as usize]));
        keep(polar_angle(centroid))
    });
    shell
}

/// A cap of 17 x 17 radial columns about +z, 0.075 rad apart (3 mm at r = 40): per column
/// its skin node (r = 50) and its bone node (r = 38); the node positions, the columns (skin
/// node first) and the unit directions.
fn radial_cap() -> (Vec<Vec3>, Vec<Vec<u32>>, Vec<Vec3>) {
    let (mut start, mut columns, mut directions) = (Vec::new(), Vec::new(), Vec::new());
    for i in -8..=8 {
        for j in -8..=8 {
            let (a, b) = (0.075 * i as f64, 0.075 * j as f64);
            let d = [a.tan(), b.tan(), 1.0];
            let d = scale(d, 1.0 / norm(d));
            let top = start.len() as u32;
            start.push(scale(d, 50.0));
            start.push(scale(d, 38.0));
            columns.push(vec![top, top + 1]);
            directions.push(d);
        }
    }
    (start, columns, directions)
}

/// The radial cap's columns, every one bone-attached, paired with `bone` and the CT `ct`.
fn pair_cap(
    bone: &crate::mesh::TriSurface,
    ct: Option<&ImageVolume>,
) -> (Vec<BoneTarget>, Vec<(u32, Pairing)>, BonePairingReport) {
    pair_cap_with(bone, ct, &BonePairingParams::default())
}

/// [`pair_cap`] with the pairing's parameters `params`.
fn pair_cap_with(
    bone: &crate::mesh::TriSurface,
    ct: Option<&ImageVolume>,
    params: &BonePairingParams,
) -> (Vec<BoneTarget>, Vec<(u32, Pairing)>, BonePairingReport) {
    let index = SurfaceIndex::new(bone).unwrap();
    let (start, columns, _) = radial_cap();
    let covered = vec![ColumnBottom::Bone; start.len()];
    let patient = PatientBone {
        surface: &index,
        ct,
        region: None,
    };
    pair_columns_with_bone(&columns, &start, &start, &covered, &patient, params)
}

/// `shell` and a far wall of bone behind it, a sphere of r = 30.
fn with_far_wall(shell: crate::mesh::TriSurface) -> crate::mesh::TriSurface {
    joined(shell, &sphere(30.0, 96))
}

/// The two surfaces as one.
fn joined(mut a: crate::mesh::TriSurface, b: &crate::mesh::TriSurface) -> crate::mesh::TriSurface {
    let offset = a.positions.len() as u32;
    a.positions.extend(&b.positions);
    a.triangles
        .extend(b.triangles.iter().map(|t| t.map(|v| v + offset)));
    a
}
