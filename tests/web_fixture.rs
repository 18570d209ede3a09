#![cfg(not(target_arch = "wasm32"))]
//! The native side of the browser tests: the fixture ROM the page is tested on and the
//! displacements the native evaluator gives for it, committed in `tests/data/web/` so that the
//! browser test (`tests/web.rs`) can check that the WebAssembly decoder and evaluator agree with
//! the native ones (<= 1e-6 mm). This test fails when the committed files no longer match what the
//! native code produces (a format or evaluator change), or when they are missing; write them
//! with `FACETWIN_BLESS=1 cargo test --test web_fixture`, the only way this test writes a file.
//!
//! It also checks that the page's benchmark ROM builds (`facetwin bench page-rom` writes it).

use std::path::Path;

use facetwin::rom::{self, fixture, Evaluator, RomFile};

const FIXTURE: &str = "tests/data/web/fixture.ftr";
const EXPECTED: &str = "tests/data/web/fixture_expected.json";

/// Lip commissures (cheilion) of the fixture's face: the skin vertices nearest these points (mm).
const CHEILION: [(&str, [f32; 3]); 2] = [
    ("cheilion_left", [-25.0, 78.0, -30.0]),
    ("cheilion_right", [25.0, 78.0, -30.0]),
];

/// The synthetic fixture (about 400 vertices, 3 inputs) with lip commissures added.
fn browser_fixture() -> RomFile {
    let mut rom = fixture::synthetic(400, 3);
    for (name, point) in CHEILION {
        let vertex = nearest_vertex(&rom.skin.positions, point);
        rom.header.landmarks.push(name.to_string());
        rom.skin.landmark_vertices.push(vertex);
    }
    rom
}

fn nearest_vertex(positions: &[[f32; 3]], point: [f32; 3]) -> u32 {
    let distance = |p: &[f32; 3]| (0..3).map(|c| (p[c] - point[c]).powi(2)).sum::<f32>();
    (0..positions.len())
        .min_by(|&a, &b| distance(&positions[a]).total_cmp(&distance(&positions[b])))
        .expect("the fixture has vertices") as u32
}

/// Input points probed: defaults, both ends, a mixed point and one outside the range (clamped).
fn probe_points(rom: &RomFile) -> Vec<Vec<f64>> {
    let inputs = &rom.header.inputs;
    vec![
        inputs.iter().map(|i| i.default).collect(),
        inputs.iter().map(|i| i.min).collect(),
        inputs.iter().map(|i| i.max).collect(),
        inputs
            .iter()
            .enumerate()
            .map(|(k, i)| i.min + (i.max - i.min) * [0.3, 0.85, 0.55][k % 3])
            .collect(),
        inputs.iter().map(|i| i.max + (i.max - i.min)).collect(),
    ]
}

fn expected_json(rom: &RomFile) -> serde_json::Value {
    let mut evaluator = Evaluator::new(rom).expect("the fixture evaluates");
    let mut displacement = vec![0.0f32; 3 * rom.vertex_count()];
    let probes: Vec<serde_json::Value> = probe_points(rom)
        .into_iter()
        .map(|x| {
            evaluator
                .evaluate(&x, &mut displacement)
                .expect("inputs fit");
            serde_json::json!({
                "inputs": x,
                "used": evaluator.used_inputs(),
                "displacement": displacement,
                "landmarks": evaluator.landmark_displacements(&displacement),
            })
        })
        .collect();
    serde_json::json!({
        "about": "Displacements (mm) of tests/data/web/fixture.ftr by the native evaluator; written by tests/web_fixture.rs",
        "vertices": rom.vertex_count(),
        "landmarks": rom.header.landmarks,
        "probes": probes,
    })
}

fn write(path: &str, bytes: &[u8]) {
    let path = Path::new(path);
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    let temporary = path.with_extension("tmp");
    std::fs::write(&temporary, bytes).unwrap();
    std::fs::rename(&temporary, path).unwrap();
}

#[test]
fn the_committed_browser_fixture_matches_the_native_code() {
    let rom = browser_fixture();
    let bytes = rom::encode(&rom).expect("the fixture encodes");
    let expected = serde_json::to_string(&expected_json(&rom)).unwrap();
    if std::env::var_os("FACETWIN_BLESS").is_some_and(|v| v == "1") {
        write(FIXTURE, &bytes);
        write(EXPECTED, expected.as_bytes());
        eprintln!("wrote {FIXTURE} ({} bytes) and {EXPECTED}", bytes.len());
    }
    let committed = read_committed(FIXTURE);
    assert!(
        committed == bytes,
        "{FIXTURE} is not what the native encoder writes now: rewrite it with FACETWIN_BLESS=1 cargo test --test web_fixture"
    );
    let decoded = rom::decode(&committed).expect("the committed fixture decodes");
    let committed_expected: serde_json::Value =
        serde_json::from_str(&String::from_utf8(read_committed(EXPECTED)).unwrap()).unwrap();
    // Compared as JSON text parsed back: f32 values print as their shortest decimal form.
    let recomputed: serde_json::Value =
        serde_json::from_str(&serde_json::to_string(&expected_json(&decoded)).unwrap()).unwrap();
    assert_eq!(
        committed_expected, recomputed,
        "{EXPECTED} is not what the native evaluator gives now: rewrite it with FACETWIN_BLESS=1"
    );
    let asymmetric_landmarks = decoded
        .header
        .landmarks
        .iter()
        .filter(|l| l.starts_with("cheilion"))
        .count();
    assert_eq!(asymmetric_landmarks, 2, "both commissures are in the file");
}

/// A committed file; a missing one fails and says how to write it.
fn read_committed(path: &str) -> Vec<u8> {
    std::fs::read(path).unwrap_or_else(|e| {
        panic!(
            "{path} cannot be read ({e}): write the browser fixture with \
             FACETWIN_BLESS=1 cargo test --test web_fixture, then commit it"
        )
    })
}

#[test]
fn the_page_benchmark_rom_builds_at_its_size() {
    let rom = fixture::page_benchmark(fixture::PAGE_BENCHMARK_VERTICES);
    assert_eq!(rom.mode_count(), fixture::PAGE_BENCHMARK_MODES);
    assert_eq!(rom.input_count(), 3);
    let vertices = rom.vertex_count();
    assert!(
        (5000..=5500).contains(&vertices),
        "{vertices} vertices, asked for at least 5,000"
    );
    let decoded = rom::decode(&rom::encode(&rom).unwrap()).unwrap();
    assert_eq!(decoded.vertex_count(), vertices);
    assert_eq!(decoded.mode_count(), rom.mode_count());
}
