#![cfg(not(target_arch = "wasm32"))]
//! The quadratic solid elements (C3D20, C3D20R, C3D15, C3D10 and their hybrid forms): patch
//! tests on distorted meshes, finite-difference tangents, a cantilever converging to beam
//! theory, and a cross-check with CalculiX 2.20 in the tissue regime (nearly incompressible
//! neo-Hookean, large strain).

use std::collections::HashMap;

use facetwin::fem::element::{
    evaluate_solid, shape::TET10_EDGES, Constitutive, ElementGeometry, ElementOutput,
    VolumetricTreatment, Want, MAX_DOFS,
};
use facetwin::fem::inp::ccx::{find_ccx, run_ccx};
use facetwin::fem::inp::quadratic::{HEX20_EDGES, WEDGE15_EDGES};
use facetwin::fem::inp::{write_inp, WriteOptions};
use facetwin::fem::material::{MaterialModel, MaterialPoint};
use facetwin::fem::problem::{Boundary, NamedMaterial, NodalForce, Problem, Section, Step};
use facetwin::fem::{solve, SolverOptions};
use facetwin::mesh::{Element, ElementKind, VolumeMesh};

const KINDS: [ElementKind; 4] = [
    ElementKind::Hex20,
    ElementKind::Hex20Reduced,
    ElementKind::Wedge15,
    ElementKind::Tet10,
];

/// The corner lists of the linear cells a hexahedron `h` (C3D8 order) is split into for `kind`.
fn cells_of_hex(kind: ElementKind, h: &[u32]) -> Vec<Vec<u32>> {
    match kind {
        ElementKind::Wedge15 => vec![
            vec![h[0], h[1], h[2], h[4], h[5], h[6]],
            vec![h[0], h[2], h[3], h[4], h[6], h[7]],
        ],
        ElementKind::Tet10 => [
            [0, 1, 2, 6],
            [0, 2, 3, 6],
            [0, 3, 7, 6],
            [0, 7, 4, 6],
            [0, 4, 5, 6],
            [0, 5, 1, 6],
        ]
        .iter()
        .map(|t| t.iter().map(|&i| h[i]).collect())
        .collect(),
        _ => vec![h[..8].to_vec()],
    }
}

fn edges(kind: ElementKind) -> &'static [[usize; 2]] {
    match kind {
        ElementKind::Wedge15 => &WEDGE15_EDGES,
        ElementKind::Tet10 => &TET10_EDGES,
        _ => &HEX20_EDGES,
    }
}

