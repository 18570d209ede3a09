#![cfg(not(target_arch = "wasm32"))]
//! The global start without landmarks on a real face it was not tuned on in any one pose: the
//! sample scan (menpo3d's james, y up and z out of the face, a camera's frame) without its
//! landmarks, turned, shifted and scaled by seeded random similarities and by the cube group's
//! axis changes, must give the same start as the scan as it is (the known similarity composed
//! with it), and that start must agree with the one its 68 landmarks give. A start forced 90
//! degrees off must score clearly worse. A coarse generic model (resolution 0.5) keeps it fast.

use std::path::PathBuf;
use std::sync::OnceLock;

use facetwin::mesh::{FaceModel, Landmarks, TriSurface};
use facetwin::register::align::{fit_similarity, Similarity};
use facetwin::register::closest::SurfaceIndex;
use facetwin::register::orientation::{
    angle_between_deg, fit_and_score, surface_start, ModelFace, PatientSkin,
};
use nalgebra::{Matrix3, Rotation3, Unit, Vector3};

fn sample_data(file: &str) -> PathBuf {
    facetwin::imaging::samples::require(file).unwrap()
}

/// The coarse generic model, built once per test binary.
fn model() -> &'static FaceModel {
    static MODEL: OnceLock<FaceModel> = OnceLock::new();
    MODEL.get_or_init(|| {
        use facetwin::model::generic::{build, GenericOptions};
        build(
            &sample_data(facetwin::imaging::samples::MEDIAPIPE_OBJ),
            &GenericOptions {
                resolution: 0.5,
                ..Default::default()
            },
        )
        .unwrap()
        .0
    })
}

fn face() -> &'static ModelFace {
    static FACE: OnceLock<ModelFace> = OnceLock::new();
    FACE.get_or_init(|| {
        let m = model();
        ModelFace::new(&m.mesh, m.mesh.node_set("skin_surface").unwrap()).unwrap()
    })
}

fn scan() -> &'static TriSurface {
    static SCAN: OnceLock<TriSurface> = OnceLock::new();
    SCAN.get_or_init(|| {
        facetwin::imaging::read_surface(sample_data(facetwin::imaging::samples::JAMES_OBJ)).unwrap()
    })
}

/// The start the scan's 68 landmarks give (the model's landmarks onto the scan's, similarity).
fn landmark_start() -> Similarity {
    let scan_landmarks: Landmarks =
        facetwin::imaging::read_landmarks(sample_data(facetwin::imaging::samples::JAMES_LJSON))
            .unwrap();
    let model_landmarks = model().landmark_set();
    let mut src = Vec::new();
    let mut dst = Vec::new();
    for (name, p) in model_landmarks.names.iter().zip(&model_landmarks.positions) {
        if let Some(q) = scan_landmarks.get(name) {
            src.push(*p);
            dst.push(q);
        }
    }
    assert_eq!(src.len(), 68, "the scan and the model share 68 landmarks");
    fit_similarity(&src, &dst, true).unwrap()
}

fn matrix(s: &Similarity) -> Matrix3<f64> {
    Matrix3::from_fn(|i, j| s.rotation[i][j])
}

/// The surface start on `surface` without landmarks.
fn start_on(surface: &TriSurface) -> (facetwin::register::align::IcpOutcome, f64) {
    let index = SurfaceIndex::new(surface).unwrap();
    let patient = PatientSkin::new(&surface.positions, &index, None);
    let clock = std::time::Instant::now();
    let outcome = surface_start(face(), &patient).unwrap();
    (outcome, clock.elapsed().as_secs_f64())
}

fn moved(surface: &TriSurface, by: &Similarity) -> TriSurface {
    let mut out = surface.clone();
    for p in &mut out.positions {
        *p = by.apply(*p);
    }
    out
}

/// Rotation error (degrees) and scale ratio of `got` against `want`.
fn error(got: &Similarity, want: &Similarity) -> (f64, f64) {
    (
        angle_between_deg(&matrix(got), &matrix(want)),
        got.scale / want.scale,
    )
}

/// SplitMix64, so that the corpus is the same on every run.
struct Rng(u64);

impl Rng {
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        lo + (hi - lo) * (z >> 11) as f64 / (1u64 << 53) as f64
    }

    /// A rotation of up to `max_deg` about a random axis, a shift of up to `max_mm` along a
    /// random direction and a scale in `scales`.
    fn similarity(&mut self, max_deg: f64, max_mm: f64, scales: (f64, f64)) -> Similarity {
        let unit = |rng: &mut Rng| loop {
            let v = Vector3::new(
                rng.uniform(-1.0, 1.0),
                rng.uniform(-1.0, 1.0),
                rng.uniform(-1.0, 1.0),
            );
            let n = v.norm();
            if n > 0.1 && n <= 1.0 {
                return v / n;
            }
        };
        let axis = unit(self);
        let angle = self.uniform(0.0, max_deg).to_radians();
        let shift = unit(self) * self.uniform(0.0, max_mm);
        let r = Rotation3::from_axis_angle(&Unit::new_normalize(axis), angle);
        Similarity {
            rotation: rows(r.matrix()),
            scale: self.uniform(scales.0, scales.1),
            translation: [shift[0], shift[1], shift[2]],
        }
    }
}

