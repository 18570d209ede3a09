//! The MediaPipe canonical face (`mediapipe_canonical_face_468.obj`, see the data's PROVENANCE.md):
//! 468 vertices, 898 triangles, one UV per vertex; units cm, +y up, +z out of the face, the
//! subject's left at +x. Read here into a [`TriSurface`] in millimetres.
//!
//! Read with the imaging stage's OBJ reader; this file adds the scaling and the topology checks.

use std::path::Path;

use crate::imaging::surface_io::parse_obj;
use crate::mesh::TriSurface;
use crate::{Error, Result};

/// Vertex count of the MediaPipe face mesh topology.
pub const MEDIAPIPE_VERTICES: usize = 468;

/// Millimetres per centimetre: the canonical face is in cm, the model in mm.
pub const CM_TO_MM: f64 = 10.0;

/// Reads the canonical face and scales it to mm. Each vertex must carry exactly one UV (the
/// MediaPipe file pairs vertex `i` with texture coordinate `i`).
pub fn read_canonical_face(path: &Path) -> Result<TriSurface> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    parse_canonical_face(&text, &path.display().to_string())
}

/// Parses the OBJ text of the canonical face (`file` names it in errors) with the imaging stage's
/// OBJ reader, scales it to mm and checks that it has the MediaPipe topology with UVs.
pub fn parse_canonical_face(text: &str, file: &str) -> Result<TriSurface> {
    let mut surface = parse_obj(text, file, None)?;
    if surface.positions.len() != MEDIAPIPE_VERTICES {
        return Err(Error::Invalid(format!(
            "{file}: {} vertices, but the MediaPipe canonical face has {MEDIAPIPE_VERTICES}; the model's landmarks index that topology",
            surface.positions.len()
        )));
    }
    if surface.uvs.as_ref().map(Vec::len) != Some(MEDIAPIPE_VERTICES) {
        return Err(Error::Invalid(format!(
            "{file}: no texture coordinate per vertex; the canonical face pairs vertex i with UV i and the grid is built in UV"
        )));
    }
    for p in &mut surface.positions {
        for x in p.iter_mut() {
            *x *= CM_TO_MM;
        }
    }
    Ok(surface)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_input_names_the_file() {
        let err = parse_canonical_face("v 1 2\n", "x.obj").unwrap_err();
        assert!(err.to_string().contains("x.obj:1"), "{err}");
        let err = parse_canonical_face(
            "v 1 2 3\nv 1 2 4\nv 1 3 3\nvt 0 0\nf 1/1 2/1 3/1\n",
            "x.obj",
        )
        .unwrap_err();
        assert!(err.to_string().contains("468"), "{err}");
    }
}
