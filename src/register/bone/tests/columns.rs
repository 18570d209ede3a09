//! The pairing along the columns and from the neighbours: the outer wall, the fascia, the
//! openings, the held sets, a ray that slips past a rim.

use super::*;
use crate::register::vec::dot;

/// A skull-like double wall (outer table r = 40, inner table r = 34): a column whose model
/// bone node lies between the walls, nearer the inner one, must still pair with the outer.
#[test]
fn pairs_with_the_outer_wall_along_the_column() {
    let both = joined(sphere(40.0, 48), &sphere(34.0, 48));
    let index = SurfaceIndex::new(&both).unwrap();
    // Skin at r = 46, the model's bone at r = 35.5 (closest wall: the inner one), on a
    // radius off the sphere's vertices.
    let radial = |r: f64| [0.8 * r, 0.48 * r, 0.36 * r];
    let start = vec![radial(46.0), radial(35.5)];
    let columns = vec![vec![0, 1]];
    // The one column, its start and fitted positions the same.
    let pair = |positions: &[Vec3], patient: &PatientBone| {
        pair_columns_with_bone(
            &columns,
            positions,
            positions,
            &[ColumnBottom::Bone; 2],
            patient,
            &BonePairingParams::default(),
        )
    };
    let (targets, _, report) = pair(&start, &surface(&index));
    assert_eq!(report.paired, 1, "{report:?}");
    assert!(index.closest(start[1]).distance < 2.0);
    assert!(
        (norm(targets[0].position) - 40.0).abs() < 0.2,
        "{targets:?}"
    );
    assert!((report.depth_ratio_p05_p50_p95[1] - 6.0 / 10.5).abs() < 0.02);
    // No bone within reach (the ray is aimed away from the walls): not paired.
    let away = vec![radial(46.0), radial(60.0)];
    let (targets, _, report) = pair(&away, &surface(&index));
    // With no paired neighbour to predict its depth, it keeps the model's depth along its
    // column (here outward), reported as over an opening, not on the bone.
    assert_eq!(report.paired, 0, "{report:?}");
    assert_eq!(report.ray_missed_within_model_reach, 1, "{report:?}");
    assert_eq!(report.over_opening, 1, "{report:?}");
    assert_eq!(targets.len(), 1);
    assert!(
        (norm(targets[0].position) - 60.0).abs() < 1e-9,
        "{targets:?}"
    );
    // The same ray inside a scanned box that it leaves within reach: not covered.
    let (_, pairing, report) = pair(
        &away,
        &PatientBone {
            region: Some(crate::mesh::ScannedRegion::from_box(
                [-50.0; 3],
                [40.0, 50.0, 50.0],
            )),
            ..surface(&index)
        },
    );
    assert_eq!(pairing, vec![(1, Pairing::LeftScan)]);
    assert_eq!(report.ray_left_scan, 1);
}

/// A CT of the cap's tissue (0.5 mm voxels, HU by radius r and polar angle theta): skin
/// from r = 50 to 48.5 (+30), fat (-100) down to the bone at r = 40 (+1000 inside), with a
/// muscle (+50) from r = 44 down to the bone where 0.12 < theta: over the muscle the fascia
/// lies at r = 44, and where the muscle is missing (theta < 0.12) on the bone itself.
fn fascia_ct() -> ImageVolume {
    cap_ct(28.0, 50, |p| match norm(p) {
        r if r > 50.0 => -1000.0,
        r if r > 48.5 => 30.0,
        r if r > 44.0 => -100.0,
        r if r > 40.0 && polar_angle(p) > 0.12 => 50.0,
        r if r > 40.0 => -100.0,
        _ => 1000.0,
    })
}

