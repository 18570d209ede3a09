#![cfg(not(target_arch = "wasm32"))]
//! Cross-checks against CalculiX 2.20 (`ccx`): facetwin's exported decks against the original
//! decks, analytic solutions, and facetwin's solver against ccx on the decks of tests/decks.
//!
//! CalculiX is a required peer: without `ccx` on the PATH the tests that need it fail
//! (`./build.sh deps` installs Debian's calculix-ccx).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use facetwin::fem::inp::ccx::{find_ccx, run_ccx};
use facetwin::fem::inp::{
    read_inp, write_inp, WriteOptions, MAX_FIELD, SCENARIO_INITIAL_INCREMENT,
};
use facetwin::fem::material::MaterialModel;
use facetwin::fem::problem::{Boundary, DofTerm, LinearConstraint, NodalForce, Problem, Truss};
use facetwin::fem::{solve, SolverOptions};
use facetwin::imaging::samples;
use facetwin::mesh::face_model::FaceModel;
use facetwin::mesh::{ElementKind, VolumeMesh};
use facetwin::model::generic::{self, GenericOptions};
use facetwin::scenario::file::LayerOverride;
use facetwin::scenario::{build, solver_options, Case, Scenario};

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

/// The exported decks with the quadratic C3D20R: the mid-side nodes, their prescribed
/// displacements and their ties make ccx reproduce uniaxial tension exactly at every node,
/// corners and middles: the block stretched by a prescribed top face (the middles of its edges
/// prescribed like their ends), and the tied plate (a rigid plate over the top face, pulled at
/// its centre: the middles of the face's edges tied like their ends, so the plate stays rigid).
#[test]
fn exported_c3d20r_decks_reproduce_uniaxial_tension_in_ccx() {
    if !have_ccx() {
        return;
    }
    let mut stretched = read_inp(&deck_path("block_tension")).unwrap();
    stretched.forces.clear();
    for (i, p) in stretched.mesh.positions.iter().enumerate() {
        if p[2] == 10.0 {
            stretched.boundaries.push(Boundary {
                node: i as u32,
                dof: 2,
                value: 0.1,
            });
        }
    }
    let plate = read_inp(&deck_path("equation_plate")).unwrap();
    for (name, problem) in [("stretched", stretched), ("plate", plate)] {
        let options = WriteOptions {
            hex_type: "C3D20R".into(),
            ..WriteOptions::default()
        };
        let (deck, report) = write_inp(&problem, &options).unwrap();
        assert!(report.warnings.is_empty(), "{:?}", report.warnings);
        assert_eq!(
            report.mid_side_nodes, 54,
            "3 x 18 edges of a 2 x 2 x 2 block"
        );
        let u = ccx_displacements(&deck, &format!("{name}-c3d20r"));
        let positions = deck_positions(&deck);
        assert_eq!(u.len(), positions.len());
        for (id, p) in &positions {
            let exact = [-0.003 * p[0], -0.003 * p[1], 0.01 * p[2]];
            for k in 0..3 {
                assert!(
                    (u[id][k] - exact[k]).abs() < 1e-6,
                    "{name} node {id} at {p:?}: {:?}",
                    u[id]
                );
            }
        }
    }
}

/// Node number -> position of the `*NODE` blocks of a deck written by facetwin (one node a line).
fn deck_positions(deck: &str) -> BTreeMap<u64, [f64; 3]> {
    let mut out = BTreeMap::new();
    let mut in_nodes = false;
    for line in deck.lines() {
        if line.starts_with("**") {
            continue;
        }
        if line.starts_with('*') {
            in_nodes = line.eq_ignore_ascii_case("*NODE");
            continue;
        }
        if !in_nodes {
            continue;
        }
        let v: Vec<f64> = line.split(',').map(|f| f.trim().parse().unwrap()).collect();
        out.insert(v[0] as u64, [v[1], v[2], v[3]]);
    }
    out
}

