#![cfg(not(target_arch = "wasm32"))]
//! The `.inp` reader and writer, and the `solve` / `export` subcommands end to end.

use std::path::{Path, PathBuf};
use std::process::Command;

use facetwin::fem::inp::{inp_number, parse_inp, read_inp, write_inp, WriteOptions, MAX_FIELD};
use facetwin::fem::material::MaterialModel;
use facetwin::fem::Problem;
use facetwin::mesh::ElementKind;

fn decks() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/decks")
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("facetwin-inp-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Every keyword of the subset, in mixed case, with comments, continuation lines and GENERATE.
const EVERY_KEYWORD: &str = "\
*Heading
 a deck that uses every keyword (mm, N, MPa)
** a comment line
*NODE, nset=Bottom
1, 0.0, 0.0, 0.0
2, 1.0, 0.0, 0.0
3, 1.0, 1.0, 0.0
4, 0.0, 1.0, 0.0
*node
5, 0.0, 0.0, 1.0
6, 1.0, 0.0, 1.0
7, 1.0, 1.0, 1.0
8, 0.0, 1.0, 1.0
9, 0.0, 0.0, 2.0
10, 1.0, 0.0, 2.0
11, 1.0, 1.0, 2.0
12, 2.0, 0.0, 0.0
13, 2.0, 0.0, 1.0
14, 2.0, 1.0, 1.5d0
*ELEMENT, TYPE=C3D8R, ELSET=Hexes
** an element continued on the next line
101, 1, 2, 3, 4,
     5, 6, 7, 8
*Element, type=c3d8i,
  elset=HEXES
102, 2, 12, 13, 6, 3, 12, 14, 7
*ELEMENT, TYPE=C3D6, ELSET=WEDGES
201, 5, 6, 7, 9, 10, 11
*ELEMENT, TYPE=T3D2, ELSET=WIRE
301, 9, 11
*ELEMENT, TYPE=C3D8H, ELSET=SPARE
103, 1, 2, 3, 4, 5, 6, 7, 8
*NSET, NSET=TOP, GENERATE
9, 11, 1
*NSET, NSET=clamped
bottom, 12
*ELSET, ELSET=SOLIDS
hexes, WEDGES, 103
*ELSET, ELSET=EVERYTHING, GENERATE
101, 103
*ELSET, ELSET=EVERYTHING
201, 301
*MATERIAL, NAME=Skin
*HYPERELASTIC, YEOH
0.01, 0.002, 0.0003, 8.0, 0.5, 0.25
*DENSITY
1.1e-9
*MATERIAL, NAME=FAT
*HYPERELASTIC, NEO HOOKE
0.001, 20.0
*MATERIAL, NAME=MUSCLE
*Hyperelastic, Mooney-Rivlin
0.004, 0.001, 5.0
*MATERIAL, NAME=WIREMAT
*ELASTIC
1000.0, 0.3
*SOLID SECTION, ELSET=HEXES, MATERIAL=SKIN
*SOLID SECTION, ELSET=WEDGES, MATERIAL=FAT
*SOLID SECTION, ELSET=SPARE, MATERIAL=MUSCLE
*SOLID SECTION, ELSET=WIRE, MATERIAL=WIREMAT
0.05
*EQUATION
2
14, 3, 1.0, 13, 3, -1.0
3
11, 1, 2.0,
10, 1, -1.0, 9, 1, -1.0
*STEP, NLGEOM, INC=100
*STATIC
0.1, 2.0, 0.002, 0.5
*BOUNDARY
CLAMPED, 1, 3
12, ENCASTRE
8, 2, 2, 0.25
*CLOAD
TOP, 3, -0.1
11, 3, -0.3
*DLOAD
SOLIDS, GRAV, 9810.0, 0.0, -2.0, 0.0
*NODE PRINT, NSET=TOP
U
*EL PRINT, ELSET=SOLIDS
S
*NODE FILE
U
*EL FILE
S
*END STEP
";

#[test]
fn every_keyword_is_read() {
    let p = parse_inp(EVERY_KEYWORD, "every.inp").unwrap();
    let mesh = &p.mesh;
    assert_eq!(mesh.node_count(), 14);
    assert_eq!(mesh.node_ids[13], 14);
    assert_eq!(mesh.positions[13], [2.0, 1.0, 1.5]);
    assert_eq!(mesh.element_ids, vec![101, 102, 201, 103]);
    assert_eq!(mesh.elements[0].kind, ElementKind::Hex8);
    assert_eq!(mesh.elements[0].node_slice(), &[0, 1, 2, 3, 4, 5, 6, 7]);
    assert_eq!(mesh.elements[2].kind, ElementKind::Wedge6);
    assert_eq!(mesh.elements[2].node_slice(), &[4, 5, 6, 8, 9, 10]);
    // Set names are case-insensitive, kept upper case; sets inside sets; GENERATE.
    assert_eq!(mesh.node_sets["BOTTOM"], vec![0, 1, 2, 3]);
    assert_eq!(mesh.node_sets["TOP"], vec![8, 9, 10]);
    assert_eq!(mesh.node_sets["CLAMPED"], vec![0, 1, 2, 3, 11]);
    assert_eq!(mesh.element_sets["HEXES"], vec![0, 1]);
    assert_eq!(mesh.element_sets["SOLIDS"], vec![0, 1, 2, 3]);
    assert_eq!(mesh.element_sets["EVERYTHING"], vec![0, 1, 2, 3]);
    assert!(!mesh.element_sets.contains_key("WIRE"));

    // WIREMAT only serves the truss: its modulus is in the truss, it is no solid's material.
    assert_eq!(p.materials.len(), 3);
    assert_eq!(p.materials[0].name, "SKIN");
    assert_eq!(p.materials[0].density, 1.1e-9);
    assert_eq!(
        p.materials[0].model,
        MaterialModel::Yeoh {
            c10: 0.01,
            c20: 0.002,
            c30: 0.0003,
            d1: 8.0,
            d2: 0.5,
            d3: 0.25
        }
    );
    assert_eq!(
        p.materials[1].model,
        MaterialModel::NeoHookean {
            c10: 0.001,
            d1: 20.0
        }
    );
    assert_eq!(
        p.materials[2].model,
        MaterialModel::MooneyRivlin {
            c10: 0.004,
            c01: 0.001,
            d1: 5.0
        }
    );
    assert_eq!(p.sections.len(), 3);
    assert_eq!(p.sections[1].element_set, "WEDGES");
    assert_eq!(p.sections[1].material, "FAT");

    assert_eq!(p.trusses.len(), 1);
    assert_eq!(p.trusses[0].nodes, [8, 10]);
    assert_eq!(p.trusses[0].area, 0.05);
    assert_eq!(p.trusses[0].modulus, 1000.0);

    assert_eq!(p.constraints.len(), 2);
    assert_eq!(p.constraints[0].terms.len(), 2);
    assert_eq!(p.constraints[0].terms[0].node, 13);
    assert_eq!(p.constraints[0].terms[0].dof, 2);
    assert_eq!(p.constraints[1].terms.len(), 3);
    assert_eq!(p.constraints[1].terms[2].node, 8);
    assert_eq!(p.constraints[1].terms[0].coefficient, 2.0);

    assert!(p.step.nlgeom);
    assert_eq!(p.step.initial_increment, 0.05);
    assert_eq!(p.step.min_increment, 0.001);
    assert_eq!(p.step.max_increment, 0.25);

    // CLAMPED (5 nodes x 3) + ENCASTRE on 12 (already in CLAMPED: replaced) + node 8 uy.
    assert_eq!(p.boundaries.len(), 16);
    let b = p.boundaries.last().unwrap();
    assert_eq!((b.node, b.dof, b.value), (7, 1, 0.25));
    // TOP gets -0.1 each; the later line replaces node 11's value.
    assert_eq!(p.forces.len(), 3);
    assert_eq!(p.forces[2].node, 10);
    assert_eq!(p.forces[2].value, -0.3);
    assert_eq!(p.body_loads.len(), 1);
    assert_eq!(p.body_loads[0].element_set, "SOLIDS");
    assert_eq!(p.body_loads[0].acceleration, [0.0, -9810.0, 0.0]);
}

#[test]
fn the_decks_of_the_cross_check_are_read() {
    let p = read_inp(&decks().join("block_tension.inp")).unwrap();
    assert_eq!(p.mesh.node_count(), 27);
    assert_eq!(p.mesh.element_count(), 8);
    assert!(!p.step.nlgeom);
    let total: f64 = p.forces.iter().map(|f| f.value).sum();
    assert!((total - 100.0).abs() < 1e-12, "1 MPa on 100 mm^2: {total}");
    let p = read_inp(&decks().join("equation_plate.inp")).unwrap();
    assert_eq!(p.constraints.len(), 8);
    let p = read_inp(&decks().join("yeoh_compression.inp")).unwrap();
    assert!(p.step.nlgeom);
    assert!(p.boundaries.iter().any(|b| b.value == -2.0 && b.dof == 2));
    let p = read_inp(&decks().join("neohooke_cantilever.inp")).unwrap();
    assert_eq!(p.step.initial_increment, 0.25);
}

fn error_of(deck: &str) -> String {
    match parse_inp(deck, "bad.inp") {
        Ok(_) => panic!("the deck should be rejected:\n{deck}"),
        Err(e) => e.to_string(),
    }
}

const SMALL: &str = "*NODE
1, 0, 0, 0
2, 1, 0, 0
3, 1, 1, 0
4, 0, 1, 0
5, 0, 0, 1
6, 1, 0, 1
7, 1, 1, 1
8, 0, 1, 1
*ELEMENT, TYPE=C3D8, ELSET=E
1, 1, 2, 3, 4, 5, 6, 7, 8
*MATERIAL, NAME=M
*ELASTIC
10.0, 0.3
*SOLID SECTION, ELSET=E, MATERIAL=M
";

const STEP: &str = "*STEP
*STATIC
*BOUNDARY
1, 1, 3
*END STEP
";

#[test]
fn bad_lines_are_named() {
    let deck = SMALL.replace("3, 1, 1, 0", "3, 1, one, 0");
    let e = error_of(&format!("{deck}{STEP}"));
    assert!(e.starts_with("bad.inp:4:"), "{e}");
    assert!(e.contains("coordinate") && e.contains("'one'"), "{e}");

    let e = error_of(&format!("{SMALL}*SURFACE, NAME=S\n{STEP}"));
    assert!(e.starts_with("bad.inp:16:"), "{e}");
    assert!(e.contains("unknown or unsupported keyword *SURFACE"), "{e}");

    let deck = SMALL.replace("1, 1, 2, 3, 4, 5, 6, 7, 8", "1, 1, 2, 3, 4, 5, 6, 7, 99");
    let e = error_of(&format!("{deck}{STEP}"));
    assert!(
        e.starts_with("bad.inp:11:") && e.contains("node 99 is not defined"),
        "{e}"
    );

    let deck = SMALL.replace("1, 1, 2, 3, 4, 5, 6, 7, 8", "1, 1, 2, 3, 4, 5, 6, 7");
    let e = error_of(&format!("{deck}{STEP}"));
    assert!(e.starts_with("bad.inp:11:") && e.contains("8 nodes"), "{e}");

    let e = error_of(&format!(
        "{SMALL}*STEP\n*STATIC\n*BOUNDARY\n1, 7, 7\n*END STEP\n"
    ));
    assert!(
        e.starts_with("bad.inp:19:") && e.contains("degree of freedom"),
        "{e}"
    );

    let e = error_of(&format!("{SMALL}*STEP\n*STATIC\n"));
    assert!(e.contains("*END STEP"), "{e}");

    let e = error_of(SMALL);
    assert!(e.contains("no *STEP"), "{e}");

    let deck = SMALL.replace("MATERIAL=M", "MATERIAL=STEEL");
    let e = error_of(&format!("{deck}{STEP}"));
    assert!(e.starts_with("bad.inp:15:") && e.contains("STEEL"), "{e}");

    let deck = SMALL.replace("*ELASTIC\n10.0, 0.3", "*HYPERELASTIC, OGDEN\n1, 2, 3");
    let e = error_of(&format!("{deck}{STEP}"));
    assert!(
        e.starts_with("bad.inp:13:") && e.contains("NEO HOOKE"),
        "{e}"
    );

    let deck = SMALL.replace("*ELASTIC\n10.0, 0.3", "*HYPERELASTIC, NEO HOOKE\n0.1, 0.0");
    let e = error_of(&format!("{deck}{STEP}"));
    assert!(e.starts_with("bad.inp:14:") && e.contains("D1"), "{e}");

    let e = error_of(&format!("{SMALL}*EQUATION\n2\n1, 1, 1.0\n{STEP}"));
    assert!(e.contains("*EQUATION") && e.contains("2 terms"), "{e}");

    let e = error_of(&format!("{SMALL}{STEP}{STEP}"));
    assert!(
        e.starts_with("bad.inp:21:") && e.contains("second step"),
        "{e}"
    );

    let e = error_of(&format!("1, 2, 3\n{SMALL}"));
    assert!(e.starts_with("bad.inp:1:") && e.contains("keyword"), "{e}");

    let deck = SMALL.replace("*SOLID SECTION, ELSET=E, MATERIAL=M\n", "");
    let e = error_of(&format!("{deck}{STEP}"));
    assert!(e.contains("element 1 has no material"), "{e}");
}

#[test]
fn a_missing_file_and_includes() {
    let e = read_inp(Path::new("/nonexistent/deck.inp"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("/nonexistent/deck.inp"), "{e}");
    let dir = temp_dir("include");
    std::fs::write(dir.join("mesh.inp"), SMALL).unwrap();
    std::fs::write(
        dir.join("main.inp"),
        format!("** main\n*INCLUDE, INPUT=mesh.inp\n{STEP}"),
    )
    .unwrap();
    let p = read_inp(&dir.join("main.inp")).unwrap();
    assert_eq!(p.mesh.node_count(), 8);
    std::fs::write(dir.join("mesh.inp"), SMALL.replace("0, 1, 1", "0, 1, x")).unwrap();
    let e = read_inp(&dir.join("main.inp")).unwrap_err().to_string();
    assert!(e.contains("mesh.inp:9:"), "the included file's line: {e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Equal as JSON, floats to 1e-12 relative (gravity is renormalised on the way).
fn assert_same(a: &serde_json::Value, b: &serde_json::Value, path: &str) {
    use serde_json::Value;
    match (a, b) {
        (Value::Number(x), Value::Number(y)) => {
            let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
            assert!(
                (x - y).abs() <= 1e-12 * x.abs().max(y.abs()),
                "{path}: {x} != {y}"
            );
        }
        (Value::Array(x), Value::Array(y)) => {
            assert_eq!(x.len(), y.len(), "{path}: lengths");
            for (i, (x, y)) in x.iter().zip(y).enumerate() {
                assert_same(x, y, &format!("{path}[{i}]"));
            }
        }
        (Value::Object(x), Value::Object(y)) => {
            let keys_x: Vec<_> = x.keys().collect();
            let keys_y: Vec<_> = y.keys().collect();
            assert_eq!(keys_x, keys_y, "{path}: keys");
            for (k, v) in x {
                assert_same(v, &y[k], &format!("{path}.{k}"));
            }
        }
        _ => assert_eq!(a, b, "{path}"),
    }
}

fn round_trip(problem: &Problem) -> Problem {
    let (text, report) = write_inp(problem, &WriteOptions::default()).unwrap();
    // C3D8 over nearly incompressible material is said to lock; nothing else may be said.
    let unheld: Vec<&String> = report
        .warnings
        .iter()
        .filter(|w| !w.contains("lock volumetrically"))
        .collect();
    assert!(unheld.is_empty(), "{unheld:?}");
    parse_inp(&text, "written.inp").unwrap_or_else(|e| panic!("{e}\n{text}"))
}

#[test]
fn read_write_read_gives_the_same_problem() {
    let mut first = parse_inp(EVERY_KEYWORD, "every.inp").unwrap();
    let mut second = round_trip(&first);
    // The reader's warnings name the file and line they come from, and the writer writes the
    // element types it solves (C3D8 for C3D8R and C3D8I): they are not part of the problem.
    assert!(
        first.warnings.iter().any(|w| w.contains("C3D8I")),
        "{:?}",
        first.warnings
    );
    first.warnings.clear();
    second.warnings.clear();
    assert_same(
        &serde_json::to_value(&first).unwrap(),
        &serde_json::to_value(&second).unwrap(),
        "problem",
    );
    for deck in [
        "block_tension",
        "neohooke_cantilever",
        "yeoh_compression",
        "equation_plate",
    ] {
        let first = read_inp(&decks().join(format!("{deck}.inp"))).unwrap();
        let second = round_trip(&first);
        assert_same(
            &serde_json::to_value(&first).unwrap(),
            &serde_json::to_value(&second).unwrap(),
            deck,
        );
    }
}

#[test]
fn what_a_deck_cannot_hold_is_reported() {
    let mut p = parse_inp(EVERY_KEYWORD, "every.inp").unwrap();
    p.trusses[0].tension_only = true;
    p.materials[1].model = MaterialModel::Muscle {
        c10: 0.001,
        d1: 20.0,
        fibre_modulus_rest: 0.01,
        fibre_modulus_active: 0.1,
        max_active_stress: 0.1,
    };
    p.constraints[0].rhs = 0.5;
    let (text, report) = write_inp(&p, &WriteOptions::default()).unwrap();
    assert_eq!(report.warnings.len(), 3, "{:?}", report.warnings);
    for what in [
        "tension-only",
        "material FAT: the muscle's fibre",
        "FAT (0.4901)",
    ] {
        assert!(
            report.warnings.iter().any(|w| w.contains(what)),
            "{what}: {:?}",
            report.warnings
        );
    }
    // The right-hand side rides on an extra node held at u_x = 1.
    let back = parse_inp(&text, "written.inp").unwrap();
    assert_eq!(back.mesh.node_count(), 15);
    let extra = back.constraints[0].terms.last().unwrap();
    assert_eq!((extra.node, extra.dof, extra.coefficient), (14, 0, -0.5));
    assert!(back
        .boundaries
        .iter()
        .any(|b| b.node == 14 && b.dof == 0 && b.value == 1.0));
    let mut bad = p.clone();
    bad.mesh.node_sets.insert("has blank".into(), vec![0]);
    assert!(write_inp(&bad, &WriteOptions::default()).is_err());
}

fn facetwin(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_facetwin"))
        .args(args)
        .output()
        .expect("run facetwin")
}

#[test]
fn export_inp_end_to_end() {
    let dir = temp_dir("export");
    let out = dir.join("exported.inp");
    let deck = decks().join("equation_plate.inp");
    let run = facetwin(&[
        "export",
        "inp",
        deck.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--json",
    ]);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let info: serde_json::Value = serde_json::from_slice(&run.stdout).unwrap();
    assert_eq!(info["nodes"], 27);
    assert_eq!(info["constraints"], 8);
    let back = read_inp(&out).unwrap();
    assert_eq!(back.constraints.len(), 8);
    let missing = facetwin(&["export", "inp", "/nonexistent.inp", "--out", "x.inp"]);
    assert_eq!(missing.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&missing.stderr).contains("/nonexistent.inp"));
    std::fs::remove_dir_all(&dir).unwrap();
}
#[test]
fn solve_end_to_end() {
    let dir = temp_dir("solve");
    let deck = decks().join("block_tension.inp");
    let run = facetwin(&[
        "solve",
        deck.to_str().unwrap(),
        "--out",
        dir.to_str().unwrap(),
        "--json",
    ]);
    assert!(
        run.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&run.stdout),
        String::from_utf8_lossy(&run.stderr)
    );
    let stats: serde_json::Value = serde_json::from_slice(&run.stdout).unwrap();
    for key in [
        "nodes",
        "elements",
        "dofs",
        "load_steps",
        "newton_iterations",
        "factorizations",
        "max_displacement_mm",
        "warnings",
    ] {
        assert!(stats.get(key).is_some(), "no {key} in {stats}");
    }
    for phase in ["total", "assemble", "factor", "solve"] {
        assert!(stats["seconds"][phase].is_number(), "seconds.{phase}");
    }
    assert_eq!(stats["nodes"], 27);
    assert_eq!(stats["elements"], 8);
    let csv = std::fs::read_to_string(dir.join("displacements.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some("node,ux,uy,uz"));
    // Uniaxial tension: uz = sigma L / E = 0.1 mm at the top (node 27 is x = y = z = 10).
    let last: Vec<f64> = lines
        .last()
        .unwrap()
        .split(',')
        .map(|v| v.parse().unwrap())
        .collect();
    assert_eq!(last[0], 27.0);
    assert!((last[3] - 0.1).abs() < 1e-6, "uz = {}", last[3]);
    assert!((last[1] + 0.03).abs() < 1e-6, "ux = {}", last[1]);
    let vtu = std::fs::read_to_string(dir.join("result.vtu")).unwrap();
    assert!(vtu.contains("Name=\"von_mises_MPa\"") && vtu.contains("Name=\"displacement\""));

    // A bad deck: the line, as JSON, exit code 1.
    let bad = dir.join("bad.inp");
    std::fs::write(&bad, "*NODE\n1, 0, zero, 0\n").unwrap();
    let run = facetwin(&[
        "solve",
        bad.to_str().unwrap(),
        "--out",
        dir.to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(run.status.code(), Some(1));
    let error: serde_json::Value = serde_json::from_slice(&run.stdout).unwrap();
    assert_eq!(error["line"], 2);
    // A model that is not held: the solver's error, as JSON.
    let free = dir.join("free.inp");
    std::fs::write(
        &free,
        format!("{SMALL}*STEP\n*STATIC\n*CLOAD\n7, 3, 1.0\n*END STEP\n"),
    )
    .unwrap();
    let run = facetwin(&[
        "solve",
        free.to_str().unwrap(),
        "--out",
        dir.to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(run.status.code(), Some(1));
    let error: serde_json::Value = serde_json::from_slice(&run.stdout).unwrap();
    assert!(
        error["error"].as_str().unwrap().contains("not held"),
        "{error}"
    );
    let missing = facetwin(&["solve", "/nonexistent.inp", "--out", dir.to_str().unwrap()]);
    assert_eq!(missing.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&missing.stderr).contains("no such file"));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Every number the writer makes fits CalculiX 2.20's 20-character field and reads back within
/// the bound of 13 significant digits (5e-13 relative): 200,000 doubles with random bits (every
/// sign and normal exponent), plus the widest cases.
#[test]
fn numbers_fit_calculix_fields_and_read_back_closely() {
    let mut state: u64 = 0x2545_f491_4f6c_dd1d;
    let mut values = vec![
        -2.402_015_674_074_498e-5,
        -f64::MIN_POSITIVE,
        -f64::MAX,
        0.1 + 0.2,
    ];
    while values.len() < 200_000 {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        let v = f64::from_bits(state);
        if v.is_finite() && v.abs() >= f64::MIN_POSITIVE {
            values.push(v);
        }
    }
    let (mut widest, mut worst) = (0, 0.0f64);
    for v in values {
        let text = inp_number(v);
        widest = widest.max(text.len());
        let back: f64 = text.parse().unwrap();
        worst = worst.max(((back - v) / v).abs());
    }
    eprintln!("widest {widest} characters, largest relative round-off {worst:e}");
    assert!(widest <= MAX_FIELD, "{widest}");
    // Half a unit of the 13th digit, relative to a mantissa of at least 1.
    assert!(worst < 5.01e-13, "{worst:e}");
    assert_eq!(inp_number(0.0025), "0.0025");
    assert_eq!(inp_number(-2.402_015_674_074_498e-5), "-2.402015674074e-5");
}

/// C3D8H (no such element in CalculiX 2.20) is refused with what to use instead; the quadratic
/// types write one mid-side node per edge, 20-node lines continued after 16 entries.
#[test]
fn hexahedron_types() {
    let problem = read_inp(&decks().join("block_tension.inp")).unwrap();
    let options = |hex: &str| WriteOptions {
        hex_type: hex.into(),
        ..WriteOptions::default()
    };
    let err = write_inp(&problem, &options("C3D8H"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("no hybrid") && err.contains("C3D20R"), "{err}");
    assert!(write_inp(&problem, &options("C3D4")).is_err());
    let (text, report) = write_inp(&problem, &options("c3d20r")).unwrap();
    assert_eq!(report.mid_side_nodes, 54);
    assert!(text.contains("*ELEMENT, TYPE=C3D20R"));
    let first = text
        .lines()
        .skip_while(|l| !l.starts_with("*ELEMENT"))
        .nth(1)
        .unwrap();
    assert_eq!(first.split(',').count(), 17, "{first}");
    assert!(first.ends_with(','));
    let (linear, report) = write_inp(&problem, &options("C3D8I")).unwrap();
    assert_eq!(report.mid_side_nodes, 0);
    assert!(linear.contains("TYPE=C3D8I"));
}