/// The cap over [`fascia_ct`], its columns within 0.3 rad of the axis `fascia_held` and the
/// rest bone-attached: the fascia columns must end on the fat-to-muscle interface (r = 44,
/// depth 6 mm) where the muscle is, on the bone (r = 40) where it is missing, and the bone
/// columns on the bone; without the CT, the fascia columns take their neighbours' depth.
#[test]
fn fascia_columns_end_on_the_muscle_and_the_others_on_the_bone() {
    let index = SurfaceIndex::new(&sphere(40.0, 96)).unwrap();
    let ct = fascia_ct();
    let (start, columns, directions) = radial_cap();
    let fascia = fascia_set();
    let bottoms: Vec<ColumnBottom> = directions
        .iter()
        .flat_map(|&d| {
            let bottom = if polar_angle(d) < 0.3 {
                ColumnBottom::Held(fascia)
            } else {
                ColumnBottom::Bone
            };
            [ColumnBottom::Ignored, bottom]
        })
        .collect();
    let patient = PatientBone {
        ct: Some(&ct),
        ..surface(&index)
    };
    let params = BonePairingParams::default();
    let (targets, pairings, report) =
        pair_columns_with_bone(&columns, &start, &start, &bottoms, &patient, &params);
    let h = &report.held_not_bone[0];
    assert_eq!(h.set, FASCIA_HELD);
    assert_eq!(h.on_fascia, h.columns, "{h:?}");
    assert_eq!(report.paired, report.columns, "{report:?}");
    let (mut on_muscle, mut on_bone) = (0, 0);
    for (target, (node, pairing)) in targets.iter().zip(&pairings) {
        let r = norm(target.position);
        let theta = polar_angle(target.position);
        match bottoms[*node as usize] {
            ColumnBottom::Held(_) => {
                assert!(matches!(pairing, Pairing::OnFascia { .. }), "{pairing:?}");
                // The interface is smeared over one voxel by the trilinear sampling.
                let want = if theta > 0.12 + 0.02 {
                    44.0
                } else if theta < 0.12 - 0.02 {
                    40.0
                } else {
                    continue;
                };
                assert!((r - want).abs() < 0.5, "theta {theta:.3}: r = {r:.2}");
                on_muscle += usize::from(want == 44.0);
            }
            _ => {
                assert!(
                    matches!(pairing, Pairing::AlongColumn { .. }),
                    "{pairing:?}"
                );
                assert!((r - 40.0).abs() < 0.05, "theta {theta:.3}: r = {r:.2}");
                on_bone += 1;
            }
        }
    }
    assert!(on_muscle >= 20 && on_bone >= 100, "{on_muscle} {on_bone}");
    // Without the CT: at the neighbours' depth (the bone's, r = 40), as the other held sets.
    let (targets, pairings, _) = pair_columns_with_bone(
        &columns,
        &start,
        &start,
        &bottoms,
        &surface(&index),
        &params,
    );
    for (target, (node, pairing)) in targets.iter().zip(&pairings) {
        if let ColumnBottom::Held(_) = bottoms[*node as usize] {
            assert!(matches!(pairing, Pairing::Held { .. }), "{pairing:?}");
            assert!((norm(target.position) - 40.0).abs() < 0.05, "{target:?}");
        }
    }
}

/// A bone shell (r = 40) with a round opening (angular radius 0.25 rad, 10 mm at r = 40)
/// under a cap of radial columns 3 mm apart, skin at r = 50, the model's bone at r = 38
/// (depth 12 mm; the patient's is 10 mm). The columns over the opening pass through it (the
/// far side of the shell is out of reach): they must be continued at the depth their paired
/// neighbours predict (r = 40) along their own column and reported as over an opening, not
/// pulled onto the rim (a closest-point pairing within 5 mm would pull the ones 1.5 to 5 mm
/// inside the rim onto it); those around it end on the bone along their column.
#[test]
fn continues_the_columns_over_an_opening() {
    let (hole, angle) = (OPENING, polar_angle);
    let index = SurfaceIndex::new(&shell_with_opening()).unwrap();
    let (start, columns, directions) = radial_cap();
    let covered = vec![ColumnBottom::Bone; start.len()];
    let params = BonePairingParams::default();
    let (targets, pairings, report) = pair_columns_with_bone(
        &columns,
        &start,
        &start,
        &covered,
        &surface(&index),
        &params,
    );
    assert_eq!(report.columns, columns.len());
    assert_eq!(targets.len(), columns.len(), "{report:?}");
    assert_eq!(
        report.paired_along_column
            + report.paired_along_column_at_neighbour_depth
            + report.paired_closest_point
            + report.over_opening
            + report.ray_left_scan,
        report.columns,
        "{report:?}"
    );
    // The rim is jagged by up to a ring of the sphere (pi / 96 rad).
    let ring = std::f64::consts::PI / 96.0;
    let inside_far = hole - ring - params.max_lateral_mm / 40.0;
    let (mut continued, mut on_bone) = (0, 0);
    for ((target, (node, pairing)), d) in targets.iter().zip(&pairings).zip(&directions) {
        assert_eq!(target.node, *node);
        let theta = angle(*d);
        let r = norm(target.position);
        let off_column = norm(sub(target.position, scale(*d, dot(target.position, *d))));
        if theta > hole + ring {
            assert!(
                matches!(pairing, Pairing::AlongColumn { .. }),
                "theta {theta:.3}: {pairing:?}"
            );
            assert!((r - 40.0).abs() < 0.05, "theta {theta:.3}: r = {r:.3}");
            assert!(off_column < 1e-9);
            on_bone += 1;
        } else if theta < inside_far {
            assert!(
                matches!(pairing, Pairing::OverOpening { .. }),
                "theta {theta:.3}: {pairing:?}"
            );
            // At the neighbours' depth (their ratio is 10 / 12 everywhere), on its column.
            assert!((r - 40.0).abs() < 0.05, "theta {theta:.3}: r = {r:.3}");
            assert!(off_column < 1e-9, "theta {theta:.3}: {off_column}");
            continued += 1;
        } else {
            // Near the rim: on the bone or continued, never more than 1.5 mm off its column.
            assert!(off_column <= params.max_lateral_mm + 1e-9, "{off_column}");
            assert!(index.closest(target.position).distance <= params.max_lateral_mm + 0.1);
        }
    }
    // The columns 1.5 to 5 mm inside the rim (theta 0.15 and 0.17) are among the continued.
    assert_eq!(continued, 21, "{report:?}");
    assert!(on_bone >= 240, "{on_bone} {report:?}");
    assert!(report.over_opening >= continued, "{report:?}");
    assert_eq!(
        report.ray_missed_within_model_reach,
        report.columns - report.paired_along_column,
        "{report:?}"
    );
}

