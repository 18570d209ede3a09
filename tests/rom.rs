#![cfg(not(target_arch = "wasm32"))]
//! The reduced order model: the `.ftr` format, its evaluator, interpolation, training and the
//! `facetwin rom` command line.

use facetwin::rom::eval::reconstruct_f64;
use facetwin::rom::format::read_preamble;
use facetwin::rom::interp::Interpolant;
use facetwin::rom::quantize::{assemble, error_bound, RomParts};
use facetwin::rom::train::{
    merge_stores, solve_shard, train, train_from_store, Shard, SnapshotSource, SnapshotStore,
    SurfaceInfo, TrainConfig,
};
use facetwin::rom::train_sweep::{
    sweep_shard, train_sweep, SweepConfig, SweepOutcome, SweepSource,
};
use facetwin::rom::{
    decode, encode, fixture, Evaluator, InputSpec, InterpolationData, InterpolationKind,
    ModeEncoding, Provenance, RomError, RomFile, StopReason,
};

/// xorshift64*: a seeded generator, so every failure can be replayed.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    fn uniform(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
}

fn fixture_rom() -> RomFile {
    let mut rom = fixture::synthetic(300, 1);
    rom.skin.texture_jpeg = Some(vec![0xFF, 0xD8, 0xFF, 0xE0, 1, 2, 3, 0xFF, 0xD9]);
    rom.header.provenance.patient = Some("study 17, case 3".into());
    rom
}

