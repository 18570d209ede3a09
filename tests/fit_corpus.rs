#![cfg(not(target_arch = "wasm32"))]
//! The fit on a corpus the code was not tuned on: the sample CT and the sample scan, each turned,
//! shifted and scaled by seeded random similarities, stored in another voxel order, cropped,
//! resampled to other slice thicknesses and given noise, fitted without landmarks. Each variant's
//! fit must match the untransformed one's: the start's orientation within 5 degrees and its
//! scale within 5 % of the truth (the known similarity composed with the untransformed start),
//! the patient's skin to the model over the face region p95 <= 1.5 mm and max <= 3 mm, every
//! element valid, status `ok`, and for the CT the share of all bone-attached nodes inside the
//! scanned region within 2 mm of bone within 2 points of the untransformed share. A start put
//! on the wrong place by wrong landmarks must be reported `failed`.
//!
//! The model's resolution is `FACETWIN_CORPUS_RESOLUTION` (default 1, the default model). Each
//! variant prints one line of figures, and the reasons of a status other than `ok`.

use std::sync::OnceLock;

use facetwin::mesh::{FaceModel, ImageVolume, Landmarks, TriSurface, Vec3, VoxelData};
use facetwin::register::align::Similarity;
use facetwin::register::fit::checks::FitStatus;
use facetwin::register::fit::{fit, Fit, FitModel, FitParams, Patient};
use nalgebra::{Matrix3, Rotation3, Unit, Vector3};

/// Largest rotation of a random variant (degrees), and the scale range (the corpus).
const MAX_ROTATION_DEG: f64 = 30.0;
const SCALE_RANGE: (f64, f64) = (0.85, 1.15);
/// Largest shift of a random variant along each axis (mm).
const MAX_SHIFT_MM: f64 = 20.0;

fn resolution() -> f64 {
    std::env::var("FACETWIN_CORPUS_RESOLUTION")
        .ok()
        .map(|v| {
            v.parse()
                .expect("FACETWIN_CORPUS_RESOLUTION must be a number")
        })
        .unwrap_or(1.0)
}

fn model() -> &'static FaceModel {
    static MODEL: OnceLock<FaceModel> = OnceLock::new();
    MODEL.get_or_init(|| {
        use facetwin::model::generic::{build, GenericOptions};
        let obj =
            facetwin::imaging::samples::require(facetwin::imaging::samples::MEDIAPIPE_OBJ).unwrap();
        build(
            &obj,
            &GenericOptions {
                resolution: resolution(),
                ..Default::default()
            },
        )
        .unwrap()
        .0
    })
}

fn ct() -> &'static ImageVolume {
    static CT: OnceLock<ImageVolume> = OnceLock::new();
    CT.get_or_init(|| {
        let path =
            facetwin::imaging::samples::require(facetwin::imaging::samples::CRANIUM_CT).unwrap();
        facetwin::imaging::read_nifti_volume(path).unwrap()
    })
}

fn scan() -> &'static TriSurface {
    static SCAN: OnceLock<TriSurface> = OnceLock::new();
    SCAN.get_or_init(|| {
        let path =
            facetwin::imaging::samples::require(facetwin::imaging::samples::JAMES_OBJ).unwrap();
        facetwin::imaging::read_surface(path).unwrap()
    })
}

/// A small seeded generator (SplitMix64): the corpus is the same on every run.
struct Rng(u64);

impl Rng {
    fn next_f64(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next_f64()
    }
    fn gaussian(&mut self) -> f64 {
        let (u, v) = (self.next_f64().max(1e-300), self.next_f64());
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }
    /// A rotation of exactly `angle_deg` about a random axis.
    fn rotation(&mut self, angle_deg: f64) -> Matrix3<f64> {
        let axis = Vector3::new(self.gaussian(), self.gaussian(), self.gaussian());
        Rotation3::from_axis_angle(&Unit::new_normalize(axis), angle_deg.to_radians()).into_inner()
    }
}

fn similarity(rotation: Matrix3<f64>, scale: f64, translation: Vec3) -> Similarity {
    Similarity {
        rotation: std::array::from_fn(|r| std::array::from_fn(|c| rotation[(r, c)])),
        scale,
        translation,
    }
}