/// The cap of columns over the shell with the opening: the columns over the opening and a
/// ring over the bone beside it end on held-but-not-bone nodes. They must not be paired with
/// the bone (not even the ring over it): every one is placed at the depth its paired
/// neighbours predict along its column (r = 40 here), reported under its set, apart from the
/// bone-attached columns, whose counts add up without them.
#[test]
fn held_columns_are_placed_at_their_neighbours_depth_and_counted_apart() {
    let (hole, angle) = (OPENING, polar_angle);
    let index = SurfaceIndex::new(&shell_with_opening()).unwrap();
    let (start, columns, directions) = radial_cap();
    let mut bottoms = Vec::new();
    for &d in &directions {
        // Held: within 0.35 rad of the axis (the opening and a ring over the bone).
        let bottom = if angle(d) < 0.35 {
            ColumnBottom::Held(1)
        } else {
            ColumnBottom::Bone
        };
        bottoms.extend([ColumnBottom::Ignored, bottom]);
    }
    let held_count = bottoms
        .iter()
        .filter(|b| matches!(b, ColumnBottom::Held(_)))
        .count();
    let params = BonePairingParams::default();
    let (targets, pairings, report) = pair_columns_with_bone(
        &columns,
        &start,
        &start,
        &bottoms,
        &surface(&index),
        &params,
    );
    assert_eq!(targets.len(), columns.len(), "{report:?}");
    assert_eq!(report.columns, columns.len() - held_count, "{report:?}");
    assert_eq!(
        report.paired + report.over_opening + report.ray_left_scan,
        report.columns,
        "{report:?}"
    );
    assert_eq!(report.held_not_bone.len(), 1, "{report:?}");
    let held = &report.held_not_bone[0];
    assert_eq!(held.set, HELD_NOT_BONE_SETS[1].0);
    assert_eq!(held.columns, held_count);
    assert_eq!(held.at_neighbour_depth, held_count);
    let mut over_bone = 0;
    for (target, (node, pairing)) in targets.iter().zip(&pairings) {
        assert_eq!(target.node, *node);
        if bottoms[*node as usize] == ColumnBottom::Bone {
            assert!(!matches!(pairing, Pairing::Held { .. }), "{pairing:?}");
            continue;
        }
        assert!(
            matches!(pairing, Pairing::Held { set: 1, .. }),
            "{pairing:?}"
        );
        // On its column at the neighbours' depth (their ratio is 10 / 12 everywhere).
        let d = scale(start[*node as usize], 1.0 / 38.0);
        let off_column = norm(sub(target.position, scale(d, dot(target.position, d))));
        assert!(off_column < 1e-9, "{off_column}");
        assert!((norm(target.position) - 40.0).abs() < 0.05, "{target:?}");
        over_bone += usize::from(angle(d) > hole + std::f64::consts::PI / 96.0);
    }
    // The ring over the bone was held too, not paired.
    assert!(over_bone >= 20, "{over_bone}");
}

/// A pinhole in the shell (0.05 rad, 2 mm at r = 40) over a far wall at r = 30: the central
/// column's ray slips through it and meets the far wall 20 mm deep, beside neighbours on the
/// shell 10 mm deep. It must be unpaired as a slip past a rim and continued at its neighbours'
/// depth (r = 40), not left on the far wall, where its elements would invert.
#[test]
fn a_ray_that_slips_past_a_rim_is_paired_from_its_neighbours() {
    let (targets, pairings, report) = pair_cap(&with_far_wall(shell_with_hole(0.05)), None);
    let (_, _, directions) = radial_cap();
    assert_eq!(report.slipped_past_a_rim, 1, "{report:?}");
    for ((target, (_, pairing)), d) in targets.iter().zip(&pairings).zip(&directions) {
        let r = norm(target.position);
        assert!((r - 40.0).abs() < 0.1, "{pairing:?} at r = {r:.2}");
        if polar_angle(*d) < 0.01 {
            assert!(
                !matches!(pairing, Pairing::AlongColumn { .. }),
                "{pairing:?}"
            );
        }
    }
}