fn temp_dir(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("facetwin-rom-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

// ---------------------------------------------------------------------------------------------
// Format

#[test]
fn round_trip_is_bit_exact() {
    for rom in [fixture_rom(), fixture::synthetic(200, 3)] {
        let bytes = encode(&rom).unwrap();
        let back = decode(&bytes).unwrap();
        assert_eq!(back, rom);
        assert_eq!(
            serde_json::to_vec(&back.header).unwrap(),
            serde_json::to_vec(&rom.header).unwrap()
        );
        assert_eq!(encode(&back).unwrap(), bytes);
        assert_eq!(&bytes[..8], &facetwin::rom::MAGIC);
        assert_eq!(read_preamble(&bytes).unwrap().file_len, bytes.len() as u64);
    }
}

/// The fixture's one-input ROM turned into a Hermite one: slopes from the interpolated
/// coordinates' central differences (any finite numbers do for the format).
fn hermite_rom() -> RomFile {
    let mut rom = fixture::synthetic(120, 1);
    let k = rom.mode_count();
    let s = rom.interpolation.sample_count(1);
    rom.interpolation.slopes = (0..s * k).map(|i| 0.25 - 0.01 * i as f64).collect();
    rom.header.interpolation = InterpolationKind::CubicHermiteLogWarped { scale: 0.05 };
    rom
}

#[test]
fn a_hermite_rom_round_trips_with_its_slopes_and_is_checked() {
    let rom = hermite_rom();
    let bytes = encode(&rom).unwrap();
    let back = decode(&bytes).unwrap();
    assert_eq!(back, rom);
    assert_eq!(encode(&back).unwrap(), bytes);
    let text = serde_json::to_string(&rom.header.interpolation).unwrap();
    assert_eq!(text, r#"{"cubic_hermite_log_warped":{"scale":0.05}}"#);
    // At a sample the Hermite ROM gives the stored coordinates, as the spline ROM does.
    let spline = fixture::synthetic(120, 1);
    let x = rom.interpolation.samples[2];
    let at_sample = |rom: &RomFile| {
        let mut u = vec![0.0f32; 3 * rom.vertex_count()];
        Evaluator::new(rom).unwrap().evaluate(&[x], &mut u).unwrap();
        u
    };
    let worst = at_sample(&back)
        .iter()
        .zip(&at_sample(&spline))
        .map(|(a, b)| (a - b).abs() as f64)
        .fold(0.0, f64::max);
    assert!(worst < 1e-4, "{worst} mm at a sample");
    // Slopes missing, or slopes for a kind that has none: named.
    let mut missing = rom.clone();
    missing.interpolation.slopes.clear();
    let e = encode(&missing).unwrap_err().to_string();
    assert!(e.contains("ISLP"), "{e}");
    let mut spare = rom.clone();
    spare.header.interpolation = InterpolationKind::CubicSplineNotAKnot;
    let e = encode(&spare).unwrap_err().to_string();
    assert!(e.contains("ISLP"), "{e}");
    // Cut short inside the slopes, or a bit flipped there: a clear error, no panic.
    assert!(matches!(
        decode(&bytes[..bytes.len() - 40]),
        Err(RomError::Truncated { .. })
    ));
    let mut flipped = bytes.clone();
    let at = bytes.len() - 30;
    flipped[at] ^= 0x10;
    assert!(matches!(decode(&flipped), Err(RomError::Checksum { .. })));
}

#[test]
fn hermite_cubics_reproduce_cubics_in_the_warped_input_from_values_and_slopes() {
    // y = p(w(F)) with p a cubic and w the log warp of scale c: the warped Hermite cubic through
    // 3 samples with dy/dF = p'(w) w'(F) is exact; the plain Hermite through the same is not.
    let spec = vec![InputSpec {
        name: "thread1.force".into(),
        unit: "N".into(),
        min: 0.0,
        max: 20.0,
        default: 0.0,
    }];
    let c = 0.05f64;
    let w = |f: f64| (f / 20.0 / c).ln_1p() / (1.0 / c).ln_1p();
    let dw = |f: f64| 1.0 / (20.0 * c * (1.0 + f / 20.0 / c)) / (1.0 / c).ln_1p();
    let p = |w: f64| 1.0 - 2.0 * w + 3.0 * w * w - 0.7 * w * w * w;
    let dp = |w: f64| -2.0 + 6.0 * w - 2.1 * w * w;
    let knots = [0.0, 3.0, 20.0];
    let values: Vec<f64> = knots.iter().map(|&f| p(w(f))).collect();
    let slopes: Vec<f64> = knots.iter().map(|&f| dp(w(f)) * dw(f)).collect();
    let build = |kind| Interpolant::hermite(kind, &spec, &knots, &values, &slopes, 1).unwrap();
    let warped = build(InterpolationKind::CubicHermiteLogWarped { scale: c });
    let plain = build(InterpolationKind::CubicHermite);
    let (mut a, mut b) = ([0.0], [0.0]);
    let mut worst_plain = 0.0f64;
    for i in 0..=100 {
        let f = 0.2 * i as f64;
        warped.evaluate(&[f], &mut a);
        plain.evaluate(&[f], &mut b);
        assert!(
            (a[0] - p(w(f))).abs() < 1e-9,
            "at {f} N: {} vs {}",
            a[0],
            p(w(f))
        );
        worst_plain = worst_plain.max((b[0] - p(w(f))).abs());
    }
    assert!(worst_plain > 1e-3, "{worst_plain}");
    // The plain Hermite reproduces a cubic in F itself.
    let q = |f: f64| 0.5 + 0.1 * f - 0.02 * f * f + 0.001 * f * f * f;
    let dq = |f: f64| 0.1 - 0.04 * f + 0.003 * f * f;
    let (v, m): (Vec<f64>, Vec<f64>) = knots.iter().map(|&f| (q(f), dq(f))).unzip();
    let exact =
        Interpolant::hermite(InterpolationKind::CubicHermite, &spec, &knots, &v, &m, 1).unwrap();
    exact.evaluate(&[7.3], &mut a);
    assert!((a[0] - q(7.3)).abs() < 1e-12);
    // Slopes are required, and the kinds are not mixed up.
    assert!(matches!(
        Interpolant::new(InterpolationKind::CubicHermite, &spec, &knots, &v, 1),
        Err(RomError::Usage(_))
    ));
    assert!(Interpolant::hermite(
        InterpolationKind::CubicSplineNotAKnot,
        &spec,
        &knots,
        &v,
        &m,
        1
    )
    .is_err());
}

#[test]
fn header_floats_survive_exactly() {
    let mut rom = fixture_rom();
    let mut rng = Rng(7);
    for _ in 0..200 {
        let a = rng.uniform() * 1e3 - 500.0;
        rom.header.tolerance_mm = rng.uniform() * 0.1 + 1e-9;
        rom.header.validation.max_error_mm = a.abs() * 1e-7;
        rom.header.validation.p95_error_mm = rng.uniform() / 3.0;
        rom.header.inputs[0].min = a;
        rom.header.inputs[0].max = a + 10.0 + rng.uniform();
        rom.header.inputs[0].default = a + 1.0 / 3.0;
        rom.interpolation.samples[0] = a;
        let back = decode(&encode(&rom).unwrap()).unwrap();
        assert_eq!(back.header, rom.header);
    }
}

#[test]
fn the_validation_set_is_recorded_and_older_headers_read_as_plan_held_out() {
    use facetwin::rom::format::ValidationKind;
    let mut rom = fixture_rom();
    // A header without the validation set's fields (as files written before them): the
    // errors are those of the plan's held-out points, and the bytes do not carry the new keys.
    let older = encode(&rom).unwrap();
    let text = String::from_utf8_lossy(&older);
    assert!(!text.contains("\"kind\"") && !text.contains("\"samples\""));
    let back = decode(&older).unwrap();
    assert_eq!(back.header.validation.kind, ValidationKind::PlanHeldOut);
    assert_eq!(
        (back.header.validation.samples, back.header.validation.seed),
        (0, None)
    );
    // A trained header keeps its set: kind, count, seed and the held-out figure.
    let v = &mut rom.header.validation;
    v.kind = ValidationKind::LatinHypercube;
    v.samples = 50;
    v.seed = Some(u64::MAX - 1);
    v.held_out_max_error_mm = Some(0.0077);
    v.max_error_mm = 0.058;
    let back = decode(&encode(&rom).unwrap()).unwrap();
    assert_eq!(back.header.validation, rom.header.validation);
}

/// Smooth modes for a skin: products of sines of the rest positions.
fn smooth_modes(rom: &RomFile, count: usize) -> Vec<f64> {
    let mut modes = Vec::new();
    for k in 0..count {
        for p in &rom.skin.positions {
            for c in 0..3 {
                let f = (k + 1) as f64 * 0.02;
                modes.push(
                    ((p[0] as f64 * f + c as f64).sin() * (p[2] as f64 * f * 0.7).cos()) * 0.01,
                );
            }
        }
    }
    modes
}

fn parts_with_modes(base: &RomFile, modes: Vec<f64>, count: usize) -> RomParts {
    let s = base.interpolation.sample_count(base.input_count());
    let mut rng = Rng(99);
    let coordinates = (0..s * count)
        .map(|i| (rng.uniform() - 0.5) * 400.0 / (1 + i % count) as f64)
        .collect();
    RomParts {
        header: base.header.clone(),
        skin: base.skin.clone(),
        mean: base.mean.iter().map(|&v| v as f64).collect(),
        modes,
        interpolation: InterpolationData {
            samples: base.interpolation.samples.clone(),
            coordinates,
            slopes: Vec::new(),
        },
    }
}

#[test]
fn quantization_error_is_within_the_stored_bound() {
    let base = fixture::synthetic(400, 1);
    let k = 6;
    let modes = smooth_modes(&base, k);
    let rom = assemble(parts_with_modes(&base, modes.clone(), k)).unwrap();
    let n = rom.vertex_count();
    // The narrowest encoding within a tenth of the tolerance, and its bound recomputed exactly.
    assert!(rom.header.modes.quantization_bound_mm <= rom.header.tolerance_mm / 10.0);
    assert_ne!(rom.header.modes.encoding, ModeEncoding::F32);
    let decoded = decode(&encode(&rom).unwrap()).unwrap();
    let interpolant = Interpolant::new(
        rom.header.interpolation,
        &rom.header.inputs,
        &rom.interpolation.samples,
        &rom.interpolation.coordinates,
        k,
    )
    .unwrap();
    let amax = interpolant.max_abs_over_box();
    let bound = error_bound(&modes, &decoded.modes, n, &amax);
    assert_eq!(bound, rom.header.modes.quantization_bound_mm);
    // Every stored value is within half a step of the original.
    for m in 0..k {
        let step = decoded.modes.scales[m] as f64;
        for j in 0..3 * n {
            let v = modes[m * 3 * n + j];
            let e = (decoded.modes.value(m, j, n) as f64 - v).abs();
            // Half a step, plus the f32 rounding of `scale * q`.
            assert!(
                e <= 0.5 * step + v.abs() * f32::EPSILON as f64,
                "mode {m} value {j}: {e} > {step}/2"
            );
        }
    }
    // The evaluator differs from the unquantized f64 ROM by at most the bound (plus f32 sums).
    let mut evaluator = Evaluator::new(&decoded).unwrap();
    let mut out = vec![0.0f32; 3 * n];
    let mut a = vec![0.0; k];
    let mut rng = Rng(3);
    let spec = &rom.header.inputs[0];
    for _ in 0..50 {
        let x = spec.min + rng.uniform() * (spec.max - spec.min);
        evaluator.evaluate(&[x], &mut out).unwrap();
        interpolant.evaluate(&[x], &mut a);
        for v in 0..n {
            let mut sq = 0.0;
            for c in 0..3 {
                let j = 3 * v + c;
                let exact: f64 =
                    rom.mean[j] as f64 + (0..k).map(|m| a[m] * modes[m * 3 * n + j]).sum::<f64>();
                sq += (out[j] as f64 - exact).powi(2);
            }
            assert!(
                sq.sqrt() <= bound + 1e-5,
                "vertex {v} at {x}: {} > {bound}",
                sq.sqrt()
            );
        }
    }
}

#[test]
fn wide_coefficients_need_sixteen_bits_and_say_so() {
    let base = fixture::synthetic(400, 1);
    let mut parts = parts_with_modes(&base, smooth_modes(&base, 4), 4);
    parts.header.tolerance_mm = 0.01;
    let i16_rom = assemble(parts.clone()).unwrap();
    parts.header.tolerance_mm = 50.0;
    let i8_rom = assemble(parts).unwrap();
    assert_eq!(i16_rom.header.modes.encoding, ModeEncoding::I16);
    assert_eq!(i8_rom.header.modes.encoding, ModeEncoding::I8);
    assert!(i8_rom.header.modes.quantization_bound_mm > i16_rom.header.modes.quantization_bound_mm);
}

#[test]
fn default_size_skin_fits_in_two_megabytes() {
    let base = fixture::synthetic(5000, 1);
    let rom = assemble(parts_with_modes(&base, smooth_modes(&base, 10), 10)).unwrap();
    let bytes = encode(&rom).unwrap();
    assert!(
        rom.vertex_count() >= 4800,
        "{} vertices",
        rom.vertex_count()
    );
    assert!(bytes.len() <= 2 * 1024 * 1024, "{} bytes", bytes.len());
}

fn with_valid_checksum(mut bytes: Vec<u8>) -> Vec<u8> {
    let body = bytes.len() - 4;
    let crc = crc32fast::hash(&bytes[..body]);
    bytes[body..].copy_from_slice(&crc.to_le_bytes());
    bytes
}

#[test]
fn decoding_errors_say_what_is_wrong() {
    let bytes = encode(&fixture_rom()).unwrap();
    assert_eq!(decode(b"GIF89a...."), Err(RomError::BadMagic));
    assert_eq!(decode(&[]), Err(RomError::BadMagic));
    assert!(matches!(
        decode(&bytes[..20]),
        Err(RomError::Truncated { .. })
    ));
    assert!(matches!(
        decode(&bytes[..bytes.len() - 1]),
        Err(RomError::Truncated { expected, actual }) if expected == bytes.len() as u64 && actual + 1 == expected
    ));
    let mut longer = bytes.clone();
    longer.push(0);
    assert!(matches!(
        decode(&longer),
        Err(RomError::TrailingBytes { .. })
    ));
    let mut newer = bytes.clone();
    newer[8] = 2;
    assert_eq!(
        decode(&newer),
        Err(RomError::UnsupportedVersion {
            found: 2,
            supported: 1
        })
    );
    let mut flipped = bytes.clone();
    let middle = bytes.len() / 2;
    flipped[middle] ^= 0x10;
    assert!(matches!(decode(&flipped), Err(RomError::Checksum { .. })));
    // A header that is not JSON, with a valid checksum.
    let mut header = bytes.clone();
    header[32] = b'#';
    assert!(matches!(
        decode(&with_valid_checksum(header)),
        Err(RomError::Header(_))
    ));
    // A section length that no longer fits its neighbours: the first directory entry (NODE).
    let preamble = read_preamble(&bytes).unwrap();
    let directory = (32 + preamble.header_len as usize).div_ceil(8) * 8;
    let mut short = bytes.clone();
    let len_at = directory + 16;
    let len = u64::from_le_bytes(short[len_at..len_at + 8].try_into().unwrap());
    short[len_at..len_at + 8].copy_from_slice(&(len - 8).to_le_bytes());
    let message = decode(&with_valid_checksum(short)).unwrap_err().to_string();
    assert!(message.contains("NODE"), "{message}");
    // A triangle pointing past the vertices.
    let mut rom = fixture_rom();
    rom.skin.triangles[5][1] = 100_000;
    let message = encode(&rom).unwrap_err().to_string();
    assert!(message.contains("triangle 5"), "{message}");
}

/// Decoding arbitrary bytes never panics; whatever it accepts can be evaluated without panicking.
fn decode_and_use(bytes: &[u8]) -> bool {
    match decode(bytes) {
        Ok(rom) => {
            if let Ok(mut evaluator) = Evaluator::new(&rom) {
                let mut out = vec![0.0f32; 3 * rom.vertex_count()];
                let inputs = evaluator.defaults();
                evaluator.evaluate(&inputs, &mut out).unwrap();
                let _ = evaluator.landmark_displacements(&out);
            }
            true
        }
        Err(error) => {
            assert!(!error.to_string().is_empty());
            false
        }
    }
}

#[test]
fn random_bytes_truncations_and_bit_flips_never_panic() {
    let valid = encode(&fixture::synthetic(60, 2)).unwrap();
    let mut rng = Rng(0x5eed);
    for _ in 0..2000 {
        let len = rng.below(600);
        let mut bytes: Vec<u8> = (0..len).map(|_| rng.next() as u8).collect();
        if len >= 8 && rng.below(2) == 0 {
            bytes[..8].copy_from_slice(&facetwin::rom::MAGIC);
        }
        assert!(!decode_and_use(&bytes));
    }
    for _ in 0..2000 {
        let cut = rng.below(valid.len());
        assert!(
            !decode_and_use(&valid[..cut]),
            "truncated at {cut} accepted"
        );
    }
    for _ in 0..2000 {
        let mut bytes = valid.clone();
        let at = rng.below(bytes.len());
        bytes[at] ^= 1 << rng.below(8);
        assert!(!decode_and_use(&bytes), "bit flip at {at} accepted");
    }
    // Flips behind a repaired checksum reach the parser and the consistency checks.
    let mut accepted = 0;
    for _ in 0..3000 {
        let mut bytes = valid.clone();
        for _ in 0..1 + rng.below(3) {
            let at = rng.below(bytes.len() - 4);
            bytes[at] ^= 1 << rng.below(8);
        }
        let bytes = with_valid_checksum(bytes);
        accepted += decode_and_use(&bytes) as usize;
        let cut = rng.below(bytes.len());
        decode_and_use(&with_valid_checksum(bytes[..cut.max(36)].to_vec()));
    }
    // Most flips land in floats, which stay valid: the parser must have been reached.
    assert!(accepted > 0);
}

// ---------------------------------------------------------------------------------------------
// Evaluator

#[test]
fn evaluator_matches_the_f64_reconstruction() {
    for inputs in [1, 3] {
        let rom = fixture::synthetic(300, inputs);
        let mut evaluator = Evaluator::new(&rom).unwrap();
        let interpolant = Interpolant::new(
            rom.header.interpolation,
            &rom.header.inputs,
            &rom.interpolation.samples,
            &rom.interpolation.coordinates,
            rom.mode_count(),
        )
        .unwrap();
        let n3 = 3 * rom.vertex_count();
        let (mut fast, mut exact) = (vec![0.0f32; n3], vec![0.0f64; n3]);
        let mut rng = Rng(11);
        for _ in 0..20 {
            let x: Vec<f64> = rom
                .header
                .inputs
                .iter()
                .map(|s| s.min + rng.uniform() * (s.max - s.min))
                .collect();
            let report = evaluator.evaluate(&x, &mut fast).unwrap();
            assert!(report.clamped.is_empty());
            reconstruct_f64(&rom, &interpolant, &x, &mut exact);
            let worst = fast
                .iter()
                .zip(&exact)
                .map(|(a, b)| (*a as f64 - b).abs())
                .fold(0.0, f64::max);
            assert!(worst < 1e-5, "{inputs} inputs at {x:?}: {worst} mm");
        }
    }
}

#[test]
fn fixture_reproduces_its_family_at_the_samples() {
    let rom = fixture::synthetic(300, 1);
    let mut evaluator = Evaluator::new(&rom).unwrap();
    let mut out = vec![0.0f32; 3 * rom.vertex_count()];
    for &x in &rom.interpolation.samples {
        evaluator.evaluate(&[x], &mut out).unwrap();
        let exact = fixture::exact_displacement(&rom.skin, &[x]);
        let worst = out
            .iter()
            .zip(&exact)
            .map(|(a, b)| (*a as f64 - b).abs())
            .fold(0.0, f64::max);
        assert!(
            worst <= rom.header.modes.quantization_bound_mm + 1e-5,
            "at {x}: {worst}"
        );
    }
}

#[test]
fn inputs_outside_the_range_are_clamped_and_reported() {
    let rom = fixture::synthetic(200, 3);
    let mut evaluator = Evaluator::new(&rom).unwrap();
    let n3 = 3 * rom.vertex_count();
    let (mut clamped, mut at_edge) = (vec![0.0f32; n3], vec![0.0f32; n3]);
    let report = evaluator
        .evaluate(&[25.0, -5.0, 0.5], &mut clamped)
        .unwrap();
    assert_eq!(report.clamped.len(), 2);
    assert_eq!(report.clamped[0].name, "thread_tension");
    assert_eq!(
        (report.clamped[0].requested, report.clamped[0].used),
        (25.0, 10.0)
    );
    assert_eq!((report.clamped[1].input, report.clamped[1].used), (1, 0.0));
    assert_eq!(evaluator.used_inputs(), &[10.0, 0.0, 0.5]);
    assert!(evaluator
        .evaluate(&[10.0, 0.0, 0.5], &mut at_edge)
        .unwrap()
        .clamped
        .is_empty());
    assert_eq!(clamped, at_edge);
    let report = evaluator
        .evaluate(&[f64::NAN, 0.0, 0.5], &mut clamped)
        .unwrap();
    assert_eq!(report.clamped[0].used, rom.header.inputs[0].default);
    // Wrong lengths are errors, not panics.
    assert!(matches!(
        evaluator.evaluate(&[1.0], &mut clamped),
        Err(RomError::Usage(_))
    ));
    assert!(matches!(
        evaluator.evaluate(&[1.0, 0.0, 0.0], &mut clamped[..3]),
        Err(RomError::Usage(_))
    ));
    // Landmarks follow the field.
    evaluator.evaluate(&[6.0, 30.0, 1.0], &mut clamped).unwrap();
    let marks = evaluator.landmark_displacements(&clamped);
    for (mark, &v) in marks.iter().zip(&rom.skin.landmark_vertices) {
        assert_eq!(mark[..], clamped[3 * v as usize..3 * v as usize + 3]);
    }
}

// ---------------------------------------------------------------------------------------------
// Interpolation

#[test]
fn not_a_knot_spline_reproduces_cubics() {
    let spec = vec![InputSpec {
        name: "f".into(),
        unit: "N".into(),
        min: -1.0,
        max: 3.0,
        default: 0.0,
    }];
    let knots = [-1.0, -0.2, 0.1, 1.3, 2.0, 3.0];
    let cubic = |x: f64| 2.0 - x + 0.5 * x * x - 0.3 * x * x * x;
    let values: Vec<f64> = knots.iter().flat_map(|&x| [cubic(x), 3.0 * x]).collect();
    let spline = Interpolant::new(
        InterpolationKind::CubicSplineNotAKnot,
        &spec,
        &knots,
        &values,
        2,
    )
    .unwrap();
    let mut out = [0.0; 2];
    for i in 0..=100 {
        let x = -1.0 + 4.0 * i as f64 / 100.0;
        spline.evaluate(&[x], &mut out);
        assert!(
            (out[0] - cubic(x)).abs() < 1e-10,
            "at {x}: {} vs {}",
            out[0],
            cubic(x)
        );
        assert!((out[1] - 3.0 * x).abs() < 1e-10);
    }
    let peak = spline.max_abs_over_box()[0];
    let sampled = (0..=4000)
        .map(|i| cubic(-1.0 + 4.0 * i as f64 / 4000.0).abs())
        .fold(0.0, f64::max);
    assert!(
        peak >= sampled && peak - sampled < 1e-9,
        "{peak} vs {sampled}"
    );
    // Three samples: the parabola through them.
    let parabola = Interpolant::new(
        InterpolationKind::CubicSplineNotAKnot,
        &spec,
        &[-1.0, 1.0, 3.0],
        &[1.0, 1.0, 9.0],
        1,
    )
    .unwrap();
    let mut one = [0.0];
    parabola.evaluate(&[2.0], &mut one);
    assert!(
        (one[0] - 4.0).abs() < 1e-12, // y = x^2
        "{}",
        one[0]
    );
    // Repeated samples are an error, not a NaN.
    assert!(matches!(
        Interpolant::new(
            InterpolationKind::CubicSplineNotAKnot,
            &spec,
            &[0.0, 0.0],
            &[1.0, 2.0],
            1
        ),
        Err(RomError::Degenerate(_))
    ));
}

#[test]
fn log_warped_spline_follows_a_stiffening_response_the_plain_spline_misses() {
    // A response linear in ln(1 + F / 1 N) over 0..20 N, like a thread pulling soft tissue
    // that stiffens: the warped spline (scale 1/20 of the range) reproduces it exactly, the
    // plain spline through the same 6 samples is far off near 0.
    let spec = vec![InputSpec {
        name: "thread1.force".into(),
        unit: "N".into(),
        min: 0.0,
        max: 20.0,
        default: 0.0,
    }];
    let response = |f: f64| 3.0 * (f / 1.0).ln_1p();
    let knots = [0.0, 0.6, 2.5, 5.0, 10.0, 20.0];
    let values: Vec<f64> = knots.iter().map(|&f| response(f)).collect();
    let build = |kind| Interpolant::new(kind, &spec, &knots, &values, 1).unwrap();
    let warped = build(InterpolationKind::CubicSplineLogWarped { scale: 0.05 });
    let plain = build(InterpolationKind::CubicSplineNotAKnot);
    let (mut a, mut b) = ([0.0], [0.0]);
    let mut worst_plain = 0.0f64;
    for i in 0..=200 {
        let f = 20.0 * i as f64 / 200.0;
        warped.evaluate(&[f], &mut a);
        plain.evaluate(&[f], &mut b);
        assert!(
            (a[0] - response(f)).abs() < 1e-9,
            "at {f} N: {} vs {}",
            a[0],
            response(f)
        );
        worst_plain = worst_plain.max((b[0] - response(f)).abs());
    }
    assert!(
        worst_plain > 0.1,
        "the plain spline is off by only {worst_plain}"
    );
    // The bound over the box holds in the warped variable too.
    let peak = warped.max_abs_over_box()[0];
    assert!(peak >= response(20.0) - 1e-9, "{peak}");
    assert!(matches!(
        Interpolant::new(
            InterpolationKind::CubicSplineLogWarped { scale: 0.0 },
            &spec,
            &knots,
            &values,
            1
        ),
        Err(RomError::Usage(_))
    ));
}

#[test]
fn rbf_reproduces_samples_and_linear_fields() {
    let spec: Vec<InputSpec> = (0..3)
        .map(|k| InputSpec {
            name: format!("x{k}"),
            unit: "1".into(),
            min: 0.0,
            max: 1.0 + k as f64,
            default: 0.0,
        })
        .collect();
    let mut rng = Rng(5);
    let points: Vec<f64> = (0..20 * 3)
        .map(|i| rng.uniform() * (1.0 + (i % 3) as f64))
        .collect();
    let linear = |p: &[f64]| 1.0 + 2.0 * p[0] - p[1] + 0.5 * p[2];
    let wavy = |p: &[f64]| (p[0] * 3.0).sin() + p[1] * p[2];
    let values: Vec<f64> = points
        .chunks(3)
        .flat_map(|p| [linear(p), wavy(p)])
        .collect();
    let rbf = Interpolant::new(
        InterpolationKind::RbfCubicLinear,
        &spec,
        &points,
        &values,
        2,
    )
    .unwrap();
    let mut out = [0.0; 2];
    for p in points.chunks(3) {
        rbf.evaluate(p, &mut out);
        assert!((out[1] - wavy(p)).abs() < 1e-8);
    }
    for _ in 0..50 {
        let p = [rng.uniform(), 2.0 * rng.uniform(), 3.0 * rng.uniform()];
        rbf.evaluate(&p, &mut out);
        assert!((out[0] - linear(&p)).abs() < 1e-8);
    }
}

#[test]
fn the_log_warped_rbf_is_exact_for_a_response_linear_in_the_warped_inputs() {
    // `f = sum_k ln(1 + s_k / c)`, `s_k` each input scaled to [0, 1]: linear in the warped
    // inputs, so the warped RBF's linear tail reproduces it anywhere, while the plain RBF over
    // the same 15 samples misses it between them (it stiffens steeply near 0).
    let c = 0.1;
    let spec: Vec<InputSpec> = (0..3)
        .map(|k| InputSpec {
            name: format!("thread{k}.force"),
            unit: "N".into(),
            min: 0.0,
            max: 20.0,
            default: 0.0,
        })
        .collect();
    let response = |p: &[f64]| -> f64 { p.iter().map(|x| (x / 20.0 / c).ln_1p()).sum() };
    let mut rng = Rng(9);
    let points: Vec<f64> = (0..15 * 3).map(|_| 20.0 * rng.uniform()).collect();
    let values: Vec<f64> = points.chunks(3).map(response).collect();
    let kind = InterpolationKind::RbfCubicLinearLogWarped { scale: c };
    let warped = Interpolant::new(kind, &spec, &points, &values, 1).unwrap();
    let plain = Interpolant::new(
        InterpolationKind::RbfCubicLinear,
        &spec,
        &points,
        &values,
        1,
    )
    .unwrap();
    let mut out = [0.0];
    for p in points.chunks(3) {
        warped.evaluate(p, &mut out);
        assert!((out[0] - response(p)).abs() < 1e-8, "at the sample {p:?}");
    }
    let (mut worst_warped, mut worst_plain) = (0.0f64, 0.0f64);
    for _ in 0..200 {
        let p: Vec<f64> = (0..3).map(|_| 20.0 * rng.uniform()).collect();
        warped.evaluate(&p, &mut out);
        worst_warped = worst_warped.max((out[0] - response(&p)).abs());
        plain.evaluate(&p, &mut out);
        worst_plain = worst_plain.max((out[0] - response(&p)).abs());
    }
    assert!(worst_warped < 1e-8, "warped RBF off by {worst_warped}");
    assert!(
        worst_plain > 0.05,
        "the plain RBF should miss it: {worst_plain}"
    );
    // The bound over the box covers the largest value, 3 ln(1 + 1 / c) at the top corner.
    let bound = warped.max_abs_over_box()[0];
    assert!(bound >= 3.0 * (1.0f64 / c).ln_1p(), "{bound}");
    assert_eq!(
        serde_json::to_string(&kind).unwrap(),
        r#"{"rbf_cubic_linear_log_warped":{"scale":0.1}}"#
    );
}

/// Three thread forces over 0..20 N, as in `examples/three-threads.json`.
fn three_forces() -> Vec<InputSpec> {
    (0..3)
        .map(|k| InputSpec {
            name: format!("thread{}.force", k + 1),
            unit: "N".into(),
            min: 0.0,
            max: 20.0,
            default: 0.0,
        })
        .collect()
}

/// A stiffening response of three forces that is not linear in any warp, and its gradient.
fn stiffening(p: &[f64]) -> (f64, [f64; 3]) {
    let g = |x: f64| (x / 4.0).ln_1p();
    let dg = |x: f64| 0.25 / (1.0 + x / 4.0);
    let value = g(p[0]) + 0.5 * g(p[1]) * g(p[2]) + 0.02 * p[0] * p[2];
    let gradient = [
        dg(p[0]) + 0.02 * p[2],
        0.5 * dg(p[1]) * g(p[2]),
        0.5 * g(p[1]) * dg(p[2]) + 0.02 * p[0],
    ];
    (value, gradient)
}

#[test]
fn the_hermite_rbf_matches_values_and_gradients_and_beats_the_value_only_rbf() {
    let spec = three_forces();
    let mut rng = Rng(21);
    let points: Vec<f64> = (0..20 * 3).map(|_| 20.0 * rng.uniform()).collect();
    let values: Vec<f64> = points.chunks(3).map(|p| stiffening(p).0).collect();
    let slopes: Vec<f64> = points.chunks(3).flat_map(|p| stiffening(p).1).collect();
    for kind in [
        InterpolationKind::RbfCubicHermite,
        InterpolationKind::RbfCubicHermiteLogWarped { scale: 0.1 },
    ] {
        let hermite = Interpolant::hermite(kind, &spec, &points, &values, &slopes, 1).unwrap();
        let mut out = [0.0];
        for p in points.chunks(3) {
            let (value, gradient) = stiffening(p);
            hermite.evaluate(p, &mut out);
            assert!((out[0] - value).abs() < 1e-8, "{kind:?} value at {p:?}");
            // Central differences of the interpolant along each force: its gradient there.
            for k in 0..3 {
                let h = 1e-4;
                let (mut plus, mut minus) = (p.to_vec(), p.to_vec());
                plus[k] += h;
                minus[k] -= h;
                let (mut up, mut down) = ([0.0], [0.0]);
                hermite.evaluate(&plus, &mut up);
                hermite.evaluate(&minus, &mut down);
                let slope = (up[0] - down[0]) / (2.0 * h);
                assert!(
                    (slope - gradient[k]).abs() < 1e-5 * (1.0 + gradient[k].abs()),
                    "{kind:?} d/dx{k} at {p:?}: {slope} vs {}",
                    gradient[k]
                );
            }
        }
    }
    // Off the samples: the same 20 samples with their gradients against the value-only RBF.
    let kind = InterpolationKind::RbfCubicHermiteLogWarped { scale: 0.1 };
    let hermite = Interpolant::hermite(kind, &spec, &points, &values, &slopes, 1).unwrap();
    let plain = Interpolant::new(
        InterpolationKind::RbfCubicLinearLogWarped { scale: 0.1 },
        &spec,
        &points,
        &values,
        1,
    )
    .unwrap();
    let (mut worst_hermite, mut worst_plain) = (0.0f64, 0.0f64);
    let mut out = [0.0];
    for _ in 0..500 {
        let p: Vec<f64> = (0..3).map(|_| 20.0 * rng.uniform()).collect();
        let exact = stiffening(&p).0;
        hermite.evaluate(&p, &mut out);
        worst_hermite = worst_hermite.max((out[0] - exact).abs());
        plain.evaluate(&p, &mut out);
        worst_plain = worst_plain.max((out[0] - exact).abs());
    }
    assert!(
        worst_hermite < 0.5 * worst_plain,
        "Hermite {worst_hermite} vs value-only {worst_plain}"
    );
    assert_eq!(
        serde_json::to_string(&kind).unwrap(),
        r#"{"rbf_cubic_hermite_log_warped":{"scale":0.1}}"#
    );
}

#[test]
fn a_hermite_rbf_rom_round_trips_and_needs_one_slope_per_input() {
    let mut rom = fixture::synthetic(120, 3);
    let k = rom.mode_count();
    let s = rom.interpolation.sample_count(3);
    rom.interpolation.slopes = (0..s * 3 * k).map(|i| 0.01 * (i % 7) as f64).collect();
    rom.header.interpolation = InterpolationKind::RbfCubicHermite;
    let bytes = encode(&rom).unwrap();
    let back = decode(&bytes).unwrap();
    assert_eq!(back, rom);
    let mut u = vec![0.0f32; 3 * rom.vertex_count()];
    Evaluator::new(&back)
        .unwrap()
        .evaluate(&[5.0, 10.0, 15.0], &mut u)
        .unwrap();
    assert!(u.iter().all(|v| v.is_finite()));
    // One slope per sample (the one-input count) is not enough for three inputs.
    let mut short = rom.clone();
    short.interpolation.slopes.truncate(s * k);
    let e = encode(&short).unwrap_err().to_string();
    assert!(e.contains("ISLP"), "{e}");
}

// ---------------------------------------------------------------------------------------------
// Training

fn surface(vertices: usize) -> SurfaceInfo {
    let rom = fixture::synthetic(vertices, 1);
    SurfaceInfo {
        skin: rom.skin,
        regions: rom.header.regions,
        landmarks: rom.header.landmarks,
        threads: rom.header.threads,
    }
}

fn provenance() -> Provenance {
    Provenance {
        model: "analytic".into(),
        scenario: "three shapes, nonlinear amplitudes".into(),
        tool_version: env!("CARGO_PKG_VERSION").into(),
        created_utc: "2026-12-14T00:00:00Z".into(),
        patient: None,
    }
}

fn specs(count: usize) -> Vec<InputSpec> {
    fixture::synthetic(16, count).header.inputs
}

fn held_out_error(rom: &RomFile, surface: &SurfaceInfo, count: usize, seed: u64) -> f64 {
    let mut rng = Rng(seed);
    let inputs: Vec<Vec<f64>> = (0..count)
        .map(|_| {
            rom.header
                .inputs
                .iter()
                .map(|s| s.min + rng.uniform() * (s.max - s.min))
                .collect()
        })
        .collect();
    error_at(rom, surface, &inputs)
}

#[test]
fn one_input_within_a_hundredth_of_a_millimetre_from_seven_solves() {
    let surface = surface(300);
    let config = TrainConfig::new(specs(1));
    let skin = surface.skin.clone();
    let outcome = train(&config, &surface, &provenance(), None, |x: &[f64]| {
        Ok(fixture::exact_displacement(&skin, x))
    })
    .unwrap();
    let v = &outcome.rom.header.validation;
    assert_eq!(
        v.stop_reason,
        StopReason::ToleranceMet,
        "{:?}",
        outcome.history
    );
    assert!(outcome.training_points.len() <= 7, "{:?}", outcome.history);
    assert!(v.max_error_mm <= 0.01 && v.p95_error_mm <= v.max_error_mm);
    let error = held_out_error(&outcome.rom, &surface, 50, 1);
    assert!(error <= 0.01, "{error} mm on 50 random held-out inputs");
}

#[test]
fn three_inputs_within_a_tenth_of_a_millimetre() {
    let surface = surface(200);
    let mut config = TrainConfig::new(specs(3));
    config.tolerance_mm = 0.05;
    let skin = surface.skin.clone();
    let outcome = train(&config, &surface, &provenance(), None, |x: &[f64]| {
        Ok(fixture::exact_displacement(&skin, x))
    })
    .unwrap();
    let v = &outcome.rom.header.validation;
    let error = held_out_error(&outcome.rom, &surface, 50, 2);
    assert!(
        error <= 0.1,
        "{error} mm on 50 random held-out inputs; {v:?} {:?}",
        outcome.history
    );
    assert!(v.training_solves as usize <= config.max_solves);
}

/// The analytic family with its derivatives by central differences (for the Hermite kinds).
struct AnalyticWithSlopes {
    skin: facetwin::rom::Skin,
    spans: Vec<f64>,
    slope_calls: std::rc::Rc<std::cell::Cell<usize>>,
}

impl SnapshotSource for AnalyticWithSlopes {
    fn solve(&mut self, x: &[f64]) -> facetwin::Result<Vec<f64>> {
        Ok(fixture::exact_displacement(&self.skin, x))
    }

    fn slopes(&mut self, x: &[f64]) -> facetwin::Result<Option<Vec<f64>>> {
        self.slope_calls.set(self.slope_calls.get() + 1);
        let mut out = Vec::new();
        for (k, span) in self.spans.iter().enumerate() {
            let h = 1e-5 * span;
            let (mut plus, mut minus) = (x.to_vec(), x.to_vec());
            plus[k] += h;
            minus[k] -= h;
            let (up, down) = (
                fixture::exact_displacement(&self.skin, &plus),
                fixture::exact_displacement(&self.skin, &minus),
            );
            out.extend(up.iter().zip(&down).map(|(a, b)| (a - b) / (2.0 * h)));
        }
        Ok(Some(out))
    }
}

#[test]
fn three_inputs_with_slopes_do_better_than_values_alone_on_the_same_solves() {
    let surface = surface(200);
    let mut config = TrainConfig::new(specs(3));
    // A tolerance out of reach: both spend the same budget of 30 solves.
    config.tolerance_mm = 1e-7;
    config.max_solves = 30;
    config.held_out = 8;
    let skin = surface.skin.clone();
    let values_only = train(&config, &surface, &provenance(), None, |x: &[f64]| {
        Ok(fixture::exact_displacement(&skin, x))
    })
    .unwrap();
    config.slopes = true;
    let calls = std::rc::Rc::new(std::cell::Cell::new(0));
    let source = AnalyticWithSlopes {
        skin: skin.clone(),
        spans: config.inputs.iter().map(|i| i.max - i.min).collect(),
        slope_calls: calls.clone(),
    };
    let with_slopes = train(&config, &surface, &provenance(), None, source).unwrap();
    assert!(with_slopes.rom.header.interpolation.has_slopes());
    // Derivatives only where training needs them: each training point once.
    assert_eq!(calls.get(), with_slopes.training_points.len());
    let plain = held_out_error(&values_only.rom, &surface, 50, 3);
    let hermite = held_out_error(&with_slopes.rom, &surface, 50, 3);
    assert!(
        hermite < 0.5 * plain,
        "with slopes {hermite} mm, values alone {plain} mm on 50 random inputs"
    );
}

#[test]
fn budget_spent_is_reported() {
    let surface = surface(100);
    let mut config = TrainConfig::new(specs(1));
    config.tolerance_mm = 1e-9;
    config.max_solves = 13;
    let skin = surface.skin.clone();
    let outcome = train(&config, &surface, &provenance(), None, |x: &[f64]| {
        Ok(fixture::exact_displacement(&skin, x))
    })
    .unwrap();
    assert_eq!(
        outcome.rom.header.validation.stop_reason,
        StopReason::BudgetSpent
    );
    assert_eq!(outcome.rom.header.validation.training_solves, 13);
    assert_eq!(
        outcome.fresh_solves,
        13 + config.validation.samples,
        "the budget and the validation inputs"
    );
}

#[test]
fn interrupted_training_resumes_with_the_same_result() {
    let surface = surface(150);
    let config = TrainConfig::new(specs(1));
    let skin = surface.skin.clone();
    let exact =
        |x: &[f64]| -> facetwin::Result<Vec<f64>> { Ok(fixture::exact_displacement(&skin, x)) };
    let reference = train(&config, &surface, &provenance(), None, exact).unwrap();

    let dir = temp_dir("resume");
    let store = SnapshotStore::open(&dir, &config.inputs, &provenance()).unwrap();
    let mut calls = 0;
    let interrupted = train(
        &config,
        &surface,
        &provenance(),
        Some(&store),
        |x: &[f64]| {
            calls += 1;
            if calls > 5 {
                return Err(facetwin::Error::Invalid("killed".into()));
            }
            exact(x)
        },
    );
    assert!(interrupted.is_err());
    assert_eq!(store.snapshot_files().unwrap().len(), 5);
    let resumed = train(&config, &surface, &provenance(), Some(&store), exact).unwrap();
    assert_eq!(resumed.fresh_solves, reference.fresh_solves - 5);
    assert_eq!(
        encode(&resumed.rom).unwrap(),
        encode(&reference.rom).unwrap()
    );
    // A store made for other inputs is refused.
    let mut other = config.inputs.clone();
    other[0].max = 20.0;
    assert!(SnapshotStore::open(&dir, &other, &provenance()).is_err());
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The analytic family as a sweep: states exact, slopes by a central difference of it (the
/// family's own derivative, to rounding), counting the work done.
struct AnalyticSweep {
    skin: facetwin::rom::Skin,
    states: usize,
    slopes: usize,
    fail_after: Option<usize>,
}

impl SweepSource for AnalyticSweep {
    fn sweep(
        &mut self,
        values: &[f64],
        on_state: &mut dyn FnMut(usize, Vec<f64>) -> facetwin::Result<()>,
    ) -> facetwin::Result<()> {
        for (i, &x) in values.iter().enumerate() {
            if self.fail_after.is_some_and(|n| self.states >= n) {
                return Err(facetwin::Error::Invalid("killed".into()));
            }
            self.states += 1;
            on_state(i, fixture::exact_displacement(&self.skin, &[x]))?;
        }
        Ok(())
    }

    fn slope(&mut self, x: f64) -> facetwin::Result<Vec<f64>> {
        self.slopes += 1;
        let h = 1e-4;
        let above = fixture::exact_displacement(&self.skin, &[x + h]);
        let below = fixture::exact_displacement(&self.skin, &[x - h]);
        Ok(above
            .iter()
            .zip(&below)
            .map(|(a, b)| (a - b) / (2.0 * h))
            .collect())
    }
}

/// The sweep trainer over the analytic family, no step callback.
fn run_sweep(
    config: &SweepConfig,
    surface: &SurfaceInfo,
    store: &SnapshotStore,
    source: &mut AnalyticSweep,
) -> facetwin::Result<SweepOutcome> {
    train_sweep(config, surface, &provenance(), store, source, |_| {})
}

#[test]
fn sweep_training_picks_few_states_with_slopes_and_resumes_without_solving_again() {
    let surface = surface(200);
    let config = SweepConfig::new(specs(1).remove(0));
    let dir = temp_dir("sweep");
    let inputs = [config.input.clone()];
    let store = SnapshotStore::open(&dir, &inputs, &provenance()).unwrap();
    let mut source = AnalyticSweep {
        skin: surface.skin.clone(),
        states: 0,
        slopes: 0,
        fail_after: Some(10),
    };
    let stopped = run_sweep(&config, &surface, &store, &mut source);
    assert!(stopped.is_err());
    assert_eq!(
        store.snapshot_files().unwrap().len(),
        10,
        "finished states kept"
    );
    source.fail_after = None;
    let trained = run_sweep(&config, &surface, &store, &mut source).unwrap();
    let states = config.sweep_values().len();
    assert_eq!(
        states,
        26 + config.validation.samples,
        "grid and validation"
    );
    assert_eq!(
        source.states, states,
        "each state solved once over the two runs"
    );
    let outcome = &trained.outcome;
    let v = &outcome.rom.header.validation;
    assert_eq!(
        v.stop_reason,
        StopReason::ToleranceMet,
        "{:?}",
        outcome.history
    );
    assert!(outcome.training_points.len() <= 7, "{:?}", outcome.history);
    assert_eq!(
        outcome.training_points.len() + outcome.held_out_points.len(),
        26
    );
    assert_eq!(v.held_out_samples as usize, outcome.held_out_points.len());
    assert_eq!(source.slopes, trained.fresh_slopes);
    assert!(
        source.slopes <= outcome.training_points.len(),
        "slopes only where chosen"
    );
    let error = held_out_error(&outcome.rom, &surface, 50, 3);
    assert!(error <= 0.01, "{error} mm on 50 random inputs");
    // Again: every state and slope from the store, the same file.
    let (states, slopes) = (source.states, source.slopes);
    let again = run_sweep(&config, &surface, &store, &mut source).unwrap();
    assert_eq!((source.states, source.slopes), (states, slopes));
    assert_eq!(
        encode(&again.outcome.rom).unwrap(),
        encode(&outcome.rom).unwrap()
    );
    // Shards: contiguous slices of the grid, merged into the same states.
    let shards: Vec<_> = (1..=3)
        .map(|i| temp_dir(&format!("sweep-shard{i}")))
        .collect();
    let mut assigned = 0;
    for (i, shard) in shards.iter().enumerate() {
        let shard_store = SnapshotStore::open(shard, &inputs, &provenance()).unwrap();
        let index = Shard {
            index: i + 1,
            count: 3,
        };
        assigned += sweep_shard(&config, &shard_store, index, &mut source)
            .unwrap()
            .assigned;
    }
    assert_eq!(assigned, states);
    let merged_dir = temp_dir("sweep-merged");
    let merged = SnapshotStore::open(&merged_dir, &inputs, &provenance()).unwrap();
    assert_eq!(merge_stores(&merged, &shards).unwrap(), states);
    let from_shards = run_sweep(&config, &surface, &merged, &mut source).unwrap();
    assert_eq!(from_shards.outcome.fresh_solves, 0);
    assert_eq!(
        encode(&from_shards.outcome.rom).unwrap(),
        encode(&outcome.rom).unwrap()
    );
    for d in shards.iter().chain([&dir, &merged_dir]) {
        std::fs::remove_dir_all(d).unwrap();
    }
}

/// The largest error over every skin node at the given inputs, the ROM against the family.
fn error_at(rom: &RomFile, surface: &SurfaceInfo, inputs: &[Vec<f64>]) -> f64 {
    let mut evaluator = Evaluator::new(rom).unwrap();
    let mut out = vec![0.0f32; 3 * rom.vertex_count()];
    let mut worst = 0.0f64;
    for x in inputs {
        evaluator.evaluate(x, &mut out).unwrap();
        let exact = fixture::exact_displacement(&surface.skin, x);
        for v in 0..rom.vertex_count() {
            let e: f64 = (0..3)
                .map(|c| (out[3 * v + c] as f64 - exact[3 * v + c]).powi(2))
                .sum();
            worst = worst.max(e.sqrt());
        }
    }
    worst
}

#[test]
fn sweep_training_exchanges_states_once_its_budget_is_spent() {
    // A budget of 4 training states and a tolerance no ROM meets: the greedy loop spends the
    // budget, then swaps lower the error without adding a state.
    let surface = surface(200);
    let mut config = SweepConfig::new(specs(1).remove(0));
    config.max_training = 4;
    config.tolerance_mm = 1e-9;
    let dir = temp_dir("sweep-exchange");
    let store = SnapshotStore::open(&dir, &[config.input.clone()], &provenance()).unwrap();
    let mut source = AnalyticSweep {
        skin: surface.skin.clone(),
        states: 0,
        slopes: 0,
        fail_after: None,
    };
    let trained = run_sweep(&config, &surface, &store, &mut source).unwrap();
    let outcome = &trained.outcome;
    let history: Vec<(usize, f64)> = outcome
        .history
        .iter()
        .map(|h| (h.training_points, h.held_out_max_error_mm))
        .collect();
    let greedy_end = history.iter().position(|h| h.0 == 4).unwrap();
    let exchanges = history.len() - 1 - greedy_end;
    assert!(exchanges >= 1, "no swap kept: {history:?}");
    for pair in history[greedy_end..].windows(2) {
        assert_eq!(pair[1].0, 4, "a swap keeps the training count: {history:?}");
        assert!(
            pair[1].1 < pair[0].1,
            "a swap is kept only if it helps: {history:?}"
        );
    }
    assert_eq!(outcome.training_points.len(), 4);
    assert_eq!(outcome.held_out_points.len(), 22);
    let v = &outcome.rom.header.validation;
    assert_eq!(v.stop_reason, StopReason::BudgetSpent);
    assert_eq!(v.held_out_max_error_mm, Some(history[history.len() - 1].1));
    assert_eq!(
        v.max_error_mm,
        outcome.history[outcome.history.len() - 1].max_error_mm
    );
    // The error the file states is the one at the validation inputs.
    assert_eq!(v.samples as usize, outcome.validation_points.len());
    let measured = error_at(&outcome.rom, &surface, &outcome.validation_points);
    assert!(
        (measured - v.max_error_mm).abs() <= 1e-3 * v.max_error_mm + 1e-6,
        "{measured} mm measured, {} mm stated",
        v.max_error_mm
    );
    // One derivative per training state of the greedy loop, one per exchange round.
    assert!(source.slopes >= 4 + exchanges, "{} slopes", source.slopes);
    assert!(source.slopes <= 4 + 4, "{} slopes", source.slopes);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn shards_merged_give_the_same_rom_as_one_machine() {
    let surface = surface(150);
    let mut config = TrainConfig::new(specs(2));
    config.tolerance_mm = 0.05;
    config.max_solves = 40;
    let skin = surface.skin.clone();
    let exact =
        |x: &[f64]| -> facetwin::Result<Vec<f64>> { Ok(fixture::exact_displacement(&skin, x)) };
    let one_machine = train(&config, &surface, &provenance(), None, exact).unwrap();

    let root = temp_dir("shards");
    let mut shard_dirs = Vec::new();
    let mut assigned = 0;
    for index in 1..=3 {
        let dir = root.join(format!("shard{index}"));
        let store = SnapshotStore::open(&dir, &config.inputs, &provenance()).unwrap();
        let shard: Shard = format!("{index}/3").parse().unwrap();
        let report = solve_shard(&config, &store, shard, exact).unwrap();
        assert_eq!(report.reused, 0);
        assigned += report.assigned;
        shard_dirs.push(dir);
    }
    let solves = config.max_solves + config.validation.samples;
    assert_eq!(assigned, solves, "the plan and the validation inputs");
    let merged = SnapshotStore::open(&root.join("merged"), &config.inputs, &provenance()).unwrap();
    assert_eq!(merge_stores(&merged, &shard_dirs).unwrap(), solves);
    let from_shards = train_from_store(&config, &surface, &provenance(), &merged).unwrap();
    assert_eq!(
        encode(&from_shards.rom).unwrap(),
        encode(&one_machine.rom).unwrap()
    );
    assert!("0/3".parse::<Shard>().is_err() && "4/3".parse::<Shard>().is_err());
    std::fs::remove_dir_all(&root).unwrap();
}

// ---------------------------------------------------------------------------------------------
// Command line

fn facetwin(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_facetwin"))
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn cli_fixture_info_and_eval() {
    let dir = temp_dir("cli");
    let file = dir.join("face.ftr");
    let file_s = file.to_str().unwrap();
    let out = facetwin(&[
        "rom",
        "fixture",
        "--out",
        file_s,
        "--vertices",
        "300",
        "--inputs",
        "2",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );

    let out = facetwin(&["rom", "info", file_s, "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let info: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(info["inputs"][0]["name"], "thread_tension");
    assert_eq!(info["inputs"][0]["unit"], "N");
    assert_eq!(info["inputs"][1]["max"], 90.0);
    assert_eq!(info["modes"]["count"], 3);
    assert_eq!(
        info["file_size_bytes"],
        std::fs::metadata(&file).unwrap().len()
    );
    assert!(info["validation"]["max_error_mm"].is_number());

    let csv = dir.join("skin.csv");
    let out = facetwin(&[
        "rom",
        "eval",
        file_s,
        "--set",
        "thread_tension=12",
        "--set",
        "gravity_angle=45",
        "--out",
        csv.to_str().unwrap(),
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(report["clamped"][0]["input"], "thread_tension");
    assert_eq!(report["clamped"][0]["used"], 10.0);
    assert_eq!(report["inputs_used"]["gravity_angle"], 45.0);
    assert_eq!(report["landmarks"].as_array().unwrap().len(), 4);
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("node,ux,uy,uz"));
    let rom = decode(&std::fs::read(&file).unwrap()).unwrap();
    let mut evaluator = Evaluator::new(&rom).unwrap();
    let mut u = vec![0.0f32; 3 * rom.vertex_count()];
    evaluator.evaluate(&[10.0, 45.0], &mut u).unwrap();
    let rows: Vec<&str> = lines.collect();
    assert_eq!(rows.len(), rom.vertex_count());
    let first: Vec<&str> = rows[7].split(',').collect();
    assert_eq!(first[0], rom.skin.node_ids[7].to_string());
    assert_eq!(first[2].parse::<f32>().unwrap(), u[3 * 7 + 1]);

    let out = facetwin(&["rom", "eval", file_s, "--set", "nose=1"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no input named nose"));
    let damaged = dir.join("damaged.ftr");
    let bytes = std::fs::read(&file).unwrap();
    std::fs::write(&damaged, &bytes[..bytes.len() / 2]).unwrap();
    let out = facetwin(&["rom", "info", damaged.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("truncated"));
    std::fs::remove_dir_all(&dir).unwrap();
}

// ---------------------------------------------------------------------------------------------
// glTF export

/// Reads a `.glb` back: its JSON document and binary chunk, checking the container's lengths.
fn parse_glb(bytes: &[u8]) -> (serde_json::Value, Vec<u8>) {
    let word = |at: usize| u32::from_le_bytes(bytes[at..at + 4].try_into().unwrap()) as usize;
    assert_eq!(&bytes[..4], b"glTF");
    assert_eq!(word(4), 2, "glTF version");
    assert_eq!(word(8), bytes.len(), "total length");
    let json_len = word(12);
    assert_eq!(&bytes[16..20], b"JSON");
    assert_eq!(json_len % 4, 0);
    let document = serde_json::from_slice(&bytes[20..20 + json_len]).unwrap();
    let bin_at = 20 + json_len;
    let bin_len = word(bin_at);
    assert_eq!(&bytes[bin_at + 4..bin_at + 8], b"BIN\0");
    assert_eq!(bin_at + 8 + bin_len, bytes.len());
    (document, bytes[bin_at + 8..].to_vec())
}

/// The float VEC3 data of accessor `index`, checked against its view, count and min/max.
fn accessor_vec3(document: &serde_json::Value, buffer: &[u8], index: usize) -> Vec<f32> {
    let accessor = &document["accessors"][index];
    assert_eq!(accessor["componentType"], 5126);
    assert_eq!(accessor["type"], "VEC3");
    let view = &document["bufferViews"][accessor["bufferView"].as_u64().unwrap() as usize];
    let offset = view["byteOffset"].as_u64().unwrap() as usize;
    let length = view["byteLength"].as_u64().unwrap() as usize;
    let count = accessor["count"].as_u64().unwrap() as usize;
    assert_eq!(length, 12 * count);
    assert_eq!(offset % 4, 0);
    let values: Vec<f32> = buffer[offset..offset + length]
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes(b.try_into().unwrap()))
        .collect();
    for c in 0..3 {
        let lo = values
            .iter()
            .skip(c)
            .step_by(3)
            .copied()
            .fold(f32::INFINITY, f32::min);
        let hi = values
            .iter()
            .skip(c)
            .step_by(3)
            .copied()
            .fold(f32::NEG_INFINITY, f32::max);
        assert_eq!(accessor["min"][c].as_f64().unwrap() as f32, lo);
        assert_eq!(accessor["max"][c].as_f64().unwrap() as f32, hi);
    }
    values
}

#[test]
fn gltf_morph_targets_rebuild_the_rom_face() {
    use facetwin::rom::gltf::{gltf_parts, to_glb};
    let rom = fixture::synthetic(250, 2);
    let n = rom.vertex_count();
    let (document, buffer) = parse_glb(&to_glb(&gltf_parts(&rom, None).unwrap()));
    assert_eq!(document["asset"]["version"], "2.0");
    assert!(document["buffers"][0].get("uri").is_none());
    assert!(document["buffers"][0]["byteLength"].as_u64().unwrap() as usize <= buffer.len());
    let primitive = &document["meshes"][0]["primitives"][0];
    assert_eq!(primitive["mode"], 4);
    let rest = accessor_vec3(
        &document,
        &buffer,
        primitive["attributes"]["POSITION"].as_u64().unwrap() as usize,
    );
    assert_eq!(rest.len(), 3 * n);
    let indices = &document["accessors"][primitive["indices"].as_u64().unwrap() as usize];
    assert_eq!(
        indices["count"].as_u64().unwrap() as usize,
        3 * rom.skin.triangles.len()
    );
    let targets = primitive["targets"].as_array().unwrap();
    assert_eq!(targets.len(), rom.mode_count() + 1);
    let weights = document["meshes"][0]["weights"].as_array().unwrap();
    assert_eq!(weights.len(), targets.len());
    // rest + sum of weighted targets is the ROM's face at the inputs' defaults.
    let mut face: Vec<f64> = rest.iter().map(|&v| v as f64).collect();
    for (target, weight) in targets.iter().zip(weights) {
        let data = accessor_vec3(
            &document,
            &buffer,
            target["POSITION"].as_u64().unwrap() as usize,
        );
        let w = weight.as_f64().unwrap();
        for (f, d) in face.iter_mut().zip(data) {
            *f += w * d as f64;
        }
    }
    let mut evaluator = Evaluator::new(&rom).unwrap();
    let mut u = vec![0.0f32; 3 * n];
    evaluator.evaluate(&evaluator.defaults(), &mut u).unwrap();
    let worst = (0..3 * n)
        .map(|j| (face[j] - (rom.skin.positions[j / 3][j % 3] + u[j]) as f64).abs())
        .fold(0.0, f64::max);
    assert!(
        worst < 1e-4,
        "morph targets differ from the ROM by {worst} mm"
    );
    let names = document["meshes"][0]["extras"]["targetNames"]
        .as_array()
        .unwrap();
    assert_eq!(names[0], "mean");
    assert_eq!(
        document["meshes"][0]["extras"]["inputs"][1]["name"],
        "gravity_angle"
    );
}

// ---------------------------------------------------------------------------------------------
// Training from real FE solves (a small layered block with a thread stands in for the face)

fn block_face_model() -> facetwin::mesh::face_model::FaceModel {
    use facetwin::fem::material::MaterialModel;
    use facetwin::mesh::face_model::{
        FaceModel, LayerMaterial, ModelFrame, ModelLandmark, Provenance as ModelProvenance,
    };
    use std::collections::BTreeMap;
    // 30 x 30 x 10 mm; bone below (z = 0), skin on top; layers bottom up.
    let layers = [
        ("muscle", 2.0),
        ("hypodermis", 7.0),
        ("dermis", 8.5),
        ("skin", 10.0),
    ];
    let mut mesh = facetwin::mesh::VolumeMesh::block([30.0, 30.0, 10.0], [5, 5, 5]);
    for p in &mut mesh.positions {
        p[0] -= 15.0;
    }
    let mut sets: BTreeMap<&str, Vec<u32>> = BTreeMap::new();
    for (e, element) in mesh.elements.iter().enumerate() {
        let z = element
            .node_slice()
            .iter()
            .map(|&n| mesh.positions[n as usize][2])
            .sum::<f64>()
            / 8.0;
        let layer = layers.iter().find(|(_, top)| z < *top).unwrap().0;
        sets.entry(layer).or_default().push(e as u32);
    }
    for (name, set) in sets {
        mesh.element_sets.insert(name.into(), set);
    }
    let on = |f: &dyn Fn([f64; 3]) -> bool| -> Vec<u32> {
        (0..mesh.positions.len() as u32)
            .filter(|&n| f(mesh.positions[n as usize]))
            .collect()
    };
    let bottom = on(&|p| p[2] == 0.0);
    let top = on(&|p| p[2] == 10.0);
    mesh.node_sets.insert("bone_attached".into(), bottom);
    mesh.node_sets.insert("skin_surface".into(), top.clone());
    let centre = *top
        .iter()
        .min_by(|&&a, &&b| {
            let d = |n: u32| {
                mesh.positions[n as usize][0].abs() + (mesh.positions[n as usize][1] - 15.0).abs()
            };
            d(a).total_cmp(&d(b))
        })
        .unwrap();
    let mut landmarks = BTreeMap::new();
    landmarks.insert(
        "pronasale".to_string(),
        ModelLandmark {
            node: centre,
            position: mesh.positions[centre as usize],
            source: "test".into(),
        },
    );
    let material = |c10: f64| LayerMaterial {
        model: MaterialModel::NeoHookean {
            c10,
            d1: 2.0 / (200.0 * c10),
        },
        density: 1.0e-9,
        citation: "test".into(),
    };
    let materials = [
        ("skin", 0.02),
        ("dermis", 0.01),
        ("hypodermis", 0.002),
        ("muscle", 0.003),
    ]
    .into_iter()
    .map(|(n, c)| (n.to_string(), material(c)))
    .collect();
    let element_count = mesh.element_count();
    FaceModel {
        format: "facetwin-face-model".into(),
        version: 1,
        frame: ModelFrame {
            units: "mm".into(),
            x: "subject's left".into(),
            y: "up".into(),
            z: "out of the face".into(),
            origin: "block".into(),
        },
        mesh,
        fibres: vec![[0.0; 3]; element_count],
        layers: layers.iter().rev().map(|(n, _)| n.to_string()).collect(),
        muscles: Vec::new(),
        landmarks,
        materials,
        provenance: ModelProvenance {
            generator: "test".into(),
            source: "block".into(),
            source_sha256: String::new(),
            parameters: BTreeMap::new(),
            references: Vec::new(),
        },
    }
}

const BLOCK_THREAD: &str = r#"{
    "model": "block.json",
    "threads": [{ "name": "thread1", "first_cone": {"point": [-8, 8, 10]},
                  "toward": {"point": [8, 24, 10]}, "force": 0.5, "cones": 3,
                  "cone_spacing": 5, "length": 20 }],
    "rom": { "inputs": [{ "name": "thread1.force", "min": 0, "max": 1 }], "tolerance": 0.002 }
}"#;

fn run_ok(args: &[&str]) -> serde_json::Value {
    let out = facetwin(args);
    assert!(
        out.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

/// A temporary directory with the block model and the one-thread scenario over it.
fn block_thread_case(name: &str) -> (std::path::PathBuf, std::path::PathBuf) {
    let dir = temp_dir(name);
    block_face_model().save(&dir.join("block.json")).unwrap();
    let scenario = dir.join("block-thread.json");
    std::fs::write(&scenario, BLOCK_THREAD).unwrap();
    (dir, scenario)
}

#[test]
fn cli_trains_from_fe_solves_resumes_validates_and_exports_gltf() {
    let (dir, scenario) = block_thread_case("fe-train");
    let (scenario_s, rom_path) = (scenario.to_str().unwrap(), dir.join("block.ftr"));
    let rom_s = rom_path.to_str().unwrap();
    let train_args = [
        "rom",
        "train",
        scenario_s,
        "--held-out",
        "3",
        "--budget",
        "8",
        "--out",
        rom_s,
        "--json",
    ];
    let first = run_ok(&train_args);
    assert_eq!(first["stop_reason"], "tolerance_met", "{first}");
    assert!(first["max_error_mm"].as_f64().unwrap() <= 0.002);
    let solves = first["solves_total"].as_u64().unwrap();
    assert_eq!(first["solves_now"].as_u64().unwrap(), solves);
    let rom = decode(&std::fs::read(&rom_path).unwrap()).unwrap();
    assert_eq!(rom.header.inputs[0].unit, "N");
    assert_eq!(rom.header.threads, vec!["thread1".to_string()]);
    assert_eq!(rom.vertex_count(), 36);
    assert_eq!(rom.skin.triangles.len(), 2 * 25);
    // The pull moves the skin: the ROM is not trivially zero at 1 N.
    let mut evaluator = Evaluator::new(&rom).unwrap();
    let mut u = vec![0.0f32; 3 * rom.vertex_count()];
    evaluator.evaluate(&[1.0], &mut u).unwrap();
    assert!(u.iter().any(|v| v.abs() > 0.05), "skin barely moves");

    // A second run finds every solve in the work directory and builds the same ROM.
    let again = run_ok(&train_args);
    assert_eq!(again["solves_now"], 0);
    let rebuilt = decode(&std::fs::read(&rom_path).unwrap()).unwrap();
    assert_eq!(
        (rebuilt.mean, rebuilt.modes),
        (rom.mean.clone(), rom.modes.clone())
    );

    // Fresh solves at random forces (the first from rest, no continuation) agree with the ROM.
    let report = run_ok(&[
        "rom",
        "validate",
        rom_s,
        scenario_s,
        "--samples",
        "3",
        "--json",
    ]);
    assert!(
        report["max_error_mm"].as_f64().unwrap() <= 0.002,
        "{report}"
    );
    // With --work the solves are kept: the second run solves nothing and finds the same errors.
    let validation_work = dir.join("validation");
    let validation_s = validation_work.display().to_string();
    let validate_kept = || {
        run_ok(&[
            "rom",
            "validate",
            rom_s,
            scenario_s,
            "--samples",
            "3",
            "--work",
            &validation_s,
            "--json",
        ])
    };
    let (first, again) = (validate_kept(), validate_kept());
    assert_eq!(first["fresh_solves"], 3, "{first}");
    assert_eq!(again["fresh_solves"], 0, "{again}");
    assert_eq!(first["max_error_mm"], report["max_error_mm"]);
    assert_eq!(again["per_sample"], first["per_sample"]);

    // Shards and merge give the same ROM as the one machine.
    let shard_dirs: Vec<String> = (1..=2)
        .map(|i| dir.join(format!("shard{i}")).display().to_string())
        .collect();
    for (i, shard) in shard_dirs.iter().enumerate() {
        let s = format!("{}/2", i + 1);
        run_ok(&[
            "rom",
            "train",
            scenario_s,
            "--held-out",
            "3",
            "--budget",
            "8",
            "--shard",
            &s,
            "--work",
            shard,
            "--json",
        ]);
    }
    let merged = dir.join("merged.ftr");
    run_ok(&[
        "rom",
        "merge",
        scenario_s,
        "--held-out",
        "3",
        "--budget",
        "8",
        "--shards",
        &shard_dirs[0],
        &shard_dirs[1],
        "--out",
        merged.to_str().unwrap(),
        "--json",
    ]);
    let out = facetwin(&[
        "rom",
        "merge",
        scenario_s,
        "--shards",
        dir.join("nowhere").to_str().unwrap(),
        "--out",
        merged.to_str().unwrap(),
    ]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("not a training work directory"));
    let merged = decode(&std::fs::read(&merged).unwrap()).unwrap();
    assert_eq!(
        (merged.mean, merged.modes),
        (rom.mean.clone(), rom.modes.clone())
    );

    // glTF: a document with its .bin, and a .glb.
    let gltf = dir.join("face.gltf");
    let out = facetwin(&["rom", "gltf", rom_s, "--out", gltf.to_str().unwrap()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let document: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&gltf).unwrap()).unwrap();
    assert_eq!(document["buffers"][0]["uri"], "face.bin");
    let buffer = std::fs::read(dir.join("face.bin")).unwrap();
    assert_eq!(
        document["buffers"][0]["byteLength"].as_u64().unwrap() as usize,
        buffer.len()
    );
    let targets = document["meshes"][0]["primitives"][0]["targets"]
        .as_array()
        .unwrap();
    assert_eq!(targets.len(), rom.mode_count() + 1);
    let mode1 = accessor_vec3(
        &document,
        &buffer,
        targets[1]["POSITION"].as_u64().unwrap() as usize,
    );
    assert_eq!(mode1[4], rom.modes.value(0, 4, rom.vertex_count()));
    let glb = dir.join("face.glb");
    let out = facetwin(&["rom", "gltf", rom_s, "--out", glb.to_str().unwrap()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let (glb_document, _) = parse_glb(&std::fs::read(&glb).unwrap());
    assert_eq!(glb_document["accessors"], document["accessors"]);

    // Bad input is named.
    let out = facetwin(&[
        "rom",
        "train",
        scenario_s,
        "--input",
        "thread9.force=0:1",
        "--out",
        rom_s,
    ]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("thread9.force"));
    let out = facetwin(&[
        "rom",
        "train",
        scenario_s,
        "--input",
        "thread1.force=2:1",
        "--out",
        rom_s,
    ]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("FROM must be below TO"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn the_plan_trainer_reaches_far_points_through_intermediate_states() {
    let (dir, scenario) = block_thread_case("fe-plan");
    let rom = dir.join("plan.ftr");
    let report = run_ok(&[
        "rom",
        "train",
        scenario.to_str().unwrap(),
        "--plan",
        "--held-out",
        "3",
        "--budget",
        "8",
        "--out",
        rom.to_str().unwrap(),
        "--json",
    ]);
    // The plan starts at both ends of 0..1 N: the second is reached from the first in steps of
    // at most a tenth of the range, 9 states in between.
    let between = report["continuation_states"].as_u64().unwrap();
    assert!(between >= 9, "{report}");
    assert_eq!(report["solves_now"], report["solves_total"], "{report}");
    let error = report["max_error_mm"].as_f64().unwrap();
    assert!(error.is_finite() && error < 0.05, "{report}");
    std::fs::remove_dir_all(&dir).unwrap();
}

// ---------------------------------------------------------------------------------------------
// Texture seams

/// The fixture with corner UVs: the triangles left of the midline keep their vertices' UVs,
/// those right of it take UVs of a second chart (shifted by half the atlas), so the midline's
/// vertices carry two UVs.
fn seamed_rom() -> RomFile {
    let mut rom = fixture_rom();
    let skin = &rom.skin;
    let uvs = skin.uvs.clone().unwrap();
    let mut table = uvs.clone();
    let indices = skin
        .triangles
        .iter()
        .map(|t| {
            let right = t
                .iter()
                .map(|&v| skin.positions[v as usize][0])
                .sum::<f32>()
                > 0.0;
            t.map(|v| {
                if !right {
                    return v;
                }
                table.push([uvs[v as usize][0] * 0.5 + 0.5, uvs[v as usize][1]]);
                (table.len() - 1) as u32
            })
        })
        .collect();
    rom.skin.corner_uvs = Some(facetwin::rom::CornerUvs { indices, table });
    rom
}

#[test]
fn corner_uvs_round_trip_and_split_the_render_mesh() {
    let rom = seamed_rom();
    let bytes = encode(&rom).unwrap();
    let back = decode(&bytes).unwrap();
    assert_eq!(back, rom);
    assert_eq!(encode(&back).unwrap(), bytes);
    let n = rom.vertex_count();
    let mesh = back.skin.render_mesh();
    assert_eq!(mesh.triangles.len(), rom.skin.triangles.len());
    assert!(mesh.split_count(n) > 0, "the midline's vertices are split");
    // Every render corner is its skin corner's vertex with that corner's UV.
    let corners = rom.skin.corner_uvs.as_ref().unwrap();
    let uvs = mesh.uvs.as_ref().unwrap();
    for (t, render) in mesh.triangles.iter().enumerate() {
        for (c, &r) in render.iter().enumerate() {
            let r = r as usize;
            assert_eq!(mesh.source[r], rom.skin.triangles[t][c]);
            assert_eq!(uvs[r], corners.table[corners.indices[t][c] as usize]);
        }
    }
    // Each skin vertex has at most one render copy per chart: two here.
    let mut copies = vec![0; n];
    for &v in &mesh.source {
        copies[v as usize] += 1;
    }
    assert!(copies.iter().all(|&c| (1..=2).contains(&c)), "{copies:?}");
}

#[test]
fn a_file_with_per_vertex_uvs_only_still_reads() {
    // What `rom texture` wrote before the corner UVs: UVS0 and TJPG alone.
    let rom = fixture_rom();
    assert!(rom.skin.corner_uvs.is_none());
    let back = decode(&encode(&rom).unwrap()).unwrap();
    assert_eq!(back, rom);
    let mesh = back.skin.render_mesh();
    assert_eq!(mesh.split_count(rom.vertex_count()), 0);
    assert_eq!(mesh.triangles, rom.skin.triangles);
    assert_eq!(mesh.uvs, rom.skin.uvs);
}

/// Overwrites the 4-byte tag of a section in the directory (then repairs the checksum).
fn retag(bytes: &[u8], from: &[u8; 4], to: &[u8; 4]) -> Vec<u8> {
    let preamble = read_preamble(bytes).unwrap();
    let directory = (32 + preamble.header_len as usize).div_ceil(8) * 8;
    let mut out = bytes.to_vec();
    let entry = (0..preamble.section_count as usize)
        .map(|i| directory + 24 * i)
        .find(|&at| &out[at..at + 4] == from)
        .expect("the section is there");
    out[entry..entry + 4].copy_from_slice(to);
    with_valid_checksum(out)
}

#[test]
fn bad_corner_uv_sections_say_what_is_wrong() {
    let bytes = encode(&seamed_rom()).unwrap();
    // One of the pair renamed away: the other is an error, not silently ignored.
    let message = decode(&retag(&bytes, b"UVCT", b"XXXX"))
        .unwrap_err()
        .to_string();
    assert!(
        message.contains("UVCI") && message.contains("UVCT"),
        "{message}"
    );
    let message = decode(&retag(&bytes, b"UVCI", b"XXXX"))
        .unwrap_err()
        .to_string();
    assert!(message.contains("without its indices UVCI"), "{message}");
    // Corner UVs need the per-vertex ones.
    let message = decode(&retag(&bytes, b"UVS0", b"XXXX"))
        .unwrap_err()
        .to_string();
    assert!(message.contains("UVS0"), "{message}");
    // An index past the table, a count that is not the triangles', a UV that is not finite.
    let mut rom = seamed_rom();
    rom.skin.corner_uvs.as_mut().unwrap().indices[7][2] = 1_000_000;
    let message = encode(&rom).unwrap_err().to_string();
    assert!(
        message.contains("triangle 7") && message.contains("UVCT"),
        "{message}"
    );
    let mut rom = seamed_rom();
    rom.skin.corner_uvs.as_mut().unwrap().indices.pop();
    let message = encode(&rom).unwrap_err().to_string();
    assert!(message.contains("UVCI"), "{message}");
    let mut rom = seamed_rom();
    rom.skin.corner_uvs.as_mut().unwrap().table[3][1] = f32::NAN;
    let message = encode(&rom).unwrap_err().to_string();
    assert!(
        message.contains("UVCT") && message.contains("not finite"),
        "{message}"
    );
}

#[test]
fn seamed_files_survive_bit_flips_without_panicking() {
    let valid = encode(&seamed_rom()).unwrap();
    let mut rng = Rng(0xc0ffee);
    for _ in 0..1500 {
        let mut bytes = valid.clone();
        let at = rng.below(bytes.len() - 4);
        bytes[at] ^= 1 << rng.below(8);
        if let Ok(rom) = decode(&with_valid_checksum(bytes)) {
            // Whatever decodes can be split without indexing out of range.
            let mesh = rom.skin.render_mesh();
            assert_eq!(mesh.triangles.len(), rom.skin.triangles.len());
        }
    }
}

/// The sample scan's atlas has a seam down the face's midline. The coarse generic model fitted
/// to the scan (the demo's ROM skin) is textured as `rom texture` does it; no skin triangle may
/// then span more of the atlas than one chart's texture map gives its size: its UV span over
/// its longest edge stays within the steepest UV-per-mm ratio of any edge inside one chart of
/// the scan itself. With one UV per vertex (before the corner UVs) the midline's triangles
/// exceed it many times over, which shows the check sees the seam.
#[test]
fn no_skin_triangle_of_the_sample_spans_the_atlas_seam() {
    use facetwin::imaging::{read_landmarks, read_surface, samples};
    use facetwin::mesh::vec3::dist;
    use facetwin::model::generic::{build, GenericOptions};
    use facetwin::register::closest::SurfaceIndex;
    use facetwin::register::fit::{fit, FitModel, FitParams, Patient};
    use facetwin::register::surface::boundary_surface;
    use facetwin::rom::seam::{skin_texture, triangle_span};

    let files = [
        samples::MEDIAPIPE_OBJ,
        samples::JAMES_OBJ,
        samples::JAMES_LJSON,
    ];
    let paths: Vec<_> = files.iter().map(|f| samples::require(f).unwrap()).collect();
    let options = GenericOptions {
        resolution: 0.35,
        ..Default::default()
    };
    let (model, _) = build(&paths[0], &options).unwrap();
    let scan = read_surface(&paths[1]).unwrap();
    let scan_landmarks = read_landmarks(&paths[2]).unwrap();
    let skin = model.mesh.node_set("skin_surface").unwrap().to_vec();
    let bone = model.mesh.node_set("bone_attached").unwrap().to_vec();
    let model_landmarks = model.landmark_set();
    let fitted = fit(
        &FitModel {
            mesh: &model.mesh,
            skin_nodes: &skin,
            bone_nodes: &bone,
            landmarks: Some(&model_landmarks),
        },
        &Patient {
            skin: &scan,
            bone: None,
            ct: None,
            landmarks: Some(&scan_landmarks),
            scanned_region: None,
        },
        &FitParams::default(),
    )
    .unwrap();
    // The ROM's skin: the skin nodes (in the scan's frame) and the boundary faces over them.
    let mut vertex_of = vec![u32::MAX; fitted.mesh.positions.len()];
    for (v, &n) in skin.iter().enumerate() {
        vertex_of[n as usize] = v as u32;
    }
    let on_skin: Vec<bool> = vertex_of.iter().map(|&v| v != u32::MAX).collect();
    let triangles: Vec<[u32; 3]> = boundary_surface(&fitted.mesh, &on_skin)
        .into_iter()
        .map(|t| t.map(|n| vertex_of[n as usize]))
        .collect();
    let points: Vec<[f64; 3]> = skin
        .iter()
        .map(|&n| fitted.mesh.positions[n as usize])
        .collect();
    let index = SurfaceIndex::new(&scan).unwrap();
    let texture = skin_texture(&scan, &index, &points, &triangles).unwrap();

    let steepest = steepest_uv_per_mm(&scan);
    let stretch = |t: [u32; 3], uvs: [[f32; 2]; 3]| {
        let [a, b, c] = t.map(|v| points[v as usize]);
        triangle_span(uvs) / dist(a, b).max(dist(b, c)).max(dist(c, a))
    };
    let corners = texture
        .corner_uvs
        .as_ref()
        .expect("the sample's skin crosses the seam");
    let mut worst_after = 0.0f64;
    let mut over_before = 0;
    for (t, ids) in triangles.iter().zip(&corners.indices) {
        let after = stretch(*t, ids.map(|i| corners.table[i as usize]));
        worst_after = worst_after.max(after);
        over_before += usize::from(stretch(*t, t.map(|v| texture.uvs[v as usize])) > steepest);
    }
    let s = &texture.seams;
    println!(
        "sample: {} skin triangles, {} charts, {} across a seam, {} corner UVs split; UV span {:.3} -> {:.3}; UV per mm: steepest in the scan {steepest:.5}, worst skin triangle {worst_after:.5} (per vertex: {over_before} triangles above it)",
        triangles.len(), s.charts, s.seam_triangles, s.split_corners, s.max_span_per_vertex, s.max_span_per_corner
    );
    assert!(s.seam_triangles > 0 && over_before > 0, "{s:?}");
    assert!(
        worst_after <= steepest,
        "a skin triangle spans {worst_after} UV per mm, the scan's charts at most {steepest}"
    );
}

/// The largest UV distance per mm along any edge inside one chart of the scan (edges shorter
/// than 1 um skipped: their ratio is rounding).
/// Each scan triangle lies in one chart, so its own edges are inside one.
fn steepest_uv_per_mm(scan: &facetwin::mesh::TriSurface) -> f64 {
    use facetwin::rom::seam::corner_uvs;
    let mut steepest = 0.0f64;
    for (t, tri) in scan.triangles.iter().enumerate() {
        let uvs = corner_uvs(scan, t).unwrap();
        for c in 0..3 {
            let (a, b) = (tri[c] as usize, tri[(c + 1) % 3] as usize);
            let length = facetwin::mesh::vec3::dist(scan.positions[a], scan.positions[b]);
            if length < 1e-3 {
                continue;
            }
            let (p, q) = (uvs[c], uvs[(c + 1) % 3]);
            let span = f64::from(p[0] - q[0]).hypot(f64::from(p[1] - q[1]));
            steepest = steepest.max(span / length);
        }
    }
    steepest
}

// ---------------------------------------------------------------------------------------------
// The stated error against fresh random inputs

/// The fixture's family with every input bent by a steep warp, `ln(1 + s / 0.02) /
/// ln(1 + 1 / 0.02)` of the input scaled to 0..1: most of the response in the first 2 % of the
/// range, as a thread takes up its pull in its first newton, so the error of a ROM is far from
/// uniform over the box.
struct SteepFamily {
    skin: facetwin::rom::Skin,
    inputs: Vec<InputSpec>,
}

impl SteepFamily {
    fn at(&self, x: &[f64]) -> Vec<f64> {
        let bent: Vec<f64> = x
            .iter()
            .zip(&self.inputs)
            .map(|(v, s)| {
                let unit = ((v - s.min) / (s.max - s.min)).clamp(0.0, 1.0);
                let warped = (unit / 0.02).ln_1p() / (1.0f64 / 0.02).ln_1p();
                s.min + warped * (s.max - s.min)
            })
            .collect();
        fixture::exact_displacement(&self.skin, &bent)
    }

    /// The largest error of `rom` over every skin node at `count` inputs drawn uniformly from
    /// the box with `seed` (as `facetwin rom validate` draws them).
    fn fresh_max_error(&self, rom: &RomFile, count: usize, seed: u64) -> f64 {
        let mut random = facetwin::rom::train::XorShift::new(seed);
        let mut evaluator = Evaluator::new(rom).unwrap();
        let mut out = vec![0.0f32; 3 * rom.vertex_count()];
        let mut worst = 0.0f64;
        for _ in 0..count {
            let x: Vec<f64> = self
                .inputs
                .iter()
                .map(|s| s.min + random.uniform() * (s.max - s.min))
                .collect();
            evaluator.evaluate(&x, &mut out).unwrap();
            for (a, b) in out.chunks_exact(3).zip(self.at(&x).chunks_exact(3)) {
                let e: f64 = (0..3).map(|c| (f64::from(a[c]) - b[c]).powi(2)).sum();
                worst = worst.max(e.sqrt());
            }
        }
        worst
    }
}

impl SnapshotSource for &SteepFamily {
    fn solve(&mut self, x: &[f64]) -> facetwin::Result<Vec<f64>> {
        Ok(self.at(x))
    }
}

impl SweepSource for &SteepFamily {
    fn sweep(
        &mut self,
        values: &[f64],
        on_state: &mut dyn FnMut(usize, Vec<f64>) -> facetwin::Result<()>,
    ) -> facetwin::Result<()> {
        for (i, &x) in values.iter().enumerate() {
            on_state(i, self.at(&[x]))?;
        }
        Ok(())
    }

    fn slope(&mut self, x: f64) -> facetwin::Result<Vec<f64>> {
        let h = 1e-6 * (self.inputs[0].max - self.inputs[0].min);
        let (above, below) = (
            self.at(&[x + h]),
            self.at(&[(x - h).max(self.inputs[0].min)]),
        );
        let step = x + h - (x - h).max(self.inputs[0].min);
        Ok(above
            .iter()
            .zip(&below)
            .map(|(a, b)| (a - b) / step)
            .collect())
    }
}

/// `count` thread forces over the fixture's ranges (the fixture's family, inputs renamed).
fn thread_forces(count: usize) -> Vec<InputSpec> {
    specs(count)
        .into_iter()
        .enumerate()
        .map(|(k, spec)| InputSpec {
            name: format!("thread{}.force", k + 1),
            ..spec
        })
        .collect()
}

/// The stated error of a trained ROM against the max over 50 fresh uniform inputs of each of
/// three seeds other than the training's: (stated, held-out figure, fresh maxima).
fn stated_and_fresh(family: &SteepFamily, rom: &RomFile) -> (f64, f64, Vec<f64>) {
    let v = &rom.header.validation;
    assert_eq!(
        v.kind,
        facetwin::rom::format::ValidationKind::LatinHypercube
    );
    assert_eq!(v.samples, 50, "the default validation set");
    assert_eq!(v.seed, Some(1));
    let fresh = [7, 8, 9]
        .map(|seed| family.fresh_max_error(rom, 50, seed))
        .to_vec();
    (v.max_error_mm, v.held_out_max_error_mm.unwrap(), fresh)
}

#[test]
fn the_stated_error_holds_on_fresh_random_inputs_of_another_seed() {
    let surface = surface(150);
    let mut checked = Vec::new();
    // One input, the sweep trainer (the default of `rom train` for one input), and three, the
    // plan trainer; both with a tolerance out of reach (the error the budget leaves is stated).
    let family = SteepFamily {
        skin: surface.skin.clone(),
        inputs: thread_forces(1),
    };
    let mut config = SweepConfig::new(family.inputs[0].clone());
    config.tolerance_mm = 1e-5;
    let dir = temp_dir("stated-one");
    let store = SnapshotStore::open(&dir, &family.inputs, &provenance()).unwrap();
    let one = train_sweep(
        &config,
        &surface,
        &provenance(),
        &store,
        &mut &family,
        |_| {},
    )
    .unwrap()
    .outcome;
    checked.push(("one input", stated_and_fresh(&family, &one.rom)));
    std::fs::remove_dir_all(&dir).unwrap();
    let family = SteepFamily {
        skin: surface.skin.clone(),
        inputs: thread_forces(3),
    };
    let mut config = TrainConfig::new(family.inputs.clone());
    config.tolerance_mm = 1e-5;
    config.max_solves = 60;
    let three = train(&config, &surface, &provenance(), None, &family).unwrap();
    checked.push(("three inputs", stated_and_fresh(&family, &three.rom)));
    for (what, (stated, held_out, fresh)) in &checked {
        eprintln!("{what}: stated {stated} mm, held out {held_out} mm, fresh {fresh:?}");
        for f in fresh {
            assert!(
                *f <= 1.5 * stated,
                "{what}: {f} mm on 50 fresh inputs, 1.5 times the stated {stated} mm exceeded"
            );
        }
    }
    // The held-out points' figure (what the files stated before) is exceeded far more.
    let worst_over_held_out = checked
        .iter()
        .flat_map(|(_, (_, held_out, fresh))| fresh.iter().map(move |f| f / held_out))
        .fold(0.0, f64::max);
    assert!(worst_over_held_out > 3.0, "{worst_over_held_out}");
}
