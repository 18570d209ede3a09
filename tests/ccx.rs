#![cfg(not(target_arch = "wasm32"))]
//! Cross-checks against CalculiX 2.20 (`ccx`): facetwin's exported decks against the original
//! decks, analytic solutions, and facetwin's solver against ccx on the decks of tests/decks.
//!
//! If `ccx` is not installed these tests print why and pass (build.sh installs calculix-ccx, so
//! CI runs them).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use facetwin::fem::inp::ccx::{find_ccx, run_ccx};
use facetwin::fem::inp::{read_inp, write_inp, WriteOptions};
use facetwin::fem::problem::{Boundary, DofTerm, LinearConstraint, NodalForce, Problem, Truss};
use facetwin::fem::{solve, SolverOptions};
use facetwin::mesh::VolumeMesh;

fn deck_path(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("tests/decks/{name}.inp"))
}

fn work_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("facetwin-ccx-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// CalculiX is a required peer of the test suite: a test that needs it fails, never passes,
/// when it is absent.
fn have_ccx() -> bool {
    assert!(
        find_ccx().is_some(),
        "ccx (CalculiX) is not on the PATH: this test compares with it; `./build.sh deps` installs it (Debian calculix-ccx)"
    );
    true
}

fn ccx_displacements(deck: &str, name: &str) -> BTreeMap<u64, [f64; 3]> {
    let dir = work_dir(name);
    let run = run_ccx(deck, &dir, "job", 1).unwrap_or_else(|e| panic!("{name}: {e}"));
    let _ = std::fs::remove_dir_all(&dir);
    run.displacements
}

/// Largest difference over all nodes, relative to the largest displacement of `reference`.
fn relative_difference(a: &BTreeMap<u64, [f64; 3]>, reference: &BTreeMap<u64, [f64; 3]>) -> f64 {
    let scale = reference
        .values()
        .flat_map(|u| u.iter().map(|v| v.abs()))
        .fold(0.0, f64::max);
    let mut worst: f64 = 0.0;
    for (node, r) in reference {
        let u = a.get(node).unwrap_or_else(|| panic!("node {node} missing"));
        for k in 0..3 {
            worst = worst.max((u[k] - r[k]).abs());
        }
    }
    worst / scale
}

#[test]
fn ccx_reproduces_uniaxial_tension_analytically() {
    if !have_ccx() {
        return;
    }
    let text = std::fs::read_to_string(deck_path("block_tension")).unwrap();
    let u = ccx_displacements(&text, "tension");
    let problem = read_inp(&deck_path("block_tension")).unwrap();
    // sigma = 1 MPa, E = 100 MPa, nu = 0.3: u = (-nu x, -nu y, z) sigma / E.
    for (i, p) in problem.mesh.positions.iter().enumerate() {
        let id = problem.mesh.node_ids[i];
        let exact = [-0.003 * p[0], -0.003 * p[1], 0.01 * p[2]];
        for k in 0..3 {
            // The .frd holds 6 significant digits.
            assert!(
                (u[&id][k] - exact[k]).abs() < 1e-6,
                "node {id}: {:?}",
                u[&id]
            );
        }
    }
}

/// facetwin's writer against ccx: the exported deck must make ccx compute what the original
/// deck makes it compute (the .frd's 6 digits are the only difference allowed).
#[test]
fn exported_decks_run_in_ccx_like_the_originals() {
    if !have_ccx() {
        return;
    }
    for name in [
        "block_tension",
        "equation_plate",
        "yeoh_compression",
        "neohooke_cantilever",
    ] {
        let original = std::fs::read_to_string(deck_path(name)).unwrap();
        let problem = read_inp(&deck_path(name)).unwrap();
        let (exported, report) = write_inp(&problem, &WriteOptions::default()).unwrap();
        assert!(report.warnings.is_empty());
        let a = ccx_displacements(&original, &format!("{name}-original"));
        let b = ccx_displacements(&exported, &format!("{name}-exported"));
        let difference = relative_difference(&b, &a);
        assert!(difference < 1e-5, "{name}: {difference:e}");
    }
}

/// A truss exported as T3D2 stretches by F L / (E A) in ccx; a nonzero *EQUATION right-hand
/// side (carried by the writer's extra node) is honoured.
#[test]
fn exported_trusses_and_equation_rhs_work_in_ccx() {
    if !have_ccx() {
        return;
    }
    // A 10 mm wire 1-2 (E = 1000 MPa, A = 2 mm^2: k1 = 200 N/mm) pulled at 2 by 20 N, and a
    // second wire 3-4 (k2 = 50 N/mm) whose end is tied by u_x(4) - u_x(2) = 0.25 mm, so that
    // 20 = k1 u2 + k2 (u2 + 0.25).
    let mut mesh = VolumeMesh::default();
    for p in [
        [0.0, 0.0, 0.0],
        [10.0, 0.0, 0.0],
        [0.0, 5.0, 0.0],
        [10.0, 5.0, 0.0],
    ] {
        mesh.push_node(p);
    }
    let mut problem = Problem {
        mesh,
        trusses: vec![
            Truss {
                nodes: [0, 1],
                area: 2.0,
                modulus: 1000.0,
                tension_only: false,
            },
            Truss {
                nodes: [2, 3],
                area: 1.0,
                modulus: 500.0,
                tension_only: false,
            },
        ],
        ..Problem::default()
    };
    for (node, dofs) in [(0u32, 0..3u8), (1, 1..3), (2, 0..3), (3, 1..3)] {
        for dof in dofs {
            problem.boundaries.push(Boundary {
                node,
                dof,
                value: 0.0,
            });
        }
    }
    problem.forces.push(NodalForce {
        node: 1,
        dof: 0,
        value: 20.0,
    });
    problem.constraints.push(LinearConstraint {
        terms: vec![
            DofTerm {
                node: 3,
                dof: 0,
                coefficient: 1.0,
            },
            DofTerm {
                node: 1,
                dof: 0,
                coefficient: -1.0,
            },
        ],
        rhs: 0.25,
    });
    problem.step.nlgeom = false;
    let (deck, _) = write_inp(&problem, &WriteOptions::default()).unwrap();
    let u = ccx_displacements(&deck, "truss");
    let (k1, k2) = (1000.0 * 2.0 / 10.0, 500.0 * 1.0 / 10.0);
    let u2 = (20.0 - k2 * 0.25) / (k1 + k2);
    assert!((u[&2][0] - u2).abs() < 1e-6, "{:?}", u[&2]);
    assert!((u[&4][0] - (u2 + 0.25)).abs() < 1e-6, "{:?}", u[&4]);
}

fn facetwin_displacements(problem: &Problem) -> BTreeMap<u64, [f64; 3]> {
    let solution = solve(problem, &SolverOptions::default()).unwrap_or_else(|e| panic!("{e}"));
    problem
        .mesh
        .node_ids
        .iter()
        .copied()
        .zip(solution.displacement)
        .collect()
}

/// Uniaxial tension of the block: u = (-nu x, -nu y, z) sigma / E, exact for any hexahedron.
#[test]
fn facetwin_reproduces_uniaxial_tension_analytically() {
    for name in ["block_tension", "equation_plate"] {
        let problem = read_inp(&deck_path(name)).unwrap();
        let u = facetwin_displacements(&problem);
        for (i, p) in problem.mesh.positions.iter().enumerate() {
            let id = problem.mesh.node_ids[i];
            let exact = [-0.003 * p[0], -0.003 * p[1], 0.01 * p[2]];
            for k in 0..3 {
                assert!(
                    (u[&id][k] - exact[k]).abs() < 1e-9,
                    "{name} node {id}: {:?}",
                    u[&id]
                );
            }
        }
    }
}

/// Homogeneous states (tension, the tied plate, 20 % Yeoh compression under NLGEOM): every
/// hexahedron formulation is exact there, so facetwin and ccx must agree to the .frd's six
/// significant digits.
#[test]
fn facetwin_agrees_with_ccx_on_homogeneous_states() {
    if !have_ccx() {
        return;
    }
    for name in ["block_tension", "equation_plate", "yeoh_compression"] {
        let problem = read_inp(&deck_path(name)).unwrap();
        let text = std::fs::read_to_string(deck_path(name)).unwrap();
        let reference = ccx_displacements(&text, name);
        let ours = facetwin_displacements(&problem);
        let difference = relative_difference(&ours, &reference);
        eprintln!("{name}: max nodal difference / max displacement = {difference:e}");
        assert!(difference < 2e-5, "{name}: {difference:e}");
    }
}

/// The neo-Hookean cantilever under NLGEOM (tip deflection about a quarter of the length).
/// facetwin's hexahedron (2x2x2 Gauss, mean dilatation) and ccx's C3D8 differ in bending, so
/// the peer is ccx's C3D8I (incompatible modes), which like facetwin's element does not lock
/// volumetrically; the remaining difference is the formulations' (measured 0.56 % at the tip),
/// and 2 % is four times that. ccx's plain C3D8 is 11 % stiffer: facetwin must be closer to
/// C3D8I than that.
#[test]
fn facetwin_agrees_with_ccx_c3d8i_on_the_neo_hookean_cantilever() {
    if !have_ccx() {
        return;
    }
    let text = std::fs::read_to_string(deck_path("neohooke_cantilever")).unwrap();
    let incompatible = text.replace("TYPE=C3D8,", "TYPE=C3D8I,");
    assert_ne!(text, incompatible);
    let c3d8i = ccx_displacements(&incompatible, "cantilever-c3d8i");
    let c3d8 = ccx_displacements(&text, "cantilever-c3d8");
    let problem = read_inp(&deck_path("neohooke_cantilever")).unwrap();
    let ours = facetwin_displacements(&problem);
    // Node 99: x = 20 (the tip), y = z = 4.
    let tip = |u: &BTreeMap<u64, [f64; 3]>| u[&99][2];
    let ours_vs_c3d8i = (tip(&ours) - tip(&c3d8i)).abs() / tip(&c3d8i).abs();
    let c3d8_vs_c3d8i = (tip(&c3d8) - tip(&c3d8i)).abs() / tip(&c3d8i).abs();
    eprintln!(
        "tip uz: facetwin {:.5}, ccx C3D8I {:.5}, ccx C3D8 {:.5} mm",
        tip(&ours),
        tip(&c3d8i),
        tip(&c3d8)
    );
    assert!(tip(&c3d8i) < -4.0, "the tip goes down by about 4.7 mm");
    assert!(ours_vs_c3d8i < 0.02, "facetwin vs C3D8I: {ours_vs_c3d8i:e}");
    assert!(ours_vs_c3d8i < c3d8_vs_c3d8i);
    let whole = relative_difference(&ours, &c3d8i);
    assert!(whole < 0.02, "largest nodal difference vs C3D8I: {whole:e}");
}
