use super::*;
use crate::mesh::Element;

fn interior_fixed(mesh: &VolumeMesh, size: f64) -> Vec<bool> {
    mesh.positions
        .iter()
        .map(|p| p.iter().any(|&v| v.abs() < 1e-9 || (v - size).abs() < 1e-9))
        .collect()
}

#[test]
fn a_unit_cube_has_unit_scaled_jacobian() {
    let mesh = VolumeMesh::block([2.0, 3.0, 4.0], [1, 1, 1]);
    let (det, sj) = element_quality(&mesh, &mesh.elements[0]);
    assert!((det - 3.0).abs() < 1e-12, "det {det}");
    assert!((sj - 1.0).abs() < 1e-12);
}

#[test]
fn a_right_wedge_is_valid_and_a_flipped_one_is_not() {
    let mut mesh = VolumeMesh::default();
    for p in [
        [0.0, 0.0, 0.0],
        [1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0, 0.0, 1.0],
        [1.0, 0.0, 1.0],
        [0.0, 1.0, 1.0],
    ] {
        mesh.push_node(p);
    }
    mesh.push_element(Element::wedge6([0, 1, 2, 3, 4, 5]));
    let (det, sj) = element_quality(&mesh, &mesh.elements[0]);
    assert!(det > 0.0 && sj > 0.99, "det {det} sj {sj}");
    mesh.push_element(Element::wedge6([0, 2, 1, 3, 5, 4]));
    assert!(element_quality(&mesh, &mesh.elements[1]).0 < 0.0);
}

#[test]
fn analytic_gradient_matches_central_differences() {
    let mut mesh = VolumeMesh::block([3.0, 2.0, 4.0], [2, 2, 2]);
    let at = |i: usize, j: usize, k: usize| i + 3 * (j + 3 * k);
    // Distort the centre node so that several samples fall below the target.
    let n = at(1, 1, 1) as u32;
    mesh.positions[n as usize] = [2.6, 1.7, 0.6];
    let incident = node_elements(&mesh);
    let x = mesh.positions[n as usize];
    let (e0, g) = local_energy(&mesh, &incident[n as usize], n, x, 0.6, true);
    assert!(e0 > 0.1, "the distortion must be felt: {e0}");
    let h = 1e-6;
    for a in 0..3 {
        let mut xp = x;
        xp[a] += h;
        let mut xm = x;
        xm[a] -= h;
        let fd = (local_energy(&mesh, &incident[n as usize], n, xp, 0.6, false).0
            - local_energy(&mesh, &incident[n as usize], n, xm, 0.6, false).0)
            / (2.0 * h);
        assert!(
            (fd - g[a]).abs() < 1e-5 * (1.0 + fd.abs()),
            "axis {a}: {fd} vs {}",
            g[a]
        );
    }
}

#[test]
fn untangles_a_deliberately_tangled_block() {
    let size = 10.0;
    let mut mesh = VolumeMesh::block([size; 3], [5, 5, 5]);
    // Push two interior nodes through their neighbours.
    let at = |i: usize, j: usize, k: usize| i + 6 * (j + 6 * k);
    mesh.positions[at(2, 2, 2)] = [7.0, 6.5, 5.0];
    mesh.positions[at(3, 3, 3)] = [3.0, 2.5, 4.0];
    let before = jacobian_stats(&mesh, 0.2);
    assert!(before.non_positive >= 4, "{before:?}");
    let fixed = interior_fixed(&mesh, size);
    let params = RepairParams {
        release_fixed: false,
        ..params(fixed.clone())
    };
    let report = repair(&mut mesh, &params).unwrap();
    let after = jacobian_stats(&mesh, 0.2);
    assert_eq!(after.non_positive, 0, "{report:?}");
    assert_eq!(after.below_threshold, 0, "{after:?}");
    assert_eq!(report.repaired_elements, report.bad_elements_before);
    assert!(report.largest_move_mm > 1.0);
    let original = VolumeMesh::block([size; 3], [5, 5, 5]);
    for (n, f) in fixed.iter().enumerate() {
        if *f {
            assert_eq!(mesh.positions[n], original.positions[n]);
        }
    }
}

/// A block whose every boundary node is fixed, with the bottom face's node at (4, 4, 0) mm
/// pushed in its plane past its neighbours, folding the elements around it: only moving
/// that fixed node repairs them.
fn folded_bottom() -> (VolumeMesh, Vec<bool>, usize) {
    let size = 10.0;
    let mut mesh = VolumeMesh::block([size; 3], [5, 5, 5]);
    let fixed = interior_fixed(&mesh, size);
    let folded = 2 + 6 * 2;
    mesh.positions[folded] = [6.6, 6.4, 0.0];
    (mesh, fixed, folded)
}

/// The tests' settings: threshold 0.2, 60 sweeps, 3 rings, fixed nodes released when needed.
fn params(fixed: Vec<bool>) -> RepairParams {
    RepairParams {
        min_scaled_jacobian: 0.2,
        fixed,
        sweeps: 60,
        max_rings: 3,
        release_fixed: true,
        guessed: Vec::new(),
        surface_normals: Vec::new(),
    }
}

#[test]
fn released_surface_nodes_slide_in_their_plane_before_moving_freely() {
    let (mut mesh, fixed, _) = folded_bottom();
    let before = mesh.positions.clone();
    assert!(jacobian_stats(&mesh, 0.2).non_positive > 0);
    let mut params = params(fixed.clone());
    params.surface_normals = before
        .iter()
        .map(|p| (p[2] == 0.0).then_some([0.0, 0.0, 1.0]))
        .collect();
    let report = repair(&mut mesh, &params).unwrap();
    let after = jacobian_stats(&mesh, 0.2);
    assert_eq!(after.below_threshold, 0, "{report:?}");
    assert!(report.released_fixed_nodes > 0, "{report:?}");
    for (v, (a, b)) in before.iter().zip(&mesh.positions).enumerate() {
        if a[2] == 0.0 {
            assert_eq!(b[2], 0.0, "bottom node {v} left its plane: {b:?}");
        } else if fixed[v] {
            assert_eq!(a, b, "fixed node {v} off the bottom moved");
        }
    }
}

#[test]
fn guessed_fixed_nodes_are_released_before_the_others() {
    let (mut mesh, fixed, folded) = folded_bottom();
    let before = mesh.positions.clone();
    let mut params = params(fixed.clone());
    params.guessed = (0..mesh.node_count()).map(|v| v == folded).collect();
    let report = repair(&mut mesh, &params).unwrap();
    assert_eq!(jacobian_stats(&mesh, 0.2).below_threshold, 0, "{report:?}");
    assert_eq!(report.released_fixed_nodes, 1, "{report:?}");
    assert!(dist(mesh.positions[folded], before[folded]) > 0.5);
    for (v, (a, b)) in before.iter().zip(&mesh.positions).enumerate() {
        if fixed[v] && v != folded {
            assert_eq!(a, b, "fixed node {v} moved");
        }
    }
}
