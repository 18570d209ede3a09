//! The `.inp` writer: a [`Problem`] as a deck that CalculiX 2.20 runs.
//!
//! Every number is written in at most [`MAX_FIELD`] characters, the widest field CalculiX 2.20
//! reads ([`inp_number`]). The hexahedra are written as the [`HexType`] asked for; the quadratic
//! types get mid-side nodes ([`super::quadratic`]).
//!
//! What a deck cannot say is reported in [`WriteReport::warnings`], never dropped silently: muscle
//! fibre terms and activation (written as the neo-Hookean matrix), tension-only cables (written as
//! plain trusses). A linear hexahedron over nearly incompressible material is written as asked,
//! with a warning that it locks.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use super::quadratic::MidSideNodes;
use crate::fem::material::MaterialModel;
use crate::fem::problem::Problem;
use crate::mesh::ElementKind;
use crate::{Error, Result};

/// The widest data field CalculiX 2.20 reads (characters): a longer number is cut, and the
/// node, element or equation it belongs to is dropped with an error.
pub const MAX_FIELD: usize = 20;

/// A number as CalculiX reads it: the shortest text that reads back as the same `f64` (`1e-7`,
/// `0.0025`, `100.0`) when that fits in [`MAX_FIELD`] characters, else 13 significant digits
/// in scientific notation (`-2.402015674074e-5`; at most 20 characters with the sign and a
/// three-digit exponent), a relative round-off of at most 5e-13.
pub fn inp_number(value: f64) -> String {
    let shortest = format!("{value:?}");
    if shortest.len() <= MAX_FIELD {
        shortest
    } else {
        format!("{value:.12e}")
    }
}

/// The CalculiX element written for facetwin's hexahedra (and, with it, for the wedges).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum HexType {
    /// 8 nodes, full integration; locks volumetrically when nearly incompressible.
    C3d8,
    /// 8 nodes, incompatible modes.
    C3d8i,
    /// 8 nodes, reduced integration (hourglass control).
    C3d8r,
    /// 20 nodes, full integration.
    C3d20,
    /// 20 nodes, reduced integration: does not lock at Poisson's ratio near 0.5.
    C3d20r,
}

impl HexType {
    /// Reads a CalculiX element name (case-insensitive). `C3D8H` is refused: CalculiX 2.20 has
    /// no hybrid elements.
    pub fn parse(name: &str) -> Result<HexType> {
        let upper = name.trim().to_uppercase();
        Ok(match upper.as_str() {
            "C3D8" => HexType::C3d8,
            "C3D8I" => HexType::C3d8i,
            "C3D8R" => HexType::C3d8r,
            "C3D20" => HexType::C3d20,
            "C3D20R" => HexType::C3d20r,
            "C3D8H" => {
                return Err(Error::Invalid(
                    "hexahedron type C3D8H: CalculiX 2.20 has no hybrid elements; for nearly \
                     incompressible tissue use C3D20R (quadratic, does not lock), or C3D8I"
                        .into(),
                ))
            }
            _ => {
                return Err(Error::Invalid(format!(
                    "hexahedron type {upper}: use C3D8, C3D8I, C3D8R, C3D20 or C3D20R"
                )))
            }
        })
    }

    /// The CalculiX name.
    pub fn name(self) -> &'static str {
        match self {
            HexType::C3d8 => "C3D8",
            HexType::C3d8i => "C3D8I",
            HexType::C3d8r => "C3D8R",
            HexType::C3d20 => "C3D20",
            HexType::C3d20r => "C3D20R",
        }
    }

    /// Whether the elements have mid-side nodes.
    pub fn is_quadratic(self) -> bool {
        matches!(self, HexType::C3d20 | HexType::C3d20r)
    }

    /// The CalculiX name of the wedges written beside these hexahedra.
    pub fn wedge_name(self) -> &'static str {
        if self.is_quadratic() {
            "C3D15"
        } else {
            "C3D6"
        }
    }
}

