#![cfg(not(target_arch = "wasm32"))]
//! Registration against a known synthetic warp of the real CT (downsampled, so that it stays
//! fast), the comparison with elastix on the same pair, and the `register image` command.

use std::path::PathBuf;

use facetwin::cli::register::{bench_elastix, bench_facetwin, bench_pair, field_volume, to_image};
use facetwin::imaging::{read_nifti_volume, write_nifti};
use facetwin::register::bspline::field_error;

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
    let ours = bench_facetwin(&pair, 16.0).unwrap();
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
    let theirs = match bench_elastix(&pair, 16.0, &dir) {
        Ok(r) => r,
        Err(reason) if reason.contains("not installed") => {
            println!("skipped: {reason}");
            return;
        }
        Err(reason) => panic!("elastix failed: {reason}"),
    };
    let ours = bench_facetwin(&pair, 16.0).unwrap();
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
        &GenericOptions { resolution: 0.5 },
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
