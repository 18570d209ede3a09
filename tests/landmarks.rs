#![cfg(not(target_arch = "wasm32"))]
//! Automatic facial landmarks on real skin: on the sample scan (menpo3d's james) without its
//! landmarks they must lie within 3 mm (median) of the scan's own 68 iBUG landmarks (their
//! counterparts, `IBUG_COUNTERPARTS`), and follow the scan when it is turned (up to 30 degrees),
//! shifted and scaled (0.85 to 1.15). On the sample CT's skin, which has no given landmarks, they
//! must be anatomically plausible. A coarse generic model (resolution 0.5) keeps it fast.

use std::path::PathBuf;
use std::sync::OnceLock;

use facetwin::mesh::{FaceModel, Landmarks, TriSurface, Vec3};
use facetwin::register::align::Similarity;
use facetwin::register::closest::SurfaceIndex;
use facetwin::register::landmarks::{
    detect, AutoLandmarks, ModelLandmarks, CONFIDENT, IBUG_COUNTERPARTS,
};
use facetwin::register::orientation::{surface_start, volume_start, ModelFace, PatientSkin};
use nalgebra::{Rotation3, Unit, Vector3};

fn sample_data(file: &str) -> PathBuf {
    facetwin::imaging::samples::require(file).unwrap()
}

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

