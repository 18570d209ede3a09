//! Tests of the bone pairing: synthetic shells and CTs with known answers.

use super::beneath::{air_before, air_without_bone_beneath, soft_tissue_beneath};
use super::*;
use crate::register::test_support::sphere;
use crate::register::vec::dot;

/// The bone surface alone (no CT, no scanned region).
fn surface(index: &SurfaceIndex) -> PatientBone<'_> {
    PatientBone {
        surface: index,
        ct: None,
        region: None,
    }
}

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
            region: Some(([-50.0; 3], [40.0, 50.0, 50.0])),
            ..surface(&index)
        },
    );
    assert_eq!(pairing, vec![(1, Pairing::LeftScan)]);
    assert_eq!(report.ray_left_scan, 1);
}

/// The angular radius (rad) of the opening of [`shell_with_opening`].
const OPENING: f64 = 0.25;

/// The angle of `p` from the +z axis (rad).
fn polar_angle(p: Vec3) -> f64 {
    (p[2] / norm(p)).clamp(-1.0, 1.0).acos()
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

/// A CT around the cap's axis (+z): 0.5 mm voxels, x and y from -32 to +32 mm, `slices` of them
/// from z = `z_from` up, each voxel's value (HU) `value(its centre)`.
fn cap_ct(z_from: f64, slices: usize, value: impl Fn(Vec3) -> f32) -> ImageVolume {
    let h = 0.5;
    let (lo, n) = ([-32.0, -32.0, z_from], [129, 129, slices]);
    let mut data = Vec::with_capacity(n[0] * n[1] * n[2]);
    for k in 0..n[2] {
        for j in 0..n[1] {
            for i in 0..n[0] {
                data.push(value([
                    lo[0] + i as f64 * h,
                    lo[1] + j as f64 * h,
                    lo[2] + k as f64 * h,
                ]));
            }
        }
    }
    ImageVolume::new(
        n,
        ImageVolume::axis_aligned_affine([h; 3], lo),
        crate::mesh::VoxelData::F32(data),
    )
    .unwrap()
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

/// A bone shell (r = 40) with a round opening of [`OPENING`] about +z.
fn shell_with_opening() -> crate::mesh::TriSurface {
    shell_with_hole(OPENING)
}

/// A bone shell (r = 40) with a round opening of angular radius `hole` (rad) about +z.
fn shell_with_hole(hole: f64) -> crate::mesh::TriSurface {
    sphere_where(40.0, |angle| angle > hole)
}

/// The triangles of a sphere of radius `r` whose centroid's polar angle (rad, from +z) is
/// kept by `keep`.
fn sphere_where(r: f64, keep: impl Fn(f64) -> bool) -> crate::mesh::TriSurface {
    let mut shell = sphere(r, 96);
    let positions = shell.positions.clone();
    shell.triangles.retain(|t| {
        let centroid = t
            .iter()
            .fold([0.0; 3], |acc, &v| add(acc, positions[v as usize]));
        keep(polar_angle(centroid))
    });
    shell
}

/// A cap of 17 x 17 radial columns about +z, 0.075 rad apart (3 mm at r = 40): per column
/// its skin node (r = 50) and its bone node (r = 38); the node positions, the columns (skin
/// node first) and the unit directions.
fn radial_cap() -> (Vec<Vec3>, Vec<Vec<u32>>, Vec<Vec3>) {
    let (mut start, mut columns, mut directions) = (Vec::new(), Vec::new(), Vec::new());
    for i in -8..=8 {
        for j in -8..=8 {
            let (a, b) = (0.075 * i as f64, 0.075 * j as f64);
            let d = [a.tan(), b.tan(), 1.0];
            let d = scale(d, 1.0 / norm(d));
            let top = start.len() as u32;
            start.push(scale(d, 50.0));
            start.push(scale(d, 38.0));
            columns.push(vec![top, top + 1]);
            directions.push(d);
        }
    }
    (start, columns, directions)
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

/// A CT of the cap over a skull with a round hole of angular radius `hole` about +z (0.5 mm
/// voxels): skin from r = 50 to 48.5 (+30 HU), fat (-100) to the bone's outer table at r = 40,
/// bone (+1000) to r = 34, and `beneath(p)` (HU) inside it and in the hole.
fn skull_ct(hole: f64, beneath: fn(Vec3) -> f32) -> ImageVolume {
    cap_ct(14.0, 78, |p| match norm(p) {
        r if r > 50.0 => -1000.0,
        r if r > 48.5 => 30.0,
        r if r > 40.0 => -100.0,
        r if r > 34.0 && polar_angle(p) > hole => 1000.0,
        _ => beneath(p),
    })
}

/// The pairing of the radial cap over a shell with a hole of angular radius `hole`, with the
/// CT [`skull_ct`] of it (`beneath` in the hole and under the bone).
fn pair_over_hole(hole: f64, beneath: fn(Vec3) -> f32) -> (Vec<(u32, Pairing)>, BonePairingReport) {
    let (_, pairings, report) = pair_cap(&shell_with_hole(hole), Some(&skull_ct(hole, beneath)));
    (pairings, report)
}

/// The radial cap's columns, every one bone-attached, paired with `bone` and the CT `ct`.
fn pair_cap(
    bone: &crate::mesh::TriSurface,
    ct: Option<&ImageVolume>,
) -> (Vec<BoneTarget>, Vec<(u32, Pairing)>, BonePairingReport) {
    let index = SurfaceIndex::new(bone).unwrap();
    let (start, columns, _) = radial_cap();
    let covered = vec![ColumnBottom::Bone; start.len()];
    let patient = PatientBone {
        surface: &index,
        ct,
        region: None,
    };
    let params = BonePairingParams::default();
    pair_columns_with_bone(&columns, &start, &start, &covered, &patient, &params)
}

/// Over a 20 mm hole in the skull with the brain's soft tissue (+35 HU) beneath, the columns
/// continued over it are over a defect of the skull, every one (21 columns, as over the plain
/// opening); over the same hole with air beneath (a sinus, the nasal cavity) they are over an
/// air cavity instead; over a hole 9.6 mm across the soft tissue is not taken for a defect,
/// which must be 10 mm across (it is soft tissue with no bone beneath, a muscle's), but over a 20 mm hole with the brain under a small part of it
/// and a sinus under the rest it is. The columns over the bone are paired either way.
#[test]
fn tells_a_defect_of_the_skull_and_an_air_cavity_from_an_opening() {
    let kinds = |pairings: &[(u32, Pairing)]| {
        let count = |keep: fn(&Pairing) -> bool| pairings.iter().filter(|(_, p)| keep(p)).count();
        [
            count(|p| matches!(p, Pairing::OverOpening { .. })),
            count(|p| matches!(p, Pairing::OverSkullDefect { .. })),
            count(|p| matches!(p, Pairing::OverAirCavity { .. })),
            count(|p| matches!(p, Pairing::OverSoftTissue { .. })),
        ]
    };
    let (brain, report) = pair_over_hole(OPENING, |_| 35.0);
    let [open, defect, air, soft] = kinds(&brain);
    assert_eq!((defect, air, soft), (21, 0, 0), "{report:?}");
    assert_eq!(report.over_skull_defect, defect);
    assert_eq!(
        report.paired + open + defect + air,
        report.columns,
        "{report:?}"
    );
    assert!(report.paired >= 240, "{report:?}");
    let (sinus, report) = pair_over_hole(OPENING, |_| -1000.0);
    let [_, defect, air, _] = kinds(&sinus);
    assert_eq!((defect, air), (0, 21), "{report:?}");
    assert_eq!(report.over_air_cavity, air);
    // A hole 9.6 mm across: 5 columns continued over it, fewer than a 10 mm patch holds.
    let (small, report) = pair_over_hole(0.12, |_| 35.0);
    let [open, defect, air, soft] = kinds(&small);
    assert_eq!((open, defect, air, soft), (0, 0, 0, 5), "{report:?}");
    assert_eq!(report.over_soft_tissue, soft);
    // The 20 mm hole over the brain at one side (x > 2 mm: 3 columns, fewer than a 10 mm patch
    // holds) and over a sinus elsewhere: the hole is both, 21 columns, and its soft part is over
    // the defect.
    let (opened_sinus, report) =
        pair_over_hole(OPENING, |p| if p[0] > 2.0 { 35.0 } else { -1000.0 });
    let [_, defect, air, _] = kinds(&opened_sinus);
    assert_eq!((defect, air), (3, 18), "{report:?}");
}

/// A CT of one column along +z from z = 0 (0.5 mm voxels, 40 mm): each layer (up to its depth
/// in mm, its value in HU), soft tissue (+35 HU) below the last.
fn column_ct(layers: &[(f64, f32)]) -> ImageVolume {
    let (h, n) = (0.5, 80);
    let data = (0..n)
        .flat_map(|k| {
            let z = k as f64 * h;
            let v = layers.iter().find(|(to, _)| z < *to).map_or(35.0, |l| l.1);
            std::iter::repeat_n(v, 9)
        })
        .collect();
    ImageVolume::new(
        [3, 3, n],
        ImageVolume::axis_aligned_affine([h; 3], [-0.5, -0.5, 0.0]),
        crate::mesh::VoxelData::F32(data),
    )
    .unwrap()
}

/// A wall of +150 to +300 HU (thin bone at partial volume) in front of a cavity is found at its
/// front; not cartilage (+110 HU), not a wall with no cavity behind it within 6 mm, not one
/// behind air, not one beyond the reach. A narrow cavity at partial volume (-250 HU) is air.
#[test]
fn finds_a_thin_wall_in_front_of_a_cavity() {
    let rule = BeneathRule::default();
    let down = [0.0, 0.0, 1.0];
    let wall = |layers: &[(f64, f32)], reach: f64| {
        thin_wall(&column_ct(layers), [0.0; 3], down, reach, &rule)
    };
    let sinus = [(8.0, -100.0), (9.0, 220.0), (12.0, 40.0), (40.0, -1000.0)];
    let front = wall(&sinus, 20.0).expect("the sinus's front wall");
    // Between the samples at 7.75 mm (fat) and 8 mm (the wall's first voxel, at 8 to 8.5 mm).
    assert!((7.7..=8.3).contains(&front), "{front}");
    let narrow = [(8.0, -100.0), (9.0, 220.0), (10.5, 40.0), (13.0, -250.0)];
    assert!(wall(&narrow, 20.0).is_some());
    assert!(wall(&[(8.0, -100.0), (9.0, 110.0), (40.0, -1000.0)], 20.0).is_none());
    assert!(wall(
        &[(8.0, -100.0), (9.0, 220.0), (16.0, 40.0), (40.0, -1000.0)],
        20.0
    )
    .is_none());
    assert!(wall(
        &[(4.0, -800.0), (8.0, 40.0), (9.0, 220.0), (40.0, -1000.0)],
        20.0
    )
    .is_none());
    assert!(wall(&sinus, 6.0).is_none());
}

/// The CT's profile along one column: soft tissue for the window is a defect's, not with fat or
/// bone in it; air behind cartilage is an air cavity's, not behind thin bone (+200 HU).
#[test]
fn reads_what_lies_beneath_a_column() {
    let rule = BeneathRule::default();
    let column = column_ct;
    let down = [0.0, 0.0, 1.0];
    let soft = |layers: &[(f64, f32)]| soft_tissue_beneath(&column(layers), [0.0; 3], down, &rule);
    assert!(soft(&[]));
    // Up to 3 mm of fat right under the node is the scalp's, passed; 0.5 mm within the window
    // is a vessel's or a septum's (within 5 % of it); 3 mm within it is not, nor 6 mm under the
    // node (the orbit's fat).
    assert!(soft(&[(2.5, -100.0)]));
    assert!(soft(&[(5.0, 35.0), (5.5, -100.0)]));
    assert!(!soft(&[(5.0, 35.0), (8.0, -100.0)]));
    assert!(!soft(&[(6.0, -100.0)]));
    assert!(!soft(&[(10.0, 35.0), (14.0, 1000.0)]));
    // The window leaving the volume (40 mm deep) says nothing.
    assert!(!soft_tissue_beneath(
        &column(&[]),
        [0.0, 0.0, 25.0],
        down,
        &rule
    ));
    let air = |layers: &[(f64, f32)]| {
        air_without_bone_beneath(&column(layers), [0.0; 3], down, 5.0, &rule)
    };
    assert!(air(&[
        (2.0, 30.0),
        (6.0, -100.0),
        (8.0, 110.0),
        (40.0, -1000.0)
    ]));
    assert!(!air(&[
        (2.0, 30.0),
        (6.0, -100.0),
        (7.0, 200.0),
        (40.0, -1000.0)
    ]));
    // Air beyond the window (depth 5 + 20 mm) is not under this column's tissue.
    assert!(!air(&[(2.0, 30.0), (27.0, -100.0), (40.0, -1000.0)]));
    // Where the air begins: between the samples at 6 and 6.25 mm (fat, then air).
    let wall = air_before(
        &column(&[(6.1, -100.0), (40.0, -1000.0)]),
        [0.0; 3],
        down,
        10.0,
        &rule,
    )
    .unwrap();
    assert!((5.9..=6.6).contains(&wall), "{wall}");
    assert!(air_before(&column(&[(20.0, -100.0)]), [0.0; 3], down, 10.0, &rule).is_none());
}

/// Over a 20 mm hole in a skull whose tissue ends on air 3 mm above the bone's level (r = 43:
/// fat over a cavity) with a far wall of bone behind the air (r = 28 to 30, as the septum lies
/// behind the nasal cavity): the columns over the hole must not pair with the far wall (it is
/// within their reach, but behind air), and end on the air's wall, not in the air at the depth
/// their neighbours predict (r = 40).
#[test]
fn columns_over_a_cavity_end_on_its_wall_and_not_on_the_bone_behind_it() {
    let hole = OPENING;
    let ct = cap_ct(14.0, 78, |p| {
        let over_hole = polar_angle(p) <= hole;
        match norm(p) {
            r if r > 50.0 => -1000.0,
            r if r > 48.5 => 30.0,
            r if r > 43.0 => -100.0,
            r if r > 40.0 && !over_hole => -100.0,
            r if r > 34.0 && !over_hole => 1000.0,
            r if r > 30.0 => -1000.0,
            r if r > 28.0 => 1000.0,
            _ => 35.0,
        }
    });
    let (targets, pairings, report) = pair_cap(&with_far_wall(shell_with_hole(hole)), Some(&ct));
    let mut over_air = 0;
    for (target, (_, pairing)) in targets.iter().zip(&pairings) {
        let r = norm(target.position);
        assert!(r > 35.0, "paired behind the air: {pairing:?} at r = {r:.2}");
        if matches!(pairing, Pairing::OverAirCavity { .. }) {
            // On the wall, within the CT's 0.5 mm voxel.
            assert!((r - 43.0).abs() < 0.5, "{pairing:?} at r = {r:.2}");
            over_air += 1;
        }
    }
    assert_eq!(over_air, 21, "{report:?}");
    assert_eq!(report.over_air_cavity, over_air);
    assert!(report.stopped_at_air >= over_air, "{report:?}");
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

/// `shell` and a far wall of bone behind it, a sphere of r = 30.
fn with_far_wall(shell: crate::mesh::TriSurface) -> crate::mesh::TriSurface {
    joined(shell, &sphere(30.0, 96))
}

/// The two surfaces as one.
fn joined(mut a: crate::mesh::TriSurface, b: &crate::mesh::TriSurface) -> crate::mesh::TriSurface {
    let offset = a.positions.len() as u32;
    a.positions.extend(&b.positions);
    a.triangles
        .extend(b.triangles.iter().map(|t| t.map(|v| v + offset)));
    a
}

/// The skin's own edge blurred over a few mm (thick slices: rising from the skin's -300 HU
/// toward the tissue) is not air; air right under the skin is, and so is the cavity under the
/// tissue.
#[test]
fn the_skins_blurred_edge_is_not_air() {
    let rule = BeneathRule::default();
    let air = |layers: &[(f64, f32)]| {
        air_before(&column_ct(layers), [0.0; 3], [0.0, 0.0, 1.0], 10.0, &rule)
    };
    let blurred = [
        (1.0, -300.0),
        (1.5, -260.0),
        (2.0, -220.0),
        (2.5, -150.0),
        (6.1, -100.0),
        (40.0, -1000.0),
    ];
    let wall = air(&blurred).expect("the cavity under the fat");
    assert!((5.9..=6.6).contains(&wall), "{wall}");
    let under_the_skin = air(&[(1.0, -300.0), (40.0, -1000.0)]).unwrap();
    assert!(under_the_skin <= 1.25, "{under_the_skin}");
}

/// A skull (outer table r = 40) whose bone under the round opening has sunk to r = 24 (a
/// sunken bone flap, a defect's sloping rim), with `under(p)` (HU) between r = 40 and 24 there,
/// under the cap of radial columns: the columns over it meet no bone near their neighbours'
/// depth (r = 40) nor within the first crossing's reach (r = 26).
fn pair_over_sunken_bone(
    under: fn(Vec3) -> f32,
) -> (Vec<BoneTarget>, Vec<(u32, Pairing)>, BonePairingReport) {
    let flap = sphere_where(24.0, |angle| angle < OPENING + 0.1);
    let bone = joined(shell_with_opening(), &flap);
    fn beneath(p: Vec3) -> f32 {
        if norm(p) < 24.0 {
            1000.0
        } else {
            35.0
        }
    }
    let ct = cap_ct(14.0, 78, |p| match norm(p) {
        r if r > 50.0 => -1000.0,
        r if r > 48.5 => 30.0,
        r if r > 40.0 => -100.0,
        r if r > 34.0 && polar_angle(p) > OPENING => 1000.0,
        r if r > 24.0 && polar_angle(p) < OPENING => under(p),
        _ => beneath(p),
    });
    pair_cap(&bone, Some(&ct))
}

/// Under soft tissue (scar, +40 HU) the sunken bone is the bone under those columns: every one
/// continued over the plain opening (21) is put on it, along its own column, 14 mm deeper than
/// its neighbours, and counted as paired below a step, none over an opening or a defect. Under
/// fat (-100 HU, as the orbit's) the bone 14 mm deeper is another wall seen through an
/// opening: they stay over the opening at their neighbours' depth.
#[test]
fn columns_below_a_step_of_the_skull_are_put_on_the_bone_there() {
    let (_, _, directions) = radial_cap();
    let inside =
        OPENING - std::f64::consts::PI / 96.0 - BonePairingParams::default().max_lateral_mm / 40.0;
    let (targets, pairings, report) = pair_over_sunken_bone(|_| 40.0);
    let mut stepped = 0;
    for ((target, (_, pairing)), d) in targets.iter().zip(&pairings).zip(&directions) {
        let r = norm(target.position);
        let off_column = norm(sub(target.position, scale(*d, dot(target.position, *d))));
        if polar_angle(*d) < inside {
            assert!(matches!(pairing, Pairing::BelowStep { .. }), "{pairing:?}");
            assert!((r - 24.0).abs() < 0.05 && off_column < 1e-9, "r = {r:.3}");
            stepped += 1;
        }
    }
    assert_eq!(stepped, 21, "{report:?}");
    assert_eq!(report.below_step, stepped, "{report:?}");
    assert_eq!(
        (report.over_opening, report.over_skull_defect),
        (0, 0),
        "{report:?}"
    );
    assert_eq!(report.paired, report.columns, "{report:?}");

    let (targets, pairings, report) = pair_over_sunken_bone(|_| -100.0);
    assert_eq!(report.below_step, 0, "{report:?}");
    let mut continued = 0;
    for ((target, (_, pairing)), d) in targets.iter().zip(&pairings).zip(&directions) {
        if polar_angle(*d) < inside {
            assert!(
                matches!(pairing, Pairing::OverOpening { .. }),
                "{pairing:?}"
            );
            assert!((norm(target.position) - 40.0).abs() < 0.05);
            continued += 1;
        }
    }
    assert_eq!(continued, 21, "{report:?}");
}
