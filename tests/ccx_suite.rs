#![cfg(not(target_arch = "wasm32"))]
//! CalculiX's own test suite as a verification suite: the decks of Debian's `calculix-ccx-test`
//! in facetwin's scope (static structural steps on solid elements or trusses, isotropic elastic
//! or hyperelastic materials, boundary conditions, nodal and distributed loads, `*EQUATION`) are
//! read and solved as `facetwin solve` does (`read_inp`, default solver options) and their
//! displacements compared with the deck's `.dat.ref` (CalculiX's printed node table at the last
//! time of the deck).
//!
//! The difference of a deck is `max_n |u_n - u_ref_n| / max_n |u_ref_n|` over the nodes the
//! reference prints (mm over mm). A deck agrees when that is at most 1 %. The test prints the
//! table deck -> read / solved / difference / reason and fails when a deck of [`AGREEING`] no
//! longer agrees (a regression); a deck that agrees but is not on the list is reported, so that
//! the list can be extended. `./build.sh deps` installs the package; without it the test fails
//! with a message naming it.
//!
//! With `FACETWIN_SUITE_FULL=1` the decks are solved with
//! `VolumetricTreatment::FullIntegration` (`U(J)` at every Gauss point, CalculiX's formulation
//! of C3D8 too): the table then shows how far facetwin's mean-dilatation C3D8 is from ccx's.

use std::io::Read;
use std::path::{Path, PathBuf};

use facetwin::fem::inp::read_inp;
use facetwin::fem::{solve, SolverOptions};

/// Where Debian's calculix-ccx-test puts the decks and references (gzipped or not).
const SUITE_DIR: &str = "/usr/share/doc/calculix-ccx-test/examples/test";

/// The in-scope decks: every deck of the suite whose keywords, element types and materials are
/// within facetwin's scope (see the module documentation). Decks with anisotropic or
/// orthotropic `*ELASTIC` (aniso, beampo1) and Ogden hyperelasticity (beamog) are out of scope,
/// and so are beamp, beamp1rotate and beamp2rotate, whose `.dat.ref` is empty (they print to
/// the `.frd` only).
const IN_SCOPE: [&str; 29] = [
    "achtel2",
    "achtel29",
    "achtel9",
    "achtelc",
    "achtelcas",
    "achteld",
    "achtelg",
    "achtelp",
    "beam10p",
    "beam20p",
    "beam8p",
    "beamd",
    "beamd2",
    "beamdelay",
    "beamidset",
    "beamnh",
    "beamnld",
    "beamnlmpc",
    "beamnlp",
    "beamp2stage",
    "beampdepmpc",
    "beampfix",
    "beampic",
    "beampis",
    "beampset",
    "beamuamp",
    "dloadlinI",
    "mpcforce",
    "truss",
];

/// The decks that agree with their reference within [`TOLERANCE`]: each one was measured to.
const AGREEING: &[&str] = &[
    "achtel2",
    "achtel29",
    "achtel9",
    "achtelcas",
    "achteld",
    "achtelg",
    "achtelp",
    "beam10p",
    "beam20p",
    "beamd",
    "beamdelay",
    "beamidset",
    "beamnld",
    "beamnlmpc",
    "beamnlp",
    "beamp2stage",
    "beampdepmpc",
    "beampic",
    "beampis",
    "beampset",
];

/// The largest difference (relative to the largest reference displacement) that agrees.
const TOLERANCE: f64 = 0.01;

/// One printed displacement table of a `.dat` file: node number -> (ux, uy, uz) in mm.
type NodeTable = Vec<(u64, [f64; 3])>;

/// The text of `name` in the suite directory, gunzipping `name.gz` when that is what is there.
fn suite_text(name: &str) -> Result<String, String> {
    let plain = Path::new(SUITE_DIR).join(name);
    if plain.is_file() {
        return std::fs::read_to_string(&plain).map_err(|e| format!("{}: {e}", plain.display()));
    }
    let gz = Path::new(SUITE_DIR).join(format!("{name}.gz"));
    let file = std::fs::File::open(&gz).map_err(|e| format!("{}: {e}", gz.display()))?;
    let mut text = String::new();
    flate2::read::GzDecoder::new(file)
        .read_to_string(&mut text)
        .map_err(|e| format!("{}: {e}", gz.display()))?;
    Ok(text)
}

/// The last displacement table of a `.dat` text (the deck's final time).
fn last_displacements(dat: &str) -> Option<NodeTable> {
    let mut tables: Vec<NodeTable> = Vec::new();
    let mut in_table = false;
    for line in dat.lines() {
        let trimmed = line.trim();
        if trimmed.starts_with("displacements (vx,vy,vz)") {
            tables.push(Vec::new());
            in_table = true;
            continue;
        }
        if trimmed.is_empty() {
            continue;
        }
        let fields: Vec<&str> = trimmed.split_whitespace().collect();
        let row = (fields.len() == 4)
            .then(|| {
                let node = fields[0].parse::<u64>().ok()?;
                let mut u = [0.0; 3];
                for (k, f) in fields[1..].iter().enumerate() {
                    u[k] = f.parse::<f64>().ok()?;
                }
                Some((node, u))
            })
            .flatten();
        match (in_table, row) {
            (true, Some(row)) => tables.last_mut().expect("a table was opened").push(row),
            _ => in_table = false,
        }
    }
    tables.pop().filter(|t| !t.is_empty())
}

/// What became of one deck.
struct Outcome {
    read: bool,
    solved: bool,
    difference: Option<f64>,
    reason: String,
}

