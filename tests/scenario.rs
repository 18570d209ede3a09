#![cfg(not(target_arch = "wasm32"))]
//! Scenarios on a small layered block that stands in for the face: 40 x 40 mm, 12 mm deep, the
//! skin on top (z = 12), bone below (z = 0). Physics checks: a thread's pull is carried to the
//! bone (reactions balance it), a rigid bone move moves the tissue rigidly, paralysis makes the
//! paralysed side sag more, and misplaced threads are refused with the place named.

use std::collections::BTreeMap;

use facetwin::fem::material::MaterialModel;
use facetwin::mesh::face_model::{
    FaceModel, LayerMaterial, ModelFrame, ModelLandmark, MuscleInfo, MuscleShape, Provenance,
};
use facetwin::mesh::VolumeMesh;
use facetwin::scenario::{self, build, Case, Scenario};

const SIZE: [f64; 3] = [40.0, 40.0, 12.0];
const CELLS: [usize; 3] = [10, 10, 6];
/// Layer boundaries in z (mm), bottom up: muscle, hypodermis, dermis, skin.
const LAYERS: [(&str, f64); 4] = [
    ("muscle", 3.0),
    ("hypodermis", 8.0),
    ("dermis", 10.0),
    ("skin", 12.0),
];

fn block_model() -> FaceModel {
    let mut mesh = VolumeMesh::block(SIZE, CELLS);
    // Centre the block on x = 0 so that left (x > 0) and right mirror each other.
    for p in &mut mesh.positions {
        p[0] -= SIZE[0] / 2.0;
    }
    let mut layer_sets: BTreeMap<&str, Vec<u32>> = BTreeMap::new();
    for (e, element) in mesh.elements.iter().enumerate() {
        let z = element
            .node_slice()
            .iter()
            .map(|&n| mesh.positions[n as usize][2])
            .sum::<f64>()
            / 8.0;
        let layer = LAYERS.iter().find(|(_, top)| z < *top).expect("inside").0;
        layer_sets.entry(layer).or_default().push(e as u32);
    }
    for (name, set) in &layer_sets {
        mesh.element_sets.insert(name.to_string(), set.clone());
    }
    let nodes_where = |f: &dyn Fn([f64; 3]) -> bool| -> Vec<u32> {
        (0..mesh.positions.len() as u32)
            .filter(|&n| f(mesh.positions[n as usize]))
            .collect()
    };
    let bottom = nodes_where(&|p| p[2] == 0.0);
    let top = nodes_where(&|p| p[2] == SIZE[2]);
    let mandible = nodes_where(&|p| p[2] == 0.0 && p[1] < 10.0);
    let muscle = &layer_sets["muscle"];
    let left: Vec<u32> = muscle
        .iter()
        .copied()
        .filter(|&e| mesh.positions[mesh.elements[e as usize].nodes[0] as usize][0] >= 0.0)
        .collect();
    let right: Vec<u32> = muscle
        .iter()
        .copied()
        .filter(|e| !left.contains(e))
        .collect();
    mesh.element_sets
        .insert("zygomaticus_major_left".into(), left);
    mesh.element_sets
        .insert("zygomaticus_major_right".into(), right);
    mesh.node_sets.insert("bone_attached".into(), bottom);
    mesh.node_sets.insert("skin_surface".into(), top.clone());
    mesh.node_sets.insert("mandible_attached".into(), mandible);
    let mut fibres = vec![[0.0; 3]; mesh.element_count()];
    for &e in muscle {
        fibres[e as usize] = [0.0, 1.0, 0.0];
    }
    let landmark = |x: f64| {
        let n = *top
            .iter()
            .min_by(|&&a, &&b| {
                let d = |n: u32| {
                    (mesh.positions[n as usize][0] - x).abs()
                        + (mesh.positions[n as usize][1] - 20.0).abs()
                };
                d(a).total_cmp(&d(b))
            })
            .unwrap();
        ModelLandmark {
            node: n,
            position: mesh.positions[n as usize],
            source: "test".into(),
        }
    };
    let mut landmarks = BTreeMap::new();
    landmarks.insert("cheilion_left".to_string(), landmark(12.0));
    landmarks.insert("cheilion_right".to_string(), landmark(-12.0));
    let soft = |c10: f64| LayerMaterial {
        model: MaterialModel::NeoHookean {
            c10,
            d1: 2.0 / (200.0 * c10),
        },
        density: 1.0e-9,
        citation: "test".into(),
    };
    let mut materials = BTreeMap::new();
    materials.insert("skin".into(), soft(0.02));
    materials.insert("dermis".into(), soft(0.01));
    materials.insert("hypodermis".into(), soft(0.002));
    materials.insert(
        "muscle".into(),
        LayerMaterial {
            model: MaterialModel::Muscle {
                c10: 0.003,
                d1: 2.0 / (200.0 * 0.003),
                fibre_modulus_rest: 0.006,
                fibre_modulus_active: 0.110,
                // No active stress: tone only stiffens the fibres (along y, the direction of gravity).
                max_active_stress: 0.0,
            },
            density: 1.0e-9,
            citation: "test".into(),
        },
    );
    let muscle_info = |name: &str| MuscleInfo {
        name: name.into(),
        origin: [0.0, 0.0, 0.0],
        insertion: [0.0, 40.0, 0.0],
        shape: MuscleShape::Band { width: 20.0 },
        description: "test".into(),
    };
    FaceModel {
        format: "facetwin-face-model".into(),
        version: 1,
        frame: ModelFrame {
            units: "mm".into(),
            x: "subject's left".into(),
            y: "up".into(),
            z: "out of the face".into(),
            origin: "block corner".into(),
        },
        mesh,
        fibres,
        layers: LAYERS.iter().rev().map(|(n, _)| n.to_string()).collect(),
        muscles: vec![
            muscle_info("zygomaticus_major_left"),
            muscle_info("zygomaticus_major_right"),
        ],
        landmarks,
        materials,
        provenance: Provenance {
            generator: "test".into(),
            source: "block".into(),
            source_sha256: String::new(),
            parameters: BTreeMap::new(),
            references: Vec::new(),
        },
    }
}

