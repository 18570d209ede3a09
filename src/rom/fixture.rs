//! A synthetic ROM for tests of the page and the command line: a face-like half-ellipsoid skin
//! (x lateral, y anterior, z superior, mm) with regions, landmarks, one thread and texture
//! coordinates, and three smooth displacement shapes driven by nonlinear functions of the
//! inputs. Not a mechanical model: its displacements are made up, its numbers are exact.

use super::format::{
    InputSpec, InterpolationData, InterpolationKind, ModeEncoding, ModesInfo, Provenance, RomFile,
    RomHeader, Skin, ValidationReport,
};
use super::quantize::{assemble, RomParts};

/// The inputs the fixture can have, first ones first.
const FIXTURE_INPUTS: [(&str, &str, f64, f64, f64); 3] = [
    ("thread_tension", "N", 0.0, 10.0, 2.0),
    ("gravity_angle", "deg", 0.0, 90.0, 0.0),
    ("zygomaticus_activation", "1", 0.0, 1.0, 0.0),
];

/// The synthetic fixture with about `vertices` skin vertices (at least 16) and 1 to 3 inputs.
pub fn synthetic(vertices: usize, inputs: usize) -> RomFile {
    let inputs = inputs.clamp(1, FIXTURE_INPUTS.len());
    let (rows, cols) = grid_size(vertices.max(16));
    let skin = face_skin(rows, cols);
    let n = skin.vertex_count();
    let shapes = shape_fields(&skin);
    let specs: Vec<InputSpec> = FIXTURE_INPUTS[..inputs]
        .iter()
        .map(|&(name, unit, min, max, default)| InputSpec {
            name: name.into(),
            unit: unit.into(),
            min,
            max,
            default,
        })
        .collect();
    let samples = sample_points(&specs);
    let sample_count = samples.len() / inputs;
    // Displacement = sum_m f_m(x) shape_m; centre it and take the unit shapes as modes.
    let amplitudes: Vec<[f64; 3]> = samples.chunks_exact(inputs).map(amplitude).collect();
    let mut mean_amplitude = [0.0; 3];
    for a in &amplitudes {
        for m in 0..3 {
            mean_amplitude[m] += a[m] / sample_count as f64;
        }
    }
    let norms: Vec<f64> = shapes
        .iter()
        .map(|s| s.iter().map(|v| v * v).sum::<f64>().sqrt())
        .collect();
    let mut mean = vec![0.0; 3 * n];
    let mut modes = Vec::with_capacity(3 * 3 * n);
    for m in 0..3 {
        for (j, v) in shapes[m].iter().enumerate() {
            mean[j] += mean_amplitude[m] * v;
        }
        modes.extend(shapes[m].iter().map(|v| v / norms[m]));
    }
    let mut coordinates = Vec::with_capacity(3 * sample_count);
    for a in &amplitudes {
        coordinates.extend((0..3).map(|m| (a[m] - mean_amplitude[m]) * norms[m]));
    }
    let header = RomHeader {
        inputs: specs,
        tolerance_mm: 0.01,
        validation: ValidationReport::not_trained(),
        provenance: Provenance {
            model: "synthetic half-ellipsoid fixture".into(),
            scenario: "synthetic shapes (not mechanics)".into(),
            tool_version: env!("CARGO_PKG_VERSION").into(),
            created_utc: "2026-01-01T00:00:00Z".into(),
            patient: None,
        },
        regions: REGIONS.iter().map(|r| r.to_string()).collect(),
        landmarks: LANDMARKS.iter().map(|l| l.to_string()).collect(),
        threads: vec!["thread_left".into()],
        modes: ModesInfo {
            count: 0,
            encoding: ModeEncoding::F32,
            quantization_bound_mm: 0.0,
            energy_captured: 1.0,
        },
        interpolation: if inputs == 1 {
            InterpolationKind::CubicSplineNotAKnot
        } else {
            InterpolationKind::RbfCubicLinear
        },
    };
    let parts = RomParts {
        header,
        skin,
        mean,
        modes,
        interpolation: InterpolationData {
            samples,
            coordinates,
            slopes: Vec::new(),
        },
    };
    assemble(parts).expect("the synthetic fixture is consistent by construction")
}

/// The displacement amplitudes (mm) of the three shapes at one input point.
pub fn amplitude(x: &[f64]) -> [f64; 3] {
    let tension = x[0] / 10.0;
    let gravity = x.get(1).map_or(0.0, |g| (g.to_radians()).sin());
    let smile = x.get(2).copied().unwrap_or(0.0);
    [
        4.0 * (1.5 * tension).tanh() + 0.8 * smile * smile,
        1.5 * tension * tension - 1.2 * gravity,
        0.5 * (2.0 * tension).sin() + 2.0 * smile + 0.3 * gravity * tension,
    ]
}