/// An `*ELEMENT` data line: the element number and its nodes, continued on further lines (each
/// ending in a comma) after every 16 entries, as CalculiX wants.
pub fn element_lines(id: u64, nodes: &[u64]) -> String {
    let entries: Vec<String> = std::iter::once(id)
        .chain(nodes.iter().copied())
        .map(|n| n.to_string())
        .collect();
    let lines: Vec<String> = entries.chunks(16).map(|c| c.join(", ")).collect();
    let mut text = lines.join(",\n");
    text.push('\n');
    text
}

/// The initial increment the export gives CalculiX for a scenario (a fraction of the load):
/// CalculiX's Newton, without line search, does not start a face under a thread and gravity at
/// the full load, and its cutbacks (to a quarter) lose two attempts before this size.
pub const SCENARIO_INITIAL_INCREMENT: f64 = 0.05;

/// Poisson's ratio above which the linear hexahedra are said to lock.
const LOCKING_POISSON_RATIO: f64 = 0.45;

/// How to write a deck.
#[derive(Clone, Debug)]
pub struct WriteOptions {
    /// The CalculiX type of the hexahedra ([`HexType::parse`]): `C3D8` (the default; full
    /// integration, one element per facetwin element, locks when nearly incompressible),
    /// `C3D8I`, `C3D8R`, or the quadratic `C3D20R` / `C3D20` (mid-side nodes added; `C3D20R` is
    /// the reference for tissue at Poisson's ratio near 0.5). Wedges follow: `C3D6`, or `C3D15`
    /// with the quadratic types.
    pub hex_type: String,
    /// The first line of `*HEADING`.
    pub heading: String,
    /// The step's initial increment (a fraction of the load in (0, 1]) instead of the
    /// problem's: CalculiX's Newton has no line search, so a nonlinear problem that facetwin
    /// takes in one increment may need CalculiX to start smaller. `None` keeps the problem's.
    pub initial_increment: Option<f64>,
}

impl Default for WriteOptions {
    fn default() -> Self {
        WriteOptions {
            hex_type: "C3D8".into(),
            heading: "facetwin model (units: mm, N, MPa, t/mm^3, s)".into(),
            initial_increment: None,
        }
    }
}

/// What the writer had to approximate.
#[derive(Clone, Debug, Default)]
pub struct WriteReport {
    pub warnings: Vec<String>,
    /// The mid-side nodes added for quadratic elements (0 for the linear types).
    pub mid_side_nodes: usize,
}

/// Writes the deck atomically (a temporary file beside `path`, then a rename).
pub fn write_inp_file(
    problem: &Problem,
    path: &Path,
    options: &WriteOptions,
) -> Result<WriteReport> {
    let (text, report) = write_inp(problem, options)?;
    crate::fem::vtu::write_atomically(path, text.as_bytes())?;
    Ok(report)
}

/// The deck as text.
pub fn write_inp(problem: &Problem, options: &WriteOptions) -> Result<(String, WriteReport)> {
    let hex_type = HexType::parse(&options.hex_type)?;
    if let Some(initial) = options.initial_increment {
        if !(initial > 0.0 && initial <= 1.0) {
            return Err(Error::Invalid(format!(
                "initial increment {initial}: use a fraction of the load in (0, 1], e.g. 0.05"
            )));
        }
    }
    let mut deck = Deck::new(problem, hex_type)?;
    deck.heading(&options.heading);
    deck.nodes();
    deck.solid_elements();
    let truss_groups = deck.truss_elements();
    deck.sets()?;
    deck.materials();
    deck.sections(&truss_groups);
    deck.equations();
    deck.step(options.initial_increment);
    deck.report.mid_side_nodes = deck.mid.as_ref().map_or(0, |m| m.edges.len());
    Ok((deck.out, deck.report))
}

/// The trusses that share area and modulus, written as one element set and material.
struct TrussGroup {
    name: String,
    area: f64,
    modulus: f64,
}

struct Deck<'p> {
    problem: &'p Problem,
    out: String,
    report: WriteReport,
    /// An extra node fixed at u_x = 1, which carries the right-hand sides of `*EQUATION`s
    /// (CalculiX's equations are homogeneous).
    rhs_node: Option<u64>,
    hex_type: HexType,
    /// The mid-side nodes, numbered after the mesh's nodes and the right-hand-side node, when
    /// the elements are quadratic.
    mid: Option<MidSideNodes>,
}

