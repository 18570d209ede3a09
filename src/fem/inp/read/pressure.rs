//! `*DLOAD` face pressures `element or element set, Pn, pressure (MPa)` on the hexahedra
//! (CalculiX's face numbers, [`crate::fem::element::face`]): the consistent nodal forces on the
//! reference faces, added to the step's forces (a dead load; under NLGEOM CalculiX's pressure
//! follows the face, which the warning of the deck says).

use super::super::lex::{Block, Field};
use super::{ElementRef, Reader};
use crate::fem::element::face::{face_nodes, pressure_forces};
use crate::fem::problem::NodalForce;
use crate::Result;

impl Reader {
    /// The solid elements a field names: an element number or an element set.
    fn solids_of(&self, block: &Block, field: &Field) -> Result<Vec<u32>> {
        if let Ok(id) = field.text.parse::<u64>() {
            return match self.element_index.get(&id) {
                Some(ElementRef::Solid(e)) => Ok(vec![*e]),
                _ => Err(block.error(
                    field.line,
                    format!(
                        "*{}: element {id} is not a solid element defined above",
                        block.name
                    ),
                )),
            };
        }
        self.problem
            .mesh
            .element_sets
            .get(&field.text.to_uppercase())
            .cloned()
            .ok_or_else(|| block.field_error(field, "an element number or an element set"))
    }

    /// One `*DLOAD` line with a face pressure `Pn`.
    pub(super) fn pressure(&mut self, block: &Block, fields: &[Field], face: usize) -> Result<()> {
        let Some(value) = fields.get(2) else {
            return Err(block.error(
                fields[1].line,
                "*DLOAD: a face pressure needs element or set, Pn, pressure (MPa)",
            ));
        };
        let pressure = block.float(value, "a pressure (MPa)")?;
        for e in self.solids_of(block, &fields[0])? {
            let element = self.problem.mesh.elements[e as usize];
            let local = face_nodes(element.kind, face).ok_or_else(|| {
                block.error(
                    fields[1].line,
                    format!(
                        "*DLOAD: face pressure P{face} on element {} ({:?}): facetwin applies \
                         pressures to the faces 1 to 6 of hexahedra (C3D8, C3D20, C3D20R) only",
                        self.problem.mesh.element_ids[e as usize], element.kind
                    ),
                )
            })?;
            let positions = &self.problem.mesh.positions;
            let nodes = element.node_slice();
            let x: Vec<[f64; 3]> = local
                .iter()
                .map(|&a| positions[nodes[a] as usize])
                .collect();
            let inside = [0, 1, 2].map(|k| {
                nodes.iter().map(|&n| positions[n as usize][k]).sum::<f64>() / nodes.len() as f64
            });
            for (&a, f) in local.iter().zip(pressure_forces(&x, inside, pressure)) {
                for (dof, value) in f.into_iter().enumerate() {
                    self.problem.forces.push(NodalForce {
                        node: nodes[a],
                        dof: dof as u8,
                        value,
                    });
                }
            }
        }
        self.pressure_lines
            .push((block.file.clone(), fields[1].line));
        Ok(())
    }
}