fn scratch_dir() -> PathBuf {
    let dir = std::env::temp_dir().join(format!("facetwin-ccx-suite-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("a scratch directory");
    dir
}

fn run_deck(name: &str, dir: &Path) -> Outcome {
    let fail = |read, solved, reason: String| Outcome {
        read,
        solved,
        difference: None,
        reason,
    };
    let deck = match suite_text(&format!("{name}.inp")) {
        Ok(text) => text,
        Err(e) => return fail(false, false, e),
    };
    let reference = match suite_text(&format!("{name}.dat.ref")).map(|t| last_displacements(&t)) {
        Ok(Some(table)) => table,
        Ok(None) => return fail(false, false, "the .dat.ref prints no displacements".into()),
        Err(e) => return fail(false, false, e),
    };
    let path = dir.join(format!("{name}.inp"));
    std::fs::write(&path, deck).expect("the scratch deck is written");
    let problem = match read_inp(&path) {
        Ok(p) => p,
        Err(e) => return fail(false, false, e.to_string()),
    };
    let mut options = SolverOptions::default();
    if std::env::var("FACETWIN_SUITE_FULL").is_ok() {
        options.volumetric = facetwin::fem::element::VolumetricTreatment::FullIntegration;
    }
    let solution = match solve(&problem, &options) {
        Ok(s) => s,
        Err(e) => return fail(true, false, e.to_string()),
    };
    let index: std::collections::HashMap<u64, usize> = problem
        .mesh
        .node_ids
        .iter()
        .enumerate()
        .map(|(i, &id)| (id, i))
        .collect();
    let scale = reference
        .iter()
        .map(|(_, u)| norm(u))
        .fold(0.0, f64::max)
        .max(1e-300);
    let mut worst: f64 = 0.0;
    for (node, u_ref) in &reference {
        let Some(&i) = index.get(node) else {
            // ccx prints the numbers of a GENERATE range that name no node as zero rows.
            if norm(u_ref) == 0.0 {
                continue;
            }
            return fail(
                true,
                true,
                format!("node {node} of the reference is not in the deck"),
            );
        };
        let u = solution.displacement[i];
        let d = [u[0] - u_ref[0], u[1] - u_ref[1], u[2] - u_ref[2]];
        worst = worst.max(norm(&d) / scale);
    }
    let mut reason = if worst <= TOLERANCE {
        "agrees".to_string()
    } else {
        "differs".to_string()
    };
    if !problem.warnings.is_empty() {
        reason = format!("{reason}; warnings: {}", problem.warnings.join(" | "));
    }
    Outcome {
        read: true,
        solved: true,
        difference: Some(worst),
        reason,
    }
}

fn norm(u: &[f64; 3]) -> f64 {
    (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt()
}

#[test]
fn calculix_test_suite_decks_agree_with_their_references() {
    assert!(
        Path::new(SUITE_DIR).is_dir(),
        "CalculiX's test decks are missing ({SUITE_DIR}): install Debian's calculix-ccx-test \
         (./build.sh deps)"
    );
    let dir = scratch_dir();
    let mut rows = Vec::new();
    for name in IN_SCOPE {
        rows.push((name, run_deck(name, &dir)));
    }
    let _ = std::fs::remove_dir_all(&dir);
    println!(
        "{:<14} {:<5} {:<6} {:>10}  reason",
        "deck", "read", "solved", "max diff"
    );
    for (name, o) in &rows {
        let diff = o
            .difference
            .map_or("-".to_string(), |d| format!("{:.3e}", d));
        let reason: String = o.reason.chars().take(200).collect();
        println!(
            "{name:<14} {:<5} {:<6} {diff:>10}  {reason}",
            o.read, o.solved
        );
    }
    let agreeing: Vec<&str> = rows
        .iter()
        .filter(|(_, o)| o.difference.is_some_and(|d| d <= TOLERANCE))
        .map(|(n, _)| *n)
        .collect();
    let read = rows.iter().filter(|(_, o)| o.read).count();
    let solved = rows.iter().filter(|(_, o)| o.solved).count();
    println!(
        "{} in-scope decks: {read} read, {solved} solved, {} within {} % of .dat.ref",
        rows.len(),
        agreeing.len(),
        100.0 * TOLERANCE
    );
    let newly: Vec<&&str> = agreeing.iter().filter(|n| !AGREEING.contains(n)).collect();
    if !newly.is_empty() {
        println!("agreeing but not on the expected list (add them): {newly:?}");
    }
    let regressions: Vec<&&str> = AGREEING.iter().filter(|n| !agreeing.contains(n)).collect();
    assert!(
        regressions.is_empty(),
        "decks that agreed within {} % no longer do: {regressions:?}",
        100.0 * TOLERANCE
    );
}

#[test]
fn the_dat_parser_takes_the_last_displacement_table() {
    let dat = "\n displacements (vx,vy,vz) for set NALL and time  0.5\n\n         1  1.0E+00  0.0E+00  0.0E+00\n\n stresses (elem, integ.pnt.,sxx,syy,szz,sxy,sxz,syz) for set EALL and time  0.5\n\n         1   1  1.0 2.0 3.0 4.0 5.0 6.0\n\n displacements (vx,vy,vz) for set NALL and time  1.0\n\n         1  2.0E+00 -1.0E-01  3.0E+00\n         2  0.0E+00  0.0E+00  0.0E+00\n";
    let table = last_displacements(dat).expect("a table");
    assert_eq!(table, vec![(1, [2.0, -0.1, 3.0]), (2, [0.0, 0.0, 0.0])]);
}