fn rows(m: &Matrix3<f64>) -> [[f64; 3]; 3] {
    [0, 1, 2].map(|i| [m[(i, 0)], m[(i, 1)], m[(i, 2)]])
}

fn about(axis: Vector3<f64>, deg: f64) -> Matrix3<f64> {
    *Rotation3::from_axis_angle(&Unit::new_normalize(axis), deg.to_radians()).matrix()
}

#[test]
fn the_landmark_free_start_on_the_scan_matches_its_landmarks() {
    let reference = landmark_start();
    let (outcome, seconds) = start_on(scan());
    let (angle, scale) = error(&outcome.transform, &reference);
    let search = outcome.search.as_ref().unwrap();
    println!(
        "as scanned: {angle:.2} deg, scale ratio {scale:.4}, {seconds:.2} s, {:?}",
        search
    );
    // The two starts are different estimates (68 landmarks, some off the surface, against the
    // whole face's surface): they agree within a few degrees and percent.
    assert!(angle < 8.0, "{angle:.2} deg from the landmarks' start");
    assert!(
        (scale - 1.0).abs() < 0.10,
        "scale {scale:.4} of the landmarks'"
    );
    assert!(search.orientation_certain, "{search:?}");
}

#[test]
fn the_start_follows_the_scan_under_random_similarities_and_axis_changes() {
    let (base, _) = start_on(scan());
    let reference = landmark_start();
    let mut rng = Rng(20_261_224);
    let mut cases: Vec<(String, Similarity)> = (0..8)
        .map(|i| {
            (
                format!("random {i}"),
                rng.similarity(30.0, 100.0, (0.85, 1.15)),
            )
        })
        .collect();
    for (name, axis, deg) in [
        ("90 about x", Vector3::x(), 90.0),
        ("90 about y", Vector3::y(), 90.0),
        ("-90 about z", Vector3::z(), -90.0),
        ("180 about y", Vector3::y(), 180.0),
        ("180 about x", Vector3::x(), 180.0),
        ("120 about (1,1,1)", Vector3::new(1.0, 1.0, 1.0), 120.0),
    ] {
        let mut s = rng.similarity(20.0, 100.0, (0.85, 1.15));
        s.rotation = rows(&(matrix(&s) * about(axis, deg)));
        cases.push((name.to_string(), s));
    }
    let mut worst = (0.0f64, 0.0f64, f64::INFINITY);
    for (name, by) in &cases {
        let (outcome, seconds) = start_on(&moved(scan(), by));
        let (angle, scale) = error(&outcome.transform, &by.compose(&base.transform));
        let (to_ref, ref_scale) = error(&outcome.transform, &by.compose(&reference));
        let s = outcome.search.as_ref().unwrap();
        println!(
            "{name}: {angle:.2} deg, scale {scale:.4} (vs landmarks {to_ref:.2} deg, {ref_scale:.4}); {seconds:.2} s; p95 {:.2} runner-up {:?} at {:?} deg, certain {}",
            s.two_way_face_mm.p95,
            s.runner_up_two_way_face_mm.map(|u| u.p95),
            s.runner_up_angle_deg,
            s.orientation_certain
        );
        let gap = s.runner_up_two_way_face_mm.unwrap().p95 / s.two_way_face_mm.p95;
        worst = (
            worst.0.max(angle),
            worst.1.max((scale - 1.0).abs()),
            worst.2.min(gap),
        );
        assert!(s.orientation_certain, "{name}: {s:?}");
        assert!(
            angle < 1.0,
            "{name}: {angle:.2} deg from the scan's own start"
        );
        assert!((scale - 1.0).abs() < 0.015, "{name}: scale {scale:.4}");
    }
    println!(
        "worst: {:.2} deg, scale {:.4}, runner-up / best two-way p95 at least {:.2}",
        worst.0, worst.1, worst.2
    );
}