fn num(value: f64) -> String {
    inp_number(value)
}

/// CalculiX replaces a zero D2 or D3 of YEOH by a default compressibility instead of dropping
/// the term (measured: a Yeoh block with C20 = C30 = D2 = D3 = 0 does not match NEO HOOKE in
/// ccx 2.20, with D2 = D3 = 1e30 it does), so "no term" is written as `NO_TERM_D`.
pub const NO_TERM_D: f64 = 1e30;

fn absent_as_huge(d: f64) -> f64 {
    if d == 0.0 {
        NO_TERM_D
    } else {
        d
    }
}

fn check_name(kind: &str, name: &str) -> Result<()> {
    if name.is_empty() || name.len() > 80 || name.contains([',', '=', '*', ' ', '\t']) {
        return Err(Error::Invalid(format!(
            "{kind} name '{name}' cannot be written to an .inp deck: use 1 to 80 characters \
             without blanks, commas, '=' or '*'"
        )));
    }
    Ok(())
}

impl<'p> Deck<'p> {
    fn new(problem: &'p Problem, hex_type: HexType) -> Result<Self> {
        let mesh = &problem.mesh;
        if mesh.node_ids.len() != mesh.positions.len()
            || mesh.element_ids.len() != mesh.elements.len()
        {
            return Err(Error::Invalid(
                "the mesh has node or element ids missing: one id per node and per element \
                 is needed to write a deck"
                    .into(),
            ));
        }
        let bad_number = mesh
            .positions
            .iter()
            .flatten()
            .chain(problem.forces.iter().map(|f| &f.value))
            .chain(problem.boundaries.iter().map(|b| &b.value))
            .any(|v| !v.is_finite());
        if bad_number {
            return Err(Error::Invalid(
                "the problem has a coordinate, force or displacement that is not a finite number"
                    .into(),
            ));
        }
        let last_id = mesh.node_ids.iter().copied().max().unwrap_or(0);
        let rhs_node = problem
            .constraints
            .iter()
            .any(|c| c.rhs != 0.0)
            .then_some(last_id + 1);
        let first_mid_id = rhs_node.unwrap_or(last_id) + 1;
        let mid = hex_type
            .is_quadratic()
            .then(|| MidSideNodes::new(mesh, first_mid_id));
        let mut deck = Deck {
            problem,
            out: String::new(),
            report: WriteReport::default(),
            rhs_node,
            hex_type,
            mid,
        };
        deck.warn_of_locking();
        Ok(deck)
    }

    /// Linear hexahedra over nearly incompressible material lock: CalculiX's displacements then
    /// come out too small, so the deck says so.
    fn warn_of_locking(&mut self) {
        if self.hex_type.is_quadratic() || self.hex_type == HexType::C3d8i {
            return;
        }
        let locking: Vec<String> = self
            .problem
            .materials
            .iter()
            .filter_map(|material| {
                let (mu, bulk) = material.model.small_strain_moduli();
                let nu = (3.0 * bulk - 2.0 * mu) / (2.0 * (3.0 * bulk + mu));
                (nu > LOCKING_POISSON_RATIO).then(|| format!("{} ({nu:.4})", material.name))
            })
            .collect();
        if !locking.is_empty() {
            self.report.warnings.push(format!(
                "{} elements lock volumetrically at the Poisson's ratio of {}, so CalculiX's \
                 displacements come out too small: use --hex-type C3D20R for a reference",
                self.hex_type.name(),
                locking.join(", ")
            ));
        }
    }

    fn node_id(&self, index: u32) -> u64 {
        self.problem.mesh.node_ids[index as usize]
    }

    fn line(&mut self, text: impl AsRef<str>) {
        self.out.push_str(text.as_ref());
        self.out.push('\n');
    }

    fn heading(&mut self, heading: &str) {
        self.line("*HEADING");
        self.line(heading.replace('\n', " "));
    }

