//! The mesh keywords of an `.inp` deck: `*NODE`, `*ELEMENT` (solid hexahedra and wedges, and
//! two-node trusses), `*NSET` and `*ELSET`, and the node and set references the other keywords
//! make.

use std::collections::{BTreeMap, BTreeSet};

use super::super::lex::{Block, Field};
use super::{ElementRef, PendingTruss, Reader};
use crate::mesh::{Element, ElementKind};
use crate::Result;

impl Reader {
    pub(super) fn node_ref(&self, block: &Block, field: &Field) -> Result<u32> {
        let id = block.integer(field, "a node number")?;
        self.node_index.get(&id).copied().ok_or_else(|| {
            block.error(
                field.line,
                format!(
                    "*{}: node {id} is not defined (by a *NODE above this line)",
                    block.name
                ),
            )
        })
    }

    /// The nodes a field names: one node number or all nodes of a node set.
    pub(super) fn nodes_of(&self, block: &Block, field: &Field) -> Result<Vec<u32>> {
        if field.text.parse::<u64>().is_ok() {
            return Ok(vec![self.node_ref(block, field)?]);
        }
        let name = field.text.to_uppercase();
        self.problem
            .mesh
            .node_sets
            .get(&name)
            .cloned()
            .ok_or_else(|| block.field_error(field, "a node number or the name of a node set"))
    }

    pub(super) fn nodes(&mut self, block: &Block) -> Result<()> {
        block.check_params(&["NSET", "SYSTEM"])?;
        if block
            .param("SYSTEM")
            .is_some_and(|s| !s.eq_ignore_ascii_case("R"))
        {
            return Err(block.keyword_error("only SYSTEM=R (rectangular) is supported"));
        }
        let mut added = Vec::new();
        for record in &block.records {
            let fields = block.at_least(record, 2, "node number, x, y, z")?;
            let id = block.integer(&fields[0], "a node number")?;
            let mut position = [0.0; 3];
            for (axis, field) in fields[1..].iter().take(3).enumerate() {
                if !field.text.is_empty() {
                    position[axis] = block.float(field, "a coordinate (mm)")?;
                }
            }
            if fields.len() > 4 {
                return Err(block.field_error(&fields[4], "at most 3 coordinates"));
            }
            let index = self.problem.mesh.positions.len() as u32;
            if self.node_index.insert(id, index).is_some() {
                return Err(block.error(record.line, format!("*NODE: node {id} is defined twice")));
            }
            self.problem.mesh.positions.push(position);
            self.problem.mesh.node_ids.push(id);
            added.push(index);
        }
        if let Some(set) = block.param("NSET") {
            add_to_set(&mut self.problem.mesh.node_sets, set, added, true);
        }
        Ok(())
    }

