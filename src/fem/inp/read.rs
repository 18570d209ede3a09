//! The `.inp` reader: the lexer's keyword blocks ([`super::lex`]) -> a [`Problem`].

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::path::Path;
use std::rc::Rc;

use super::lex::{blocks, load_lines, push_text_lines, Block, Field, RawLine};
use crate::fem::material::MaterialModel;
use crate::fem::problem::{
    BodyLoad, Boundary, DofTerm, LinearConstraint, NamedMaterial, NodalForce, Problem, Section,
    Step, Truss,
};
use crate::mesh::{Element, ElementKind};
use crate::{Error, Result};

/// Reads a deck from a file (and the files it `*INCLUDE`s).
pub fn read_inp(path: &Path) -> Result<Problem> {
    let mut lines = Vec::new();
    load_lines(path, &mut lines, 0)?;
    interpret(&lines)
}

/// Parses a deck held in memory; `file_name` is used in error messages and `*INCLUDE` paths are
/// taken relative to the working directory.
pub fn parse_inp(text: &str, file_name: &str) -> Result<Problem> {
    let mut lines = Vec::new();
    let file: Rc<str> = Rc::from(file_name);
    push_text_lines(text, &file, Path::new("."), &mut lines, 0)?;
    interpret(&lines)
}

/// Where an element number points: a solid element of the mesh or a truss.
#[derive(Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum ElementRef {
    Solid(u32),
    Truss(u32),
}

/// A truss element as read, before its section gives it an area and a modulus.
struct PendingTruss {
    id: u64,
    nodes: [u32; 2],
    section: Option<(f64, String)>,
}

/// The state of reading one deck.
#[derive(Default)]
struct Reader {
    problem: Problem,
    node_index: HashMap<u64, u32>,
    element_index: HashMap<u64, ElementRef>,
    trusses: Vec<PendingTruss>,
    truss_sets: BTreeMap<String, Vec<u32>>,
    current_material: Option<usize>,
    material_lines: HashMap<String, (Rc<str>, usize)>,
    section_lines: Vec<(Rc<str>, usize)>,
    boundary_slots: HashMap<(u32, u8), usize>,
    force_slots: HashMap<(u32, u8), usize>,
    in_step: bool,
    steps: usize,
}

const SOLID_HEX_TYPES: [&str; 4] = ["C3D8", "C3D8R", "C3D8H", "C3D8I"];
const MATERIAL_KEYWORDS: [&str; 3] = ["ELASTIC", "HYPERELASTIC", "DENSITY"];
const OUTPUT_KEYWORDS: [&str; 7] = [
    "NODE PRINT",
    "EL PRINT",
    "NODE FILE",
    "EL FILE",
    "NODE OUTPUT",
    "ELEMENT OUTPUT",
    "OUTPUT",
];

fn interpret(lines: &[RawLine]) -> Result<Problem> {
    let blocks = blocks(lines)?;
    let mut reader = Reader::default();
    for block in &blocks {
        reader.keyword(block)?;
    }
    reader.finish(&blocks)
}

impl Reader {
    fn keyword(&mut self, block: &Block) -> Result<()> {
        let name = block.name.as_str();
        if !MATERIAL_KEYWORDS.contains(&name) {
            self.current_material = None;
        }
        match name {
            "HEADING" => Ok(()),
            "NODE" => self.nodes(block),
            "ELEMENT" => self.elements(block),
            "NSET" => self.node_set(block),
            "ELSET" => self.element_set(block),
            "MATERIAL" => self.material(block),
            "ELASTIC" | "HYPERELASTIC" | "DENSITY" => self.material_property(block),
            "SOLID SECTION" => self.solid_section(block),
            "BOUNDARY" => self.boundary(block),
            "CLOAD" => self.cload(block),
            "DLOAD" => self.dload(block),
            "EQUATION" => self.equation(block),
            "STEP" => self.step(block),
            "STATIC" => self.static_step(block),
            "END STEP" => {
                if !self.in_step {
                    return Err(block.keyword_error("without a *STEP before it"));
                }
                self.in_step = false;
                Ok(())
            }
            _ if OUTPUT_KEYWORDS.contains(&name) => Ok(()),
            _ => Err(block.error(
                block.line,
                format!(
                    "unknown or unsupported keyword *{name}; facetwin reads *HEADING, *NODE, \
                     *ELEMENT, *NSET, *ELSET, *MATERIAL, *ELASTIC, *HYPERELASTIC, *DENSITY, \
                     *SOLID SECTION, *BOUNDARY, *CLOAD, *DLOAD, *EQUATION, *STEP, *STATIC, \
                     *END STEP, *INCLUDE and output requests"
                ),
            )),
        }
    }