    fn nodes(&mut self) {
        self.line("** Nodes (mm)");
        self.line("*NODE");
        let mesh = &self.problem.mesh;
        for (id, p) in mesh.node_ids.iter().zip(&mesh.positions) {
            let _ = writeln!(
                self.out,
                "{id}, {}, {}, {}",
                num(p[0]),
                num(p[1]),
                num(p[2])
            );
        }
        if let Some(id) = self.rhs_node {
            self.line("** The node carrying the right-hand sides of the *EQUATIONs (u_x = 1)");
            let _ = writeln!(self.out, "{id}, 0.0, 0.0, 0.0");
        }
        if let Some(mid) = &self.mid {
            self.out
                .push_str("** The mid-side nodes of the quadratic elements (edge midpoints)\n");
            for i in 0..mid.edges.len() {
                let p = mid.position(mesh, i);
                let _ = writeln!(
                    self.out,
                    "{}, {}, {}, {}",
                    mid.first_id + i as u64,
                    num(p[0]),
                    num(p[1]),
                    num(p[2])
                );
            }
        }
    }

    /// Consecutive runs of one kind, so that the element order (and so the indices) survive.
    fn solid_elements(&mut self) {
        let mesh = &self.problem.mesh;
        let mut current: Option<(ElementKind, bool)> = None;
        for (element, &id) in mesh.elements.iter().zip(&mesh.element_ids) {
            if current != Some((element.kind, element.hybrid)) {
                current = Some((element.kind, element.hybrid));
                let type_name = match element.kind {
                    ElementKind::Hex8 => self.hex_type.name(),
                    ElementKind::Wedge6 => self.hex_type.wedge_name(),
                    ElementKind::Hex20 if element.hybrid => "C3D20H",
                    ElementKind::Hex20Reduced if element.hybrid => "C3D20RH",
                    ElementKind::Wedge15 if element.hybrid => "C3D15H",
                    ElementKind::Tet10 if element.hybrid => "C3D10H",
                    ElementKind::Hex20 => "C3D20",
                    ElementKind::Hex20Reduced => "C3D20R",
                    ElementKind::Wedge15 => "C3D15",
                    ElementKind::Tet10 => "C3D10",
                };
                let _ = writeln!(self.out, "*ELEMENT, TYPE={type_name}");
            }
            let nodes: Vec<u64> = match &self.mid {
                Some(mid) if !element.kind.is_quadratic() => mid.element_nodes(mesh, element),
                _ => element
                    .node_slice()
                    .iter()
                    .map(|&n| mesh.node_ids[n as usize])
                    .collect(),
            };
            self.out.push_str(&element_lines(id, &nodes));
        }
    }

    fn truss_elements(&mut self) -> Vec<TrussGroup> {
        let trusses = &self.problem.trusses;
        if trusses.is_empty() {
            return Vec::new();
        }
        let mut next_id = self
            .problem
            .mesh
            .element_ids
            .iter()
            .copied()
            .max()
            .unwrap_or(0)
            + 1;
        let mut groups: Vec<TrussGroup> = Vec::new();
        let mut members: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
        for (i, truss) in trusses.iter().enumerate() {
            let group = groups
                .iter()
                .position(|g| g.area == truss.area && g.modulus == truss.modulus)
                .unwrap_or_else(|| {
                    groups.push(TrussGroup {
                        name: format!("FACETWIN_TRUSS_{}", groups.len() + 1),
                        area: truss.area,
                        modulus: truss.modulus,
                    });
                    groups.len() - 1
                });
            members.entry(group).or_default().push(i);
        }
        if trusses.iter().any(|t| t.tension_only) {
            self.report.warnings.push(
                "tension-only cables are written as plain T3D2 trusses (CalculiX 2.20 has no \
                 compression-free truss); results differ where a cable would go slack"
                    .into(),
            );
        }
        // Written in the order of Problem::trusses so that reading back keeps that order.
        let group_of: Vec<usize> = {
            let mut g = vec![0; trusses.len()];
            for (group, list) in &members {
                for &i in list {
                    g[i] = *group;
                }
            }
            g
        };
        let mut previous = usize::MAX;
        for (i, truss) in trusses.iter().enumerate() {
            if group_of[i] != previous {
                previous = group_of[i];
                let _ = writeln!(
                    self.out,
                    "*ELEMENT, TYPE=T3D2, ELSET={}",
                    groups[previous].name
                );
            }
            let (a, b) = (self.node_id(truss.nodes[0]), self.node_id(truss.nodes[1]));
            let _ = writeln!(self.out, "{next_id}, {a}, {b}");
            next_id += 1;
        }
        groups
    }