    pub(super) fn elements(&mut self, block: &Block) -> Result<()> {
        block.check_params(&["TYPE", "ELSET"])?;
        let kind_name = block.required_param("TYPE")?.to_uppercase();
        let hybrid = HYBRID_TYPES.contains(&kind_name.as_str());
        let kind = solid_kind(
            kind_name
                .strip_suffix('H')
                .filter(|_| hybrid)
                .unwrap_or(&kind_name),
        );
        let node_count = match (kind, kind_name.as_str()) {
            (Some(kind), _) => kind.node_count(),
            (None, "T3D2") => 2,
            (None, other) => {
                return Err(block.keyword_error(format!(
                    "element type {other} is not supported; facetwin reads C3D8, C3D8H, C3D6, \
                     C3D20, C3D20R, C3D15, C3D10, their hybrid forms C3D20H, C3D20RH, C3D15H, \
                     C3D10H, T3D2, and C3D8R, C3D8I as C3D8 (with a warning)"
                )))
            }
        };
        if let Some(note) = substitution_note(&kind_name) {
            self.problem.warnings.push(format!(
                "{}:{}: *ELEMENT, TYPE={kind_name}: {note}",
                block.file, block.line
            ));
        }
        let mut extra_fields_line = None;
        let mut solids = Vec::new();
        let mut trusses = Vec::new();
        for record in &block.records {
            let fields = block.at_least(
                record,
                node_count + 1,
                &format!("element number and {node_count} nodes"),
            )?;
            let extra = fields[node_count + 1..].iter().any(|f| !f.text.is_empty());
            if extra && extra_fields_line.is_none() {
                extra_fields_line = Some(fields[node_count + 1].line);
            }
            let id = block.integer(&fields[0], "an element number")?;
            let mut nodes = [u32::MAX; crate::mesh::MAX_ELEMENT_NODES];
            for (slot, field) in nodes.iter_mut().zip(&fields[1..=node_count]) {
                *slot = self.node_ref(block, field)?;
            }
            let reference = if node_count == 2 {
                self.trusses.push(PendingTruss {
                    id,
                    nodes: [nodes[0], nodes[1]],
                    section: None,
                });
                let index = (self.trusses.len() - 1) as u32;
                trusses.push(index);
                ElementRef::Truss(index)
            } else {
                let kind = kind.expect("solid kinds have more than two nodes");
                let mesh = &mut self.problem.mesh;
                mesh.elements.push(Element {
                    kind,
                    nodes,
                    hybrid,
                });
                mesh.element_ids.push(id);
                let index = (mesh.elements.len() - 1) as u32;
                solids.push(index);
                ElementRef::Solid(index)
            };
            if self.element_index.insert(id, reference).is_some() {
                return Err(block.error(
                    record.line,
                    format!("*ELEMENT: element {id} is defined twice"),
                ));
            }
        }
        if let Some(line) = extra_fields_line {
            self.problem.warnings.push(format!(
                "{}:{line}: *ELEMENT, TYPE={kind_name}: fields after the {node_count} nodes are \
                 ignored (as CalculiX does); first on this line",
                block.file
            ));
        }
        if let Some(set) = block.param("ELSET") {
            let only_trusses = solids.is_empty() && !trusses.is_empty();
            add_to_set(
                &mut self.problem.mesh.element_sets,
                set,
                solids,
                !only_trusses,
            );
            add_to_set(&mut self.truss_sets, set, trusses, false);
        }
        Ok(())
    }

    /// The entries of a set block: numbers, set names or GENERATE ranges, as resolved ids.
    fn set_members<T: Copy>(
        &self,
        block: &Block,
        resolve_id: impl Fn(&Field) -> Result<Vec<T>>,
        resolve_name: impl Fn(&str) -> Option<Vec<T>>,
        what: &str,
    ) -> Result<(Vec<T>, usize)> {
        let generate = block.has_flag("GENERATE");
        let mut members = Vec::new();
        let mut skipped = 0;
        for record in &block.records {
            if generate {
                let fields = block.at_least(record, 2, "first, last[, increment]")?;
                let first = block.integer(&fields[0], "the first number")?;
                let last = block.integer(&fields[1], "the last number")?;
                let step = match fields.get(2) {
                    Some(f) if !f.text.is_empty() => block.integer(f, "an increment")?,
                    _ => 1,
                };
                if step == 0 || last < first {
                    return Err(block.error(
                        record.line,
                        format!(
                            "*{}, GENERATE: expected first <= last and increment >= 1",
                            block.name
                        ),
                    ));
                }
                for id in (first..=last).step_by(step as usize) {
                    let field = Field {
                        text: id.to_string(),
                        line: record.line,
                    };
                    // Numbers of a range that name nothing are skipped, as in CalculiX.
                    match resolve_id(&field) {
                        Ok(found) => members.extend(found),
                        Err(_) => skipped += 1,
                    }
                }
                continue;
            }
            for field in record.fields.iter().filter(|f| !f.text.is_empty()) {
                if field.text.parse::<u64>().is_ok() {
                    members.extend(resolve_id(field)?);
                } else {
                    let found = resolve_name(&field.text.to_uppercase())
                        .ok_or_else(|| block.field_error(field, what))?;
                    members.extend(found);
                }
            }
        }
        Ok((members, skipped))
    }

    /// Warns of the numbers of a GENERATE range that name no node or element.
    fn warn_skipped(&mut self, block: &Block, skipped: usize) {
        if skipped > 0 {
            self.problem.warnings.push(format!(
                "{}:{}: *{}, GENERATE: {skipped} numbers of the range name nothing defined and \
                 are left out (as CalculiX does)",
                block.file, block.line, block.name
            ));
        }
    }