fn volume6(p: &[[f64; 3]], c: &[u32]) -> f64 {
    let x = |i: usize| p[c[i] as usize];
    let d = |a: [f64; 3], b: [f64; 3]| [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    let (a, b, e) = (d(x(0), x(1)), d(x(0), x(2)), d(x(0), x(3)));
    a[0] * (b[1] * e[2] - b[2] * e[1]) - a[1] * (b[0] * e[2] - b[2] * e[0])
        + a[2] * (b[0] * e[1] - b[1] * e[0])
}

/// A block of `cells` hexahedra over `size` (mm) turned into quadratic elements of `kind`, with
/// mid-side nodes at the edge midpoints, each element `hybrid` or not.
fn quadratic_block(
    kind: ElementKind,
    size: [f64; 3],
    cells: [usize; 3],
    hybrid: bool,
) -> VolumeMesh {
    let linear = VolumeMesh::block(size, cells);
    let mut mesh = VolumeMesh {
        positions: linear.positions.clone(),
        node_ids: linear.node_ids.clone(),
        ..VolumeMesh::default()
    };
    let mut mids: HashMap<[u32; 2], u32> = HashMap::new();
    for hex in &linear.elements {
        for mut corners in cells_of_hex(kind, hex.node_slice()) {
            if kind == ElementKind::Tet10 && volume6(&mesh.positions, &corners) < 0.0 {
                corners.swap(1, 2);
            }
            let mut nodes = corners.clone();
            for &[a, b] in edges(kind) {
                let key = [corners[a].min(corners[b]), corners[a].max(corners[b])];
                let id = *mids.entry(key).or_insert_with(|| {
                    let (pa, pb) = (
                        mesh.positions[key[0] as usize],
                        mesh.positions[key[1] as usize],
                    );
                    mesh.push_node([0, 1, 2].map(|k| 0.5 * (pa[k] + pb[k])))
                });
                nodes.push(id);
            }
            let mut element = Element::new(kind, &nodes);
            element.hybrid = hybrid;
            mesh.push_element(element);
        }
    }
    let all: Vec<u32> = (0..mesh.element_count() as u32).collect();
    mesh.element_sets.insert("EALL".into(), all);
    mesh
}

fn problem_on(mesh: VolumeMesh, model: MaterialModel, nlgeom: bool) -> Problem {
    Problem {
        mesh,
        materials: vec![NamedMaterial {
            name: "M".into(),
            model,
            density: 0.0,
        }],
        sections: vec![Section {
            element_set: "EALL".into(),
            material: "M".into(),
        }],
        step: Step {
            nlgeom,
            ..Step::default()
        },
        ..Problem::default()
    }
}

fn on_boundary(p: [f64; 3], size: [f64; 3]) -> bool {
    (0..3).any(|k| p[k].abs() < 1e-9 || (p[k] - size[k]).abs() < 1e-9)
}

/// Homogeneous deformation `u = (F - I) X` with a stretch, shear and volume change.
fn affine(p: [f64; 3]) -> [f64; 3] {
    let g = [
        [0.05, 0.02, -0.01],
        [0.01, -0.03, 0.02],
        [-0.02, 0.01, 0.04],
    ];
    [0, 1, 2].map(|i| g[i][0] * p[0] + g[i][1] * p[1] + g[i][2] * p[2])
}

#[test]
fn a_homogeneous_deformation_is_reproduced_exactly_on_distorted_quadratic_meshes() {
    let size = [2.0, 2.0, 2.0];
    for kind in KINDS {
        for hybrid in [false, true] {
            for nlgeom in [false, true] {
                let mut mesh = quadratic_block(kind, size, [2, 2, 2], hybrid);
                // Distort every interior node (corner and mid-side) by a different offset.
                for (i, p) in mesh.positions.iter_mut().enumerate() {
                    if !on_boundary(*p, size) {
                        let s = 0.12 * (1.0 + (i % 5) as f64 / 5.0);
                        *p = [p[0] + s, p[1] - 0.7 * s, p[2] + 0.4 * s];
                    }
                }
                let mut problem = problem_on(
                    mesh,
                    MaterialModel::NeoHookean { c10: 0.5, d1: 0.04 },
                    nlgeom,
                );
                let positions = problem.mesh.positions.clone();
                for (n, p) in positions.iter().enumerate() {
                    if on_boundary(*p, size) {
                        for (dof, value) in affine(*p).into_iter().enumerate() {
                            problem.boundaries.push(Boundary {
                                node: n as u32,
                                dof: dof as u8,
                                value,
                            });
                        }
                    }
                }
                let solution = solve(&problem, &SolverOptions::default())
                    .unwrap_or_else(|e| panic!("{kind:?} hybrid {hybrid}: {e}"));
                let worst = positions
                    .iter()
                    .zip(&solution.displacement)
                    .map(|(p, u)| {
                        let e = affine(*p);
                        (0..3).map(|k| (u[k] - e[k]).abs()).fold(0.0, f64::max)
                    })
                    .fold(0.0, f64::max);
                // Displacements of 0.1 mm; the residual tolerance leaves ~1e-9 mm.
                assert!(
                    worst < 1e-8,
                    "{kind:?} hybrid {hybrid} nlgeom {nlgeom}: patch test off by {worst:e} mm"
                );
            }
        }
    }
}

#[test]
fn element_tangents_match_central_differences_of_the_forces() {
    let material = MaterialModel::NeoHookean { c10: 0.4, d1: 0.05 }
        .build()
        .expect("a valid material");
    let law = Constitutive::Finite {
        material: material.as_ref(),
        point: MaterialPoint::default(),
    };
    for kind in KINDS {
        for hybrid in [false, true] {
            let mesh = quadratic_block(kind, [1.0, 1.2, 0.9], [1, 1, 1], hybrid);
            let element = mesh.elements[0];
            let geometry = ElementGeometry::new(&element, &mesh.positions).expect("valid");
            let n = element.kind.node_count();
            let u: Vec<[f64; 3]> = (0..n)
                .map(|a| {
                    let t = a as f64;
                    [
                        0.03 * (t * 0.7).sin(),
                        -0.02 * (t * 1.3).cos(),
                        0.025 * (t * 0.4).sin(),
                    ]
                })
                .collect();
            let mut out = ElementOutput::default();
            evaluate_solid(
                &geometry,
                &law,
                VolumetricTreatment::MeanDilatation,
                &u,
                Want::ForceTangent,
                &mut out,
            )
            .expect("not inverted");
            let k = out.stiffness.clone();
            let h = 1e-6;
            let mut worst: f64 = 0.0;
            let mut scale: f64 = 0.0;
            for c in 0..3 * n {
                let mut plus = u.clone();
                let mut minus = u.clone();
                plus[c / 3][c % 3] += h;
                minus[c / 3][c % 3] -= h;
                let mut fp = ElementOutput::default();
                let mut fm = ElementOutput::default();
                evaluate_solid(
                    &geometry,
                    &law,
                    VolumetricTreatment::MeanDilatation,
                    &plus,
                    Want::Force,
                    &mut fp,
                )
                .unwrap();
                evaluate_solid(
                    &geometry,
                    &law,
                    VolumetricTreatment::MeanDilatation,
                    &minus,
                    Want::Force,
                    &mut fm,
                )
                .unwrap();
                for r in 0..3 * n {
                    let fd = (fp.force[r] - fm.force[r]) / (2.0 * h);
                    worst = worst.max((fd - k[r * MAX_DOFS + c]).abs());
                    scale = scale.max(k[r * MAX_DOFS + c].abs());
                }
            }
            // Central differences with h = 1e-6: truncation ~1e-12 relative, rounding ~1e-9.
            assert!(
                worst < 1e-6 * scale,
                "{kind:?} hybrid {hybrid}: tangent off by {worst:e} (largest entry {scale:e})"
            );
        }
    }
}

/// Tip deflection (mm) of a cantilever `length x 1 x 1` mm clamped at x = 0 under a shear load
/// `load` (N) spread over the tip face by consistent nodal forces, small strain, nu = 0.
fn cantilever_tip(
    kind: ElementKind,
    hybrid: bool,
    cells: [usize; 3],
    length: f64,
    load: f64,
) -> f64 {
    let size = [length, 1.0, 1.0];
    let mesh = quadratic_block(kind, size, cells, hybrid);
    let mut problem = problem_on(
        mesh,
        MaterialModel::LinearElastic {
            youngs_modulus: 1000.0,
            poisson_ratio: 0.0,
        },
        false,
    );
    let positions = problem.mesh.positions.clone();
    for (n, p) in positions.iter().enumerate() {
        if p[0].abs() < 1e-9 {
            for dof in 0..3 {
                problem.boundaries.push(Boundary {
                    node: n as u32,
                    dof,
                    value: 0.0,
                });
            }
        }
    }
    // Consistent loads of a uniform traction on the 8-node tip faces: corners -1/12 and
    // mid-sides 1/3 of each face's share.
    let (ny, nz) = (cells[1] as f64, cells[2] as f64);
    let face_load = load / (ny * nz);
    let dy = 1.0 / ny;
    let dz = 1.0 / nz;
    let mut forces: HashMap<u32, f64> = HashMap::new();
    for (n, p) in positions.iter().enumerate() {
        if (p[0] - length).abs() > 1e-9 {
            continue;
        }
        let (fy, fz) = (p[1] / dy, p[2] / dz);
        let on_grid = |f: f64| (f - f.round()).abs() < 1e-9;
        let weight_of = |f: f64, cells: f64| {
            // How many faces share this position along one direction.
            if f.abs() < 1e-9 || (f - cells).abs() < 1e-9 {
                1.0
            } else {
                2.0
            }
        };
        let w = match (on_grid(fy), on_grid(fz)) {
            (true, true) => -weight_of(fy, ny) * weight_of(fz, nz) / 12.0,
            (true, false) => weight_of(fy, ny) / 3.0,
            (false, true) => weight_of(fz, nz) / 3.0,
            (false, false) => 0.0,
        };
        forces.insert(n as u32, w * face_load);
    }
    for (node, value) in forces {
        problem.forces.push(NodalForce {
            node,
            dof: 1,
            value,
        });
    }
    let tip_nodes: Vec<usize> = positions
        .iter()
        .enumerate()
        .filter(|(_, p)| (p[0] - length).abs() < 1e-9)
        .map(|(i, _)| i)
        .collect();
    let solution = solve(&problem, &SolverOptions::default()).expect("the cantilever solves");
    tip_nodes
        .iter()
        .map(|&i| solution.displacement[i][1])
        .sum::<f64>()
        / tip_nodes.len() as f64
}

#[test]
fn a_cantilever_of_quadratic_hexahedra_converges_to_timoshenko_beam_theory() {
    let (length, load, e): (f64, f64, f64) = (10.0, 0.1, 1000.0);
    // Timoshenko: P L^3 / (3 E I) + P L / (kappa G A), I = 1/12, G = E / 2 (nu = 0), kappa = 5/6.
    let exact = load * length.powi(3) / (3.0 * e / 12.0) + load * length / (5.0 / 6.0 * e / 2.0);
    for kind in [ElementKind::Hex20, ElementKind::Hex20Reduced] {
        let coarse = cantilever_tip(kind, false, [4, 1, 1], length, load);
        let fine = cantilever_tip(kind, false, [16, 2, 2], length, load);
        let (e_coarse, e_fine) = ((coarse - exact).abs() / exact, (fine - exact).abs() / exact);
        println!("{kind:?}: tip {coarse:.6} mm (4x1x1), {fine:.6} mm (16x2x2), beam theory {exact:.6} mm; errors {e_coarse:.2e}, {e_fine:.2e}");
        assert!(e_fine < e_coarse, "{kind:?}: no convergence");
        assert!(
            e_fine < 0.01,
            "{kind:?}: {e_fine:.3e} from beam theory on 16x2x2"
        );
    }
}

#[test]
fn c3d20r_agrees_with_calculix_on_a_nearly_incompressible_neo_hookean_block() {
    assert!(
        find_ccx().is_some(),
        "CalculiX (ccx) is not on the PATH: install Debian's calculix-ccx (./build.sh deps)"
    );
    let size = [4.0, 4.0, 8.0];
    let mesh = quadratic_block(ElementKind::Hex20Reduced, size, [2, 2, 4], false);
    // nu = 0.49: mu = 2 C10 = 0.01 MPa (soft tissue), K = 2 / D1 = 50 mu.
    let mut problem = problem_on(
        mesh,
        MaterialModel::NeoHookean {
            c10: 0.005,
            d1: 4.0,
        },
        true,
    );
    let positions = problem.mesh.positions.clone();
    for (n, p) in positions.iter().enumerate() {
        if p[2].abs() < 1e-9 {
            for dof in 0..3 {
                problem.boundaries.push(Boundary {
                    node: n as u32,
                    dof,
                    value: 0.0,
                });
            }
        }
        if (p[2] - size[2]).abs() < 1e-9 {
            // The top is pulled up 20 % and sheared 10 %.
            problem.boundaries.push(Boundary {
                node: n as u32,
                dof: 2,
                value: 0.2 * size[2],
            });
            problem.boundaries.push(Boundary {
                node: n as u32,
                dof: 0,
                value: 0.1 * size[2],
            });
        }
    }
    problem.step.initial_increment = 0.1;
    problem.step.max_increment = 0.1;
    let solution = solve(&problem, &SolverOptions::default()).expect("facetwin solves");
    let (deck, _) = write_inp(&problem, &WriteOptions::default()).expect("a deck");
    let dir = std::env::temp_dir().join(format!("facetwin-quadratic-ccx-{}", std::process::id()));
    let run = run_ccx(&deck, &dir, "job", 1).unwrap_or_else(|e| panic!("ccx: {e}"));
    let _ = std::fs::remove_dir_all(&dir);
    let scale = run
        .displacements
        .values()
        .flat_map(|u| u.iter().map(|v| v.abs()))
        .fold(0.0, f64::max);
    let mut worst: f64 = 0.0;
    for (i, id) in problem.mesh.node_ids.iter().enumerate() {
        let r = run.displacements[id];
        let u = solution.displacement[i];
        worst = worst.max((0..3).map(|k| (u[k] - r[k]).abs()).fold(0.0, f64::max));
    }
    println!(
        "C3D20R, nu = 0.49 neo-Hookean, 20 % stretch: max difference {:.3e} of {scale:.3} mm",
        worst / scale
    );
    // Same element, same law: the difference is the solvers' convergence tolerances.
    assert!(
        worst / scale < 1e-4,
        "facetwin and ccx differ by {:.3e}",
        worst / scale
    );
}
