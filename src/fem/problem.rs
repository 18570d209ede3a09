//! The definition of a finite element problem, independent of any file format. The `.inp` reader
//! and the scenario builder both produce a [`Problem`]; the solver only reads it.
//!
//! Units: mm, N, MPa (N/mm²), t/mm³ (1000 kg/m³ = 1e-9 t/mm³), mm/s² (g = 9810 mm/s²).

use serde::{Deserialize, Serialize};

use super::material::MaterialModel;
use crate::mesh::VolumeMesh;

/// A named material: constitutive model and density.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct NamedMaterial {
    pub name: String,
    pub model: MaterialModel,
    /// Mass density (t/mm³); 0 when not given.
    pub density: f64,
}

/// Assigns a material to an element set (`*SOLID SECTION`).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Section {
    pub element_set: String,
    pub material: String,
}

/// One displacement component prescribed at one node (mm), scaled by the load fraction.
#[derive(Clone, Copy, Debug, Serialize, Deserialize)]
pub struct Boundary {
    pub node: u32,
    /// 0, 1, 2 for x, y, z.
    pub dof: u8,
    pub value: f64,
}

/// A force component at one node (N), scaled by the load fraction.
#[derive(Clone, Copy, Debug, Serialize, Deserialize)]
pub struct NodalForce {
    pub node: u32,
    pub dof: u8,
    pub value: f64,
}

/// A body force from an acceleration (gravity) on an element set: density times acceleration.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct BodyLoad {
    pub element_set: String,
    /// Acceleration vector (mm/s²), e.g. `[0, -9810, 0]`.
    pub acceleration: [f64; 3],
}

/// One term `coefficient * u[node][dof]` of a linear constraint.
#[derive(Clone, Copy, Debug, Serialize, Deserialize)]
pub struct DofTerm {
    pub node: u32,
    pub dof: u8,
    pub coefficient: f64,
}

/// A linear multi-point constraint `sum(terms) = rhs` (`*EQUATION`); the first term's degree of
/// freedom is the one eliminated (the slave), so its coefficient must not be zero. A node tied to a
/// weighted combination of other nodes is three such constraints.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct LinearConstraint {
    pub terms: Vec<DofTerm>,
    pub rhs: f64,
}

/// A two-node truss or cable (the wire of a thread): axial stiffness only.
#[derive(Clone, Copy, Debug, Serialize, Deserialize)]
pub struct Truss {
    pub nodes: [u32; 2],
    /// Cross-section area (mm²).
    pub area: f64,
    /// Young's modulus (MPa).
    pub modulus: f64,
    /// A cable carries no compression.
    pub tension_only: bool,
}

/// Load stepping of a static step (`*STATIC`): fractions of the total load in (0, 1].
#[derive(Clone, Copy, Debug, Serialize, Deserialize)]
pub struct Step {
    /// Geometric nonlinearity (`NLGEOM`); without it the problem is linear (small strain).
    pub nlgeom: bool,
    pub initial_increment: f64,
    pub min_increment: f64,
    pub max_increment: f64,
}

impl Default for Step {
    fn default() -> Self {
        Step {
            nlgeom: true,
            initial_increment: 1.0,
            min_increment: 1e-4,
            max_increment: 1.0,
        }
    }
}

/// Everything the solver needs.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct Problem {
    pub mesh: VolumeMesh,
    pub materials: Vec<NamedMaterial>,
    pub sections: Vec<Section>,
    /// Per-element unit fibre direction (empty: no element has fibres).
    pub fibres: Vec<[f64; 3]>,
    /// Per-element muscle activation in [0, 1] (empty: all at rest).
    pub activation: Vec<f64>,
    pub boundaries: Vec<Boundary>,
    pub forces: Vec<NodalForce>,
    pub body_loads: Vec<BodyLoad>,
    pub constraints: Vec<LinearConstraint>,
    pub trusses: Vec<Truss>,
    pub step: Step,
    /// What the reader changed or left out of its input (an element solved as another, a
    /// material law standing in for another, ignored fields), each naming the file and line: the
    /// solver reports them with its statistics.
    #[serde(default)]
    pub warnings: Vec<String>,
}