    pub(super) fn node_set(&mut self, block: &Block) -> Result<()> {
        block.check_params(&["NSET", "GENERATE"])?;
        let name = block.required_param("NSET")?;
        let sets = &self.problem.mesh.node_sets;
        let (members, skipped) = self.set_members(
            block,
            |f| Ok(vec![self.node_ref(block, f)?]),
            |set| sets.get(set).cloned(),
            "a node number or the name of a node set defined above",
        )?;
        self.warn_skipped(block, skipped);
        add_to_set(&mut self.problem.mesh.node_sets, &name, members, true);
        Ok(())
    }

    pub(super) fn element_set(&mut self, block: &Block) -> Result<()> {
        block.check_params(&["ELSET", "GENERATE"])?;
        let name = block.required_param("ELSET")?;
        let solid_sets = &self.problem.mesh.element_sets;
        let truss_sets = &self.truss_sets;
        let (members, skipped) = self.set_members(
            block,
            |f| {
                let id = block.integer(f, "an element number")?;
                let reference = self.element_index.get(&id).copied().ok_or_else(|| {
                    block.error(
                        f.line,
                        format!("*ELSET: element {id} is not defined (by an *ELEMENT above)"),
                    )
                })?;
                Ok(vec![reference])
            },
            |set| {
                let solids = solid_sets.get(set);
                let trusses = truss_sets.get(set);
                if solids.is_none() && trusses.is_none() {
                    return None;
                }
                let mut refs: Vec<ElementRef> = solids
                    .into_iter()
                    .flatten()
                    .map(|&i| ElementRef::Solid(i))
                    .collect();
                refs.extend(trusses.into_iter().flatten().map(|&i| ElementRef::Truss(i)));
                Some(refs)
            },
            "an element number or the name of an element set defined above",
        )?;
        self.warn_skipped(block, skipped);
        let (mut solids, mut trusses) = (Vec::new(), Vec::new());
        for member in members {
            match member {
                ElementRef::Solid(i) => solids.push(i),
                ElementRef::Truss(i) => trusses.push(i),
            }
        }
        let only_trusses = solids.is_empty() && !trusses.is_empty();
        add_to_set(
            &mut self.problem.mesh.element_sets,
            &name,
            solids,
            !only_trusses,
        );
        add_to_set(&mut self.truss_sets, &name, trusses, false);
        Ok(())
    }
}

/// The quadratic types in their hybrid (mixed displacement-pressure) form.
const HYBRID_TYPES: [&str; 4] = ["C3D20H", "C3D20RH", "C3D15H", "C3D10H"];

/// The solid kind an element type is solved as.
fn solid_kind(type_name: &str) -> Option<ElementKind> {
    Some(match type_name {
        "C3D8" | "C3D8H" | "C3D8R" | "C3D8I" => ElementKind::Hex8,
        "C3D6" => ElementKind::Wedge6,
        "C3D20" => ElementKind::Hex20,
        "C3D20R" => ElementKind::Hex20Reduced,
        "C3D15" => ElementKind::Wedge15,
        "C3D10" => ElementKind::Tet10,
        _ => return None,
    })
}

/// What a user must know when an element type is solved as another element.
fn substitution_note(type_name: &str) -> Option<&'static str> {
    match type_name {
        "C3D8R" => Some(
            "CalculiX's reduced-integration hexahedron (1 point, hourglass control) is solved as \
             facetwin's C3D8 (2x2x2 points, mean dilatation); on CalculiX's beam8p cantilever \
             the two are 12.5 % apart: use C3D8 or C3D20R for a like-for-like comparison",
        ),
        "C3D8I" => Some(
            "CalculiX's incompatible-mode hexahedron is solved as facetwin's C3D8 (2x2x2 points, \
             mean dilatation, no incompatible modes), stiffer in bending; on CalculiX's beam8p \
             cantilever the two are 6.7 % apart: use C3D20R for bending",
        ),
        _ => None,
    }
}

/// Adds members to a named set; an empty addition creates the set only if `create_empty`.
fn add_to_set(
    sets: &mut BTreeMap<String, Vec<u32>>,
    name: &str,
    members: Vec<u32>,
    create_empty: bool,
) {
    let name = name.to_uppercase();
    if members.is_empty() && !create_empty {
        return;
    }
    let entry = sets.entry(name).or_default();
    let mut merged: BTreeSet<u32> = entry.iter().copied().collect();
    merged.extend(members);
    *entry = merged.into_iter().collect();
}