fn case(json: &str) -> Case {
    Case::new(
        Scenario::parse(json, "test.json").expect("valid scenario"),
        block_model(),
        "block".into(),
    )
}

const THREAD: &str = r#"{
    "model": "block",
    "threads": [{ "name": "thread1", "first_cone": {"point": [-10, 10, 12]},
                  "toward": {"point": [10, 30, 12]}, "force": 1.0, "cone_spacing": 6, "length": 30 }]
}"#;

#[test]
fn thread_cones_sit_in_the_hypodermis_and_the_pull_reaches_the_bone() {
    let mut case = case(THREAD);
    let built = build::build(&case.scenario, &case.model).unwrap();
    let thread = &built.threads[0];
    assert_eq!(thread.cones.len(), 4);
    for c in &thread.cones {
        // Mid-hypodermis under the skin: the hypodermis elements span z = 2..8 mm (their
        // centroids lie between 3 and 8), so the middle is at 5 mm.
        assert!((c[2] - 5.0).abs() < 0.15, "cone at {c:?}");
    }
    let state = case.solve(&scenario::solver_options(), None).unwrap();
    let d = thread.pull_direction;
    let moved = state.report.threads[0].cone_displacement_mm.clone();
    // Measured 1.27 to 1.49 mm.
    assert!(moved.iter().all(|&m| m > 0.5), "cones move: {moved:?}");
    // Each cone hands part of the pull to the tissue: the wire's tension grows towards the
    // pulled cone and stays below the 1 N pull.
    let tension = &state.report.threads[0].wire_tension_n;
    assert_eq!(tension.len(), 3);
    assert!(
        tension.windows(2).all(|w| 0.0 < w[0] && w[0] < w[1]) && tension[2] < 1.0,
        "wire tensions {tension:?} N"
    );
    // The uppermost cone moves along the pull.
    let last = thread.cone_nodes[3] as usize;
    let u = state.solution.displacement[last];
    let along = u[0] * d[0] + u[1] * d[1] + u[2] * d[2];
    // Measured 3.4 degrees off the pull (cosine 0.998); bound 3x the angle.
    assert!(
        along > 0.98 * (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt(),
        "u = {u:?}, pull {d:?}"
    );
}

#[test]
fn twice_the_pull_moves_the_tissue_about_twice_as_far_by_continuation() {
    let mut case = case(THREAD);
    let one = case.solve(&scenario::solver_options(), None).unwrap();
    case.scenario.set("thread1.force", 2.0).unwrap();
    let two = case
        .solve(
            &scenario::solver_options(),
            Some(&one.solution.displacement),
        )
        .unwrap();
    let (a, b) = (
        one.report.threads[0].cone_displacement_mm[3],
        two.report.threads[0].cone_displacement_mm[3],
    );
    // Nearly linear at these small strains: twice the force, about twice the displacement
    // (measured 2.023 times; bound 2.6x the departure from 2).
    assert!((b / a - 2.0).abs() < 0.06, "1 N: {a} mm, 2 N: {b} mm");
}

#[test]
fn the_force_derivative_matches_a_central_difference_of_two_converged_solves() {
    // du/dF from one exact-tangent solve at 1 N against (u(1 + h) - u(1 - h)) / 2h: the
    // difference is O(h^2) (the response is smooth here) plus the solves' tolerance over 2h.
    let options = scenario::solver_options();
    let mut case = case(THREAD);
    let h = 0.05;
    let solve_at = |case: &mut Case, f: f64| {
        case.scenario.set("thread1.force", f).unwrap();
        case.solve(&options, None).unwrap().solution.displacement
    };
    let below = solve_at(&mut case, 1.0 - h);
    let above = solve_at(&mut case, 1.0 + h);
    let at = solve_at(&mut case, 1.0);
    let derivative = case
        .force_sensitivity("thread1.force", &at, &options)
        .unwrap();
    assert!(
        !derivative.indefinite,
        "the exact tangent at rest is definite"
    );
    // Round-off of the direct solve: measured 4.4e-14; 3.4x.
    assert!(
        derivative.relative_residual < 1.5e-13,
        "{}",
        derivative.relative_residual
    );
    let mut largest = 0.0f64;
    let mut worst = 0.0f64;
    for ((d, a), b) in derivative.displacement.iter().zip(&above).zip(&below) {
        for k in 0..3 {
            let central = (a[k] - b[k]) / (2.0 * h);
            largest = largest.max(d[k].abs());
            worst = worst.max((d[k] - central).abs());
        }
    }
    // Measured 1.28 mm/N.
    assert!(largest > 0.5, "the pull moves the tissue: {largest} mm/N");
    // Measured 7.1e-5 of the largest; 2.8x.
    assert!(
        worst < 2e-4 * largest,
        "derivative off the central difference by {worst} mm/N (largest {largest} mm/N)"
    );
    let wrong = case.force_sensitivity("gravity.g", &at, &options);
    assert!(wrong.unwrap_err().to_string().contains("THREAD.force"));
}

#[test]
fn a_wider_engagement_spreads_the_pull_and_moves_the_cone_less() {
    let with_radius = |r: f64| {
        let json = THREAD.replace(
            "\"length\": 30",
            &format!("\"length\": 30, \"cone\": {{\"height\": 2.54, \"base_diameter\": 1.27, \"top_diameter\": 0.53, \"engagement_radius\": {r}}}"),
        );
        let state = case(&json)
            .solve(&scenario::solver_options(), None)
            .unwrap();
        state.report.threads[0].cone_displacement_mm[3]
    };
    // A pull spread over a wider cylinder of fat meets more tissue: a smaller displacement, but
    // of the same order (the tie is a mean, not a new stiffness).
    // Measured 0.70 times as far.
    let (narrow, wide) = (with_radius(0.7), with_radius(3.0));
    assert!(
        wide < 0.9 * narrow && wide > 0.5 * narrow,
        "0.7 mm: {narrow}, 3 mm: {wide}"
    );
    let bad = THREAD.replace(
        "\"length\": 30",
        "\"length\": 30, \"cone\": {\"height\": 2.54, \"base_diameter\": 1.27, \"top_diameter\": 0.53, \"engagement_radius\": 0.3}",
    );
    let err = Scenario::parse(&bad, "test.json")
        .expect_err("refused")
        .to_string();
    assert!(
        err.contains("engagement_radius") && err.contains("thread1"),
        "{err}"
    );
}

#[test]
fn a_thread_in_the_muscle_is_refused_with_its_place() {
    let bad = THREAD.replace("\"length\": 30", "\"length\": 30, \"depth\": 10.5");
    let first = case(&bad);
    let err = build::build(&first.scenario, &first.model)
        .err()
        .expect("refused")
        .to_string();
    assert!(
        err.contains("thread1 cone 1") && err.contains("muscle") && err.contains("hypodermis"),
        "{err}"
    );
    let outside = THREAD.replace("[10, 30, 12]", "[90, 10, 12]").replace(
        "\"cone_spacing\": 6, \"length\": 30",
        "\"cone_spacing\": 25, \"length\": 80",
    );
    let second = case(&outside);
    let err = build::build(&second.scenario, &second.model)
        .err()
        .expect("refused")
        .to_string();
    assert!(err.contains("thread1 cone"), "{err}");
}

#[test]
fn a_rigid_bone_move_of_the_whole_base_moves_the_block_rigidly() {
    let mut c = case(
        r#"{ "model": "block", "bone_moves": [{ "name": "advance", "bone": "mandible",
             "translation": [0, 0, 2], "pivot": {"point": [0, 0, 0]} }] }"#,
    );
    // Make the whole base the mandible: then the block must follow as a rigid body.
    let bottom = c.model.mesh.node_sets["bone_attached"].clone();
    c.model
        .mesh
        .node_sets
        .insert("mandible_attached".into(), bottom);
    let state = c.solve(&scenario::solver_options(), None).unwrap();
    // The solver stops at a residual of 1e-8 of the reference force (2-norm); with K/mu = 200
    // that leaves displacement errors of order 1e-8 mm: measured 3.5e-8 mm; 2.8x.
    for u in &state.solution.displacement {
        assert!(
            (u[0]).abs() < 1e-7 && (u[1]).abs() < 1e-7 && (u[2] - 2.0).abs() < 1e-7,
            "{u:?}"
        );
    }
}