    fn id_list(&mut self, ids: impl Iterator<Item = u64>) {
        let ids: Vec<u64> = ids.collect();
        for chunk in ids.chunks(10) {
            let text: Vec<String> = chunk.iter().map(u64::to_string).collect();
            self.line(text.join(", "));
        }
    }

    fn sets(&mut self) -> Result<()> {
        let mesh = &self.problem.mesh;
        let mid_members = self.mid.as_ref().map(|m| m.node_sets(mesh));
        for (name, members) in &mesh.node_sets {
            check_name("node set", name)?;
            let _ = writeln!(self.out, "*NSET, NSET={name}");
            let mids = mid_members
                .as_ref()
                .and_then(|m| m.get(name))
                .map_or(&[][..], Vec::as_slice);
            let ids = members.iter().map(|&i| mesh.node_ids[i as usize]);
            self.id_list(ids.chain(mids.iter().copied()));
        }
        for (name, members) in &mesh.element_sets {
            check_name("element set", name)?;
            let _ = writeln!(self.out, "*ELSET, ELSET={name}");
            self.id_list(members.iter().map(|&i| mesh.element_ids[i as usize]));
        }
        for material in &self.problem.materials {
            check_name("material", &material.name)?;
        }
        Ok(())
    }

    fn materials(&mut self) {
        let active = self
            .problem
            .activation
            .iter()
            .filter(|&&a| a != 0.0)
            .count();
        if active > 0 {
            self.report.warnings.push(format!(
                "the muscle activation of {active} elements is not written (an .inp deck has no \
                 place for it): CalculiX solves the muscles at rest"
            ));
        }
        for material in &self.problem.materials {
            let _ = writeln!(self.out, "*MATERIAL, NAME={}", material.name);
            let text = match material.model {
                MaterialModel::LinearElastic {
                    youngs_modulus,
                    poisson_ratio,
                } => format!("*ELASTIC\n{}, {}", num(youngs_modulus), num(poisson_ratio)),
                MaterialModel::NeoHookean { c10, d1 } => {
                    format!("*HYPERELASTIC, NEO HOOKE\n{}, {}", num(c10), num(d1))
                }
                MaterialModel::MooneyRivlin { c10, c01, d1 } => format!(
                    "*HYPERELASTIC, MOONEY-RIVLIN\n{}, {}, {}",
                    num(c10),
                    num(c01),
                    num(d1)
                ),
                MaterialModel::Yeoh {
                    c10,
                    c20,
                    c30,
                    d1,
                    d2,
                    d3,
                } => format!(
                    "*HYPERELASTIC, YEOH\n{}, {}, {}, {}, {}, {}",
                    num(c10),
                    num(c20),
                    num(c30),
                    num(d1),
                    num(absent_as_huge(d2)),
                    num(absent_as_huge(d3))
                ),
                MaterialModel::Muscle { c10, d1, .. } => {
                    self.report.warnings.push(format!(
                        "material {}: the muscle's fibre and active terms are dropped (CalculiX \
                         has no such material); written as its neo-Hookean matrix",
                        material.name
                    ));
                    format!("*HYPERELASTIC, NEO HOOKE\n{}, {}", num(c10), num(d1))
                }
            };
            self.line(text);
            if material.density > 0.0 {
                let _ = writeln!(self.out, "*DENSITY\n{}", num(material.density));
            }
        }
    }