/// The exact displacement of the fixture's family at `x`, f64, for tests (`3n`).
pub fn exact_displacement(skin: &Skin, x: &[f64]) -> Vec<f64> {
    let shapes = shape_fields(skin);
    let a = amplitude(x);
    (0..3 * skin.vertex_count())
        .map(|j| (0..3).map(|m| a[m] * shapes[m][j]).sum())
        .collect()
}

fn sample_points(specs: &[InputSpec]) -> Vec<f64> {
    let d = specs.len();
    let mut unit: Vec<Vec<f64>> = Vec::new();
    if d == 1 {
        unit.extend((0..=6).map(|i| vec![i as f64 / 6.0]));
    } else {
        // Corners, the centre and the face centres of the box: enough for a smooth fixture.
        for corner in 0..(1usize << d) {
            unit.push((0..d).map(|k| ((corner >> k) & 1) as f64).collect());
        }
        unit.push(vec![0.5; d]);
        for k in 0..d {
            for end in [0.0, 1.0] {
                let mut p = vec![0.5; d];
                p[k] = end;
                unit.push(p);
            }
        }
    }
    unit.iter()
        .flat_map(|p| {
            p.iter()
                .zip(specs)
                .map(|(u, s)| s.min + u * (s.max - s.min))
        })
        .collect()
}

const REGIONS: [&str; 5] = [
    "forehead",
    "cheek_left",
    "cheek_right",
    "nose_mouth",
    "chin",
];
const LANDMARKS: [&str; 4] = ["glabella", "pronasale", "gnathion", "cheek_left"];

fn grid_size(vertices: usize) -> (usize, usize) {
    let rows = ((vertices as f64 * 1.2).sqrt().round() as usize).max(4);
    let cols = (vertices / rows).max(4);
    (rows, cols)
}

/// Angles of grid vertex (row, col): longitude in [-70, 70] degrees, latitude in [-60, 60].
fn angles(row: usize, col: usize, rows: usize, cols: usize) -> (f64, f64) {
    let lon = (-70.0 + 140.0 * col as f64 / (cols - 1) as f64).to_radians();
    let lat = (-60.0 + 120.0 * row as f64 / (rows - 1) as f64).to_radians();
    (lon, lat)
}

fn ellipsoid(lon: f64, lat: f64, depth: f64) -> [f32; 3] {
    let (a, b, c) = (70.0 - depth, 90.0 - depth, 100.0 - depth);
    [
        (a * lon.sin() * lat.cos()) as f32,
        (b * lon.cos() * lat.cos()) as f32,
        (c * lat.sin()) as f32,
    ]
}

fn face_skin(rows: usize, cols: usize) -> Skin {
    let mut skin = Skin::default();
    let mut uvs = Vec::new();
    for row in 0..rows {
        for col in 0..cols {
            let (lon, lat) = angles(row, col, rows, cols);
            skin.positions.push(ellipsoid(lon, lat, 0.0));
            skin.node_ids.push(1000 + (row * cols + col) as u64);
            uvs.push([
                col as f32 / (cols - 1) as f32,
                1.0 - row as f32 / (rows - 1) as f32,
            ]);
            skin.region_labels
                .push(region(lon.to_degrees(), lat.to_degrees()));
        }
    }
    for row in 0..rows - 1 {
        for col in 0..cols - 1 {
            let v = (row * cols + col) as u32;
            let (right, up) = (v + 1, v + cols as u32);
            // Counter-clockwise seen from outside (+y, the front).
            skin.triangles.push([v, up, right]);
            skin.triangles.push([right, up, up + 1]);
        }
    }
    skin.uvs = Some(uvs);
    let at = |row: usize, col: usize| (row * cols + col) as u32;
    skin.landmark_vertices = vec![
        at(rows * 3 / 4, cols / 2),
        at(rows / 2, cols / 2),
        at(0, cols / 2),
        at(rows * 2 / 5, cols / 4),
    ];
    skin.thread_paths = vec![(0..8)
        .map(|i| {
            let t = i as f64 / 7.0;
            let lon = (-55.0 + 25.0 * t).to_radians();
            let lat = (25.0 - 35.0 * t).to_radians();
            ellipsoid(lon, lat, 4.0)
        })
        .collect()];
    skin
}