#[test]
fn gravity_with_left_paralysis_sags_the_left_commissure_more() {
    let json = r#"{ "model": "block", "gravity": {"direction": [0, -1, 0], "g": 9810},
                    "paralysis": {"side": "left", "tone": 0.0, "healthy_tone": 1.0} }"#;
    let state = case(json).solve(&scenario::solver_options(), None).unwrap();
    let left = state.report.landmarks["cheilion_left"].displacement;
    let right = state.report.landmarks["cheilion_right"].displacement;
    assert!(
        left[1] < 0.0 && right[1] < 0.0,
        "both sag: {left:?} {right:?}"
    );
    assert!(
        left[1] < right[1],
        "the paralysed left sags more: {left:?} vs {right:?}"
    );
    let asym = state.report.commissures.unwrap();
    assert!(asym.height_difference_mm < asym.rest_height_difference_mm);
}

#[test]
fn a_thread_scenario_exported_as_a_deck_solves_to_the_same_displacements() {
    use facetwin::fem::inp::{parse_inp, write_inp, WriteOptions};
    let case = case(THREAD);
    let built = build::build(&case.scenario, &case.model).unwrap();
    let (deck, report) = write_inp(&built.problem, &WriteOptions::default()).unwrap();
    assert!(deck.contains("*EQUATION") && deck.contains("TYPE=T3D2"));
    // The only loss: cables become plain trusses (all taut under this pull).
    assert!(report.warnings.iter().any(|w| w.contains("tension-only")));
    assert!(report.warnings.iter().any(|w| w.contains("fibre")));
    let reread = parse_inp(&deck, "exported.inp").unwrap();
    assert_eq!(reread.constraints.len(), built.problem.constraints.len());
    assert_eq!(reread.trusses.len(), built.problem.trusses.len());
    // The deck has no fibres: compare with the scenario's problem without them (the muscle as
    // its neo-Hookean matrix), which is what the warnings say was written.
    let mut expected = built.problem.clone();
    expected.fibres.clear();
    for m in &mut expected.materials {
        if let MaterialModel::Muscle { c10, d1, .. } = m.model {
            m.model = MaterialModel::NeoHookean { c10, d1 };
        }
    }
    let direct = facetwin::fem::solve(&expected, &scenario::solver_options()).unwrap();
    let from_deck = facetwin::fem::solve(&reread, &scenario::solver_options()).unwrap();
    let scale = direct.stats.max_displacement_mm;
    // Measured 2.18 mm.
    assert!(scale > 1.0, "the pull moves the tissue: {scale} mm");
    // Measured 4.2e-11 of the largest displacement; 3x.
    for (a, b) in direct.displacement.iter().zip(&from_deck.displacement) {
        for i in 0..3 {
            assert!((a[i] - b[i]).abs() <= 1.3e-10 * scale, "{a:?} vs {b:?}");
        }
    }
}