/// The coarse generic model (resolution 0.5: 5,748 nodes, 4,280 hexahedra), so that ccx runs
/// every example scenario in about a minute.
fn coarse_model() -> &'static FaceModel {
    static MODEL: OnceLock<FaceModel> = OnceLock::new();
    MODEL.get_or_init(|| {
        let face = samples::require(samples::MEDIAPIPE_OBJ).expect("the sample data");
        let options = GenericOptions {
            resolution: 0.5,
            ..GenericOptions::default()
        };
        generic::build(&face, &options).unwrap().0
    })
}

fn example_scenarios() -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples");
    let mut paths: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "json"))
        .collect();
    paths.sort();
    paths
}

/// `scenario` (an example with its model replaced by the coarse one) built into a problem.
fn coarse_case(path: &Path, edit: impl FnOnce(&mut Scenario)) -> Case {
    let mut scenario = Scenario::read(path).unwrap();
    edit(&mut scenario);
    Case::new(scenario, coarse_model().clone(), path.to_path_buf())
}

/// Runs `deck` with the sum of the reaction forces over `held` (node numbers) printed, and
/// returns the displacements and that sum (N).
fn ccx_with_reactions(
    deck: &str,
    held: &[u64],
    name: &str,
) -> (BTreeMap<u64, [f64; 3]>, [f64; 3], f64) {
    let mut set = String::from("*NSET, NSET=FACETWIN_HELD\n");
    for chunk in held.chunks(10) {
        let ids: Vec<String> = chunk.iter().map(u64::to_string).collect();
        set.push_str(&ids.join(", "));
        set.push('\n');
    }
    let step = deck.find("*STEP").expect("a step");
    let end = deck.rfind("*END STEP").expect("an end of step");
    let deck = format!(
        "{}{set}{}*NODE PRINT, NSET=FACETWIN_HELD, TOTALS=ONLY\nRF\n{}",
        &deck[..step],
        &deck[step..end],
        &deck[end..]
    );
    let dir = work_dir(name);
    let run = run_ccx(&deck, &dir, "job", 1).unwrap_or_else(|e| panic!("{name}: {e}"));
    let dat = std::fs::read_to_string(dir.join("job.dat")).unwrap();
    // " total force (fx,fy,fz) for set FACETWIN_HELD and time ..." then the three sums.
    let mut lines = dat.lines();
    let mut total = None;
    while let Some(line) = lines.next() {
        if line.contains("total force") && line.to_uppercase().contains("FACETWIN_HELD") {
            let values = lines.by_ref().find(|l| !l.trim().is_empty()).unwrap();
            let v: Vec<f64> = values
                .split_whitespace()
                .map(|t| t.parse().unwrap())
                .collect();
            total = Some([v[0], v[1], v[2]]);
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    (
        run.displacements,
        total.unwrap_or_else(|| panic!("{name}: no reaction totals in job.dat")),
        run.measured.wall_seconds,
    )
}

/// The weight of the problem's elements (N, along the gravity of its body loads) that rests on
/// the nodes not in `held`: density times acceleration times the integral of each node's shape
/// function (2 x 2 x 2 Gauss, exact for the trilinear hexahedron). The share of the held nodes
/// goes straight into the supports: CalculiX's reaction forces are the elements' internal
/// forces there, which do not carry it.
fn free_weight(problem: &Problem, held: &[bool]) -> [f64; 3] {
    let mesh = &problem.mesh;
    let density: BTreeMap<&str, f64> = problem
        .sections
        .iter()
        .map(|s| {
            let m = problem.materials.iter().find(|m| m.name == s.material);
            (s.element_set.as_str(), m.unwrap().density)
        })
        .collect();
    let g = 1.0 / 3f64.sqrt();
    let mut total = [0.0; 3];
    for load in &problem.body_loads {
        let mut mass = 0.0;
        for &e in &mesh.element_sets[&load.element_set] {
            let element = mesh.elements[e as usize];
            assert_eq!(element.kind, ElementKind::Hex8);
            let x: Vec<[f64; 3]> = element
                .node_slice()
                .iter()
                .map(|&n| mesh.positions[n as usize])
                .collect();
            let signs = facetwin::fem::element::quadrature::HEX_CORNERS;
            for q in signs {
                let xi = q.map(|s| s * g);
                let free_share: f64 = signs
                    .iter()
                    .zip(element.node_slice())
                    .filter(|(_, &n)| !held[n as usize])
                    .map(|(s, _)| (0..3).map(|o| 0.5 * (1.0 + s[o] * xi[o])).product::<f64>())
                    .sum();
                let mut jac = [[0.0; 3]; 3];
                for (a, s) in signs.iter().enumerate() {
                    for d in 0..3 {
                        let mut dn = 0.125 * s[d];
                        for o in 0..3 {
                            if o != d {
                                dn *= 1.0 + s[o] * xi[o];
                            }
                        }
                        for k in 0..3 {
                            jac[k][d] += x[a][k] * dn;
                        }
                    }
                }
                let det = jac[0][0] * (jac[1][1] * jac[2][2] - jac[1][2] * jac[2][1])
                    - jac[0][1] * (jac[1][0] * jac[2][2] - jac[1][2] * jac[2][0])
                    + jac[0][2] * (jac[1][0] * jac[2][1] - jac[1][1] * jac[2][0]);
                mass += free_share * det * density[load.element_set.as_str()];
            }
        }
        for (t, a) in total.iter_mut().zip(load.acceleration) {
            *t += mass * a;
        }
    }
    total
}

/// Every example scenario, exported on the coarse model as C3D8 (CalculiX's fastest), runs in
/// ccx without an error; what the deck cannot hold is said (muscle fibres always, activation
/// where the scenario sets it, the tension-only wire); and ccx carries the same gravity: the
/// reactions at the held nodes balance the thread pulls and the weight of the tissue on the
/// free nodes (equilibrium holds in any configuration, and the weight of a material volume does
/// not change under NLGEOM).
#[test]
fn every_example_scenario_runs_in_ccx_on_a_coarse_model() {
    if !have_ccx() {
        return;
    }
    for path in example_scenarios() {
        let name = path.file_stem().unwrap().to_string_lossy().to_string();
        let case = coarse_case(&path, |_| {});
        let built = build::build(&case.scenario, &case.model).unwrap();
        let problem = &built.problem;
        let options = WriteOptions {
            initial_increment: Some(SCENARIO_INITIAL_INCREMENT),
            ..WriteOptions::default()
        };
        let (deck, report) = write_inp(problem, &options).unwrap();
        let said = |what: &str| report.warnings.iter().any(|w| w.contains(what));
        assert!(said("fibre"), "{name}: {:?}", report.warnings);
        assert_eq!(
            said("activation"),
            problem.activation.iter().any(|&a| a != 0.0),
            "{name}: {:?}",
            report.warnings
        );
        assert_eq!(said("tension-only"), !problem.trusses.is_empty());
        assert!(said("lock"), "C3D8 at nu 0.499: {:?}", report.warnings);
        // Every data line but the heading's free text.
        let widest = deck
            .lines()
            .skip(2)
            .filter(|l| !l.starts_with('*') && l.contains(','))
            .flat_map(|l| l.split(','))
            .map(|f| f.trim().len())
            .max()
            .unwrap();
        assert!(
            widest <= MAX_FIELD,
            "{name}: a field of {widest} characters"
        );
        let held: Vec<u64> = case
            .model
            .held_nodes()
            .unwrap()
            .iter()
            .map(|&n| problem.mesh.node_ids[n as usize])
            .collect();
        let (u, reactions, seconds) = ccx_with_reactions(&deck, &held, &name);
        assert!(u.len() >= problem.mesh.node_count());
        assert!(u.values().flatten().all(|v| v.is_finite()));
        let mut is_held = vec![false; problem.mesh.node_count()];
        for n in case.model.held_nodes().unwrap() {
            is_held[n as usize] = true;
        }
        let weight = free_weight(problem, &is_held);
        let mut pulls = [0.0; 3];
        for f in &problem.forces {
            pulls[f.dof as usize] += f.value;
        }
        let expected: Vec<f64> = (0..3).map(|k| -(weight[k] + pulls[k])).collect();
        eprintln!(
            "{name}: ccx {seconds:.1} s; reactions {reactions:?} N, -(weight {weight:?} + pulls \
             {pulls:?}) = {expected:?} N"
        );
        let scale = expected.iter().map(|v| v.abs()).fold(0.0, f64::max);
        assert!(scale > 0.1, "{name}: the loads are {expected:?} N");
        for k in 0..3 {
            // ccx prints the totals with 7 significant digits.
            assert!(
                (reactions[k] - expected[k]).abs() < 1e-4 * scale,
                "{name}: reactions {reactions:?} vs {expected:?} N"
            );
        }
    }
}

/// The commissures (cheilion landmarks) of the coarse cheek-thread scenario: ccx's C3D20R
/// (quadratic, does not lock) against facetwin's hexahedron (trilinear, mean dilatation).
/// The muscle layer is given as its neo-Hookean matrix on both sides (the deck cannot hold the
/// fibre term: the export says so and facetwin solves the same material); the wire is
/// tension-only in facetwin and a plain truss in ccx, the same problem as long as every wire
/// segment stays stretched, which is checked.
#[test]
fn ccx_c3d20r_agrees_with_facetwin_at_the_commissures() {
    if !have_ccx() {
        return;
    }
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/cheek-thread.json");
    let MaterialModel::Muscle { c10, d1, .. } = coarse_model().materials["muscle"].model else {
        panic!("the model's muscle layer is a muscle material");
    };
    let mut case = coarse_case(&path, |s| {
        s.materials.insert(
            "muscle".into(),
            LayerOverride {
                model: MaterialModel::NeoHookean { c10, d1 },
                density: None,
            },
        );
    });
    assert!(
        case.scenario.gravity.is_some(),
        "gravity is part of the comparison"
    );
    let state = case.solve(&solver_options(), None).unwrap();
    let problem = &state.built.problem;
    let u_ours = &state.solution.displacement;
    for truss in &problem.trusses {
        let [a, b] = truss.nodes.map(|n| n as usize);
        let length = |u: &[[f64; 3]]| {
            let d: Vec<f64> = (0..3)
                .map(|k| {
                    problem.mesh.positions[b][k] + u[b][k] - problem.mesh.positions[a][k] - u[a][k]
                })
                .collect();
            (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
        };
        let rest = vec![[0.0; 3]; problem.mesh.node_count()];
        assert!(length(u_ours) > length(&rest), "a wire segment went slack");
    }
    let options = WriteOptions {
        hex_type: "C3D20R".into(),
        initial_increment: Some(SCENARIO_INITIAL_INCREMENT),
        ..WriteOptions::default()
    };
    let (deck, report) = write_inp(problem, &options).unwrap();
    assert_eq!(report.warnings.len(), 1, "{:?}", report.warnings);
    assert!(report.warnings[0].contains("tension-only"));
    let dir = work_dir("cheek-c3d20r");
    // The longest test of the suite: ccx on both cores.
    let run = run_ccx(&deck, &dir, "job", 2).unwrap_or_else(|e| panic!("{e}"));
    let _ = std::fs::remove_dir_all(&dir);
    // Measured (coarse model, gravity, 2 N): left 4.069 mm facetwin vs 4.234 mm C3D20R (gap
    // 0.167 mm), right 0.864 vs 0.881 mm (gap 0.050 mm): the tolerances are 2.5 times those
    // gaps. ccx's plain C3D8 locks: 1.686 mm left (gap 2.4 mm) and 0.532 mm right.
    for (side, tolerance) in [("cheilion_left", 0.42), ("cheilion_right", 0.125)] {
        let node = state.built.landmarks[side];
        let ours = u_ours[node as usize];
        let theirs = run.displacements[&problem.mesh.node_ids[node as usize]];
        let norm = |v: [f64; 3]| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        let gap = norm([0, 1, 2].map(|k| ours[k] - theirs[k]));
        eprintln!(
            "{side}: facetwin {ours:.4?} ({:.3} mm), ccx C3D20R {theirs:.4?} ({:.3} mm), \
             difference {gap:.3} mm ({:.1} %); ccx {:.1} s",
            norm(ours),
            norm(theirs),
            100.0 * gap / norm(theirs),
            run.measured.wall_seconds
        );
        assert!(gap < tolerance, "{side}: {gap} mm apart");
    }
}
