//! Writing the face model for ParaView: a VTK XML unstructured grid (`.vtu`, ASCII).
//!
//! Cell data: `element_id`, `layer` (0 skin, 1 dermis, 2 hypodermis, 3 muscle), `muscle` (index
//! into the model's `muscles`, -1 outside every muscle), `fibre` (unit vector or zero) and
//! `scaled_jacobian`. Point data: `node_id` and `attachment` (0 not on the bone surface,
//! 1 skull, 2 maxilla, 3 mandible, 4 free, 5 held over the orbit, 6 held over the nasal
//! cartilage, 7 held on the deep fascia over the temporalis and the masseter). Positions in mm.
//!
//! Kept here until the FE stage's VTU writer exists; the two should then be merged.

use std::fmt::Write as _;
use std::path::Path;

use crate::mesh::face_model::write_file_atomically;
use crate::mesh::quality::element_qualities;
use crate::mesh::{ElementKind, FaceModel};
use crate::Result;

/// Writes the model as a `.vtu` file, atomically.
pub fn write_vtu(model: &FaceModel, path: &Path) -> Result<()> {
    write_file_atomically(path, vtu_text(model).as_bytes())
}

/// The `.vtu` document of the model.
pub fn vtu_text(model: &FaceModel) -> String {
    let mesh = &model.mesh;
    let mut s = String::new();
    let _ = writeln!(s, "<?xml version=\"1.0\"?>");
    let _ = writeln!(
        s,
        "<VTKFile type=\"UnstructuredGrid\" version=\"1.0\" byte_order=\"LittleEndian\">"
    );
    let _ = writeln!(s, "<UnstructuredGrid>");
    let _ = writeln!(
        s,
        "<Piece NumberOfPoints=\"{}\" NumberOfCells=\"{}\">",
        mesh.node_count(),
        mesh.element_count()
    );

    s.push_str("<PointData>\n");
    int_array(&mut s, "node_id", mesh.node_ids.iter().map(|&i| i as i64));
    let mut attachment = vec![0i64; mesh.node_count()];
    for (set, code) in [
        ("bone_attached", 1),
        ("maxilla_attached", 2),
        ("mandible_attached", 3),
        ("free", 4),
        ("orbit_held", 5),
        ("nasal_cartilage_held", 6),
        ("fascia_held", 7),
    ] {
        for &n in mesh.node_sets.get(set).map(Vec::as_slice).unwrap_or(&[]) {
            attachment[n as usize] = code;
        }
    }
    int_array(&mut s, "attachment", attachment.into_iter());
    s.push_str("</PointData>\n");

    s.push_str("<CellData>\n");
    int_array(
        &mut s,
        "element_id",
        mesh.element_ids.iter().map(|&i| i as i64),
    );
    let layers = model.element_layers();
    int_array(
        &mut s,
        "layer",
        layers.iter().map(|l| l.map(i64::from).unwrap_or(-1)),
    );
    let mut muscle = vec![-1i64; mesh.element_count()];
    for (k, m) in model.muscles.iter().enumerate() {
        for &e in mesh
            .element_sets
            .get(&m.name)
            .map(Vec::as_slice)
            .unwrap_or(&[])
        {
            muscle[e as usize] = k as i64;
        }
    }
    int_array(&mut s, "muscle", muscle.into_iter());
    s.push_str(
        "<DataArray type=\"Float64\" Name=\"fibre\" NumberOfComponents=\"3\" format=\"ascii\">\n",
    );
    for f in &model.fibres {
        let _ = writeln!(s, "{} {} {}", f[0], f[1], f[2]);
    }
    s.push_str("</DataArray>\n");
    s.push_str("<DataArray type=\"Float64\" Name=\"scaled_jacobian\" format=\"ascii\">\n");
    for q in element_qualities(mesh) {
        let _ = writeln!(s, "{}", q.min_scaled_jacobian);
    }
    s.push_str("</DataArray>\n</CellData>\n");

    s.push_str(
        "<Points>\n<DataArray type=\"Float64\" NumberOfComponents=\"3\" format=\"ascii\">\n",
    );
    for p in &mesh.positions {
        let _ = writeln!(s, "{} {} {}", p[0], p[1], p[2]);
    }
    s.push_str("</DataArray>\n</Points>\n<Cells>\n");
    s.push_str("<DataArray type=\"Int64\" Name=\"connectivity\" format=\"ascii\">\n");
    for e in &mesh.elements {
        let nodes: Vec<String> = vtk_order(e.kind, e.node_slice())
            .iter()
            .map(u32::to_string)
            .collect();
        let _ = writeln!(s, "{}", nodes.join(" "));
    }
    s.push_str("</DataArray>\n<DataArray type=\"Int64\" Name=\"offsets\" format=\"ascii\">\n");
    let mut offset = 0;
    for e in &mesh.elements {
        offset += e.kind.node_count();
        let _ = writeln!(s, "{offset}");
    }
    s.push_str("</DataArray>\n<DataArray type=\"UInt8\" Name=\"types\" format=\"ascii\">\n");
    for e in &mesh.elements {
        let t = crate::fem::vtu::vtk_cell(e.kind, e.node_slice()).0;
        let _ = writeln!(s, "{t}");
    }
    s.push_str("</DataArray>\n</Cells>\n</Piece>\n</UnstructuredGrid>\n</VTKFile>\n");
    s
}

/// C3D8 and VTK_HEXAHEDRON share the node order; VTK's wedge has its first triangle's normal
/// pointing away from the second triangle, the reverse of C3D6.
fn vtk_order(kind: ElementKind, nodes: &[u32]) -> Vec<u32> {
    crate::fem::vtu::vtk_cell(kind, nodes).1
}

fn int_array(s: &mut String, name: &str, values: impl Iterator<Item = i64>) {
    let _ = writeln!(
        s,
        "<DataArray type=\"Int64\" Name=\"{name}\" format=\"ascii\">"
    );
    let mut line = Vec::new();
    for v in values {
        line.push(v.to_string());
        if line.len() == 16 {
            let _ = writeln!(s, "{}", line.join(" "));
            line.clear();
        }
    }
    if !line.is_empty() {
        let _ = writeln!(s, "{}", line.join(" "));
    }
    s.push_str("</DataArray>\n");
}