fn region(lon_deg: f64, lat_deg: f64) -> u16 {
    if lat_deg > 25.0 {
        0
    } else if lat_deg < -35.0 {
        4
    } else if lon_deg < -20.0 {
        1
    } else if lon_deg > 20.0 {
        2
    } else {
        3
    }
}

/// Three smooth unnormalized shapes (`3n` each): a cheek lift, a lateral pull and a forward bulge.
fn shape_fields(skin: &Skin) -> [Vec<f64>; 3] {
    let bump = |p: &[f32; 3], centre: [f64; 3], width: f64| {
        let r2: f64 = (0..3).map(|c| (p[c] as f64 - centre[c]).powi(2)).sum();
        (-r2 / (2.0 * width * width)).exp()
    };
    let mut shapes = [Vec::new(), Vec::new(), Vec::new()];
    for p in &skin.positions {
        let lift = bump(p, [-45.0, 60.0, 0.0], 25.0) + bump(p, [45.0, 60.0, 0.0], 25.0);
        let pull = bump(p, [0.0, 80.0, -30.0], 30.0);
        let bulge = bump(p, [0.0, 85.0, 10.0], 20.0);
        let side = (p[0] as f64 / 70.0).clamp(-1.0, 1.0);
        shapes[0].extend([0.2 * side * lift, 0.1 * lift, lift]);
        shapes[1].extend([side * pull, -0.3 * pull, 0.2 * pull]);
        shapes[2].extend([0.0, bulge, 0.1 * bulge]);
    }
    shapes
}

/// A larger synthetic ROM for benchmarks and size checks: the fixture's skin and samples with
/// `modes` smooth made-up modes (unit norm) and coordinates of a few hundred mm·sqrt(n) that
/// fall off with the mode number, as POD coordinates do.
pub fn with_modes(vertices: usize, inputs: usize, modes: usize) -> RomFile {
    let base = synthetic(vertices, inputs);
    let n = base.vertex_count();
    let d = base.input_count();
    let mut fields = Vec::with_capacity(modes * 3 * n);
    for k in 0..modes {
        let f = 0.01 * (k + 1) as f64;
        let start = fields.len();
        for p in &base.skin.positions {
            for c in 0..3 {
                let (x, z) = (p[0] as f64, p[2] as f64);
                fields.push((x * f + c as f64).sin() * (z * f * 0.7 + k as f64).cos());
            }
        }
        let norm = fields[start..].iter().map(|v| v * v).sum::<f64>().sqrt();
        fields[start..].iter_mut().for_each(|v| *v /= norm);
    }
    let samples = base.interpolation.samples.clone();
    let mut coordinates = Vec::new();
    for point in samples.chunks_exact(d) {
        let t: f64 = point
            .iter()
            .zip(&base.header.inputs)
            .map(|(x, s)| (x - s.min) / (s.max - s.min))
            .sum();
        coordinates.extend((0..modes).map(|k| 300.0 / (k + 1) as f64 * (t * (k + 1) as f64).sin()));
    }
    let parts = RomParts {
        header: base.header.clone(),
        skin: base.skin.clone(),
        mean: base.mean.iter().map(|&v| v as f64).collect(),
        modes: fields,
        interpolation: InterpolationData {
            samples,
            coordinates,
            slopes: Vec::new(),
        },
    };
    assemble(parts).expect("the synthetic fixture is consistent by construction")
}

/// Skin vertices of the page's benchmark ROM at least: about the default generic model's skin
/// (3,940 vertices) rounded up, so that the page and the native evaluator are timed on a skin of
/// the size a patient ROM has.
pub const PAGE_BENCHMARK_VERTICES: usize = 5000;

/// Modes of the page's benchmark ROM: about what a one-thread ROM of the default model keeps.
pub const PAGE_BENCHMARK_MODES: usize = 10;

/// The page's benchmark ROM: [`with_modes`] with 3 inputs, [`PAGE_BENCHMARK_MODES`] modes and at
/// least `min_vertices` skin vertices (the fixture's grid rounds a request down, so the request
/// grows until it is met). The same file is timed in the browser and natively
/// (`facetwin bench page-rom`, `tests/e2e/e2e.mjs --bench-rom`).
pub fn page_benchmark(min_vertices: usize) -> RomFile {
    let mut asked = min_vertices;
    loop {
        let rom = with_modes(asked, 3, PAGE_BENCHMARK_MODES);
        if rom.vertex_count() >= min_vertices {
            return rom;
        }
        asked += min_vertices / 50 + 1;
    }
}