/// A random similarity about `centre`: rotation up to [`MAX_ROTATION_DEG`] (at least half of
/// it), scale in [`SCALE_RANGE`], shift up to [`MAX_SHIFT_MM`].
fn random_similarity(rng: &mut Rng, centre: Vec3) -> Similarity {
    let angle = rng.uniform(MAX_ROTATION_DEG / 2.0, MAX_ROTATION_DEG);
    let rotation = rng.rotation(angle);
    let scale = rng.uniform(SCALE_RANGE.0, SCALE_RANGE.1);
    let shift: Vec3 = std::array::from_fn(|_| rng.uniform(-MAX_SHIFT_MM, MAX_SHIFT_MM));
    // x -> s R (x - c) + c + shift
    let rc = rotation * Vector3::from(centre) * scale;
    similarity(
        rotation,
        scale,
        std::array::from_fn(|a| centre[a] - rc[a] + shift[a]),
    )
}

fn volume_centre(v: &ImageVolume) -> Vec3 {
    v.voxel_to_world(v.dims.map(|d| (d as f64 - 1.0) / 2.0))
}

/// The same voxels placed by `truth` after the volume's own affine: a head turned, shifted and
/// scaled in the scanner, with its frame declared exactly.
fn moved(v: &ImageVolume, truth: &Similarity) -> ImageVolume {
    let m = Matrix3::from_fn(|r, c| truth.scale * truth.rotation[r][c]);
    let mut affine = v.affine;
    for (r, row) in affine.iter_mut().take(3).enumerate() {
        *row = std::array::from_fn(|c| {
            (0..3).map(|k| m[(r, k)] * v.affine[k][c]).sum::<f64>()
                + if c == 3 { truth.translation[r] } else { 0.0 }
        });
    }
    ImageVolume::new(v.dims, affine, v.data.clone()).unwrap()
}

/// The voxels stored in the other order of the first two axes (LPS-like storage: i and j
/// reversed), the affine changed so that every voxel keeps its place.
fn reversed_in_plane(v: &ImageVolume) -> ImageVolume {
    let [nx, ny, nz] = v.dims;
    let data: Vec<f32> = (0..nz)
        .flat_map(|k| (0..ny).flat_map(move |j| (0..nx).map(move |i| (i, j, k))))
        .map(|(i, j, k)| v.value(nx - 1 - i, ny - 1 - j, k, 0))
        .collect();
    let mut affine = v.affine;
    for row in affine.iter_mut().take(3) {
        row[3] += row[0] * (nx - 1) as f64 + row[1] * (ny - 1) as f64;
        row[0] = -row[0];
        row[1] = -row[1];
    }
    ImageVolume::new(v.dims, affine, VoxelData::F32(data)).unwrap()
}

/// The volume resampled to slices `thickness` mm apart over the same extent: each new slice the
/// mean of the old volume over its slab (trilinear samples 0.25 mm apart), as a scanner
/// reconstructs a thicker slice.
fn reslice(v: &ImageVolume, thickness: f64) -> ImageVolume {
    let [nx, ny, nz] = v.dims;
    let dz = v.spacing[2];
    let extent = (nz - 1) as f64 * dz;
    let count = (extent / thickness).floor() as usize + 1;
    let sub = ((thickness / 0.25).ceil() as usize).max(1);
    let mut data = Vec::with_capacity(nx * ny * count);
    for k in 0..count {
        for j in 0..ny {
            for i in 0..nx {
                let mut sum = 0.0;
                let mut n = 0;
                for s in 0..sub {
                    let z =
                        k as f64 * thickness + thickness * ((s as f64 + 0.5) / sub as f64 - 0.5);
                    if let Some(value) = v.sample_voxel([i as f64, j as f64, z / dz], 0) {
                        sum += value;
                        n += 1;
                    }
                }
                data.push(if n > 0 {
                    (sum / n as f64) as f32
                } else {
                    -1000.0
                });
            }
        }
    }
    let mut affine = v.affine;
    for row in affine.iter_mut().take(3) {
        row[2] *= thickness / dz;
    }
    ImageVolume::new([nx, ny, count], affine, VoxelData::F32(data)).unwrap()
}

