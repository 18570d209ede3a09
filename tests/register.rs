#![cfg(not(target_arch = "wasm32"))]
//! Registration against a known synthetic warp of the real CT (downsampled, so that it stays
//! fast), the comparison with elastix on the same pair, and the `register image` command.

use std::path::PathBuf;

use facetwin::app::bench::register::{
    bench_elastix, bench_facetwin, bench_pair, field_volume, to_image,
};
use facetwin::imaging::{read_nifti_volume, write_nifti};
use facetwin::register::bspline::{field_error, Params};

fn ct() -> PathBuf {
    sample_data(facetwin::imaging::samples::CRANIUM_CT)
}

fn scratch(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn recovers_a_known_warp_of_the_ct_within_1_mm() {
    // 64 x 64 x 27 voxels of 3.8 x 3.8 x 6 mm; the warp peaks near 4 mm.
    let pair = bench_pair(&ct(), 2, 4.0).unwrap();
    let zero = vec![[0f32; 3]; pair.truth.len()];
    let (before, _, voxels) = field_error(&zero, &pair.truth, &pair.mask);
    assert!(voxels > 10_000, "head mask has {voxels} voxels");
    assert!(
        before > 1.0,
        "the synthetic warp is too small to test: {before} mm"
    );
    let ours = bench_facetwin(&pair, &Params::default()).unwrap();
    assert!(
        ours.mean_error_mm <= 1.0,
        "{ours:?} (mean true displacement {before:.2} mm)"
    );
    assert!(ours.mean_error_mm < 0.4 * before, "{ours:?}");
}

#[test]
fn at_least_as_accurate_as_elastix_on_the_same_pair() {
    let pair = bench_pair(&ct(), 2, 4.0).unwrap();
    let dir = scratch("elastix-compare");
    let theirs = bench_elastix(&pair, 16.0, &dir).unwrap_or_else(|reason| {
        panic!("elastix failed: {reason}; `./build.sh deps` installs it (Debian elastix)")
    });
    let ours = bench_facetwin(&pair, &Params::default()).unwrap();
    println!("facetwin {ours:?}\nelastix {theirs:?}");
    assert!(
        theirs.mean_error_mm < 2.0,
        "elastix did not register at all: {theirs:?}"
    );
    assert!(
        ours.mean_error_mm <= theirs.mean_error_mm * 1.05,
        "facetwin {:.3} mm vs elastix {:.3} mm",
        ours.mean_error_mm,
        theirs.mean_error_mm
    );
    // And in the tail: the 99th percentile of the error over the head.
    let [ours_p99, theirs_p99] = [&ours, &theirs].map(|r| r.p95_p99_error_mm[1]);
    assert!(
        ours_p99 <= theirs_p99 * 1.05,
        "p99 facetwin {ours_p99:.3} mm vs elastix {theirs_p99:.3} mm"
    );
}

#[test]
fn register_image_command_writes_the_field() {
    let pair = bench_pair(&ct(), 3, 3.0).unwrap();
    let dir = scratch("register-cli");
    let fixed = dir.join("fixed.nii.gz");
    let moving = dir.join("moving.nii.gz");
    let as_volume = |im: &facetwin::register::bspline::Image| {
        facetwin::mesh::ImageVolume::new(
            im.dims,
            [
                im.affine[0],
                im.affine[1],
                im.affine[2],
                [0.0, 0.0, 0.0, 1.0],
            ],
            facetwin::mesh::VoxelData::F32(im.data.clone()),
        )
        .unwrap()
    };
    write_nifti(&fixed, &as_volume(&pair.fixed)).unwrap();
    write_nifti(&moving, &as_volume(&pair.moving)).unwrap();
    let out = dir.join("out");
    let output = std::process::Command::new(env!("CARGO_BIN_EXE_facetwin"))
        .args([
            "register",
            "image",
            "--grid-spacing",
            "24",
            "--levels",
            "2",
            "--json",
        ])
        .arg("--fixed")
        .arg(&fixed)
        .arg("--moving")
        .arg(&moving)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let json: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    assert_eq!(json["metric"], "MeanSquares");
    assert!(json["seconds"].as_f64().unwrap() > 0.0);
    assert!(
        json["final_similarity"].as_f64().unwrap() < json["initial_similarity"].as_f64().unwrap()
    );
    let field = read_nifti_volume(out.join("displacement.nii.gz")).unwrap();
    assert_eq!(field.components, 3);
    assert_eq!(field.dims, pair.fixed.dims);
    let n = field.voxel_count();
    let read: Vec<[f32; 3]> = (0..n)
        .map(|i| {
            [
                field.data.get(i),
                field.data.get(n + i),
                field.data.get(2 * n + i),
            ]
        })
        .collect();
    let (err, _, _) = field_error(&read, &pair.truth, &pair.mask);
    let zero = vec![[0f32; 3]; n];
    let (before, _, _) = field_error(&zero, &pair.truth, &pair.mask);
    assert!(
        err < 0.6 * before,
        "field error {err} mm vs {before} mm before"
    );
    // The written field round-trips through our own writer and reader.
    let again = to_image(&read_nifti_volume(&fixed).unwrap(), &fixed).unwrap();
    assert_eq!(again.dims, pair.fixed.dims);
    let _ = field_volume(&again, &read).unwrap();
}

/// A sample file (../shared/data, ./data or $FACETWIN_DATA); the test fails when it is absent.
fn sample_data(file: &str) -> PathBuf {
    facetwin::imaging::samples::require(file).unwrap()
}

/// The whole fit on the real 3D scan with its 68 landmarks, with a coarse generic model (6 mm
/// grid) so that it stays fast: the targets of issue 3 (p95 <= 1 mm, Hausdorff <= 2 mm, every
/// element valid) and the landmarks where the scan has them.
#[test]
fn fits_the_coarse_generic_model_to_the_james_scan() {
    use facetwin::imaging::{read_landmarks, read_surface, samples};
    use facetwin::model::generic::{build, GenericOptions};
    use facetwin::register::fit::{fit, FitModel, FitParams, Patient};

    let (model, _) = build(
        &sample_data(samples::MEDIAPIPE_OBJ),
        &GenericOptions {
            resolution: 0.5,
            ..Default::default()
        },
    )
    .unwrap();
    let scan = read_surface(sample_data(samples::JAMES_OBJ)).unwrap();
    let scan_landmarks = read_landmarks(sample_data(samples::JAMES_LJSON)).unwrap();
    let model_landmarks = model.landmark_set();
    let skin = model.mesh.node_set("skin_surface").unwrap().to_vec();
    let bone = model.mesh.node_set("bone_attached").unwrap().to_vec();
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
    let r = &fitted.report;
    assert_eq!(r.start, "landmarks_tps");
    assert_eq!(r.skin_nodes_measured, skin.len());
    assert!(r.skin_distance_mm.p95 <= 1.0, "{r:?}");
    assert!(r.skin_distance_mm.max <= 2.0, "{r:?}");
    assert!(r.within_2mm_percent >= 99.9, "{r:?}");
    assert_eq!(r.jacobian_after_repair.non_positive, 0, "{r:?}");
    assert_eq!(r.jacobian_after_repair.below_threshold, 0, "{r:?}");
    assert!(r.min_scaled_jacobian >= 0.05, "{r:?}");
    // The landmarks follow: the model's nose tip and mouth corners end near the scan's (the
    // scan's landmarks lie a little off its surface, and the elastic step moves on from the TPS).
    for name in ["ibug_31", "ibug_49", "ibug_55", "ibug_37", "ibug_46"] {
        let node = model.landmarks[name].node as usize;
        let got = fitted.mesh.positions[node];
        let want = scan_landmarks.get(name).unwrap();
        let d = (0..3)
            .map(|a| (got[a] - want[a]).powi(2))
            .sum::<f64>()
            .sqrt();
        assert!(d < 4.0, "{name}: {d:.2} mm from the scan's landmark");
    }
}

/// The whole fit on the real CT (`../shared/data/invesalius_cranium_ct_0051.nii.gz`, or the
/// fetched cache; the test fails without it), at full resolution, without landmarks, with the
/// default generic model (resolution 1), as the targets are stated (about 1 minute in
/// the test profile): the start must put the face on the front of the head at a plausible size
/// (the old principal-axes start put it on the side of the skull, 1.5 times too large, with a
/// perfect skin distance), every element valid, the skin within the bounds inside the
/// scan, the bone-attached nodes on the bone where bone lies near their column (along it, or
/// near the depth their neighbours predict), the others counted as over an opening (thin bone)
/// or, where the CT shows no bone, over the skull's defect or over air, the nodes over the
/// temporalis and the masseter (`fascia_held`) on the CT's fat-to-muscle interface, the CT's
/// skin over the face within 1 mm of the model's at p95 and 2 mm at most (the reverse
/// direction), and the lower face below the last slice reported as extrapolated.
#[test]
fn fits_the_generic_model_to_the_ct_without_landmarks() {
    use facetwin::register::bone::Pairing;
    use facetwin::register::fit::FitParams;

    let (model, ct, fitted) = fit_default_model_to_the_ct(&FitParams::default());
    let skin_surface = &ct.skin;
    let skin = model.mesh.node_set("skin_surface").unwrap().to_vec();
    let r = &fitted.report;
    assert_eq!(r.start, "anatomical_axes_icp");
    let scale = r.start_transform.as_ref().unwrap().transform.scale;
    assert!((0.85..=1.15).contains(&scale), "start scale {scale}");
    // Where the face went (RAS): nose tip in front, at the front of the CT's skin; nasion above
    // subnasale; outer eye corners a face's width apart, level.
    let at = |name: &str| fitted.mesh.positions[model.landmarks[name].node as usize];
    let (nose, nasion, subnasale) = (at("ibug_31"), at("ibug_28"), at("ibug_34"));
    let front = skin_surface
        .positions
        .iter()
        .map(|p| p[1])
        .fold(f64::NEG_INFINITY, f64::max);
    assert!(
        front - nose[1] < 5.0,
        "nose tip y {} vs front {front}",
        nose[1]
    );
    assert!(nasion[2] - subnasale[2] > 20.0, "{nasion:?} {subnasale:?}");
    let (right, left) = (at("ibug_37"), at("ibug_46"));
    let width = (0..3)
        .map(|a| (right[a] - left[a]).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(
        (75.0..=110.0).contains(&width),
        "eye corners {width:.1} mm apart"
    );
    assert!((right[2] - left[2]).abs() < 10.0, "{right:?} {left:?}");
    // Every element valid.
    assert_eq!(r.jacobian_after_repair.non_positive, 0, "{r:?}");
    assert_eq!(r.jacobian_after_repair.below_threshold, 0, "{r:?}");
    assert!(r.min_scaled_jacobian >= 0.05, "{r:?}");
    // Skin inside the scan; the lower face outside it is extrapolated and said so.
    assert!(r.skin_nodes_measured > skin.len() / 2, "{r:?}");
    assert!(r.skin_distance_mm.p95 <= 1.0, "{r:?}");
    assert!(r.skin_distance_mm.max <= 2.0, "{r:?}");
    assert!(r.skin_nodes_excluded > 0, "{r:?}");
    assert!(
        r.warnings.iter().any(|w| w.contains("extrapolated")),
        "{:?}",
        r.warnings
    );
    // Bone: most covered bone-attached columns meet the bone, and their nodes end on it (within
    // 2 mm, after the repair); the others are over an opening (bone thinner than +300 HU beside
    // the nose), or where the CT shows no bone at all: over the right frontal bone's defect (the
    // brain under the scalp) or over air with no bone in front of it (the nasal aperture below
    // this patient's short nasal bones), counted apart.
    let pairing = r.bone_pairing.as_ref().unwrap();
    assert!(pairing.paired * 100 >= pairing.columns * 90, "{pairing:?}");
    assert_eq!(
        pairing.paired_along_column
            + pairing.on_thin_wall
            + pairing.paired_along_column_at_neighbour_depth
            + pairing.paired_closest_point
            + pairing.below_step,
        pairing.paired,
        "{pairing:?}"
    );
    assert_eq!(
        pairing.paired
            + pairing.below_step_capped
            + pairing.over_opening
            + pairing.over_skull_defect
            + pairing.over_air_cavity
            + pairing.over_soft_tissue
            + pairing.ray_left_scan,
        pairing.columns,
        "{pairing:?}"
    );
    // The nodes on the bone end on it after the repair (the repair slides them along the bone;
    // the rays that slipped past a rim are paired again from their neighbours).
    let paired = r.bone_distance_paired_mm.as_ref().unwrap();
    assert!(paired.p95 <= 0.1 && paired.max <= 1.0, "{paired:?}");
    // Some on a bony wall too thin for the +300 HU surface, in front of a cavity (8: the maxilla
    // over the sinus, beside the nose), within 2 mm of it.
    let thin = r.bone_distance_on_thin_wall_mm.as_ref().unwrap();
    assert!(pairing.on_thin_wall > 0, "{pairing:?}");
    assert_eq!(thin.count, pairing.on_thin_wall, "{thin:?}");
    assert!(thin.max <= 2.0, "{thin:?}");
    assert!(r.bone_paired_within_2mm_percent.unwrap() >= 100.0, "{r:?}");
    assert!(pairing.slipped_past_a_rim > 0, "{pairing:?}");
    let over = r.bone_distance_over_openings_mm.as_ref().unwrap();
    assert_eq!(over.count, pairing.over_opening, "{over:?}");
    // The defect (about 30 by 35 mm): on the patient's
    // right (RAS x below the nasion's) and above the brows, as the CT shows it, and nowhere
    // else.
    let nasion = at("nasion");
    let placed = |kind: fn(&Pairing) -> bool| -> Vec<[f64; 3]> {
        fitted
            .bone_pairings
            .iter()
            .filter(|(_, p)| kind(p))
            .map(|(v, _)| fitted.mesh.positions[*v as usize])
            .collect()
    };
    let defect = placed(|p| matches!(p, Pairing::OverSkullDefect { .. }));
    assert!((20..=100).contains(&defect.len()), "{pairing:?}");
    assert_eq!(defect.len(), pairing.over_skull_defect);
    for p in &defect {
        assert!(p[0] < nasion[0] - 15.0 && p[2] > nasion[2] + 10.0, "{p:?}");
    }
    let defect_distance = r.bone_distance_over_skull_defect_mm.as_ref().unwrap();
    assert_eq!(defect_distance.count, defect.len());
    // No bone within 2 mm of the defect's middle (it is a hole, not a miss).
    assert!(defect_distance.p95 > 5.0, "{defect_distance:?}");
    // Where the skull steps down deeper than the neighbours predict (at the defect's lower rim
    // under scar tissue), the columns below the step are put on the bone there, within 2 mm of
    // it, and they are few. How many and where depends on the image fit's path, which a change
    // of the voxel size in the eighth digit alters: no count or place of one run is pinned.
    let step = placed(|p| matches!(p, Pairing::BelowStep { .. }));
    assert!(step.len() <= 20, "{pairing:?}");
    assert_eq!(step.len(), pairing.below_step + pairing.below_step_capped);
    // Those put on the bone are on it; those held short of it where the columns would cross
    // (capped) are not, and count in the covered share above.
    for (v, p) in &fitted.bone_pairings {
        if matches!(p, Pairing::BelowStep { capped: false, .. }) {
            let d = fitted.node_bone_distance[*v as usize];
            assert!(d <= 2.0, "node {v} below a step is {d:.2} mm from the bone");
        }
    }
    // Over air: over the nasal cavity or a paranasal sinus (the frontal sinus above the nasion,
    // the maxillary sinuses beside the nose), all within 70 mm of the nasion; and few.
    let air = placed(|p| matches!(p, Pairing::OverAirCavity { .. }));
    assert_eq!(air.len(), pairing.over_air_cavity);
    assert!(air.len() <= 60, "{pairing:?}");
    for p in &air {
        let d = (0..3)
            .map(|a| (p[a] - nasion[a]).powi(2))
            .sum::<f64>()
            .sqrt();
        assert!(d < 70.0, "{p:?} is {d:.0} mm from the nasion {nasion:?}");
    }
    // Over soft tissue in a patch too small for a defect: few (where depends on the image
    // fit's path).
    let soft = placed(|p| matches!(p, Pairing::OverSoftTissue { .. }));
    assert_eq!(soft.len(), pairing.over_soft_tissue);
    assert!(soft.len() <= 10, "{pairing:?}");
    // The honest figure over every covered bone-attached node, the openings included.
    let all = r.bone_distance_mm.as_ref().unwrap();
    assert_eq!(
        all.count,
        pairing.paired + pairing.below_step_capped + pairing.over_opening,
        "{all:?}"
    );
    // With the default, the surface fit: nearly every covered node within 2 mm, and nine in ten
    // counting those where the CT shows no bone (the issue asks for the same share within 2
    // points on every variant of the CT: tests/fit_corpus.rs).
    assert_eq!(r.method, facetwin::register::fit::FitMethod::Surface);
    assert!(r.bone_within_2mm_percent.unwrap() >= 98.0, "{r:?}");
    assert!(
        r.bone_within_2mm_percent_counting_no_bone_shown.unwrap() >= 90.0,
        "{r:?}"
    );
    // The nodes held over the orbits, over the nasal cartilage and on the deep fascia are not
    // paired with the bone: reported apart, by name, every one placed at its neighbours' depth
    // or, for the fascia, on the CT's fat-to-muscle interface.
    let held: Vec<&str> = pairing
        .held_not_bone
        .iter()
        .map(|h| h.set.as_str())
        .collect();
    assert_eq!(
        held,
        ["orbit_held", "nasal_cartilage_held", "fascia_held"],
        "{pairing:?}"
    );
    for (h, distance) in pairing
        .held_not_bone
        .iter()
        .zip(&r.bone_distance_held_not_bone_mm)
    {
        let in_model = model.mesh.node_set(&h.set).unwrap().len();
        assert!(h.columns >= 100 && h.columns <= in_model, "{h:?}");
        let placed = h.at_neighbour_depth + h.on_fascia;
        assert_eq!(placed + h.ray_left_scan, h.columns, "{h:?}");
        assert_eq!(distance.set, h.set);
        assert_eq!(distance.distance_mm.count, placed, "{distance:?}");
        assert!(distance.description.ends_with("not bone"), "{distance:?}");
        if h.set != "fascia_held" {
            assert_eq!(h.on_fascia, 0, "{h:?}");
            assert!(distance.fascia.is_none(), "{distance:?}");
            continue;
        }
        // Over the temporalis and the masseter: most columns find the fascia, and after the
        // repair their nodes have fat above and muscle below (the others a thin denser layer
        // within 3 mm above), with the muscle between them and the bone.
        assert!(h.on_fascia * 100 >= h.columns * 80, "{h:?}");
        let check = distance.fascia.as_ref().unwrap();
        assert_eq!(check.nodes, h.on_fascia, "{check:?}");
        assert!(check.fat_above_muscle_below_percent >= 80.0, "{check:?}");
        assert!(check.hu_above_p05_p50_p95[1] < -50.0, "{check:?}");
        assert!(check.hu_below_p05_p50_p95[1] > 20.0, "{check:?}");
        assert!(distance.distance_mm.mean > 3.0, "{distance:?}");
    }
    assert!(
        r.warnings.iter().any(|w| w.contains("orbit_held")),
        "{:?}",
        r.warnings
    );
    // The CT's skin over the face, to the model's skin.
    let back = r.patient_skin_to_model.as_ref().unwrap();
    assert!(back.distance_mm.count > 50_000, "{back:?}");
    assert!(back.distance_mm.p95 <= 1.0, "{back:?}");
    // Its largest too: the 2 mm both ways.
    assert!(back.distance_mm.max <= 2.0, "{back:?}");
    assert!(r.skin_hausdorff_both_ways_mm <= 2.0, "{r:?}");
}

/// The synthetic skull with a patch of the model's bone nodes moved to a held-but-not-bone set
/// (`orbit_held`), as the generic model does over the orbits: those columns must not be paired
/// with the bone but placed at the depth their paired neighbours predict (here the same outer
/// table, r = 52, since the patient's tissue is 10 / 12 of the model's everywhere), reported
/// under the set's name and left out of the bone-attached counts and distances; a model without
/// the set (the other test) is paired as before.
#[test]
fn ct_fit_places_held_nodes_at_their_neighbours_depth_on_a_synthetic_skull() {
    use facetwin::app::fit::ct_patient_of;
    use facetwin::register::bone::Pairing;

    let ct = ct_patient_of(&synthetic_skull_ct()).unwrap();
    let (mut mesh, skin, all_bone) = layered_cap();
    // A 5 x 4 patch of columns in the middle of the cap (i 6..=10, j 6..=9 of the 17 x 13 grid).
    let held: Vec<u32> = all_bone
        .iter()
        .copied()
        .filter(|&v| (6..=10).contains(&(v % 17)) && (6..=9).contains(&(v / 17)))
        .collect();
    assert_eq!(held.len(), 20);
    let bone: Vec<u32> = all_bone
        .iter()
        .copied()
        .filter(|v| held.binary_search(v).is_err())
        .collect();
    mesh.node_sets.insert("orbit_held".into(), held.clone());
    let fitted = fit_cap_to_skull(&mesh, &skin, &bone, &ct);
    let r = &fitted.report;
    let pairing = r.bone_pairing.as_ref().unwrap();
    assert_eq!(pairing.columns, 10 * 17 - held.len(), "{pairing:?}");
    assert_eq!(pairing.paired, pairing.columns, "{pairing:?}");
    assert_eq!(pairing.held_not_bone.len(), 1, "{pairing:?}");
    let h = &pairing.held_not_bone[0];
    assert_eq!(h.set, "orbit_held");
    assert_eq!(h.description, "held over the orbit: not bone");
    assert_eq!(
        (h.columns, h.at_neighbour_depth),
        (held.len(), held.len()),
        "{h:?}"
    );
    assert_eq!(r.bone_distance_mm.as_ref().unwrap().count, pairing.columns);
    let d = &r.bone_distance_held_not_bone_mm;
    assert_eq!(d.len(), 1, "{d:?}");
    assert_eq!(d[0].distance_mm.count, held.len());
    // At the neighbours' depth: on the outer table within the tolerance of the other nodes.
    assert!(d[0].distance_mm.max <= 0.35, "{d:?}");
    for &v in &held {
        let (_, p) = fitted.bone_pairings.iter().find(|(n, _)| *n == v).unwrap();
        assert!(matches!(p, Pairing::Held { set: 0, .. }), "{v}: {p:?}");
        let got = radius(fitted.mesh.positions[v as usize]);
        assert!((got - 52.0).abs() < 0.35, "node {v}: r = {got:.2}");
    }
    assert_eq!(r.jacobian_after_repair.non_positive, 0, "{r:?}");
}

/// The image fit then the surface fit from it (`--method image-then-surface`) on the real CT:
/// the skin on the CT's both ways, every element valid, nearly every covered bone-attached node
/// within 2 mm of the bone, and more of all of them than the surface fit alone puts there (the
/// registered model's columns start nearer the bone).
#[test]
fn image_then_surface_fit_on_the_ct() {
    use facetwin::register::fit::{FitMethod, FitParams};

    let (_, _, fitted) = fit_default_model_to_the_ct(&FitParams {
        method: FitMethod::ImageThenSurface,
        ..FitParams::default()
    });
    let r = &fitted.report;
    assert_eq!(r.method, FitMethod::ImageThenSurface);
    assert!(r.image_registration.is_some());
    assert!(
        r.skin_distance_mm.p95 <= 1.0 && r.skin_distance_mm.max <= 2.0,
        "{r:?}"
    );
    assert!(r.skin_hausdorff_both_ways_mm <= 2.0, "{r:?}");
    assert!(r.bone_within_2mm_percent.unwrap() >= 98.0, "{r:?}");
    assert!(
        r.bone_within_2mm_percent_counting_no_bone_shown.unwrap() >= 92.0,
        "{r:?}"
    );
    assert_eq!(r.jacobian_after_repair.non_positive, 0, "{r:?}");
    assert_eq!(r.jacobian_after_repair.below_threshold, 0, "{r:?}");
}

/// The image-based alternative (`--method image`) on the real CT with the default model, no
/// landmarks: the model's reference volume registered to the CT (Mattes mutual information,
/// 16 mm grid) must bring the skin closer than the global start left it, within the issue's
/// 2 mm at p95 and for 95 % of the skin nodes, put most bone-attached nodes within 2 mm of the
/// bone and leave every element
/// valid; the report says which method ran. (On a synthetic sphere the registration is
/// ill-posed, sliding along the sphere costs nothing, so the real CT is the test.)
#[test]
fn image_fit_brings_the_model_onto_the_ct() {
    use facetwin::register::fit::{FitMethod, FitParams};

    let (_, _, fitted) = fit_default_model_to_the_ct(&FitParams {
        method: FitMethod::Image,
        ..FitParams::default()
    });
    let r = &fitted.report;
    assert_eq!(r.method, FitMethod::Image);
    assert!(r.bone_pairing.is_none(), "no bone pairing in the image fit");
    let image = r.image_registration.as_ref().unwrap();
    let before = image.skin_distance_before_mm.as_ref().unwrap();
    let after = &r.skin_distance_mm;
    assert!(after.p95 < 0.6 * before.p95, "{after:?} from {before:?}");
    assert!(after.p95 <= 2.0 && r.within_2mm_percent >= 95.0, "{r:?}");
    assert!(
        image.registration.final_similarity < image.registration.initial_similarity,
        "{image:?}"
    );
    assert!(r.bone_within_2mm_percent.unwrap() >= 75.0, "{r:?}");
    assert_eq!(r.jacobian_after_repair.non_positive, 0, "{r:?}");
    assert_eq!(r.jacobian_after_repair.below_threshold, 0, "{r:?}");
}

/// The default generic model (resolution 1) fitted without landmarks to the real CT (full
/// resolution; the test fails without the data), with `params`: the model, the CT's surfaces
/// and the fit.
fn fit_default_model_to_the_ct(
    params: &facetwin::register::fit::FitParams,
) -> (
    facetwin::mesh::FaceModel,
    facetwin::app::fit::CtPatient,
    facetwin::register::fit::Fit,
) {
    use facetwin::app::fit::ct_patient_of;
    use facetwin::imaging::samples;
    use facetwin::model::generic::{build, GenericOptions};
    use facetwin::register::fit::{fit, FitModel, Patient};

    let (model, _) = build(
        &sample_data(samples::MEDIAPIPE_OBJ),
        &GenericOptions::default(),
    )
    .unwrap();
    let ct = ct_patient_of(&read_nifti_volume(ct()).unwrap()).unwrap();
    let skin = model.mesh.node_set("skin_surface").unwrap().to_vec();
    let bone = model.mesh.node_set("bone_attached").unwrap().to_vec();
    let fitted = fit(
        &FitModel {
            mesh: &model.mesh,
            skin_nodes: &skin,
            bone_nodes: &bone,
            landmarks: None,
        },
        &Patient {
            skin: &ct.skin,
            bone: Some(&ct.bone),
            ct: Some(&ct.volume),
            landmarks: None,
            scanned_region: Some(ct.region),
        },
        params,
    )
    .unwrap();
    (model, ct, fitted)
}

/// The layered cap `mesh` (skin nodes `skin`, bone-paired nodes `bone`) fitted to the synthetic
/// skull CT `ct`, from six of its own skin nodes as landmarks on both sides.
fn fit_cap_to_skull(
    mesh: &facetwin::mesh::VolumeMesh,
    skin: &[u32],
    bone: &[u32],
    ct: &facetwin::app::fit::CtPatient,
) -> facetwin::register::fit::Fit {
    use facetwin::register::fit::{FitMethod, FitParams};
    // The surface fit itself: these tests check its bone pairing against known answers (the
    // image fit is ill-posed on a sphere).
    let params = FitParams {
        method: FitMethod::Surface,
        ..FitParams::default()
    };
    fit_cap_with(mesh, skin, bone, ct, &params)
}

/// [`fit_cap_to_skull`] with the given settings.
fn fit_cap_with(
    mesh: &facetwin::mesh::VolumeMesh,
    skin: &[u32],
    bone: &[u32],
    ct: &facetwin::app::fit::CtPatient,
    params: &facetwin::register::fit::FitParams,
) -> facetwin::register::fit::Fit {
    use facetwin::mesh::Landmarks;
    use facetwin::register::fit::{fit, FitModel, Patient};
    let landmarks = Landmarks {
        names: (0..6).map(|i| format!("lm{i}")).collect(),
        positions: [20, 60, 100, 140, 180, 200]
            .map(|i| mesh.positions[skin[i] as usize])
            .to_vec(),
    };
    fit(
        &FitModel {
            mesh,
            skin_nodes: skin,
            bone_nodes: bone,
            landmarks: Some(&landmarks),
        },
        &Patient {
            skin: &ct.skin,
            bone: Some(&ct.bone),
            ct: Some(&ct.volume),
            landmarks: Some(&landmarks),
            scanned_region: Some(ct.region),
        },
        params,
    )
    .unwrap()
}

/// Radius (mm) of a point from the origin.
fn radius(p: [f64; 3]) -> f64 {
    (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt()
}

/// A synthetic CT with a known answer, 2 mm voxels, cut below y = -20 mm (its "last slice"):
/// skin (-300 HU) a sphere of radius 62, the skull a shell of bone between r = 45 (inner
/// table) and r = 52 (outer table), a separate ball of bone (r 15 mm, at (0, 10, -10) inside
/// the skull, out of the columns' reach: a piece the threshold cut off, to be kept) and a
/// 2.5 mm speck of bone in the soft tissue at (0, 0, 56) (to be dropped). Values are linear in r near each iso-surface, so marching cubes puts them
/// within a few hundredths of a mm of the true radii.
fn synthetic_skull_ct() -> facetwin::mesh::ImageVolume {
    let (spacing, origin) = (2.0, [-70.0, -20.0, -70.0]);
    let dims = [71, 46, 71];
    let hu = |p: [f64; 3]| {
        let r = radius(p);
        let soft = (-300.0 - 80.0 * (r - 62.0)).clamp(-1000.0, 40.0);
        let bone = (300.0 + 70.0 * (3.5 - (r - 48.5).abs())).clamp(-1000.0, 1000.0);
        // Steep enough to stay below the skin's values at r = 62 (no bump in the skin).
        let speck = 300.0 + 300.0 * (2.5 - radius([p[0], p[1], p[2] - 56.0]));
        let ball = 300.0 + 100.0 * (15.0 - radius([p[0], p[1] - 10.0, p[2] + 10.0]));
        soft.max(bone).max(speck).max(ball.min(1000.0)) as f32
    };
    let mut data = Vec::with_capacity(dims[0] * dims[1] * dims[2]);
    for k in 0..dims[2] {
        for j in 0..dims[1] {
            for i in 0..dims[0] {
                let at = |n: usize, a: usize| origin[a] + spacing * n as f64;
                data.push(hu([at(i, 0), at(j, 1), at(k, 2)]));
            }
        }
    }
    let affine = facetwin::mesh::ImageVolume::axis_aligned_affine([spacing; 3], origin);
    facetwin::mesh::ImageVolume::new(dims, affine, facetwin::mesh::VoxelData::F32(data)).unwrap()
}

/// A layered model with radial columns: 16 x 12 x 3 hexahedra bent onto a cap of the sphere
/// (theta +-0.8 rad about z, phi +-0.6 rad), skin at r = 60, bone-attached nodes at r = 48.
fn layered_cap() -> (facetwin::mesh::VolumeMesh, Vec<u32>, Vec<u32>) {
    let (nx, ny, nz) = (16, 12, 3);
    let mut mesh = facetwin::mesh::VolumeMesh::block([1.0, 1.0, 1.0], [nx, ny, nz]);
    for p in &mut mesh.positions {
        let (theta, phi, r) = ((p[0] - 0.5) * 1.6, (p[1] - 0.5) * 1.2, 48.0 + 12.0 * p[2]);
        *p = [
            r * theta.sin() * phi.cos(),
            r * phi.sin(),
            r * theta.cos() * phi.cos(),
        ];
    }
    let layer = (nx + 1) * (ny + 1);
    let skin = (0..mesh.node_count() as u32)
        .filter(|&v| v as usize / layer == nz)
        .collect();
    let bone = (0..layer as u32).collect();
    (mesh, skin, bone)
}

/// The CT path of the fit on a known answer: the model's skin must end on the r = 62 skin, each
/// covered bone-attached node on the outer table (r = 52) along its own column, although the
/// inner table (r = 45, 3 mm away) is nearer to it than the outer one (4 mm), so closest-point
/// matching would put it on the wrong wall; the speck must be dropped from the bone surface
/// (else the central column would stop on it at r = 58.5); the inner nodes must lie on their
/// column in proportion (layer k at 52 + 10 k / 3 mm); the nodes below the cut are reported as
/// extrapolated. The landmarks are the model's own skin nodes, so the start is the identity
/// and the moves are left to the skin registration and the bone pairing.
#[test]
fn ct_fit_pairs_the_bone_along_the_columns_on_a_synthetic_skull() {
    use facetwin::app::fit::ct_patient_of;
    use facetwin::imaging::components::triangle_components;
    use facetwin::imaging::extract_isosurface;
    use facetwin::register::closest::SurfaceIndex;

    let volume = synthetic_skull_ct();
    let ct = ct_patient_of(&volume).unwrap();
    // At +300 HU: the skull (both tables, joined by the cap at the cut), the separate ball and
    // the speck; the speck alone is dropped.
    let (_, raw) = triangle_components(&extract_isosurface(&volume, 300.0).unwrap());
    assert_eq!(raw.len(), 3, "{raw:?}");
    assert!(raw[1] * 50 > raw[0] && raw[2] * 100 < raw[0], "{raw:?}");
    let (_, kept) = triangle_components(&ct.bone);
    assert_eq!(kept, raw[..2], "{kept:?}");
    // The voxel centres 2 mm inside: x -68..68, y -18..68, z -68..68.
    for corner in [[-68.0, -18.0, -68.0], [68.0, 68.0, 68.0]] {
        assert!(ct.region.contains(corner), "{corner:?}");
    }
    for beyond in [[-68.1, 0.0, 0.0], [0.0, -18.1, 0.0], [0.0, 0.0, 68.1]] {
        assert!(!ct.region.contains(beyond), "{beyond:?}");
    }
    let (mesh, skin, bone) = layered_cap();
    let bone_index = SurfaceIndex::new(&ct.bone).unwrap();
    for &v in bone
        .iter()
        .filter(|&&v| mesh.positions[v as usize][1] >= -18.0)
    {
        let nearest = bone_index.closest(mesh.positions[v as usize]);
        assert!((radius(nearest.point) - 45.0).abs() < 0.1, "{nearest:?}");
    }
    let fitted = fit_cap_to_skull(&mesh, &skin, &bone, &ct);
    let r = &fitted.report;
    assert_eq!(r.start, "landmarks_tps");
    // The three rows of nodes with y below -18 mm are outside the scan; the fourth leaves it as
    // its skin moves out, and is carried by its neighbours' displacement.
    let well_inside = |p: [f64; 3]| p[1] >= -16.0;
    assert!(r.skin_nodes_excluded >= 3 * 17, "{r:?}");
    assert!(
        r.warnings.iter().any(|w| w.contains("extrapolated")),
        "{:?}",
        r.warnings
    );
    assert!(r.skin_distance_mm.p95 <= 0.3, "{r:?}");
    assert!(r.skin_distance_mm.max <= 0.6, "{r:?}");
    let pairing = r.bone_pairing.as_ref().unwrap();
    assert_eq!(pairing.columns, 10 * 17, "{pairing:?}");
    assert_eq!(pairing.paired, pairing.columns, "{pairing:?}");
    assert_eq!(pairing.paired_along_column, pairing.columns, "{pairing:?}");
    assert_eq!(pairing.over_opening, 0, "{pairing:?}");
    let ratio = pairing.depth_ratio_p05_p50_p95;
    assert!((ratio[1] - 10.0 / 12.0).abs() < 0.03, "{pairing:?}");
    let paired = r.bone_distance_paired_mm.as_ref().unwrap();
    assert!(paired.max <= 0.3, "{paired:?}");
    // Every node of a covered column at its known radius, the central one too.
    let layer = 17 * 13;
    let mut checked = 0;
    for (v, p) in fitted.mesh.positions.iter().enumerate() {
        let column_bottom = mesh.positions[v % layer];
        if !well_inside(column_bottom) || !well_inside(mesh.positions[v % layer + 3 * layer]) {
            continue;
        }
        let want = 52.0 + 10.0 * (v / layer) as f64 / 3.0;
        assert!(
            (radius(*p) - want).abs() < 0.35,
            "node {v}: r = {:.2}, want {want:.2}",
            radius(*p)
        );
        checked += 1;
    }
    assert!(checked >= 4 * 17 * 9, "{checked}");
    assert_eq!(r.jacobian_after_repair.non_positive, 0, "{r:?}");
    assert!(r.min_scaled_jacobian >= 0.05, "{r:?}");
}