fn model_skin() -> &'static TriSurface {
    static SKIN: OnceLock<TriSurface> = OnceLock::new();
    SKIN.get_or_init(|| {
        let m = model();
        ModelLandmarks::skin_of(&m.mesh, m.mesh.node_set("skin_surface").unwrap())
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

/// The scan's given landmarks, as the counterparts of the automatic ones.
fn given() -> Vec<(&'static str, Vec3)> {
    let ibug: Landmarks =
        facetwin::imaging::read_landmarks(sample_data(facetwin::imaging::samples::JAMES_LJSON))
            .unwrap();
    IBUG_COUNTERPARTS
        .iter()
        .map(|(name, points)| {
            let mut p = [0.0; 3];
            for q in points.iter() {
                let q = ibug.get(q).unwrap_or_else(|| panic!("the scan has no {q}"));
                for a in 0..3 {
                    p[a] += q[a] / points.len() as f64;
                }
            }
            (*name, p)
        })
        .collect()
}

/// The landmarks detected on a surface without landmarks, and the seconds of the start's search
/// and of the detection.
fn detect_on(surface: &TriSurface) -> (AutoLandmarks, f64, f64) {
    let (auto, search, seconds, _) = detect_with_start(surface);
    (auto, search, seconds)
}

fn detect_with_start(surface: &TriSurface) -> (AutoLandmarks, f64, f64, Similarity) {
    let index = SurfaceIndex::new(surface).unwrap();
    let patient = PatientSkin::new(&surface.positions, &index, None);
    let clock = std::time::Instant::now();
    let start = surface_start(face(), &patient).unwrap();
    let search = clock.elapsed().as_secs_f64();
    let model_landmarks = model().landmark_set();
    let m = ModelLandmarks {
        landmarks: &model_landmarks,
        skin: model_skin(),
    };
    let auto = detect(&m, &index, None, &start.transform).unwrap();
    let seconds = auto.seconds;
    (auto, search, seconds, start.transform)
}

fn dist(a: Vec3, b: Vec3) -> f64 {
    (0..3).map(|i| (a[i] - b[i]).powi(2)).sum::<f64>().sqrt()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Per landmark: the distance of the automatic landmark to the given one (transformed by `by`),
/// printed; returns the median over the landmarks with a counterpart.
fn compare(auto: &AutoLandmarks, by: &Similarity, label: &str) -> f64 {
    compare_with(auto, by, label, None)
}

/// As [`compare`], also printing the distance of the start's estimate (the model's landmark
/// placed by the start) when `start` is given.
fn compare_with(
    auto: &AutoLandmarks,
    by: &Similarity,
    label: &str,
    start: Option<&Similarity>,
) -> f64 {
    let model_landmarks = model().landmark_set();
    let mut distances = Vec::new();
    for (name, p) in given() {
        let want = by.apply(p);
        let got = auto
            .landmarks
            .get(name)
            .unwrap_or_else(|| panic!("{label}: no automatic {name}"));
        let d = dist(got.position_mm, want);
        let prior = start
            .map(|s| {
                format!(
                    ", start's estimate {:.2} mm",
                    dist(s.apply(model_landmarks.get(name).unwrap()), want)
                )
            })
            .unwrap_or_default();
        println!(
            "{label}: {name:<20} {d:6.2} mm  confidence {:.2}{prior}",
            got.confidence
        );
        distances.push(d);
    }
    let m = median(distances);
    println!(
        "{label}: median {m:.2} mm over {} landmarks; confident {}",
        given().len(),
        auto.confident
    );
    m
}

#[test]
fn the_automatic_landmarks_lie_within_3_mm_of_the_scans_own() {
    let (auto, search, seconds, start) = detect_with_start(scan());
    println!(
        "search {search:.2} s, detection {seconds:.2} s, symmetry {:?}",
        auto.symmetry
    );
    let median = compare_with(&auto, &Similarity::identity(), "as scanned", Some(&start));
    assert!(median <= 3.0, "median {median:.2} mm");
    assert!(auto.confident, "{auto:?}");
}

fn rows(m: &nalgebra::Matrix3<f64>) -> [[f64; 3]; 3] {
    [0, 1, 2].map(|i| [m[(i, 0)], m[(i, 1)], m[(i, 2)]])
}

#[test]
fn the_automatic_landmarks_follow_the_scan_turned_shifted_and_scaled() {
    let (base, _, _) = detect_on(scan());
    let cases = [
        (
            Vector3::new(1.0, 0.3, -0.2),
            30.0,
            [40.0, -25.0, 80.0],
            0.85,
        ),
        (
            Vector3::new(-0.2, 1.0, 0.4),
            -25.0,
            [-90.0, 10.0, 5.0],
            1.15,
        ),
        (
            Vector3::new(0.1, -0.3, 1.0),
            20.0,
            [15.0, 60.0, -30.0],
            0.92,
        ),
        (Vector3::new(1.0, 1.0, 1.0), -30.0, [0.0, 0.0, 100.0], 1.07),
    ];
    for (i, (axis, deg, shift, scale)) in cases.into_iter().enumerate() {
        let r = Rotation3::from_axis_angle(&Unit::new_normalize(axis), f64::to_radians(deg));
        let by = Similarity {
            rotation: rows(r.matrix()),
            scale,
            translation: shift,
        };
        let mut moved = scan().clone();
        for p in &mut moved.positions {
            *p = by.apply(*p);
        }
        let label = format!("case {i} ({deg} deg, scale {scale})");
        let (auto, search, seconds) = detect_on(&moved);
        println!("{label}: search {search:.2} s, detection {seconds:.2} s");
        let to_given = compare(&auto, &by, &label);
        assert!(to_given <= 3.0 * scale, "{label}: median {to_given:.2} mm");
        let follow: Vec<f64> = base
            .landmarks
            .iter()
            .map(|(name, l)| {
                let got = auto.landmarks[name].position_mm;
                dist(got, by.apply(l.position_mm)) / scale
            })
            .collect();
        let worst = follow.iter().copied().fold(0.0, f64::max);
        let m = median(follow);
        println!("{label}: moved with the scan: median {m:.2} mm, worst {worst:.2} mm (scan mm)");
        assert!(
            m <= 3.0,
            "{label}: the landmarks did not follow: median {m:.2} mm"
        );
    }
}

/// The CT's skin (-300 HU, the largest piece) and its scanned region.
fn ct_skin() -> (TriSurface, facetwin::mesh::ScannedRegion) {
    let volume =
        facetwin::imaging::read_nifti_volume(sample_data(facetwin::imaging::samples::CRANIUM_CT))
            .unwrap();
    let ct = facetwin::app::fit::ct_patient_of(&volume).unwrap();
    (ct.skin, ct.region)
}

#[test]
fn the_automatic_landmarks_on_the_ct_skin_are_anatomically_plausible() {
    use facetwin::register::align::MODEL_TO_RAS;
    let (skin, region) = ct_skin();
    let index = SurfaceIndex::new(&skin).unwrap();
    let patient = PatientSkin::new(&skin.positions, &index, Some(region));
    let start = volume_start(face(), &patient, MODEL_TO_RAS).unwrap();
    let model_landmarks = model().landmark_set();
    let m = ModelLandmarks {
        landmarks: &model_landmarks,
        skin: model_skin(),
    };
    let auto = detect(&m, &index, Some(region), &start.transform).unwrap();
    println!("CT region {region:?}; detection {:.2} s", auto.seconds);
    for (name, l) in &auto.landmarks {
        println!(
            "CT (RAS mm): {name:<20} [{:7.1}, {:7.1}, {:7.1}]  confidence {:.2}",
            l.position_mm[0], l.position_mm[1], l.position_mm[2], l.confidence
        );
    }
    let at = |name: &str| {
        auto.landmarks
            .get(name)
            .unwrap_or_else(|| panic!("no automatic {name} on the CT"))
            .position_mm
    };
    // RAS: x toward the subject's right, y anterior, z superior.
    let (prn, sn, n) = (at("pronasale"), at("subnasale"), at("nasion"));
    for name in ["pronasale", "subnasale", "nasion"] {
        let c = auto.landmarks[name].confidence;
        assert!(c >= CONFIDENT, "{name}: confidence {c:.2} on the CT");
    }
    // The nose projects 8 to 35 mm in front of the subnasale and the nasion; the nasion lies 35
    // to 60 mm above the nose tip, the subnasale 10 to 30 mm below it.
    let projection = prn[1] - sn[1];
    assert!(
        (8.0..=35.0).contains(&projection),
        "pronasale {prn:?} vs subnasale {sn:?}: {projection:.1} mm"
    );
    assert!(
        (8.0..=40.0).contains(&(prn[1] - n[1])),
        "pronasale {prn:?} vs nasion {n:?}"
    );
    assert!(
        (35.0..=60.0).contains(&(n[2] - prn[2])),
        "nasion {n:?} vs pronasale {prn:?}"
    );
    assert!(
        (10.0..=30.0).contains(&(prn[2] - sn[2])),
        "subnasale {sn:?} vs pronasale {prn:?}"
    );
    let (er, el) = (at("endocanthion_right"), at("endocanthion_left"));
    let inner = dist(er, el);
    assert!(
        (25.0..=40.0).contains(&inner),
        "endocanthion distance {inner:.1} mm"
    );
    let (xr, xl) = (at("exocanthion_right"), at("exocanthion_left"));
    let outer = dist(xr, xl);
    assert!(
        (75.0..=110.0).contains(&outer),
        "exocanthion distance {outer:.1} mm"
    );
    let tilt = ((xl[2] - xr[2]) / outer).asin().to_degrees();
    assert!(
        tilt.abs() < 5.0,
        "the eyes are not level: {tilt:.1} degrees"
    );
    println!("CT: endocanthions {inner:.1} mm apart, exocanthions {outer:.1} mm, eye line tilt {tilt:.1} deg");
}

/// The automatic landmarks written as a Slicer `.mrk.json` and read back give the same points;
/// the file follows Slicer's conventions: the schema, a point list ("Fiducial") whose
/// `coordinateSystem` is stated (LPS: the RAS x and y negated), mm, every point defined, labelled
/// and described with its confidence.
#[test]
fn the_automatic_landmarks_round_trip_through_a_slicer_markups_file() {
    let (auto, _, _) = detect_on(scan());
    let dir = std::env::temp_dir().join(format!("facetwin-landmarks-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("auto.mrk.json");
    auto.write_markups(&path).unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    let json: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(
        json["@schema"],
        "https://raw.githubusercontent.com/slicer/slicer/master/Modules/Loadable/Markups/Resources/Schema/markups-schema-v1.0.3.json#"
    );
    let markup = &json["markups"][0];
    assert_eq!(markup["type"], "Fiducial");
    assert_eq!(markup["coordinateSystem"], "LPS");
    assert_eq!(markup["coordinateUnits"], "mm");
    let points = markup["controlPoints"].as_array().unwrap();
    let written = auto.as_landmarks();
    assert_eq!(points.len(), written.names.len());
    for (point, (name, ras)) in points
        .iter()
        .zip(written.names.iter().zip(&written.positions))
    {
        assert_eq!(point["label"], name.as_str());
        assert_eq!(point["positionStatus"], "defined");
        let lps: Vec<f64> = point["position"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        assert_eq!(lps, vec![-ras[0], -ras[1], ras[2]], "{name}");
        let confidence = auto.landmarks[name].confidence;
        let description = point["description"].as_str().unwrap();
        assert!(
            description.contains(&format!("confidence {confidence:.2}")),
            "{name}: {description}"
        );
    }
    let back = facetwin::imaging::read_landmarks(&path).unwrap();
    assert_eq!(back.names, written.names);
    for (a, b) in back.positions.iter().zip(&written.positions) {
        assert!(dist(*a, *b) < 1e-9, "{a:?} vs {b:?}");
    }
    // The same file stated in RAS reads to the same points.
    let mut ras = json.clone();
    ras["markups"][0]["coordinateSystem"] = "RAS".into();
    for (point, p) in ras["markups"][0]["controlPoints"]
        .as_array_mut()
        .unwrap()
        .iter_mut()
        .zip(&written.positions)
    {
        point["position"] = serde_json::json!(p);
    }
    let back =
        facetwin::imaging::landmarks_io::parse_slicer_markups(&ras.to_string(), "ras.mrk.json")
            .unwrap();
    for (a, b) in back.positions.iter().zip(&written.positions) {
        assert!(dist(*a, *b) < 1e-9, "RAS file: {a:?} vs {b:?}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// From a start turned 90 degrees (about the vertical: the model looking at the cheek; about the
/// face's normal: the face on its side) the landmarks are not confident: the detection says so
/// instead of giving a face that is not there.
#[test]
fn a_start_90_degrees_off_gives_unconfident_landmarks() {
    let (_, _, _, start) = detect_with_start(scan());
    let index = SurfaceIndex::new(scan()).unwrap();
    let model_landmarks = model().landmark_set();
    let m = ModelLandmarks {
        landmarks: &model_landmarks,
        skin: model_skin(),
    };
    let good = detect(&m, &index, None, &start).unwrap();
    for (name, axis) in [
        ("about the vertical", Vector3::y()),
        ("about the face's normal", Vector3::z()),
    ] {
        let turn = Rotation3::from_axis_angle(&Unit::new_normalize(axis), f64::to_radians(90.0));
        let r = nalgebra::Matrix3::from_fn(|i, j| start.rotation[i][j]) * turn.matrix();
        let wrong = Similarity {
            rotation: rows(&r),
            ..start
        };
        let auto = detect(&m, &index, None, &wrong).unwrap();
        let confident = auto
            .confidences()
            .iter()
            .filter(|&&c| c >= CONFIDENT)
            .count();
        let mean =
            |a: &AutoLandmarks| a.confidences().iter().sum::<f64>() / a.confidences().len() as f64;
        println!(
            "{name}: {confident} confident, mean confidence {:.2} (right start {:.2}), confident {}",
            mean(&auto),
            mean(&good),
            auto.confident
        );
        assert!(!auto.confident, "{name}: {auto:?}");
    }
}