/// The slices `keep` of the volume (a scan that stops lower or starts higher).
fn cropped(v: &ImageVolume, keep: std::ops::Range<usize>) -> ImageVolume {
    let [nx, ny, _] = v.dims;
    let data: Vec<f32> = keep
        .clone()
        .flat_map(|k| (0..ny).flat_map(move |j| (0..nx).map(move |i| (i, j, k))))
        .map(|(i, j, k)| v.value(i, j, k, 0))
        .collect();
    let mut affine = v.affine;
    for row in affine.iter_mut().take(3) {
        row[3] += row[2] * keep.start as f64;
    }
    ImageVolume::new([nx, ny, keep.len()], affine, VoxelData::F32(data)).unwrap()
}

/// The in-plane voxel size times `factor`, about the grid's origin.
fn rescaled_in_plane(v: &ImageVolume, factor: f64) -> ImageVolume {
    let mut affine = v.affine;
    for row in affine.iter_mut().take(3) {
        row[0] *= factor;
        row[1] *= factor;
    }
    ImageVolume::new(v.dims, affine, v.data.clone()).unwrap()
}

/// Gaussian noise of `sigma` HU on every voxel.
fn noisy(v: &ImageVolume, sigma: f64, rng: &mut Rng) -> ImageVolume {
    let data: Vec<f32> = (0..v.voxel_count())
        .map(|n| v.data.get(n) + (sigma * rng.gaussian()) as f32)
        .collect();
    ImageVolume::new(v.dims, v.affine, VoxelData::F32(data)).unwrap()
}

/// The volume turned by `truth` about its centre and resampled on its own grid (a head tilted
/// in a scanner whose axes are the grid's); air where the turned volume does not reach.
fn resampled_turn(v: &ImageVolume, truth: &Similarity) -> ImageVolume {
    let back = truth.inverse();
    let [nx, ny, nz] = v.dims;
    let data: Vec<f32> = (0..nz)
        .flat_map(|k| (0..ny).flat_map(move |j| (0..nx).map(move |i| (i, j, k))))
        .map(|(i, j, k)| {
            let x = v.voxel_to_world([i as f64, j as f64, k as f64]);
            v.sample_world(back.apply(x), 0).unwrap_or(-1000.0) as f32
        })
        .collect();
    ImageVolume::new(v.dims, v.affine, VoxelData::F32(data)).unwrap()
}

fn fit_ct(volume: &ImageVolume, landmarks: Option<&Landmarks>) -> Fit {
    let ct = facetwin::app::fit::ct_patient_of(volume).unwrap();
    fit_patient(
        &Patient {
            skin: &ct.skin,
            bone: Some(&ct.bone),
            ct: Some(&ct.volume),
            landmarks,
            scanned_region: Some(ct.region),
        },
        landmarks.is_some(),
    )
}

fn fit_patient(patient: &Patient, with_landmarks: bool) -> Fit {
    let m = model();
    let skin = m.mesh.node_set("skin_surface").unwrap().to_vec();
    let bone = m.mesh.node_set("bone_attached").unwrap().to_vec();
    let landmarks = m.landmark_set();
    let result = fit(
        &FitModel {
            mesh: &m.mesh,
            skin_nodes: &skin,
            bone_nodes: &bone,
            landmarks: Some(&landmarks),
        },
        patient,
        &FitParams::default(),
    );
    match result {
        Ok(f) => f,
        Err(e) if with_landmarks => panic!("the fit with landmarks failed: {e}"),
        Err(e) => panic!("the fit without landmarks failed: {e}"),
    }
}

/// One variant's figures against the reference fit.
struct Figures {
    angle_deg: f64,
    scale_ratio: f64,
    skin_p95: f64,
    skin_max: f64,
    bone_share: Option<f64>,
    node_p95: f64,
    node_max: f64,
    status: FitStatus,
    reasons: Vec<String>,
    /// The automatic landmarks the start did not use against the fitted model's: median and max
    /// (mm), and how many.
    auto_held_out: Option<(f64, f64, usize)>,
    valid: bool,
    seconds: f64,
}

fn rotation_of(s: &Similarity) -> Matrix3<f64> {
    Matrix3::from_fn(|r, c| s.rotation[r][c])
}

