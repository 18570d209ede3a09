//! Results for ParaView: a VTK XML UnstructuredGrid (`.vtu`, ASCII) with the displacement (mm)
//! as point data and per-element fields (von Mises stress in MPa, Jacobian, ...) as cell data.
//!
//! Node order: VTK_HEXAHEDRON (12) is CalculiX's C3D8 order; for VTK_WEDGE (13) VTK wants the
//! first triangle's normal to point away from the second triangle, while C3D6's points towards
//! it, so each triangle's last two nodes are swapped.

use std::fmt::Write as _;
use std::path::Path;

use crate::mesh::{ElementKind, VolumeMesh};
use crate::{Error, Result};

pub const VTK_HEXAHEDRON: u8 = 12;
pub const VTK_WEDGE: u8 = 13;

/// A named per-element field for the cell data.
#[derive(Clone, Copy, Debug)]
pub struct CellField<'a> {
    pub name: &'a str,
    pub values: &'a [f64],
}

/// VTK's quadratic cell types.
pub const VTK_QUADRATIC_TETRA: u8 = 24;
pub const VTK_QUADRATIC_HEXAHEDRON: u8 = 25;
pub const VTK_QUADRATIC_WEDGE: u8 = 26;

/// The VTK type and the element's nodes in VTK order. C3D8, C3D20 and C3D10 share VTK's node
/// order; VTK's wedge has its first triangle's normal pointing away from the second triangle,
/// the reverse of C3D6 / C3D15, so the triangles (and their mid-side nodes) are reversed.
pub fn vtk_cell(kind: ElementKind, nodes: &[u32]) -> (u8, Vec<u32>) {
    let pick = |order: &[usize]| order.iter().map(|&i| nodes[i]).collect();
    match kind {
        ElementKind::Hex8 => (VTK_HEXAHEDRON, nodes[..8].to_vec()),
        ElementKind::Wedge6 => (VTK_WEDGE, pick(&[0, 2, 1, 3, 5, 4])),
        ElementKind::Hex20 | ElementKind::Hex20Reduced => {
            (VTK_QUADRATIC_HEXAHEDRON, nodes[..20].to_vec())
        }
        ElementKind::Wedge15 => (
            VTK_QUADRATIC_WEDGE,
            pick(&[0, 2, 1, 3, 5, 4, 8, 7, 6, 11, 10, 9, 12, 14, 13]),
        ),
        ElementKind::Tet10 => (VTK_QUADRATIC_TETRA, nodes[..10].to_vec()),
    }
}

/// The document as text. `displacement` has one entry per node (mm); every cell field one value
/// per element.
pub fn vtu_string(
    mesh: &VolumeMesh,
    displacement: &[[f64; 3]],
    cell_fields: &[CellField<'_>],
) -> Result<String> {
    if displacement.len() != mesh.node_count() {
        return Err(Error::Invalid(format!(
            "VTU: {} displacements for {} nodes",
            displacement.len(),
            mesh.node_count()
        )));
    }
    for field in cell_fields {
        if field.values.len() != mesh.element_count() {
            return Err(Error::Invalid(format!(
                "VTU: cell field '{}' has {} values for {} elements",
                field.name,
                field.values.len(),
                mesh.element_count()
            )));
        }
    }
    let mut s = String::with_capacity(64 * (mesh.node_count() + mesh.element_count()) + 512);
    s.push_str("<?xml version=\"1.0\"?>\n");
    s.push_str(
        "<VTKFile type=\"UnstructuredGrid\" version=\"1.0\" byte_order=\"LittleEndian\" \
         header_type=\"UInt64\">\n<UnstructuredGrid>\n",
    );
    let _ = writeln!(
        s,
        "<Piece NumberOfPoints=\"{}\" NumberOfCells=\"{}\">",
        mesh.node_count(),
        mesh.element_count()
    );
    s.push_str("<PointData Vectors=\"displacement\">\n");
    data_array(
        &mut s,
        "Float64",
        "displacement",
        3,
        displacement.iter().flatten(),
    );
    data_array_ints(&mut s, "Int64", "node_id", mesh.node_ids.iter().copied());
    s.push_str("</PointData>\n<CellData>\n");
    for field in cell_fields {
        data_array(&mut s, "Float64", field.name, 1, field.values.iter());
    }
    data_array_ints(
        &mut s,
        "Int64",
        "element_id",
        mesh.element_ids.iter().copied(),
    );
    s.push_str("</CellData>\n<Points>\n");
    data_array(
        &mut s,
        "Float64",
        "position",
        3,
        mesh.positions.iter().flatten(),
    );
    s.push_str("</Points>\n<Cells>\n");
    let mut connectivity = Vec::new();
    let mut offsets = Vec::with_capacity(mesh.element_count());
    let mut types = Vec::with_capacity(mesh.element_count());
    for element in &mesh.elements {
        let (vtk_type, nodes) = vtk_cell(element.kind, element.node_slice());
        connectivity.extend(nodes.iter().map(|&n| n as u64));
        offsets.push(connectivity.len() as u64);
        types.push(vtk_type as u64);
    }
    data_array_ints(&mut s, "Int64", "connectivity", connectivity.into_iter());
    data_array_ints(&mut s, "Int64", "offsets", offsets.into_iter());
    data_array_ints(&mut s, "UInt8", "types", types.into_iter());
    s.push_str("</Cells>\n</Piece>\n</UnstructuredGrid>\n</VTKFile>\n");
    Ok(s)
}

fn data_array<'a>(
    s: &mut String,
    type_name: &str,
    name: &str,
    components: usize,
    values: impl Iterator<Item = &'a f64>,
) {
    let _ = writeln!(
        s,
        "<DataArray type=\"{type_name}\" Name=\"{}\" NumberOfComponents=\"{components}\" \
         format=\"ascii\">",
        xml_escape(name)
    );
    for (i, v) in values.enumerate() {
        // NaN is not valid XML number text for every reader; ParaView reads "nan" though, and a
        // missing value must stay visible, so it is written as is.
        let _ = write!(s, "{v:e}");
        s.push(if (i + 1) % (3 * components) == 0 {
            '\n'
        } else {
            ' '
        });
    }
    s.push_str("\n</DataArray>\n");
}