#[test]
fn a_start_90_degrees_off_scores_clearly_worse() {
    let index = SurfaceIndex::new(scan()).unwrap();
    let patient = PatientSkin::new(&scan().positions, &index, None);
    let reference = landmark_start();
    let (right, right_score) = fit_and_score(face(), &patient, reference).unwrap().unwrap();
    for (name, axis) in [
        ("about the vertical", Vector3::y()),
        ("about the face's normal", Vector3::z()),
        ("about the ear axis", Vector3::x()),
    ] {
        let turned = Similarity {
            rotation: rows(&(matrix(&reference) * about(axis, 90.0))),
            ..reference
        };
        let (wrong, wrong_score) = fit_and_score(face(), &patient, turned).unwrap().unwrap();
        let off = angle_between_deg(&matrix(&wrong.transform), &matrix(&right.transform));
        println!(
            "{name}: right {:.2} mm, wrong {:.2} mm ({:.1}x; {wrong_score:?}), ICP ended {off:.1} deg from right, scale {:.3}",
            right_score.p95,
            wrong_score.p95,
            wrong_score.p95 / right_score.p95,
            wrong.transform.scale
        );
        assert!(off > 30.0, "{name}: ICP found its way back ({off:.1} deg)");
        assert!(
            wrong_score.p95 > 3.0 * right_score.p95,
            "{name}: wrong {:.2} mm vs right {:.2} mm",
            wrong_score.p95,
            right_score.p95
        );
    }
}

/// The CT's skin (-300 HU, the largest piece) and scanned region, without the cut planes' caps
/// (the skin vertices outside the region dropped), so that it can be turned like a tilted head.
fn ct_skin() -> (TriSurface, facetwin::mesh::ScannedRegion) {
    let volume =
        facetwin::imaging::read_nifti_volume(sample_data(facetwin::imaging::samples::CRANIUM_CT))
            .unwrap();
    let ct = facetwin::app::fit::ct_patient_of(&volume).unwrap();
    let inside = |p: &facetwin::mesh::Vec3| ct.region.contains(*p);
    let skin = TriSurface {
        positions: ct.skin.positions.clone(),
        triangles: ct
            .skin
            .triangles
            .iter()
            .copied()
            .filter(|t| t.iter().all(|&v| inside(&ct.skin.positions[v as usize])))
            .collect(),
        ..Default::default()
    };
    (skin, ct.region)
}

/// An axis-aligned region.
fn box_region(
    (lo, hi): (facetwin::mesh::Vec3, facetwin::mesh::Vec3),
) -> facetwin::mesh::ScannedRegion {
    facetwin::mesh::ScannedRegion::from_box(lo, hi)
}

/// The bounding box of a surface's vertices used by its triangles.
fn used_bounds(surface: &TriSurface) -> (facetwin::mesh::Vec3, facetwin::mesh::Vec3) {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for t in &surface.triangles {
        for &v in t {
            let p = surface.positions[v as usize];
            for a in 0..3 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
    }
    (lo, hi)
}

/// The CT's start (declared frame RAS) as it is and with the head turned 20 degrees in the
/// scanner (nodding, turning, tilting) and shifted: the multi-start around the declared
/// orientation must follow the turn.
#[test]
fn the_ct_start_follows_a_head_turned_20_degrees() {
    use facetwin::register::align::MODEL_TO_RAS;
    use facetwin::register::orientation::volume_start;
    let (skin, region) = ct_skin();
    let start_of = |surface: &TriSurface, region| {
        let index = SurfaceIndex::new(surface).unwrap();
        let patient = PatientSkin::new(&surface.positions, &index, Some(region));
        let clock = std::time::Instant::now();
        let outcome = volume_start(face(), &patient, MODEL_TO_RAS).unwrap();
        (outcome, clock.elapsed().as_secs_f64())
    };
    let (base, seconds) = start_of(&skin, region);
    let s = base.search.as_ref().unwrap();
    println!(
        "CT as is: scale {:.3}, {seconds:.2} s, {s:?}",
        base.transform.scale
    );
    assert!(s.orientation_certain, "{s:?}");
    let (lo, hi) = used_bounds(&skin);
    let centre: Vector3<f64> = (Vector3::from(lo) + Vector3::from(hi)) / 2.0;
    for (name, axis) in [
        ("nodding (about R-L)", Vector3::x()),
        ("turning (about S-I)", Vector3::z()),
        ("tilting (about A-P)", Vector3::y()),
    ] {
        let r = about(axis, 20.0);
        let t = centre - r * centre + Vector3::new(5.0, -8.0, 6.0);
        let by = Similarity {
            rotation: rows(&r),
            scale: 1.0,
            translation: [t[0], t[1], t[2]],
        };
        let turned = moved(&skin, &by);
        let (outcome, seconds) = start_of(&turned, box_region(used_bounds(&turned)));
        let (angle, scale) = error(&outcome.transform, &by.compose(&base.transform));
        let s = outcome.search.as_ref().unwrap();
        println!(
            "CT {name}: {angle:.2} deg, scale {scale:.4} from the turned start; {seconds:.2} s; from declared {:?} deg; p95 {:.2}, runner-up {:?}, certain {}",
            s.angle_from_declared_frame_deg,
            s.two_way_face_mm.p95,
            s.runner_up_two_way_face_mm.map(|u| u.p95),
            s.orientation_certain
        );
        assert!(s.orientation_certain, "{name}: {s:?}");
        assert!(angle < 8.0, "{name}: {angle:.2} deg from the turned start");
        assert!((scale - 1.0).abs() < 0.02, "{name}: scale {scale:.4}");
    }
}