/// `fitted` (a variant moved by `truth`) against `reference` (the untransformed fit).
fn figures(fitted: &Fit, reference: &Fit, truth: &Similarity) -> Figures {
    let start = |f: &Fit| {
        f.report
            .start_transform
            .as_ref()
            .expect("a fit without landmarks reports its start")
            .transform
    };
    let expected = truth.compose(&start(reference));
    let got = start(fitted);
    let angle_deg = facetwin::register::orientation::angle_between_deg(
        &rotation_of(&expected),
        &rotation_of(&got),
    );
    let back = truth.inverse();
    let mut node: Vec<f64> = fitted
        .mesh
        .positions
        .iter()
        .zip(&reference.mesh.positions)
        .map(|(p, q)| {
            let p = back.apply(*p);
            (0..3).map(|a| (p[a] - q[a]).powi(2)).sum::<f64>().sqrt()
        })
        .collect();
    node.sort_by(f64::total_cmp);
    let r = &fitted.report;
    let skin = &r.patient_skin_to_model.as_ref().unwrap().distance_mm;
    Figures {
        angle_deg,
        scale_ratio: got.scale / expected.scale,
        skin_p95: skin.p95,
        skin_max: skin.max,
        bone_share: r.bone_within_2mm_percent_counting_no_bone_shown,
        node_p95: node[(0.95 * (node.len() - 1) as f64).round() as usize],
        node_max: node.last().copied().unwrap_or(0.0),
        status: r.status,
        reasons: r.status_reasons.clone(),
        auto_held_out: r
            .automatic_landmarks_to_model
            .as_ref()
            .and_then(|a| Some((a.held_out_median_mm?, a.held_out_max_mm?, a.held_out_count))),
        valid: r.jacobian_after_repair.non_positive == 0,
        seconds: r.seconds,
    }
}

/// Prints the line and returns what misses the targets.
fn check(name: &str, f: &Figures, reference_bone: Option<f64>) -> Vec<String> {
    println!(
        "{name:<28} angle {:5.2} deg  scale {:6.4}  skin p95 {:5.2} max {:5.2} mm  bone {}  nodes p95 {:5.2} max {:5.2} mm  {:?}  {:5.1} s",
        f.angle_deg,
        f.scale_ratio,
        f.skin_p95,
        f.skin_max,
        f.bone_share.map_or("-".into(), |b| format!("{b:5.1} %")),
        f.node_p95,
        f.node_max,
        f.status,
        f.seconds
    );
    if let Some((median, max, count)) = f.auto_held_out {
        println!(
            "{name:<28} automatic landmarks not used by the start ({count}) to the fitted model's: median {median:.2}, max {max:.2} mm"
        );
    }
    let mut misses = Vec::new();
    let mut miss = |ok: bool, what: String| {
        if !ok {
            misses.push(format!("{name}: {what}"));
        }
    };
    miss(
        f.angle_deg <= 5.0,
        format!("orientation {:.2} deg off", f.angle_deg),
    );
    miss(
        (f.scale_ratio - 1.0).abs() <= 0.05,
        format!("scale {:.4} of the truth", f.scale_ratio),
    );
    miss(f.skin_p95 <= 1.5, format!("skin p95 {:.2} mm", f.skin_p95));
    miss(f.skin_max <= 3.0, format!("skin max {:.2} mm", f.skin_max));
    miss(f.valid, "an inverted element".into());
    miss(
        f.status == FitStatus::Ok,
        format!("status {:?}: {:?}", f.status, f.reasons),
    );
    if let (Some(b), Some(r)) = (f.bone_share, reference_bone) {
        miss(
            (b - r).abs() <= 2.0,
            format!("bone share {b:.1} % vs {r:.1} %"),
        );
    }
    misses
}

