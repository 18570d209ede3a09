//! What the CT shows beneath the columns: a defect of the skull, air, thin walls, the skin's
//! blurred edge, a step of the skull.

use super::super::beneath::{
    air_before, air_without_bone_beneath, soft_tissue_beneath, thin_bone_front_near,
};
use super::*;
use crate::register::vec::{dist, dot};

/// A CT of the cap over a skull with a round hole of angular radius `hole` about +z (0.5 mm
/// voxels): skin from r = 50 to 48.5 (+30 HU), fat (-100) to the bone's outer table at r = 40,
/// bone (+1000) to r = 34, and `beneath(p)` (HU) inside it and in the hole.
fn skull_ct(hole: f64, beneath: impl Fn(Vec3) -> f32) -> ImageVolume {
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

/// Over a 20 mm hole in the skull with the brain's soft tissue (+35 HU) beneath, the columns
/// continued over it are over a defect of the skull, every one (21 columns, as over the plain
/// opening); over the same hole with air beneath (a sinus, the nasal cavity) they are over an
/// air cavity instead; over a hole 9.6 mm across the soft tissue is not taken for a defect,
/// which must be 10 mm across (it is soft tissue with no bone beneath, a muscle's), and neither
/// is a 20 mm hole with the brain under a small part of it and a sinus under the rest; with the
/// brain under half of it, it is. The
/// columns over the bone are paired either way.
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
    // holds) and over a sinus elsewhere: the soft part is too small to show a hole in the skull
    // (air joins a defect's patch but does not make one), so it is soft tissue over an opening.
    let (opened_sinus, report) =
        pair_over_hole(OPENING, |p| if p[0] > 2.0 { 35.0 } else { -1000.0 });
    let [_, defect, air, soft] = kinds(&opened_sinus);
    assert_eq!((defect, air, soft), (0, 18, 3), "{report:?}");
    // Over the brain on the half x > -2 mm (12 columns, more than a 10 mm patch holds) and a
    // sinus under the rest: a defect that opens the sinus.
    let (half, report) = pair_over_hole(OPENING, |p| if p[0] > -2.0 { 35.0 } else { -1000.0 });
    let [_, defect, air, _] = kinds(&half);
    assert!(
        defect >= 6 && defect + air == 21,
        "{defect} {air} {report:?}"
    );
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

/// After the repair the QA finds a node's thin bone again as the rise through +150 HU nearest
/// the node along its column: of two plates (fronts at 8 and 14 mm), the one nearer; none when
/// no rise lies within the span, nor where the span begins inside a plate.
#[test]
fn finds_the_front_of_thin_bone_nearest_a_node() {
    let rule = BeneathRule::default();
    let ct = column_ct(&[(8.0, 40.0), (9.0, 220.0), (14.0, 40.0), (15.0, 250.0)]);
    let near = |depth: f64, span: f64| {
        thin_bone_front_near(&ct, [0.0; 3], [0.0, 0.0, 1.0], depth, span, &rule)
    };
    // Each front between the last soft-tissue sample and the plate's first voxel.
    let deeper = near(12.5, 5.0).unwrap();
    assert!((13.7..=14.3).contains(&deeper), "{deeper}");
    let shallower = near(10.0, 5.0).unwrap();
    assert!((7.7..=8.3).contains(&shallower), "{shallower}");
    assert_eq!(near(11.5, 1.5), None);
    assert_eq!(near(9.0, 0.5), None);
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
/// depth (r = 40) nor within the first crossing's reach (r = 26). Paired with `params`.
fn pair_over_sunken_bone(
    under: fn(Vec3) -> f32,
    params: &BonePairingParams,
) -> (Vec<BoneTarget>, Vec<(u32, Pairing)>, BonePairingReport) {
    let flap = sphere_where(24.0, |angle| angle < OPENING + 0.1);
    let bone = joined(shell_with_opening(), &flap);
    let ct = skull_ct(OPENING, |p| match norm(p) {
        r if r > 24.0 && polar_angle(p) < OPENING => under(p),
        r if r < 24.0 => 1000.0,
        _ => 35.0,
    });
    pair_cap_with(&bone, Some(&ct), params)
}

/// The columns of the radial cap well inside the round opening (not at its rim).
fn inside_the_opening(direction: Vec3) -> bool {
    let rim = std::f64::consts::PI / 96.0 + BonePairingParams::default().max_lateral_mm / 40.0;
    polar_angle(direction) < OPENING - rim
}

/// Under soft tissue (scar, +40 HU) the sunken bone is the bone under those columns: every one
/// continued over the plain opening (21) is put on it, along its own column, 14 mm deeper than
/// its neighbours, and counted as paired below a step, none over an opening or a defect. Under
/// fat (-100 HU, as the orbit's) the bone 14 mm deeper is another wall seen through an
/// opening: they stay over the opening at their neighbours' depth.
#[test]
fn columns_below_a_step_of_the_skull_are_put_on_the_bone_there() {
    let (_, _, directions) = radial_cap();
    let defaults = BonePairingParams::default();
    let (targets, pairings, report) = pair_over_sunken_bone(|_| 40.0, &defaults);
    let mut stepped = 0;
    for ((target, (_, pairing)), d) in targets.iter().zip(&pairings).zip(&directions) {
        let r = norm(target.position);
        let off_column = norm(sub(target.position, scale(*d, dot(target.position, *d))));
        if inside_the_opening(*d) {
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

    let (targets, pairings, report) = pair_over_sunken_bone(|_| -100.0, &defaults);
    assert_eq!(report.below_step, 0, "{report:?}");
    let mut continued = 0;
    for ((target, (_, pairing)), d) in targets.iter().zip(&pairings).zip(&directions) {
        if inside_the_opening(*d) {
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

/// Where the columns could reach the sunken bone (r = 24, 26 mm under the skin) only by
/// crossing (their bottom edges kept to 60 % of the skin's: no deeper than 20 mm, r = 30), they
/// stop there, short of it: below a step but capped, covered and not counted as on the bone.
#[test]
fn columns_below_a_step_deeper_than_they_can_reach_stop_short_of_it() {
    let (_, _, directions) = radial_cap();
    let params = BonePairingParams {
        min_bottom_edge_fraction: 0.6,
        ..BonePairingParams::default()
    };
    let (targets, pairings, report) = pair_over_sunken_bone(|_| 40.0, &params);
    let mut capped = 0;
    for ((target, (_, pairing)), d) in targets.iter().zip(&pairings).zip(&directions) {
        if inside_the_opening(*d) {
            let r = norm(target.position);
            assert!(
                matches!(
                    pairing,
                    Pairing::BelowStep {
                        capped: true,
                        thin: false,
                        ..
                    }
                ),
                "{pairing:?}"
            );
            assert!((r - 30.0).abs() < 0.05, "r = {r:.3}");
            assert!(pairing.at_predicted_depth() && !pairing.on_bone());
            capped += 1;
        }
    }
    assert_eq!(capped, 21, "{report:?}");
    assert_eq!(report.below_step_capped, capped, "{report:?}");
    assert_eq!(report.below_step, 0, "{report:?}");
    assert_eq!(report.paired + capped, report.columns, "{report:?}");
}

/// The cap's skull with, under its round opening, soft tissue (scar, +40 HU) down to a plate of
/// bone too thin for the bone surface (+200 HU from r = 25 to 24: bone under a mm thick shows
/// +150 to +300 HU at partial volume) over the brain (+35); with `fat`, 2 mm of fat (-100 HU,
/// r = 28 to 26) over the plate, as over a defect's sloping rim. The bone surface has the
/// opening only: no +300 HU surface under it.
fn thin_plate_under_the_opening(fat: bool) -> ImageVolume {
    skull_ct(OPENING, move |p| match norm(p) {
        _ if polar_angle(p) > OPENING => 35.0,
        r if r > 28.0 => 40.0,
        r if r > 26.0 && fat => -100.0,
        r if r > 25.0 => 40.0,
        r if r > 24.0 => 200.0,
        _ => 35.0,
    })
}

/// Below a step onto bone too thin for the bone surface, the columns go on its front (r = 25),
/// along their columns, and are counted as on thin bone; the front is found again from the skin
/// at the node's depth (as the QA reads it along the final column). Under soft tissue alone,
/// with no fat over the plate, the patch reads as a defect of the skull: faint values there are
/// the defect's dura and scar (a CT shows them up to about +260 HU), not bone.
#[test]
fn columns_below_a_step_onto_thin_bone_go_on_its_front() {
    let (start, columns, directions) = radial_cap();
    let rule = BeneathRule::default();
    let ct = thin_plate_under_the_opening(true);
    let (targets, pairings, report) = pair_cap(&shell_with_opening(), Some(&ct));
    let mut stepped = 0;
    for (((target, (_, pairing)), d), column) in
        targets.iter().zip(&pairings).zip(&directions).zip(&columns)
    {
        if !inside_the_opening(*d) {
            continue;
        }
        assert!(
            matches!(
                pairing,
                Pairing::BelowStep {
                    thin: true,
                    capped: false,
                    ..
                }
            ),
            "{pairing:?}"
        );
        let r = norm(target.position);
        let off_column = norm(sub(target.position, scale(*d, dot(target.position, *d))));
        assert!((r - 25.0).abs() < 0.5 && off_column < 1e-9, "r = {r:.3}");
        let skin = start[column[0] as usize];
        let depth = dist(skin, target.position);
        let inward = scale(*d, -1.0);
        // 5 mm either side: the cap's CT ends 11 mm under the plate.
        let front = thin_bone_front_near(&ct, skin, inward, depth, 5.0, &rule).unwrap();
        // Read from another start, the profile's 0.25 mm samples interpolate a little apart.
        assert!((front - depth).abs() < 0.05, "{front} vs {depth}");
        stepped += 1;
    }
    assert_eq!(stepped, 21, "{report:?}");
    assert_eq!(report.below_step_on_thin_bone, stepped, "{report:?}");
    assert_eq!(report.below_step, stepped, "{report:?}");

    let ct = thin_plate_under_the_opening(false);
    let (_, pairings, report) = pair_cap(&shell_with_opening(), Some(&ct));
    assert_eq!(report.below_step, 0, "{report:?}");
    for ((_, pairing), d) in pairings.iter().zip(&directions) {
        if inside_the_opening(*d) {
            assert!(
                matches!(pairing, Pairing::OverSkullDefect { .. }),
                "{pairing:?}"
            );
        }
    }
}
