//! A minimal DICOM writer: an int16 volume as a series of explicit VR little endian CT slices.

use std::path::Path;

use crate::mesh::{ImageVolume, Vec3, VoxelData};
use crate::{Error, Result};

const EXPLICIT_LE: &str = "1.2.840.10008.1.2.1";

/// Writes a scalar int16 volume as a series of explicit VR little endian CT slices (one file per
/// k, `slice_0001.dcm` ...), positions and orientation from the affine (RAS -> LPS). A minimal
/// data set for tests and exchange: it carries the geometry and pixel tags only, not a complete
/// CT Image IOD.
pub fn write_dicom_series(
    dir: impl AsRef<Path>,
    volume: &ImageVolume,
    series_uid: &str,
) -> Result<()> {
    let dir = dir.as_ref();
    let VoxelData::I16(data) = &volume.data else {
        return Err(Error::Invalid(
            "write_dicom_series writes int16 volumes only".into(),
        ));
    };
    let [nx, ny, nz] = volume.dims;
    let a = &volume.affine;
    let col = |c: usize| -> Vec3 { [-a[0][c], -a[1][c], a[2][c]] };
    let (ci, cj) = (col(0), col(1));
    let (si, sj) = (volume.spacing[0], volume.spacing[1]);
    let iop = [
        ci[0] / si,
        ci[1] / si,
        ci[2] / si,
        cj[0] / sj,
        cj[1] / sj,
        cj[2] / sj,
    ];
    for k in 0..nz {
        let o = volume.voxel_to_world([0.0, 0.0, k as f64]);
        let ipp = [-o[0], -o[1], o[2]];
        let mut ds = Vec::new();
        let ds_list = |v: &[f64]| {
            v.iter()
                .map(|x| format!("{x:.6}"))
                .collect::<Vec<_>>()
                .join("\\")
        };
        put(&mut ds, (0x0008, 0x0060), b"CS", b"CT");
        put(
            &mut ds,
            (0x0018, 0x0050),
            b"DS",
            ds_list(&[volume.spacing[2]]).as_bytes(),
        );
        put(&mut ds, (0x0020, 0x000E), b"UI", series_uid.as_bytes());
        put(
            &mut ds,
            (0x0020, 0x0013),
            b"IS",
            (k + 1).to_string().as_bytes(),
        );
        put(&mut ds, (0x0020, 0x0032), b"DS", ds_list(&ipp).as_bytes());
        put(&mut ds, (0x0020, 0x0037), b"DS", ds_list(&iop).as_bytes());
        put(&mut ds, (0x0028, 0x0002), b"US", &1u16.to_le_bytes());
        put(&mut ds, (0x0028, 0x0004), b"CS", b"MONOCHROME2");
        put(&mut ds, (0x0028, 0x0010), b"US", &(ny as u16).to_le_bytes());
        put(&mut ds, (0x0028, 0x0011), b"US", &(nx as u16).to_le_bytes());
        put(
            &mut ds,
            (0x0028, 0x0030),
            b"DS",
            ds_list(&[sj, si]).as_bytes(),
        );
        put(&mut ds, (0x0028, 0x0100), b"US", &16u16.to_le_bytes());
        put(&mut ds, (0x0028, 0x0101), b"US", &16u16.to_le_bytes());
        put(&mut ds, (0x0028, 0x0102), b"US", &15u16.to_le_bytes());
        put(&mut ds, (0x0028, 0x0103), b"US", &1u16.to_le_bytes());
        put(&mut ds, (0x0028, 0x1052), b"DS", b"0");
        put(&mut ds, (0x0028, 0x1053), b"DS", b"1");
        let mut px = Vec::with_capacity(nx * ny * 2);
        for j in 0..ny {
            for i in 0..nx {
                px.extend_from_slice(&data[volume.index(i, j, k)].to_le_bytes());
            }
        }
        put(&mut ds, (0x7FE0, 0x0010), b"OW", &px);
        let mut meta = Vec::new();
        put(&mut meta, (0x0002, 0x0010), b"UI", EXPLICIT_LE.as_bytes());
        let mut file = vec![0u8; 128];
        file.extend_from_slice(b"DICM");
        put(
            &mut file,
            (0x0002, 0x0000),
            b"UL",
            &(meta.len() as u32).to_le_bytes(),
        );
        file.extend_from_slice(&meta);
        file.extend_from_slice(&ds);
        crate::files::write_atomically(&dir.join(format!("slice_{:04}.dcm", k + 1)), &file)?;
    }
    Ok(())
}

/// Appends an explicit VR little endian element (values padded to even length).
fn put(out: &mut Vec<u8>, tag: (u16, u16), vr: &[u8; 2], value: &[u8]) {
    let mut v = value.to_vec();
    if v.len() % 2 == 1 {
        v.push(if vr == b"UI" { 0 } else { b' ' });
    }
    out.extend_from_slice(&tag.0.to_le_bytes());
    out.extend_from_slice(&tag.1.to_le_bytes());
    out.extend_from_slice(vr);
    if matches!(vr, b"OB" | b"OW" | b"SQ" | b"UN" | b"UT") {
        out.extend_from_slice(&[0, 0]);
        out.extend_from_slice(&(v.len() as u32).to_le_bytes());
    } else {
        out.extend_from_slice(&(v.len() as u16).to_le_bytes());
    }
    out.extend_from_slice(&v);
}
