#![cfg(not(target_arch = "wasm32"))]
//! The shipped scenarios (`examples/*.json`) read and solved as `facetwin solve` does, over a
//! coarse generic model: each file is copied with its `"model": "generic"` pointed at that model
//! (written beside the copy), then opened with [`Case::open`]. The checks are the physics each
//! example is there to show: the cheek thread lifts the left commissure up and towards the
//! temple, the paralysed side sags under gravity and the example's 0.2 N levels it, the two
//! cheek threads of `three-threads.json` lift both commissures alike, every wire is in tension
//! below its pull.
//!
//! The model is the default generic one at [`RESOLUTION`] (a 4.3 mm skin grid instead of 3 mm,
//! about half the nodes), the coarsest at which the paralysed commissure sags below the healthy
//! one as on the default model: on a 6 mm grid (0.5) it does not.
//! Needs the sample data (`facetwin data fetch --dir data`, or FACETWIN_DATA).

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use facetwin::imaging::samples;
use facetwin::model::generic::{self, GenericOptions};
use facetwin::scenario::{self, Case, Scenario, SolvedState};

/// Grid refinement of the coarse generic model (1 = the default 3 mm grid).
const RESOLUTION: f64 = 0.7;

type Vec3 = [f64; 3];

fn sub(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn dot(a: Vec3, b: Vec3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn norm(a: Vec3) -> f64 {
    dot(a, a).sqrt()
}

fn example_path(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("examples")
        .join(name)
}

/// A folder holding the coarse generic model (`coarse-generic.json`), built once per run.
fn model_dir() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = std::env::temp_dir().join(format!("facetwin-examples-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let face = samples::require(samples::MEDIAPIPE_OBJ).unwrap();
        let options = GenericOptions {
            resolution: RESOLUTION,
            ..GenericOptions::default()
        };
        let (model, _) = generic::build(&face, &options).unwrap();
        model.save(&dir.join("coarse-generic.json")).unwrap();
        dir
    })
}

/// The example `name` as shipped, checked to parse, then copied beside the coarse model with
/// its model pointed at it and opened as `facetwin solve` opens a scenario.
fn open_example(name: &str) -> Case {
    let path = example_path(name);
    let shipped = Scenario::read(&path).unwrap();
    assert_eq!(shipped.model, scenario::GENERIC_MODEL, "{name}");
    let text = std::fs::read_to_string(&path).unwrap();
    let generic = r#""model": "generic""#;
    assert_eq!(text.matches(generic).count(), 1, "{name}: one model line");
    let copy = model_dir().join(name);
    std::fs::write(
        &copy,
        text.replace(generic, r#""model": "coarse-generic.json""#),
    )
    .unwrap();
    Case::open(&copy).unwrap()
}

fn solve(case: &mut Case, start: Option<&SolvedState>) -> SolvedState {
    let start = start.map(|s| s.solution.displacement.as_slice());
    case.solve(&scenario::solver_options(), start).unwrap()
}

fn landmark(state: &SolvedState, name: &str) -> Vec3 {
    state.report.landmarks[name].displacement
}

/// Every wire segment of each thread carries tension (a cable: never compression), growing
/// towards the pulled cone as each cone hands part of the pull to the tissue, and the last
/// segment carries less than the pull itself.
fn assert_wires_taut_below_their_pull(case: &Case, state: &SolvedState) {
    for (thread, report) in case.scenario.threads.iter().zip(&state.report.threads) {
        let t = &report.wire_tension_n;
        assert_eq!(
            t.len(),
            thread.cones - 1,
            "{}: one tension per segment",
            thread.name
        );
        assert!(
            t.windows(2).all(|w| 0.0 < w[0] && w[0] < w[1]),
            "{}: tensions {t:?} N grow towards the pulled cone",
            thread.name
        );
        let last = t[t.len() - 1];
        assert!(
            last < thread.force && last > 0.25 * thread.force,
            "{}: last segment {last} N against a pull of {} N",
            thread.name,
            thread.force
        );
    }
}

#[test]
fn every_example_parses_and_its_rom_inputs_are_its_thread_forces() {
    for name in [
        "cheek-thread.json",
        "paralysis-thread.json",
        "three-threads.json",
    ] {
        let mut scenario = Scenario::read(&example_path(name)).unwrap();
        let rom = scenario.rom.clone().expect("each example declares its ROM");
        assert_eq!(rom.inputs.len(), scenario.threads.len(), "{name}");
        for (input, thread) in rom.inputs.iter().zip(scenario.threads.clone()) {
            assert_eq!(input.name, format!("{}.force", thread.name), "{name}");
            assert!(
                input.min <= thread.force && thread.force <= input.max,
                "{name}: {} N outside {}..{} N",
                thread.force,
                input.min,
                input.max
            );
            scenario.set(&input.name, input.max).unwrap();
            let set = scenario.threads.iter().find(|t| t.name == thread.name);
            assert_eq!(set.unwrap().force, input.max, "{name}: {}", input.name);
        }
    }
}

#[test]
fn the_cheek_thread_lifts_the_left_commissure_up_and_towards_the_temple() {
    let mut case = open_example("cheek-thread.json");
    let pull = case.scenario.threads[0].force;
    assert_eq!(pull, 2.0);
    case.scenario.set("thread1.force", 0.0).unwrap();
    let gravity = solve(&mut case, None);
    case.scenario.set("thread1.force", pull).unwrap();
    let pulled = solve(&mut case, Some(&gravity));

    // Gravity alone sags both commissures.
    for side in ["cheilion_left", "cheilion_right"] {
        assert!(
            landmark(&gravity, side)[1] < -0.2,
            "{side} under gravity: {:?}",
            landmark(&gravity, side)
        );
    }
    // The pull's own effect: the left commissure moves up and towards the temple (the model's
    // x runs to the subject's left), along the thread; the right one hardly moves.
    let lift = sub(
        landmark(&pulled, "cheilion_left"),
        landmark(&gravity, "cheilion_left"),
    );
    let thread = &pulled.built.threads[0];
    let along = sub(thread.cones[thread.cones.len() - 1], thread.cones[0]);
    let cosine = dot(lift, along) / (norm(lift) * norm(along));
    assert!(
        lift[1] > 1.0 && lift[0] > 1.0,
        "left commissure lift {lift:?} mm"
    );
    assert!(cosine > 0.9, "lift {lift:?} against the thread {along:?}");
    let right = sub(
        landmark(&pulled, "cheilion_right"),
        landmark(&gravity, "cheilion_right"),
    );
    assert!(
        norm(right) < 0.15 * norm(lift),
        "right commissure {right:?} mm"
    );
    let asymmetry = pulled.report.commissures.as_ref().unwrap();
    assert!(asymmetry.rest_height_difference_mm.abs() < 1e-9);
    assert!(asymmetry.height_difference_mm > 1.0, "{asymmetry:?}");

    // The uppermost cone follows the pull.
    let top = *thread.cone_nodes.last().unwrap() as usize;
    let moved = sub(
        pulled.solution.displacement[top],
        gravity.solution.displacement[top],
    );
    let cosine = dot(moved, thread.pull_direction) / norm(moved);
    assert!(
        cosine > 0.8,
        "top cone {moved:?} mm against the pull {:?}",
        thread.pull_direction
    );
    assert_wires_taut_below_their_pull(&case, &pulled);
}

#[test]
fn the_paralysed_side_sags_under_gravity_and_the_examples_pull_levels_it() {
    let mut case = open_example("paralysis-thread.json");
    let pull = case.scenario.threads[0].force;
    assert_eq!(pull, 0.2);
    case.scenario.set("thread1.force", 0.0).unwrap();
    let sagging = solve(&mut case, None);
    case.scenario.set("thread1.force", pull).unwrap();
    let pulled = solve(&mut case, Some(&sagging));

    let (left, right) = (
        landmark(&sagging, "cheilion_left"),
        landmark(&sagging, "cheilion_right"),
    );
    assert!(
        left[1] < right[1] && left[1] < -0.2,
        "left {left:?}, right {right:?} mm"
    );
    let before = sagging.report.commissures.as_ref().unwrap();
    let after = pulled.report.commissures.as_ref().unwrap();
    assert!(before.rest_height_difference_mm.abs() < 1e-9);
    assert!(before.height_difference_mm < -0.15, "{before:?}");
    // Levelled: what is left of the difference is under a tenth of the sag.
    assert!(
        after.height_difference_mm.abs() < 0.1 * before.height_difference_mm.abs(),
        "{pull} N leaves {after:?}"
    );
    let raised = landmark(&pulled, "cheilion_left")[1] - left[1];
    assert!(raised > 0.15, "the left commissure rises {raised} mm");
    assert_wires_taut_below_their_pull(&case, &pulled);
}

#[test]
fn three_threads_lift_both_commissures_alike_and_the_jowl_along_its_thread() {
    let mut case = open_example("three-threads.json");
    let state = solve(&mut case, None);
    let (left, right) = (
        landmark(&state, "cheilion_left"),
        landmark(&state, "cheilion_right"),
    );
    // The two cheek threads mirror each other: both commissures rise, and towards their own
    // temple (x flips between the sides), by nearly the same amount.
    assert!(
        left[1] > 1.0 && right[1] > 1.0,
        "left {left:?}, right {right:?} mm"
    );
    assert!(
        left[0] > 1.0 && right[0] < -1.0,
        "left {left:?}, right {right:?} mm"
    );
    let mirrored = state
        .report
        .commissures
        .as_ref()
        .unwrap()
        .mirrored_displacement_difference_mm;
    assert!(
        mirrored < 0.2 * norm(left),
        "mirrored difference {mirrored} mm, left {left:?}"
    );
    // The jowl thread moves its cones towards its anchor side.
    let jowl = &state.built.threads[2];
    for &node in &jowl.cone_nodes {
        let u = state.solution.displacement[node as usize];
        assert!(
            dot(u, jowl.pull_direction) > 0.6 * norm(u),
            "jowl cone {u:?} mm"
        );
    }
    assert_wires_taut_below_their_pull(&case, &state);
}