fn data_array_ints(s: &mut String, type_name: &str, name: &str, values: impl Iterator<Item = u64>) {
    let _ = writeln!(
        s,
        "<DataArray type=\"{type_name}\" Name=\"{name}\" format=\"ascii\">"
    );
    for (i, v) in values.enumerate() {
        let _ = write!(s, "{v}");
        s.push(if (i + 1) % 16 == 0 { '\n' } else { ' ' });
    }
    s.push_str("\n</DataArray>\n");
}

fn xml_escape(text: &str) -> String {
    text.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// Writes the `.vtu` atomically.
pub fn write_vtu(
    path: &Path,
    mesh: &VolumeMesh,
    displacement: &[[f64; 3]],
    cell_fields: &[CellField<'_>],
) -> Result<()> {
    let text = vtu_string(mesh, displacement, cell_fields)?;
    write_atomically(path, text.as_bytes())
}

pub use crate::files::write_atomically;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::Element;

    /// The signed volume of VTK's wedge: positive when the first triangle's normal points away
    /// from the second triangle (VTK's convention).
    fn vtk_wedge_orientation(p: &[[f64; 3]], n: &[u32]) -> f64 {
        let at = |i: usize| nalgebra::Vector3::from(p[n[i] as usize]);
        let normal = (at(1) - at(0)).cross(&(at(2) - at(0)));
        -normal.dot(&(at(3) - at(0)))
    }

    #[test]
    fn wedge_is_reordered_for_vtk_and_hex_is_not() {
        // A C3D6 wedge in CalculiX order: 1-2-3 counter-clockwise seen from 4-5-6 (positive
        // Jacobian), 4-5-6 above.
        let positions = vec![
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, 0.0, 1.0],
            [1.0, 0.0, 1.0],
            [0.0, 1.0, 1.0],
        ];
        let wedge = Element::wedge6([0, 1, 2, 3, 4, 5]);
        let (t, nodes) = vtk_cell(wedge.kind, wedge.node_slice());
        assert_eq!(t, VTK_WEDGE);
        assert!(vtk_wedge_orientation(&positions, &nodes) > 0.0);
        assert!(vtk_wedge_orientation(&positions, &[0, 1, 2, 3, 4, 5]) < 0.0);
        let hex = Element::hex8([0, 1, 2, 3, 4, 5, 6, 7]);
        assert_eq!(
            vtk_cell(hex.kind, hex.node_slice()),
            (VTK_HEXAHEDRON, vec![0, 1, 2, 3, 4, 5, 6, 7])
        );
    }

    #[test]
    fn document_has_the_arrays_and_counts() {
        let mesh = VolumeMesh::block([2.0, 1.0, 1.0], [2, 1, 1]);
        let u = vec![[0.5, 0.0, -1.0]; mesh.node_count()];
        let vm = vec![1.5; mesh.element_count()];
        let doc = vtu_string(
            &mesh,
            &u,
            &[CellField {
                name: "von_mises_MPa",
                values: &vm,
            }],
        )
        .unwrap();
        assert!(doc.contains("NumberOfPoints=\"12\" NumberOfCells=\"2\""));
        assert!(doc.contains("Name=\"displacement\" NumberOfComponents=\"3\""));
        assert!(doc.contains("Name=\"von_mises_MPa\""));
        assert!(doc.contains("Name=\"types\" format=\"ascii\">\n12 12"));
        assert!(doc.contains("Name=\"offsets\" format=\"ascii\">\n8 16"));
        let short = vtu_string(&mesh, &u[..3], &[]);
        assert!(short.is_err());
    }

    #[test]
    fn atomic_write_replaces_the_file() {
        let dir = std::env::temp_dir().join(format!("facetwin-vtu-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("a.txt");
        write_atomically(&path, b"one").unwrap();
        write_atomically(&path, b"two").unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "two");
        let leftovers = std::fs::read_dir(&dir).unwrap().count();
        assert_eq!(leftovers, 1);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
