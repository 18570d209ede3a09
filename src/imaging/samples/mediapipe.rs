//! MediaPipe's packed face mesh: the protobuf of its geometry pipeline metadata decoded by hand
//! (varints and length-delimited fields) into the canonical face, written as OBJ.

use super::*;

pub(super) fn varint(b: &[u8], at: &mut usize) -> Option<u64> {
    let mut v = 0u64;
    for shift in (0..64).step_by(7) {
        let byte = *b.get(*at)?;
        *at += 1;
        v |= ((byte & 0x7f) as u64) << shift;
        if byte & 0x80 == 0 {
            return Some(v);
        }
    }
    None
}

/// The fields of one protobuf message: (field number, wire type, payload or varint value).
/// One protobuf field: (field number, wire type, payload, varint value).
type ProtoField<'a> = (u64, u8, &'a [u8], u64);

/// A decoded MediaPipe mesh: vertices (x, y, z, u, v) and triangles.
pub type MediapipeMesh = (Vec<[f32; 5]>, Vec<[u32; 3]>);

pub(super) fn proto_fields(b: &[u8]) -> std::result::Result<Vec<ProtoField<'_>>, String> {
    let mut at = 0;
    let mut out = Vec::new();
    while at < b.len() {
        let key = varint(b, &mut at).ok_or("truncated key")?;
        let (field, wire) = (key >> 3, (key & 7) as u8);
        match wire {
            0 => {
                let v = varint(b, &mut at).ok_or("truncated varint")?;
                out.push((field, wire, &b[0..0], v));
            }
            1 | 5 => {
                let n = if wire == 1 { 8 } else { 4 };
                let p = b.get(at..at + n).ok_or("truncated fixed field")?;
                at += n;
                out.push((field, wire, p, 0));
            }
            2 => {
                let len = varint(b, &mut at).ok_or("truncated length")? as usize;
                let p = b
                    .get(at..at + len)
                    .ok_or("truncated length-delimited field")?;
                at += len;
                out.push((field, wire, p, 0));
            }
            w => return Err(format!("unsupported wire type {w} at byte {at}")),
        }
    }
    Ok(out)
}

/// The face mesh of MediaPipe's geometry pipeline metadata: field 1 is the mesh, whose field 3
/// holds the vertex buffer (x, y, z, u, v per vertex, float) and field 4 the triangle indices.
pub fn decode_mediapipe_mesh(proto: &[u8]) -> Result<MediapipeMesh> {
    let bad = |m: String| Error::Invalid(format!("MediaPipe mesh protobuf: {m}"));
    let top = proto_fields(proto).map_err(bad)?;
    let mesh = top
        .iter()
        .find(|f| f.0 == 1 && f.1 == 2)
        .ok_or_else(|| bad("no field 1 (mesh)".into()))?
        .2;
    let mut floats: Vec<f32> = Vec::new();
    let mut indices: Vec<u32> = Vec::new();
    for (field, wire, payload, value) in proto_fields(mesh).map_err(bad)? {
        match (field, wire) {
            (3, 2) => floats.extend(
                payload
                    .chunks_exact(4)
                    .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])),
            ),
            (3, 5) => floats.push(f32::from_le_bytes([
                payload[0], payload[1], payload[2], payload[3],
            ])),
            (4, 2) => {
                let mut at = 0;
                while at < payload.len() {
                    indices.push(
                        varint(payload, &mut at)
                            .ok_or_else(|| bad("truncated packed index".into()))?
                            as u32,
                    );
                }
            }
            (4, 0) => indices.push(value as u32),
            _ => {}
        }
    }
    if floats.len() % 5 != 0 || indices.len() % 3 != 0 || floats.is_empty() {
        return Err(bad(format!(
            "{} floats and {} indices are not whole vertices (5) and triangles (3)",
            floats.len(),
            indices.len()
        )));
    }
    let verts: Vec<[f32; 5]> = floats
        .chunks_exact(5)
        .map(|c| [c[0], c[1], c[2], c[3], c[4]])
        .collect();
    let tris: Vec<[u32; 3]> = indices
        .chunks_exact(3)
        .map(|c| [c[0], c[1], c[2]])
        .collect();
    if let Some(t) = tris
        .iter()
        .find(|t| t.iter().any(|&i| i as usize >= verts.len()))
    {
        return Err(bad(format!(
            "triangle {t:?} refers past the {} vertices",
            verts.len()
        )));
    }
    Ok((verts, tris))
}

/// The canonical face OBJ (cm, as MediaPipe gives it) from the packed assets file.
pub fn mediapipe_obj_from_packed_assets(data: &[u8]) -> Result<String> {
    let proto = data.get(MEDIAPIPE_MESH_BYTES).ok_or_else(|| {
        Error::Invalid(format!(
            "packed assets file has {} bytes, the mesh lies at {:?}",
            data.len(),
            MEDIAPIPE_MESH_BYTES
        ))
    })?;
    let (verts, tris) = decode_mediapipe_mesh(proto)?;
    Ok(mediapipe_obj_text(&verts, &tris))
}

/// The OBJ text, in the layout of the reference copy: `v`, then `vt`, then `f a/a b/b c/c`.
pub fn mediapipe_obj_text(verts: &[[f32; 5]], tris: &[[u32; 3]]) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    for v in verts {
        let _ = writeln!(s, "v {:.6} {:.6} {:.6}", v[0], v[1], v[2]);
    }
    for v in verts {
        let _ = writeln!(s, "vt {:.6} {:.6}", v[3], v[4]);
    }
    for t in tris {
        let [a, b, c] = t.map(|i| i + 1);
        let _ = writeln!(s, "f {a}/{a} {b}/{b} {c}/{c}");
    }
    s
}
