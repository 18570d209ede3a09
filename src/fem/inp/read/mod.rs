//! The `.inp` reader: the lexer's keyword blocks ([`super::lex`]) -> a [`Problem`]. One
//! `Reader` state is built keyword by keyword: the mesh's keywords in `mesh.rs`, the materials'
//! and sections' in `materials.rs`, the boundaries', loads' and steps' in `loads.rs`; what needs
//! the whole deck (every solid has a section, the trusses' areas and moduli) here, at the end.

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::path::Path;
use std::rc::Rc;

use super::lex::{blocks, load_lines, push_text_lines, Block, RawLine};
use crate::fem::material::MaterialModel;
use crate::fem::problem::{Problem, Truss};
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
    /// Where face pressures were read (for the warning under NLGEOM).
    pressure_lines: Vec<(Rc<str>, usize)>,
    /// `*AMPLITUDE` tables by name: `(step time s, factor)`.
    amplitudes: HashMap<String, Vec<(f64, f64)>>,
    /// The step time of `*STATIC` (s); 1 when not given.
    step_time: Option<f64>,
}

mod amplitude;
mod loads;
mod materials;
mod mesh;
mod pressure;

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
            "AMPLITUDE" => self.amplitude(block),
            "STEP" => self.step(block),
            "STATIC" => self.static_step(block),
            // ccx takes END STEP written without the blank too.
            "END STEP" | "ENDSTEP" => {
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
                     *SOLID SECTION, *BOUNDARY, *CLOAD, *DLOAD, *EQUATION, *AMPLITUDE, *STEP, *STATIC, \
                     *END STEP, *INCLUDE and output requests"
                ),
            )),
        }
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
        self.warn_elastic_under_nlgeom(&file_of_deck);
        if let (true, Some((file, line))) = (self.problem.step.nlgeom, self.pressure_lines.first())
        {
            self.problem.warnings.push(format!(
                "{file}:{line}: *DLOAD face pressure under NLGEOM is applied as a dead load on the \
                 reference faces, where CalculiX's follows the deformed faces: they agree while \
                 the faces turn and stretch little"
            ));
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

    /// `*ELASTIC` under NLGEOM is not CalculiX's law: say so in the solve's output.
    fn warn_elastic_under_nlgeom(&mut self, file: &str) {
        if !self.problem.step.nlgeom {
            return;
        }
        for material in &self.problem.materials {
            if matches!(material.model, MaterialModel::LinearElastic { .. }) {
                self.problem.warnings.push(format!(
                    "{file}: *MATERIAL {}: *ELASTIC under NLGEOM is solved as the compressible \
                     neo-Hookean solid with the same moduli (C10 = mu/2, D1 = 2/K), where \
                     CalculiX uses St. Venant-Kirchhoff: equal at small strain, 26.5 % apart in \
                     uniaxial tension at a load of 0.1 E; use *HYPERELASTIC for large strain",
                    material.name
                ));
            }
        }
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