/// The CT corpus: the sample CT as it is (the reference) and its variants.
#[test]
fn the_ct_corpus_fits_like_the_ct() {
    let ct = ct();
    let reference = fit_ct(ct, None);
    let identity = Similarity::identity();
    let base = figures(&reference, &reference, &identity);
    let mut misses = check("ct as it is", &base, base.bone_share);
    let reference_bone = base.bone_share;
    let centre = volume_centre(ct);
    let mut rng = Rng(24);
    let mut variants: Vec<(String, ImageVolume, Similarity)> = Vec::new();
    for n in 0..2 {
        let truth = random_similarity(&mut rng, centre);
        variants.push((format!("moved {n}"), moved(ct, &truth), truth));
    }
    let turn = random_similarity(&mut rng, centre);
    let turn = Similarity { scale: 1.0, ..turn };
    variants.push(("turned, resampled".into(), resampled_turn(ct, &turn), turn));
    variants.push((
        "i, j reversed (LPS order)".into(),
        reversed_in_plane(ct),
        identity,
    ));
    for thickness in [0.5, 1.25, 3.0] {
        variants.push((
            format!("{thickness} mm slices"),
            reslice(ct, thickness),
            identity,
        ));
    }
    let nz = ct.dims[2];
    let top_cut = (30.0 / ct.spacing[2]).round() as usize;
    variants.push((
        "no scalp top (30 mm)".into(),
        cropped(ct, 0..nz - top_cut),
        identity,
    ));
    let bottom_cut = (10.0 / ct.spacing[2]).round() as usize;
    variants.push((
        "lower face cut 10 mm more".into(),
        cropped(ct, bottom_cut..nz),
        identity,
    ));
    variants.push(("noise 25 HU".into(), noisy(ct, 25.0, &mut rng), identity));
    for (name, volume, truth) in &variants {
        let fitted = fit_ct(volume, None);
        misses.extend(check(
            name,
            &figures(&fitted, &reference, truth),
            reference_bone,
        ));
    }
    // The voxel size rounded in its eighth digit (as a fetched copy stores it): the same model.
    let rounded = rescaled_in_plane(ct, 0.95703119 / 0.95703125);
    let f = figures(&fit_ct(&rounded, None), &reference, &identity);
    misses.extend(check("voxel size -6e-8 mm", &f, reference_bone));
    if f.node_p95 > 0.05 {
        misses.push(format!(
            "voxel size -6e-8 mm: nodes moved {:.3} mm (p95)",
            f.node_p95
        ));
    }
    assert!(misses.is_empty(), "targets missed:\n{}", misses.join("\n"));
}

fn transformed(surface: &TriSurface, truth: &Similarity) -> TriSurface {
    TriSurface {
        positions: surface.positions.iter().map(|&p| truth.apply(p)).collect(),
        ..surface.clone()
    }
}

fn fit_scan(surface: &TriSurface, landmarks: Option<&Landmarks>) -> Fit {
    fit_patient(
        &Patient {
            skin: surface,
            bone: None,
            ct: None,
            landmarks,
            scanned_region: None,
        },
        landmarks.is_some(),
    )
}

/// The scan corpus: the sample scan without its landmarks, as it is and moved by seeded random
/// similarities and the axis changes of an LPS frame and of a camera looking down its z axis.
#[test]
fn the_scan_corpus_fits_like_the_scan() {
    let scan = scan();
    let reference = fit_scan(scan, None);
    let identity = Similarity::identity();
    let base = figures(&reference, &reference, &identity);
    let mut misses = check("scan as it is", &base, None);
    misses.extend(held_out_landmarks("scan as it is", &reference, &identity));
    let (lo, hi) = bounds(&scan.positions);
    let centre: Vec3 = std::array::from_fn(|a| (lo[a] + hi[a]) / 2.0);
    let mut rng = Rng(7);
    let mut variants: Vec<(String, Similarity)> = (0..3)
        .map(|n| (format!("moved {n}"), random_similarity(&mut rng, centre)))
        .collect();
    let lps = Matrix3::from_diagonal(&Vector3::new(-1.0, -1.0, 1.0));
    variants.push(("x, y negated (LPS)".into(), similarity(lps, 1.0, [0.0; 3])));
    for (name, truth) in &variants {
        let fitted = fit_scan(&transformed(scan, truth), None);
        misses.extend(check(name, &figures(&fitted, &reference, truth), None));
        misses.extend(held_out_landmarks(name, &fitted, truth));
    }
    assert!(misses.is_empty(), "targets missed:\n{}", misses.join("\n"));
}

/// iBUG-68 points 1 to 17 trace the jaw's outline as a camera saw it (the silhouette, which
/// moves over the skin as the head turns), not anatomical points: left out of the held-out
/// landmarks.
fn is_jaw_contour(name: &str) -> bool {
    name.strip_prefix("ibug_")
        .and_then(|n| n.parse::<u32>().ok())
        .is_some_and(|n| n <= 17)
}