#[test]
fn an_unloaded_scenario_is_at_rest_at_once() {
    // No gravity, the thread not pulled: the residual at rest is round-off of the cone ties
    // and the wire, which a tolerance relative to itself could never meet.
    let mut case = case(THREAD);
    case.scenario.set("thread1.force", 0.0).unwrap();
    let state = case.solve(&scenario::solver_options(), None).unwrap();
    assert_eq!(
        state.solution.stats.newton_iterations, 0,
        "{:?}",
        state.solution.stats.increments
    );
    let moved = state
        .solution
        .displacement
        .iter()
        .flatten()
        .fold(0.0f64, |a, &b| a.max(b.abs()));
    // No iteration, no update: exactly at rest.
    assert!(moved == 0.0, "the tissue moved {moved} mm without a load");
}

#[test]
fn a_step_newton_cannot_take_at_once_is_taken_in_halves_not_from_rest() {
    // With a few Newton iterations allowed, the jump from rest to a strong pull fails in one
    // increment; the path halves it from the converged rest state instead of ramping the load
    // from rest. Every increment of the result is then a full-load solve at some input on
    // the way (load fraction 1), and the answer is the one a ramped solve finds.
    let mut options = scenario::solver_options();
    options.max_iterations = 4;
    let names = ["thread1.force".to_string()];
    let mut continued = case(THREAD);
    continued.scenario.set("thread1.force", 0.0).unwrap();
    let rest = continued
        .solve(&options, None)
        .unwrap()
        .solution
        .displacement;
    let from = scenario::Converged {
        values: &[0.0],
        displacement: &rest,
    };
    let stepped = continued
        .solve_continued(&names, from, &[STRONG_PULL_N], None, &options)
        .unwrap();
    let stats = &stepped.solution.stats;
    assert!(stats.cutbacks >= 2, "the full step failed: {stats:?}");
    assert!(stats.increments.len() >= 2, "{:?}", stats.increments);
    assert!(
        stats.increments.iter().all(|i| i.load_fraction == 1.0),
        "no ramp from rest: {:?}",
        stats.increments
    );
    let mut patient = case(THREAD);
    patient
        .scenario
        .set("thread1.force", STRONG_PULL_N)
        .unwrap();
    let ramped = patient
        .solve(&scenario::solver_options(), None)
        .unwrap()
        .solution
        .displacement;
    let (mut largest, mut worst) = (0.0f64, 0.0f64);
    for (a, b) in stepped.solution.displacement.iter().zip(&ramped) {
        for k in 0..3 {
            largest = largest.max(b[k].abs());
            worst = worst.max((a[k] - b[k]).abs());
        }
    }
    // Measured 9.2 mm.
    assert!(largest > 5.0, "the pull moves the tissue: {largest} mm");
    // Both converged to the residual tolerance 1e-8: measured 9.4e-9 of the largest; 3.2x.
    assert!(
        worst < 3e-8 * largest,
        "{worst} mm apart (largest {largest} mm)"
    );
}

/// A pull (N) the block's thread cannot reach from rest in one increment of four iterations.
const STRONG_PULL_N: f64 = 8.0;
