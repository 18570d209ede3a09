//! InVesalius' `.inv3` project (a tar of plists and the raw voxel matrix) read into a volume.

use super::*;

/// The CT of an InVesalius project (`.inv3`, a gzip'd tar): `main.plist` gives the shape
/// (z, y, x) and spacing (x, y, z mm), `matrix.dat` the raw little-endian int16 voxels in z-y-x
/// order. The affine is the voxel sizes along +x, +y, +z (InVesalius keeps no patient position).
pub fn inv3_to_volume(inv3: &[u8]) -> Result<ImageVolume> {
    let tar = gunzip(inv3, "Cranium.inv3")?;
    let entries = tar_entries(&tar);
    let by_suffix = |suffix: &str| {
        entries
            .iter()
            .find(|(n, _)| n.ends_with(suffix))
            .map(|(_, b)| *b)
    };
    let plist =
        by_suffix("main.plist").ok_or_else(|| Error::Invalid("inv3: no main.plist".into()))?;
    let matrix =
        by_suffix("matrix.dat").ok_or_else(|| Error::Invalid("inv3: no matrix.dat".into()))?;
    let plist = String::from_utf8_lossy(plist);
    let shape = plist_numbers(&plist, "shape")
        .ok_or_else(|| Error::Invalid("inv3 main.plist: no matrix shape".into()))?;
    let spacing = plist_numbers(&plist, "spacing")
        .ok_or_else(|| Error::Invalid("inv3 main.plist: no spacing".into()))?;
    if shape.len() != 3 || spacing.len() != 3 {
        return Err(Error::Invalid(format!(
            "inv3 main.plist: shape {shape:?} / spacing {spacing:?} are not 3 numbers"
        )));
    }
    inv3_arrays_to_volume(
        matrix,
        [shape[0] as usize, shape[1] as usize, shape[2] as usize],
        [spacing[0], spacing[1], spacing[2]],
    )
}

/// Raw z-y-x int16 voxels of shape (nz, ny, nx) and spacing (sx, sy, sz) -> a volume.
pub fn inv3_arrays_to_volume(
    raw: &[u8],
    shape_zyx: [usize; 3],
    spacing_xyz: [f64; 3],
) -> Result<ImageVolume> {
    let [nz, ny, nx] = shape_zyx;
    let n = nx * ny * nz;
    if raw.len() != 2 * n {
        return Err(Error::Invalid(format!(
            "inv3 matrix.dat has {} bytes; shape {nz} x {ny} x {nx} of int16 needs {}",
            raw.len(),
            2 * n
        )));
    }
    // z-y-x order with x fastest is exactly NIfTI's i-fastest order.
    let data: Vec<i16> = raw
        .chunks_exact(2)
        .map(|c| i16::from_le_bytes([c[0], c[1]]))
        .collect();
    ImageVolume::new(
        [nx, ny, nz],
        ImageVolume::axis_aligned_affine(spacing_xyz, [0.0; 3]),
        VoxelData::I16(data),
    )
}

/// The numbers of `<key>KEY</key><array>...</array>` in an XML plist (integers or reals).
pub fn plist_numbers(plist: &str, key: &str) -> Option<Vec<f64>> {
    let at = plist.find(&format!("<key>{key}</key>"))?;
    let rest = &plist[at..];
    let start = rest.find("<array>")?;
    let end = rest[start..].find("</array>")? + start;
    let body = &rest[start..end];
    let mut out = Vec::new();
    let mut s = body;
    while let Some(open) = s.find('<') {
        let close = s[open..].find('>')? + open;
        let tag = &s[open + 1..close];
        if tag == "integer" || tag == "real" {
            let end = s[close..].find('<')? + close;
            out.push(s[close + 1..end].trim().parse().ok()?);
            s = &s[end..];
        } else {
            s = &s[close + 1..];
        }
    }
    Some(out)
}