    fn sections(&mut self, truss_groups: &[TrussGroup]) {
        for section in &self.problem.sections {
            let _ = writeln!(
                self.out,
                "*SOLID SECTION, ELSET={}, MATERIAL={}",
                section.element_set, section.material
            );
        }
        for group in truss_groups {
            let _ = writeln!(
                self.out,
                "*MATERIAL, NAME={name}\n*ELASTIC\n{}, 0.0\n*SOLID SECTION, ELSET={name}, \
                 MATERIAL={name}\n{}",
                num(group.modulus),
                num(group.area),
                name = group.name
            );
        }
    }

    fn equations(&mut self) {
        let mut equations: Vec<Vec<(u64, u8, f64)>> = Vec::new();
        for constraint in &self.problem.constraints {
            let mut terms = super::quadratic::numbered_terms(&self.problem.mesh, &constraint.terms);
            if let (Some(node), true) = (self.rhs_node, constraint.rhs != 0.0) {
                terms.push((node, 1, -constraint.rhs));
            }
            equations.push(terms);
        }
        if let Some(mid) = &self.mid {
            for (mut terms, rhs) in mid.constraints(self.problem) {
                if rhs != 0.0 {
                    let node = self
                        .rhs_node
                        .expect("a mid-side right-hand side comes from a constraint's");
                    terms.push((node, 1, -rhs));
                }
                equations.push(terms);
            }
        }
        if equations.is_empty() {
            return;
        }
        self.line("*EQUATION");
        for terms in equations {
            let _ = writeln!(self.out, "{}", terms.len());
            // At most four terms (twelve fields) on a line, as CalculiX wants.
            for chunk in terms.chunks(4) {
                let text: Vec<String> = chunk
                    .iter()
                    .map(|(n, d, c)| format!("{n}, {d}, {}", num(*c)))
                    .collect();
                self.line(text.join(", "));
            }
        }
    }

    fn step(&mut self, initial_increment: Option<f64>) {
        let mut step = self.problem.step;
        if let Some(initial) = initial_increment {
            step.initial_increment = initial;
            step.min_increment = step.min_increment.min(initial);
        }
        let nlgeom = if step.nlgeom { ", NLGEOM" } else { "" };
        let _ = writeln!(self.out, "*STEP{nlgeom}, INC=10000");
        let _ = writeln!(
            self.out,
            "*STATIC\n{}, 1.0, {}, {}",
            num(step.initial_increment),
            num(step.min_increment),
            num(step.max_increment)
        );
        if !self.problem.boundaries.is_empty() || self.rhs_node.is_some() {
            self.line("*BOUNDARY");
            for b in &self.problem.boundaries {
                let dof = b.dof + 1;
                let _ = writeln!(
                    self.out,
                    "{}, {dof}, {dof}, {}",
                    self.node_id(b.node),
                    num(b.value)
                );
            }
            for (node, dof, value) in self
                .mid
                .iter()
                .flat_map(|m| m.boundaries(&self.problem.boundaries))
            {
                let dof = dof + 1;
                let _ = writeln!(self.out, "{node}, {dof}, {dof}, {}", num(value));
            }
            if let Some(node) = self.rhs_node {
                let _ = writeln!(self.out, "{node}, 1, 1, 1.0\n{node}, 2, 3, 0.0");
            }
        }
        if !self.problem.forces.is_empty() {
            self.line("*CLOAD");
            for f in &self.problem.forces {
                let _ = writeln!(
                    self.out,
                    "{}, {}, {}",
                    self.node_id(f.node),
                    f.dof + 1,
                    num(f.value)
                );
            }
        }
        let gravity: Vec<_> = self
            .problem
            .body_loads
            .iter()
            .filter(|l| l.acceleration.iter().any(|&a| a != 0.0))
            .collect();
        if !gravity.is_empty() {
            self.line("*DLOAD");
            for load in gravity {
                let a = load.acceleration;
                let g = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
                let _ = writeln!(
                    self.out,
                    "{}, GRAV, {}, {}, {}, {}",
                    load.element_set,
                    num(g),
                    num(a[0] / g),
                    num(a[1] / g),
                    num(a[2] / g)
                );
            }
        }
        self.line("*NODE FILE\nU\n*END STEP");
    }
}
