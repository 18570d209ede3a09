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
//! | `*ELEMENT, TYPE= [, ELSET=]` | C3D8, C3D8R, C3D8H, C3D8I as 8-node hexahedra, C3D6 wedges, T3D2 trusses |
//! | `*NSET`, `*ELSET` `[, GENERATE]` | numbers, set names, or `first, last[, step]` |
//! | `*MATERIAL, NAME=` | then `*ELASTIC` (E MPa, nu), `*HYPERELASTIC, NEO HOOKE` (C10, D1), `MOONEY-RIVLIN` (C10, C01, D1), `YEOH` (C10, C20, C30, D1, D2, D3), `*DENSITY` (t/mm³) |
//! | `*SOLID SECTION, ELSET=, MATERIAL=` | a cross-section area (mm²) on the data line for trusses |
//! | `*BOUNDARY` | `node or set, first dof[, last dof[, value mm]]`, or `ENCASTRE`/`PINNED`/`XSYMM`/... |
//! | `*CLOAD` | `node or set, dof, value (N)` |
//! | `*DLOAD` | `element set, GRAV, magnitude (mm/s²), nx, ny, nz` |
//! | `*EQUATION` | `number of terms`, then `node, dof, coefficient` per term |
//! | `*STEP [, NLGEOM]`, `*STATIC`, `*END STEP` | one static step: initial, total, min, max increment |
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