    fn node_ref(&self, block: &Block, field: &Field) -> Result<u32> {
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
    fn nodes_of(&self, block: &Block, field: &Field) -> Result<Vec<u32>> {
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

    fn nodes(&mut self, block: &Block) -> Result<()> {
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

    fn elements(&mut self, block: &Block) -> Result<()> {
        block.check_params(&["TYPE", "ELSET"])?;
        let kind_name = block.required_param("TYPE")?.to_uppercase();
        let node_count = match kind_name.as_str() {
            t if SOLID_HEX_TYPES.contains(&t) => 8,
            "C3D6" => 6,
            "T3D2" => 2,
            other => {
                return Err(block.keyword_error(format!(
                    "element type {other} is not supported; use C3D8, C3D8R, C3D8H, C3D8I (read \
                     as 8-node hexahedra), C3D6 or T3D2"
                )))
            }
        };
        let mut solids = Vec::new();
        let mut trusses = Vec::new();
        for record in &block.records {
            let fields = block.at_least(
                record,
                node_count + 1,
                &format!("element number and {node_count} nodes"),
            )?;
            if fields.len() > node_count + 1 {
                return Err(block.field_error(
                    &fields[node_count + 1],
                    &format!("{node_count} nodes for {kind_name}, no more"),
                ));
            }
            let id = block.integer(&fields[0], "an element number")?;
            let mut nodes = [u32::MAX; 8];
            for (slot, field) in nodes.iter_mut().zip(&fields[1..]) {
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
                let kind = if node_count == 8 {
                    ElementKind::Hex8
                } else {
                    ElementKind::Wedge6
                };
                let mesh = &mut self.problem.mesh;
                mesh.elements.push(Element { kind, nodes });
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
    ) -> Result<Vec<T>> {
        let generate = block.has_flag("GENERATE");
        let mut members = Vec::new();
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
                    members.extend(resolve_id(&field)?);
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
        Ok(members)
    }

    fn node_set(&mut self, block: &Block) -> Result<()> {
        block.check_params(&["NSET", "GENERATE"])?;
        let name = block.required_param("NSET")?;
        let sets = &self.problem.mesh.node_sets;
        let members = self.set_members(
            block,
            |f| Ok(vec![self.node_ref(block, f)?]),
            |set| sets.get(set).cloned(),
            "a node number or the name of a node set defined above",
        )?;
        add_to_set(&mut self.problem.mesh.node_sets, &name, members, true);
        Ok(())
    }

    fn element_set(&mut self, block: &Block) -> Result<()> {
        block.check_params(&["ELSET", "GENERATE"])?;
        let name = block.required_param("ELSET")?;
        let solid_sets = &self.problem.mesh.element_sets;
        let truss_sets = &self.truss_sets;
        let members = self.set_members(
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

    fn material(&mut self, block: &Block) -> Result<()> {
        block.check_params(&["NAME"])?;
        let name = block.required_param("NAME")?.to_uppercase();
        if self.material_lines.contains_key(&name) {
            return Err(block.keyword_error(format!("material {name} is defined twice")));
        }
        self.material_lines
            .insert(name.clone(), (block.file.clone(), block.line));
        self.problem.materials.push(NamedMaterial {
            name,
            // Replaced by the *ELASTIC or *HYPERELASTIC that follows; checked in `finish`.
            model: MaterialModel::LinearElastic {
                youngs_modulus: f64::NAN,
                poisson_ratio: f64::NAN,
            },
            density: 0.0,
        });
        self.current_material = Some(self.problem.materials.len() - 1);
        Ok(())
    }

    /// The numbers of a material property: exactly one data line (no temperature tables).
    fn property_values(&self, block: &Block, count: usize, what: &str) -> Result<Vec<f64>> {
        let [record] = block.records.as_slice() else {
            let line = block.records.get(1).map_or(block.line, |r| r.line);
            return Err(block.error(
                line,
                format!(
                    "*{}: expected one data line with {what} (temperature-dependent tables are \
                     not supported)",
                    block.name
                ),
            ));
        };
        if record.fields.len() > count + 1 {
            return Err(block.field_error(&record.fields[count + 1], &format!("{what}, no more")));
        }
        let mut values = vec![0.0; count];
        for (value, field) in values.iter_mut().zip(&record.fields) {
            if !field.text.is_empty() {
                *value = block.float(field, what)?;
            }
        }
        if let Some(temperature) = record.fields.get(count) {
            if !temperature.text.is_empty() {
                block.float(temperature, "a temperature")?;
            }
        }
        Ok(values)
    }

    fn material_property(&mut self, block: &Block) -> Result<()> {
        let Some(index) = self.current_material else {
            return Err(block.keyword_error("must follow a *MATERIAL, NAME=..."));
        };
        let first_line = block.records.first().map_or(block.line, |r| r.line);
        let positive = |value: f64, what: &str| -> Result<()> {
            if value > 0.0 {
                Ok(())
            } else {
                Err(block.error(
                    first_line,
                    format!("*{}: {what} must be > 0, found {value}", block.name),
                ))
            }
        };
        match block.name.as_str() {
            "DENSITY" => {
                block.check_params(&[])?;
                let v = self.property_values(block, 1, "density (t/mm^3)")?;
                self.problem.materials[index].density = v[0];
            }
            "ELASTIC" => {
                block.check_params(&["TYPE"])?;
                if block
                    .param("TYPE")
                    .is_some_and(|t| !t.eq_ignore_ascii_case("ISO"))
                {
                    return Err(block.keyword_error("only TYPE=ISO (isotropic) is supported"));
                }
                let v = self.property_values(block, 2, "Young's modulus (MPa), Poisson's ratio")?;
                positive(v[0], "Young's modulus")?;
                if !(-1.0..0.5).contains(&v[1]) {
                    return Err(block.error(
                        first_line,
                        format!(
                            "*ELASTIC: Poisson's ratio must be in (-1, 0.5), found {}",
                            v[1]
                        ),
                    ));
                }
                self.problem.materials[index].model = MaterialModel::LinearElastic {
                    youngs_modulus: v[0],
                    poisson_ratio: v[1],
                };
            }
            _ => {
                let model = self.hyperelastic(block, &positive)?;
                self.problem.materials[index].model = model;
            }
        }
        Ok(())
    }

    fn hyperelastic(
        &self,
        block: &Block,
        positive: &dyn Fn(f64, &str) -> Result<()>,
    ) -> Result<MaterialModel> {
        let options: Vec<&str> = block.params.iter().map(|(k, _)| k.as_str()).collect();
        let model = match options.as_slice() {
            ["NEO HOOKE"] => {
                let v = self.property_values(block, 2, "C10 (MPa), D1 (1/MPa)")?;
                positive(v[1], "D1 (CalculiX has no incompressible solids; give D1)")?;
                MaterialModel::NeoHookean {
                    c10: v[0],
                    d1: v[1],
                }
            }
            ["MOONEY-RIVLIN"] => {
                let v = self.property_values(block, 3, "C10, C01 (MPa), D1 (1/MPa)")?;
                positive(v[2], "D1 (CalculiX has no incompressible solids; give D1)")?;
                MaterialModel::MooneyRivlin {
                    c10: v[0],
                    c01: v[1],
                    d1: v[2],
                }
            }
            ["YEOH"] => {
                let v =
                    self.property_values(block, 6, "C10, C20, C30 (MPa), D1, D2, D3 (1/MPa)")?;
                positive(v[3], "D1 (CalculiX has no incompressible solids; give D1)")?;
                // D2, D3 >= 1e30 is the writer's spelling of "no term" (see `NO_TERM_D`).
                let term = |d: f64| if d >= super::write::NO_TERM_D { 0.0 } else { d };
                MaterialModel::Yeoh {
                    c10: v[0],
                    c20: v[1],
                    c30: v[2],
                    d1: v[3],
                    d2: term(v[4]),
                    d3: term(v[5]),
                }
            }
            _ => {
                return Err(block.keyword_error(
                    "supported models: NEO HOOKE, MOONEY-RIVLIN, YEOH (one of them, given \
                     explicitly)",
                ))
            }
        };
        Ok(model)
    }

    fn solid_section(&mut self, block: &Block) -> Result<()> {
        block.check_params(&["ELSET", "MATERIAL"])?;
        let set = block.required_param("ELSET")?.to_uppercase();
        let material = block.required_param("MATERIAL")?.to_uppercase();
        let solids = self.problem.mesh.element_sets.contains_key(&set);
        let trusses = self.truss_sets.get(&set).cloned();
        if !solids && trusses.is_none() {
            return Err(block.keyword_error(format!(
                "element set {set} is not defined (by *ELSET or *ELEMENT, ELSET= above)"
            )));
        }
        if solids {
            self.problem.sections.push(Section {
                element_set: set.clone(),
                material: material.clone(),
            });
            self.section_lines.push((block.file.clone(), block.line));
        }
        if let Some(trusses) = trusses {
            let area = match block.records.first() {
                Some(record) if !record.fields.is_empty() => {
                    block.float(&record.fields[0], "the truss cross-section area (mm^2)")?
                }
                _ => {
                    return Err(block.keyword_error(format!(
                        "set {set} holds T3D2 trusses: give the cross-section area (mm^2) on \
                         the data line"
                    )))
                }
            };
            if area <= 0.0 {
                return Err(block.keyword_error(format!("truss area must be > 0, found {area}")));
            }
            for index in trusses {
                self.trusses[index as usize].section = Some((area, material.clone()));
            }
        }
        Ok(())
    }

    fn dof(&self, block: &Block, field: &Field) -> Result<u8> {
        match block.integer(field, "a degree of freedom 1, 2 or 3")? {
            d @ 1..=3 => Ok(d as u8 - 1),
            _ => Err(block.field_error(
                field,
                "a degree of freedom 1, 2 or 3 (solids have no rotations or temperature)",
            )),
        }
    }

    fn boundary(&mut self, block: &Block) -> Result<()> {
        block.check_params(&["OP"])?;
        for record in &block.records {
            let fields = block.at_least(record, 2, "node or set, first dof[, last dof, value]")?;
            let nodes = self.nodes_of(block, &fields[0])?;
            let (first, last, value) = match fields[1].text.to_uppercase().as_str() {
                "ENCASTRE" | "PINNED" => (0, 2, 0.0),
                "XSYMM" => (0, 0, 0.0),
                "YSYMM" => (1, 1, 0.0),
                "ZSYMM" => (2, 2, 0.0),
                _ => {
                    let first = self.dof(block, &fields[1])?;
                    let last = match fields.get(2) {
                        Some(f) if !f.text.is_empty() => self.dof(block, f)?,
                        _ => first,
                    };
                    if last < first {
                        return Err(block.field_error(&fields[2], "a last dof >= the first dof"));
                    }
                    let value = match fields.get(3) {
                        Some(f) if !f.text.is_empty() => block.float(f, "a displacement (mm)")?,
                        _ => 0.0,
                    };
                    (first, last, value)
                }
            };
            for &node in &nodes {
                for dof in first..=last {
                    let entry = Boundary { node, dof, value };
                    upsert(
                        &mut self.problem.boundaries,
                        &mut self.boundary_slots,
                        (node, dof),
                        entry,
                    );
                }
            }
        }
        Ok(())
    }

    fn cload(&mut self, block: &Block) -> Result<()> {
        block.check_params(&["OP"])?;
        for record in &block.records {
            let fields = block.at_least(record, 3, "node or set, dof, force (N)")?;
            let nodes = self.nodes_of(block, &fields[0])?;
            let dof = self.dof(block, &fields[1])?;
            let value = block.float(&fields[2], "a force (N)")?;
            for &node in &nodes {
                let entry = NodalForce { node, dof, value };
                upsert(
                    &mut self.problem.forces,
                    &mut self.force_slots,
                    (node, dof),
                    entry,
                );
            }
        }
        Ok(())
    }

    fn dload(&mut self, block: &Block) -> Result<()> {
        block.check_params(&["OP"])?;
        for record in &block.records {
            let fields = block.at_least(
                record,
                6,
                "element set, GRAV, magnitude (mm/s^2), direction x, y, z",
            )?;
            let set = fields[0].text.to_uppercase();
            if !self.problem.mesh.element_sets.contains_key(&set) {
                return Err(block.field_error(&fields[0], "the name of an element set of solids"));
            }
            if !fields[1].text.eq_ignore_ascii_case("GRAV") {
                return Err(block.field_error(
                    &fields[1],
                    "the load type GRAV (pressure and other distributed loads are not supported)",
                ));
            }
            let magnitude = block.float(&fields[2], "a magnitude (mm/s^2)")?;
            let mut direction = [0.0; 3];
            for (d, field) in direction.iter_mut().zip(&fields[3..6]) {
                *d = block.float(field, "a direction component")?;
            }
            let norm = direction.iter().map(|d| d * d).sum::<f64>().sqrt();
            if norm == 0.0 {
                return Err(block.error(record.line, "*DLOAD: the GRAV direction is zero"));
            }
            self.problem.body_loads.push(BodyLoad {
                element_set: set,
                acceleration: direction.map(|d| magnitude * d / norm),
            });
        }
        Ok(())
    }

    fn equation(&mut self, block: &Block) -> Result<()> {
        block.check_params(&[])?;
        let mut records = block.records.iter();
        while let Some(head) = records.next() {
            let count_field = &head.fields[0];
            let count = block.integer(count_field, "the number of terms")? as usize;
            if count == 0 {
                return Err(block.field_error(count_field, "a number of terms >= 1"));
            }
            // Terms may follow on the same record (after continuation) or on the next records.
            let mut fields: Vec<Field> = head.fields[1..]
                .iter()
                .filter(|f| !f.text.is_empty())
                .cloned()
                .collect();
            while fields.len() < 3 * count {
                let Some(more) = records.next() else {
                    return Err(block.error(
                        head.line,
                        format!(
                            "*EQUATION: expected {count} terms (node, dof, coefficient), the \
                             deck ends after {}",
                            fields.len() / 3
                        ),
                    ));
                };
                fields.extend(more.fields.iter().filter(|f| !f.text.is_empty()).cloned());
            }
            if fields.len() > 3 * count {
                return Err(block.field_error(&fields[3 * count], "no more terms"));
            }
            let mut terms = Vec::with_capacity(count);
            for term in fields.chunks(3) {
                terms.push(DofTerm {
                    node: self.node_ref(block, &term[0])?,
                    dof: self.dof(block, &term[1])?,
                    coefficient: block.float(&term[2], "a coefficient")?,
                });
            }
            if terms[0].coefficient == 0.0 {
                return Err(block.field_error(
                    &fields[2],
                    "a nonzero first coefficient (its dof is the one eliminated)",
                ));
            }
            self.problem
                .constraints
                .push(LinearConstraint { terms, rhs: 0.0 });
        }
        Ok(())
    }

    fn step(&mut self, block: &Block) -> Result<()> {
        block.check_params(&["NLGEOM", "INC", "AMPLITUDE", "PERTURBATION", "NAME"])?;
        if self.in_step {
            return Err(block.keyword_error("the previous *STEP has no *END STEP"));
        }
        if self.steps > 0 {
            return Err(block.keyword_error(
                "a second step: facetwin solves one static step; merge the steps into one",
            ));
        }
        if block.has_flag("PERTURBATION") {
            return Err(block.keyword_error("PERTURBATION steps are not supported"));
        }
        let nlgeom = match block.param("NLGEOM") {
            None => false,
            Some(v) if v.is_empty() || v.eq_ignore_ascii_case("YES") => true,
            Some(v) if v.eq_ignore_ascii_case("NO") => false,
            Some(v) => return Err(block.keyword_error(format!("NLGEOM={v}: expected YES or NO"))),
        };
        self.in_step = true;
        self.steps += 1;
        self.problem.step = Step {
            nlgeom,
            ..Step::default()
        };
        Ok(())
    }

    fn static_step(&mut self, block: &Block) -> Result<()> {
        block.check_params(&["SOLVER", "DIRECT", "TIME RESET", "TOTAL TIME"])?;
        if !self.in_step {
            return Err(block.keyword_error("must be inside a *STEP"));
        }
        let Some(record) = block.records.first() else {
            return Ok(());
        };
        if block.records.len() > 1 {
            return Err(block.error(block.records[1].line, "*STATIC: expected one data line"));
        }
        let value = |i: usize, what: &str| -> Result<Option<f64>> {
            match record.fields.get(i) {
                Some(f) if !f.text.is_empty() => {
                    let v = block.float(f, what)?;
                    if v <= 0.0 {
                        return Err(block.field_error(f, &format!("{what} > 0")));
                    }
                    Ok(Some(v))
                }
                _ => Ok(None),
            }
        };
        let total = value(1, "the step time")?.unwrap_or(1.0);
        let defaults = Step::default();
        let fraction = |v: Option<f64>, default: f64| v.map_or(default, |v| (v / total).min(1.0));
        let step = &mut self.problem.step;
        step.initial_increment = fraction(value(0, "the initial increment")?, 1.0);
        step.min_increment = fraction(value(2, "the minimum increment")?, defaults.min_increment);
        step.max_increment = fraction(value(3, "the maximum increment")?, 1.0);
        if block.has_flag("DIRECT") {
            step.min_increment = step.initial_increment;
            step.max_increment = step.initial_increment;
        }
        if step.min_increment > step.initial_increment {
            step.min_increment = step.initial_increment;
        }
        Ok(())
    }

    /// Checks what needs the whole deck and assembles the trusses.
    fn finish(mut self, blocks: &[Block]) -> Result<Problem> {
        let file_of_deck = blocks
            .first()
            .map_or_else(|| "deck".to_string(), |b| b.file.to_string());
        if self.in_step {
            return Err(Error::parse(
                file_of_deck,
                blocks.last().map_or(0, |b| b.line),
                "the deck ends inside a *STEP: add *END STEP",
            ));
        }
        if self.steps == 0 {
            return Err(Error::Invalid(format!(
                "{file_of_deck}: no *STEP, so no analysis is defined; add *STEP, NLGEOM / \
                 *STATIC / ... / *END STEP"
            )));
        }
        for material in &self.problem.materials {
            if let MaterialModel::LinearElastic { youngs_modulus, .. } = material.model {
                if youngs_modulus.is_nan() {
                    let (file, line) = &self.material_lines[&material.name];
                    return Err(Error::parse(
                        file.to_string(),
                        *line,
                        format!(
                            "*MATERIAL {}: no *ELASTIC or *HYPERELASTIC follows",
                            material.name
                        ),
                    ));
                }
            }
        }
        for (section, (file, line)) in self.problem.sections.iter().zip(&self.section_lines) {
            if !self.material_lines.contains_key(&section.material) {
                return Err(Error::parse(
                    file.to_string(),
                    *line,
                    format!(
                        "*SOLID SECTION: material {} is not defined by a *MATERIAL",
                        section.material
                    ),
                ));
            }
        }
        self.check_every_solid_has_a_section(&file_of_deck)?;
        self.problem.trusses = self.assemble_trusses(&file_of_deck)?;
        self.drop_truss_only_materials();
        for set in self.problem.mesh.node_sets.values_mut() {
            set.sort_unstable();
            set.dedup();
        }
        for set in self.problem.mesh.element_sets.values_mut() {
            set.sort_unstable();
            set.dedup();
        }
        Ok(self.problem)
    }

    fn check_every_solid_has_a_section(&self, file: &str) -> Result<()> {
        let mesh = &self.problem.mesh;
        let mut covered = vec![false; mesh.elements.len()];
        for section in &self.problem.sections {
            for &e in &mesh.element_sets[&section.element_set] {
                covered[e as usize] = true;
            }
        }
        if let Some(e) = covered.iter().position(|c| !c) {
            return Err(Error::Invalid(format!(
                "{file}: element {} has no material: add it to an element set with a *SOLID \
                 SECTION",
                mesh.element_ids[e]
            )));
        }
        Ok(())
    }

    /// A truss keeps its modulus in `Truss::modulus`; a material that only trusses use is not a
    /// material of the solids (and the writer makes its own for the trusses).
    fn drop_truss_only_materials(&mut self) {
        let truss_materials: BTreeSet<&str> = self
            .trusses
            .iter()
            .filter_map(|t| t.section.as_ref().map(|(_, m)| m.as_str()))
            .collect();
        let solid_materials: BTreeSet<&str> = self
            .problem
            .sections
            .iter()
            .map(|s| s.material.as_str())
            .collect();
        let dropped: BTreeSet<String> = truss_materials
            .difference(&solid_materials)
            .map(|m| m.to_string())
            .collect();
        self.problem
            .materials
            .retain(|m| !dropped.contains(&m.name));
    }

    fn assemble_trusses(&self, file: &str) -> Result<Vec<Truss>> {
        let mut trusses = Vec::with_capacity(self.trusses.len());
        for truss in &self.trusses {
            let Some((area, material)) = &truss.section else {
                return Err(Error::Invalid(format!(
                    "{file}: truss element {} has no *SOLID SECTION (with its area)",
                    truss.id
                )));
            };
            let model = self.problem.materials.iter().find(|m| &m.name == material);
            let modulus = match model.map(|m| &m.model) {
                Some(MaterialModel::LinearElastic { youngs_modulus, .. }) => *youngs_modulus,
                Some(_) => {
                    return Err(Error::Invalid(format!(
                        "{file}: truss element {}: material {material} must be *ELASTIC",
                        truss.id
                    )))
                }
                None => {
                    return Err(Error::Invalid(format!(
                        "{file}: truss element {}: material {material} is not defined",
                        truss.id
                    )))
                }
            };
            trusses.push(Truss {
                nodes: truss.nodes,
                area: *area,
                modulus,
                tension_only: false,
            });
        }
        Ok(trusses)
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

/// A later value for the same node and dof replaces the earlier one (CalculiX's OP=MOD).
fn upsert<T>(list: &mut Vec<T>, slots: &mut HashMap<(u32, u8), usize>, key: (u32, u8), entry: T) {
    match slots.get(&key) {
        Some(&slot) => list[slot] = entry,
        None => {
            slots.insert(key, list.len());
            list.push(entry);
        }
    }
}
