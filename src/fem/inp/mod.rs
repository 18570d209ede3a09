//! Abaqus/CalculiX `.inp` decks: reading a subset into a [`Problem`](super::Problem) and writing a
//! problem back as a deck that CalculiX 2.20 runs (every field at most 20 characters; the
//! hexahedra as C3D8, C3D8I, C3D8R or, with mid-side nodes added by [`quadratic`], C3D20 /
//! C3D20R); [`ccx`] runs CalculiX and reads its results.
//!
//! The subset read (keywords and parameters case-insensitive, `**` comments, data lines ending in a
//! comma continue on the next line, `*INCLUDE, INPUT=` relative to the including file):
//!
//! | keyword | what is read |
//! |---|---|
//! | `*HEADING` | ignored text |
//! | `*NODE [, NSET=]` | `id, x, y, z` (mm) |
//! | `*ELEMENT, TYPE= [, ELSET=]` | C3D8, C3D8H hexahedra, C3D6 wedges, C3D20, C3D20R, C3D15, C3D10 (CalculiX's quadratic elements) and their hybrid forms C3D20H, C3D20RH, C3D15H, C3D10H, T3D2 trusses; C3D8R and C3D8I as C3D8 with a warning; fields after the nodes ignored with a warning |
//! | `*NSET`, `*ELSET` `[, GENERATE]` | numbers, set names, or `first, last[, step]` (numbers of a range that name nothing are left out, with a warning) |
//! | `*MATERIAL, NAME=` | then `*ELASTIC` (E MPa, nu), `*HYPERELASTIC, NEO HOOKE` (C10, D1), `MOONEY-RIVLIN` (C10, C01, D1), `YEOH` (C10, C20, C30, D1, D2, D3), `*DENSITY` (t/mm³) |
//! | `*SOLID SECTION, ELSET=, MATERIAL=` | a cross-section area (mm²) on the data line for trusses |
//! | `*BOUNDARY` | `node or set, first dof[, last dof[, value mm]]`, or `ENCASTRE`/`PINNED`/`XSYMM`/... |
//! | `*CLOAD [, AMPLITUDE=, TIME DELAY=]` | `node or set, dof, value (N)`; an amplitude applied as its value at the end of the step |
//! | `*DLOAD` | `element set, GRAV, magnitude (mm/s²), nx, ny, nz`, or `element or set, P1..P6, pressure (MPa)` on hexahedron faces (a dead load; warned under NLGEOM) |
//! | `*AMPLITUDE, NAME=` | `time, value` pairs (step time) |
//! | `*EQUATION` | `number of terms`, then `node, dof, coefficient` per term |
//! | `*STEP [, NLGEOM]`, `*STATIC`, `*END STEP` (or `*ENDSTEP`) | one static step: initial, total, min, max increment; `*ELASTIC` under NLGEOM is warned of (neo-Hookean, not CalculiX's St. Venant-Kirchhoff) |
//! | `*NODE PRINT`, `*EL PRINT`, `*NODE FILE`, `*EL FILE`, `*NODE OUTPUT`, `*ELEMENT OUTPUT`, `*OUTPUT` | accepted, ignored |
//!
//! Set and material names are case-insensitive and kept in upper case, as CalculiX does. The
//! file's node and element numbers are kept in `VolumeMesh::node_ids` / `element_ids`.

pub mod ccx;
mod lex;
pub mod quadratic;
mod read;
mod write;

pub use read::{parse_inp, read_inp};
pub use write::{
    element_lines, inp_number, write_inp, write_inp_file, HexType, WriteOptions, WriteReport,
    MAX_FIELD, SCENARIO_INITIAL_INCREMENT,
};