/// The scan's 51 inner given landmarks, which the fit without landmarks did not use, against the
/// fitted model's landmarks of the same names (mapped back by `truth`): how far the fit slid
/// along the skin, which its skin distances cannot show. Prints the median, p90, max and the
/// worst five; misses when the median is above 5 mm or the largest above 15 mm (a face slid by
/// half an eye's width, or a feature put on its neighbour). The 3 mm median is the
/// automatic landmarks' target, not this one's.
fn held_out_landmarks(name: &str, fitted: &Fit, truth: &Similarity) -> Vec<String> {
    let path =
        facetwin::imaging::samples::require(facetwin::imaging::samples::JAMES_LJSON).unwrap();
    let given: Landmarks = facetwin::imaging::read_landmarks(path).unwrap();
    let back = truth.inverse();
    let mut named: Vec<(f64, &str)> = given
        .names
        .iter()
        .zip(&given.positions)
        .filter(|(n, _)| !is_jaw_contour(n))
        .filter_map(|(n, p)| {
            let node = model().landmarks.get(n)?.node as usize;
            let q = back.apply(fitted.mesh.positions[node]);
            Some((
                (0..3).map(|a| (p[a] - q[a]).powi(2)).sum::<f64>().sqrt(),
                n.as_str(),
            ))
        })
        .collect();
    named.sort_by(|a, b| a.0.total_cmp(&b.0));
    let worst: Vec<String> = named
        .iter()
        .rev()
        .take(5)
        .map(|(d, n)| format!("{n} {d:.1}"))
        .collect();
    let d: Vec<f64> = named.iter().map(|x| x.0).collect();
    assert!(
        d.len() >= 50,
        "only {} of the given landmarks are on the model",
        d.len()
    );
    let at = |q: f64| d[(q * (d.len() - 1) as f64).round() as usize];
    let (median, p90, max) = (at(0.5), at(0.9), at(1.0));
    println!(
        "{name:<28} held-out landmarks ({}): median {median:.2}, p90 {p90:.2}, max {max:.2} mm; worst {worst:?}",
        d.len()
    );
    let mut misses = Vec::new();
    if median > 5.0 || max > 15.0 {
        misses.push(format!(
            "{name}: held-out landmarks median {median:.2} mm, max {max:.2} mm"
        ));
    }
    misses
}

fn bounds(points: &[Vec3]) -> (Vec3, Vec3) {
    points.iter().fold(
        ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]),
        |(lo, hi), p| {
            (
                std::array::from_fn(|a| lo[a].min(p[a])),
                std::array::from_fn(|a| hi[a].max(p[a])),
            )
        },
    )
}

/// The sample scan's landmarks turned 90 degrees about the vertical through their centre: a
/// landmark file of another pose or a wrong frame. The fit follows them onto the side of the
/// face and must say `failed`.
#[test]
fn landmarks_that_put_the_face_on_the_side_are_reported_failed() {
    let path =
        facetwin::imaging::samples::require(facetwin::imaging::samples::JAMES_LJSON).unwrap();
    let given: Landmarks = facetwin::imaging::read_landmarks(path).unwrap();
    let (lo, hi) = bounds(&given.positions);
    let centre: Vec3 = std::array::from_fn(|a| (lo[a] + hi[a]) / 2.0);
    let turn = Rotation3::from_axis_angle(&Vector3::y_axis(), 90f64.to_radians()).into_inner();
    let rc = turn * Vector3::from(centre);
    let wrong = similarity(turn, 1.0, std::array::from_fn(|a| centre[a] - rc[a]));
    let wrong_landmarks = Landmarks {
        names: given.names.clone(),
        positions: given.positions.iter().map(|&p| wrong.apply(p)).collect(),
    };
    let fitted = fit_scan(scan(), Some(&wrong_landmarks));
    let r = &fitted.report;
    println!(
        "wrong landmarks: {:?} {:?}; {:?}",
        r.status, r.status_reasons, r.stage_seconds
    );
    assert_eq!(r.status, FitStatus::Failed, "{:?}", r.status_reasons);
    assert!(!r.status_reasons.is_empty());
}
