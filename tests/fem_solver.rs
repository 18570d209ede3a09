#![cfg(not(target_arch = "wasm32"))]
//! Physics tests of the FE solver core: patch tests, element tangents against finite
//! differences, locking and mesh convergence of a nearly incompressible cantilever, quadratic
//! Newton convergence, constraints (MPC tie, truss), body loads and the error reports.
//!
//! The material is a compressible neo-Hookean written here (independent of the material
//! library): `W = mu/2 (I1bar - 3) + K/2 (J - 1)^2`.

use std::sync::Arc;

use facetwin::fem::element::{
    evaluate_solid, Constitutive, ElementGeometry, ElementOutput, VolumetricTreatment, Want,
    MAX_DOFS,
};
use facetwin::fem::material::{Hyperelastic, MaterialModel, MaterialPoint, Tangent};
use facetwin::fem::problem::{
    BodyLoad, Boundary, DofTerm, LinearConstraint, NamedMaterial, NodalForce, Section, Step, Truss,
};
use facetwin::fem::{LinearStrategy, Problem, SolveError, Solver, SolverOptions, TangentTreatment};
use facetwin::mesh::{Element, VolumeMesh};
use nalgebra::Matrix3;

#[derive(Debug, Clone, Copy)]
struct TestNeoHookean {
    mu: f64,
    bulk: f64,
}

impl Hyperelastic for TestNeoHookean {
    fn iso_energy(&self, f: &Matrix3<f64>, _: &MaterialPoint) -> f64 {
        let j = f.determinant();
        0.5 * self.mu * (j.powf(-2.0 / 3.0) * (f.transpose() * f).trace() - 3.0)
    }

    fn iso_stress_tangent(&self, f: &Matrix3<f64>, _: &MaterialPoint) -> (Matrix3<f64>, Tangent) {
        let j = f.determinant();
        let a = j.powf(-2.0 / 3.0);
        let i1 = (f.transpose() * f).trace();
        let g = f.try_inverse().unwrap().transpose();
        let p = (f - g * (i1 / 3.0)) * (self.mu * a);
        let mut t = Tangent::zeros();
        for i in 0..3 {
            for k in 0..3 {
                for jj in 0..3 {
                    for l in 0..3 {
                        let d = |x: usize, y: usize| if x == y { 1.0 } else { 0.0 };
                        let v = -2.0 / 3.0 * a * g[(jj, l)] * (f[(i, k)] - i1 / 3.0 * g[(i, k)])
                            + a * (d(i, jj) * d(k, l) - 2.0 / 3.0 * f[(jj, l)] * g[(i, k)]
                                + i1 / 3.0 * g[(i, l)] * g[(jj, k)]);
                        t[(i + 3 * k, jj + 3 * l)] = self.mu * v;
                    }
                }
            }
        }
        (p, t)
    }

    fn volumetric(&self, j: f64) -> [f64; 3] {
        [
            0.5 * self.bulk * (j - 1.0).powi(2),
            self.bulk * (j - 1.0),
            self.bulk,
        ]
    }

    fn small_strain_moduli(&self) -> (f64, f64) {
        (self.mu, self.bulk)
    }
}

fn material(mu: f64, bulk: f64) -> Vec<Arc<dyn Hyperelastic>> {
    vec![Arc::new(TestNeoHookean { mu, bulk })]
}

/// A problem on `mesh` with one material on every element and no loads yet.
fn problem_on(mesh: VolumeMesh, mu: f64, bulk: f64, nlgeom: bool) -> Problem {
    let mut mesh = mesh;
    mesh.element_sets
        .insert("ALL".into(), (0..mesh.elements.len() as u32).collect());
    Problem {
        mesh,
        materials: vec![NamedMaterial {
            name: "TISSUE".into(),
            model: MaterialModel::NeoHookean {
                c10: mu / 2.0,
                d1: 2.0 / bulk,
            },
            density: 1e-9,
        }],
        sections: vec![Section {
            element_set: "ALL".into(),
            material: "TISSUE".into(),
        }],
        step: Step {
            nlgeom,
            ..Step::default()
        },
        ..Problem::default()
    }
}

fn direct() -> SolverOptions {
    SolverOptions {
        linear: LinearStrategy::Direct,
        ..SolverOptions::default()
    }
}

fn solve_with(problem: &Problem, mu: f64, bulk: f64, options: &SolverOptions) -> Vec<[f64; 3]> {
    Solver::with_materials(problem, material(mu, bulk), options)
        .unwrap()
        .solve()
        .unwrap()
        .displacement
}

/// A deterministic pseudo-random number in [-1, 1].
fn jitter(seed: usize) -> f64 {
    let x = (seed as f64 * 12.9898 + 78.233).sin() * 43758.5453;
    2.0 * (x - x.floor()) - 1.0
}

/// A 2x2x2 block of hexahedra (or 16 wedges) with its interior nodes moved off the grid.
fn distorted_mesh(wedges: bool) -> VolumeMesh {
    let mut mesh = VolumeMesh::block([2.0, 2.0, 2.0], [2, 2, 2]);
    for (n, p) in mesh.positions.iter_mut().enumerate() {
        let interior = p.iter().all(|&c| c > 0.0 && c < 2.0);
        // Interior node and face-interior nodes on the faces move within their face.
        for (k, c) in p.iter_mut().enumerate() {
            if *c > 0.0 && *c < 2.0 {
                *c += 0.25 * jitter(3 * n + k) * if interior { 1.0 } else { 0.8 };
            }
        }
    }
    if wedges {
        let hexes = std::mem::take(&mut mesh.elements);
        for h in hexes {
            let n = h.nodes;
            mesh.elements
                .push(Element::wedge6([n[0], n[1], n[2], n[4], n[5], n[6]]));
            mesh.elements
                .push(Element::wedge6([n[0], n[2], n[3], n[4], n[6], n[7]]));
        }
        mesh.element_ids = (1..=mesh.elements.len() as u64).collect();
    }
    mesh
}

fn on_boundary(p: [f64; 3]) -> bool {
    p.iter()
        .any(|&c| c.abs() < 1e-12 || (c - 2.0).abs() < 1e-12)
}

fn linear_field(p: [f64; 3], scale: f64) -> [f64; 3] {
    let a = [[0.3, -0.1, 0.2], [0.05, -0.2, 0.1], [-0.15, 0.25, 0.1]];
    std::array::from_fn(|i| scale * (0.1 * i as f64 + (0..3).map(|k| a[i][k] * p[k]).sum::<f64>()))
}

#[test]
fn patch_test_reproduces_linear_fields_on_distorted_hexahedra_and_wedges() {
    for wedges in [false, true] {
        for (nlgeom, scale) in [(false, 1.0), (true, 0.05)] {
            let mesh = distorted_mesh(wedges);
            let mut problem = problem_on(mesh, 1.0, 50.0, nlgeom);
            let positions = problem.mesh.positions.clone();
            for (n, &p) in positions.iter().enumerate() {
                if on_boundary(p) {
                    let u = linear_field(p, scale);
                    for dof in 0..3 {
                        problem.boundaries.push(Boundary {
                            node: n as u32,
                            dof,
                            value: u[dof as usize],
                        });
                    }
                }
            }
            let options = SolverOptions {
                residual_tolerance: 1e-12,
                ..direct()
            };
            let u = solve_with(&problem, 1.0, 50.0, &options);
            let mut interior = 0;
            for (n, &p) in positions.iter().enumerate() {
                let expected = linear_field(p, scale);
                for i in 0..3 {
                    // Measured 3.9e-15 (NLGEOM, relative to the field's scale); 2.6x.
                    assert!(
                        (u[n][i] - expected[i]).abs() < 1e-14 * scale,
                        "wedges {wedges} nlgeom {nlgeom}: node {n} dof {i}: {} vs {}",
                        u[n][i],
                        expected[i]
                    );
                }
                interior += usize::from(!on_boundary(p));
            }
            assert!(interior >= 1);
        }
    }
}

/// Central differences of the element force against the element tangent, and of the energy
/// against the force, for hexahedra and wedges, both volumetric treatments, finite strain.
#[test]
fn element_tangent_matches_finite_differences_of_the_force() {
    let law = TestNeoHookean {
        mu: 0.7,
        bulk: 40.0,
    };
    for wedges in [false, true] {
        let mesh = distorted_mesh(wedges);
        let element = mesh.elements[0];
        let geometry = ElementGeometry::new(&element, &mesh.positions).unwrap();
        let n = geometry.node_count;
        let u: Vec<[f64; 3]> = (0..n)
            .map(|a| std::array::from_fn(|i| 0.08 * jitter(100 + 3 * a + i)))
            .collect();
        for treatment in [
            VolumetricTreatment::MeanDilatation,
            VolumetricTreatment::FullIntegration,
        ] {
            let constitutive = Constitutive::Finite {
                material: &law,
                point: MaterialPoint::default(),
            };
            let eval = |u: &[[f64; 3]], want: Want| {
                let mut out = ElementOutput::default();
                evaluate_solid(&geometry, &constitutive, treatment, u, want, &mut out).unwrap();
                out
            };
            let base = eval(&u, Want::ForceTangent);
            let h = 1e-6;
            let mut worst: f64 = 0.0;
            let mut worst_force: f64 = 0.0;
            let scale = base.stiffness.iter().fold(0.0f64, |a, b| a.max(b.abs()));
            for q in 0..3 * n {
                let mut plus = u.clone();
                let mut minus = u.clone();
                plus[q / 3][q % 3] += h;
                minus[q / 3][q % 3] -= h;
                let fp = eval(&plus, Want::Energy);
                let fm = eval(&minus, Want::Energy);
                let de = (fp.energy - fm.energy) / (2.0 * h);
                worst_force = worst_force.max((de - base.force[q]).abs());
                for p in 0..3 * n {
                    let fd = (fp.force[p] - fm.force[p]) / (2.0 * h);
                    let k = base.stiffness[p * MAX_DOFS + q];
                    worst = worst.max((fd - k).abs());
                    // Symmetric, as a pure displacement energy must be: measured 1.9e-16 of the
                    // largest entry (round-off), bound 5 ulp.
                    let kt = base.stiffness[q * MAX_DOFS + p];
                    assert!((k - kt).abs() <= 1e-15 * scale);
                }
            }
            // Central differences with h = 1e-6: measured at most 5.1e-10 of the largest entry
            // over both elements and treatments; 3x.
            assert!(
                worst <= 1.5e-9 * scale,
                "wedges {wedges} {treatment:?}: tangent error {worst:e} (scale {scale:e})"
            );
            let fscale = base.force[..3 * n]
                .iter()
                .fold(0.0f64, |a, b| a.max(b.abs()));
            // Measured at most 5.7e-10 of the largest force component; 2.6x.
            assert!(
                worst_force <= 1.5e-9 * fscale,
                "wedges {wedges} {treatment:?}: force vs energy {worst_force:e}"
            );
        }
    }
}

/// Cantilever of length 5, 1 x 1 section, clamped at x = 0, shear load P on the tip face.
fn cantilever(n: usize, bulk: f64, nlgeom: bool, load: f64) -> Problem {
    let cells = [5 * n, n, n];
    let mesh = VolumeMesh::block([5.0, 1.0, 1.0], cells);
    let mut problem = problem_on(mesh, 1.0, bulk, nlgeom);
    let positions = problem.mesh.positions.clone();
    let h = 1.0 / n as f64;
    for (k, p) in positions.iter().enumerate() {
        if p[0].abs() < 1e-12 {
            for dof in 0..3 {
                problem.boundaries.push(Boundary {
                    node: k as u32,
                    dof,
                    value: 0.0,
                });
            }
        }
        if (p[0] - 5.0).abs() < 1e-12 {
            // Tributary area of the node on the tip face (uniform shear traction).
            let wy = if p[1].abs() < 1e-12 || (p[1] - 1.0).abs() < 1e-12 {
                0.5
            } else {
                1.0
            };
            let wz = if p[2].abs() < 1e-12 || (p[2] - 1.0).abs() < 1e-12 {
                0.5
            } else {
                1.0
            };
            problem.forces.push(NodalForce {
                node: k as u32,
                dof: 2,
                value: -load * wy * wz * h * h,
            });
        }
    }
    problem
}

fn tip_deflection(problem: &Problem, u: &[[f64; 3]]) -> f64 {
    let tip: Vec<usize> = (0..u.len())
        .filter(|&k| (problem.mesh.positions[k][0] - 5.0).abs() < 1e-12)
        .collect();
    -tip.iter().map(|&k| u[k][2]).sum::<f64>() / tip.len() as f64
}

#[test]
fn mean_dilatation_does_not_lock_and_converges_for_nearly_incompressible_bending() {
    let bulk = 1000.0; // K / mu = 1000, nu = 0.4995
    let deflection = |n: usize, treatment: VolumetricTreatment| {
        let problem = cantilever(n, bulk, false, 1e-3);
        let options = SolverOptions {
            volumetric: treatment,
            ..direct()
        };
        tip_deflection(&problem, &solve_with(&problem, 1.0, bulk, &options))
    };
    let md: Vec<f64> = [1, 2, 4, 8]
        .iter()
        .map(|&n| deflection(n, VolumetricTreatment::MeanDilatation))
        .collect();
    // Richardson extrapolation of the two finest meshes (O(h^2) in displacement).
    let reference = md[3] + (md[3] - md[2]) / 3.0;
    let errors: Vec<f64> = md
        .iter()
        .map(|d| (d - reference).abs() / reference)
        .collect();
    for w in errors.windows(2) {
        assert!(w[1] < 0.6 * w[0], "errors must decrease: {errors:?}");
    }
    assert!(
        errors[2] < 0.05,
        "4 elements through the thickness: {errors:?}"
    );
    // Euler-Bernoulli with E = 3 mu (incompressible): P L^3 / (3 E I) with I = 1/12. The
    // extrapolated tip is measured 0.79 % off the beam (shear and the clamp's constraint); 2.5x.
    let beam = 1e-3 * 125.0 / (3.0 * 3.0 / 12.0);
    assert!(
        (reference - beam).abs() / beam < 0.02,
        "{reference} vs {beam}"
    );
    // Full integration locks: far too stiff on the same meshes.
    let full = deflection(2, VolumetricTreatment::FullIntegration);
    assert!(
        full < 0.5 * md[1],
        "full {full} vs mean dilatation {}",
        md[1]
    );
    // NLGEOM with a small load follows the small-strain solution: measured 9.6e-6 apart
    // (relative); 3x.
    let problem = cantilever(2, bulk, true, 1e-4);
    let nonlinear = tip_deflection(&problem, &solve_with(&problem, 1.0, bulk, &direct()));
    assert!(
        (nonlinear / 1e-1 - md[1]).abs() < 3e-5 * md[1],
        "{nonlinear} vs {}",
        md[1] * 1e-1
    );
}

#[test]
fn newton_converges_quadratically() {
    let mesh = VolumeMesh::block([2.0, 2.0, 4.0], [2, 2, 4]);
    let mut problem = problem_on(mesh, 1.0, 20.0, true);
    let positions = problem.mesh.positions.clone();
    for (k, p) in positions.iter().enumerate() {
        if p[2].abs() < 1e-12 {
            for dof in 0..3 {
                problem.boundaries.push(Boundary {
                    node: k as u32,
                    dof,
                    value: 0.0,
                });
            }
        }
        if (p[2] - 4.0).abs() < 1e-12 {
            problem.forces.push(NodalForce {
                node: k as u32,
                dof: 0,
                value: 0.02,
            });
        }
    }
    // Quadratic convergence is the exact tangent's property.
    let options = SolverOptions {
        residual_tolerance: 1e-13,
        line_search: false,
        tangent: TangentTreatment::Exact,
        ..direct()
    };
    let solution = Solver::with_materials(&problem, material(1.0, 20.0), &options)
        .unwrap()
        .solve()
        .unwrap();
    let increments = &solution.stats.increments;
    let r = &increments.last().unwrap().residuals;
    let r0 = r[0];
    let rel: Vec<f64> = r.iter().map(|x| x / r0).collect();
    // Where the error is small, the next residual goes like the square of this one: measured
    // `r_next / r^2` = 1.9 and 0.47 on the two steps above the floor; bound 2.6x.
    let mut quadratic = 0;
    for w in rel.windows(2) {
        // Above the round-off floor (~1e-13 of r0 here).
        if w[0] < 1e-2 && w[1] > 1e-11 {
            assert!(
                w[1] < 5.0 * w[0] * w[0],
                "not quadratic: {rel:?} ({increments:?})"
            );
            quadratic += 1;
        }
    }
    // Two steps between 1e-2 and the floor (measured).
    assert!(quadratic >= 2, "{rel:?} ({increments:?})");
    // Measured 1.07 mm: the load bends the column well beyond small strain.
    assert!(
        solution.stats.max_displacement_mm > 0.5,
        "{}",
        solution.stats.max_displacement_mm
    );
}

#[test]
fn singular_model_names_the_free_rigid_modes() {
    let problem = problem_on(
        VolumeMesh::block([1.0, 1.0, 1.0], [2, 2, 2]),
        1.0,
        10.0,
        true,
    );
    match Solver::with_materials(&problem, material(1.0, 10.0), &direct()) {
        Err(SolveError::Singular { modes }) => {
            assert_eq!(modes.len(), 6, "{modes:?}");
            let text = modes.join("; ");
            for m in [
                "translation along x",
                "translation along y",
                "translation along z",
                "rotation about x",
                "rotation about y",
                "rotation about z",
            ] {
                assert!(text.contains(m), "{text}");
            }
        }
        other => panic!("expected Singular, got {:?}", other.err()),
    }
    // Rollers on the base (z held only): free are x, y and the rotation about z.
    let mut problem = problem;
    for (k, p) in problem.mesh.positions.clone().iter().enumerate() {
        if p[2] == 0.0 {
            problem.boundaries.push(Boundary {
                node: k as u32,
                dof: 2,
                value: 0.0,
            });
        }
    }
    match Solver::with_materials(&problem, material(1.0, 10.0), &direct()) {
        Err(SolveError::Singular { modes }) => {
            let text = modes.join("; ");
            assert_eq!(modes.len(), 3, "{text}");
            assert!(text.contains("translation along x"), "{text}");
            assert!(text.contains("translation along y"), "{text}");
            assert!(text.contains("rotation about z"), "{text}");
        }
        other => panic!("expected Singular, got {:?}", other.err()),
    }
}

#[test]
fn inverted_element_is_reported_with_its_id() {
    let mut mesh = VolumeMesh::block([1.0, 1.0, 1.0], [1, 1, 2]);
    mesh.element_ids = vec![701, 702];
    let mut problem = problem_on(mesh, 1.0, 10.0, true);
    problem.step = Step {
        nlgeom: true,
        initial_increment: 1.0,
        min_increment: 0.5,
        max_increment: 1.0,
    };
    for (k, p) in problem.mesh.positions.clone().iter().enumerate() {
        if p[2] == 0.0 {
            for dof in 0..3 {
                problem.boundaries.push(Boundary {
                    node: k as u32,
                    dof,
                    value: 0.0,
                });
            }
        }
        // Push one top corner through the bottom of the upper element.
        if p == &[1.0, 1.0, 1.0] {
            problem.boundaries.push(Boundary {
                node: k as u32,
                dof: 2,
                value: -0.9,
            });
        }
    }
    match Solver::with_materials(&problem, material(1.0, 10.0), &direct())
        .unwrap()
        .solve()
    {
        Err(SolveError::InvertedElement { element_id, .. }) => assert_eq!(element_id, 702),
        other => panic!("expected InvertedElement, got {other:?}"),
    }
}

/// `u_c = w_a u_a + w_b u_b` in every direction, as three linear constraints.
fn tie(problem: &mut Problem, c: u32, masters: [(u32, f64); 2]) {
    for dof in 0..3 {
        let mut terms = vec![DofTerm {
            node: c,
            dof,
            coefficient: 1.0,
        }];
        terms.extend(masters.iter().map(|&(node, weight)| DofTerm {
            node,
            dof,
            coefficient: -weight,
        }));
        problem
            .constraints
            .push(LinearConstraint { terms, rhs: 0.0 });
    }
}

/// The assembled tangent is the derivative of the assembled force when a multi-point
/// constraint ties a node that elements share (as a thread's cone ties its host element): the
/// elements around that node scatter through the constraint's terms, the others through their
/// precomputed plans, and both must land in the same places.
#[test]
fn assembled_tangent_matches_finite_differences_with_a_tie_inside_the_mesh() {
    use facetwin::fem::assembly::Model;
    let mesh = VolumeMesh::block([3.0, 1.0, 1.0], [3, 1, 1]);
    let mut problem = problem_on(mesh, 1.0, 10.0, true);
    let find = |problem: &Problem, x: [f64; 3]| {
        problem.mesh.positions.iter().position(|p| *p == x).unwrap() as u32
    };
    let clamped: Vec<u32> = (0..problem.mesh.node_count() as u32)
        .filter(|&k| problem.mesh.positions[k as usize][0] == 0.0)
        .collect();
    problem.boundaries.extend(clamped.iter().flat_map(|&node| {
        (0..3).map(move |dof| Boundary {
            node,
            dof,
            value: 0.0,
        })
    }));
    // The shared corner (2, 1, 1) of the second and third elements follows two far nodes.
    let c = find(&problem, [2.0, 1.0, 1.0]);
    let a = find(&problem, [3.0, 1.0, 1.0]);
    let b = find(&problem, [1.0, 0.0, 0.0]);
    tie(&mut problem, c, [(a, 0.4), (b, 0.6)]);
    let materials = vec![std::sync::Arc::from(
        problem.materials[0].model.build().unwrap(),
    )];
    let model = Model::new(&problem, materials, Default::default()).unwrap();
    let n = model.unknowns();
    let x: Vec<f64> = (0..n).map(|i| 0.02 * ((i * 7 % 11) as f64 - 5.0)).collect();
    let residual_at = |x: &[f64]| {
        let mut full = vec![[0.0; 3]; model.map.node_count];
        model.map.expand(x, 1.0, &mut full);
        let mut r = vec![0.0; n];
        model
            .assemble(&full, Want::Force, TangentTreatment::Exact, &mut r, None)
            .unwrap();
        r
    };
    let mut full = vec![[0.0; 3]; model.map.node_count];
    model.map.expand(&x, 1.0, &mut full);
    let mut r = vec![0.0; n];
    let mut upper = vec![0.0; model.pattern.nnz()];
    model
        .assemble(
            &full,
            Want::ForceTangent,
            TangentTreatment::Exact,
            &mut r,
            Some(&mut upper),
        )
        .unwrap();
    let h = 1e-6;
    let mut worst = 0.0f64;
    for col in 0..n {
        let (mut plus, mut minus) = (x.clone(), x.clone());
        plus[col] += h;
        minus[col] -= h;
        let (rp, rm) = (residual_at(&plus), residual_at(&minus));
        for row in 0..=col {
            let fd = (rp[row] - rm[row]) / (2.0 * h);
            // Column `col` of the upper triangle holds rows `row <= col`.
            let (from, to) = (model.pattern.col_ptr[col], model.pattern.col_ptr[col + 1]);
            let stored = model.pattern.row_idx[from..to]
                .binary_search(&row)
                .map_or(0.0, |k| upper[from + k]);
            worst = worst.max((stored - fd).abs());
        }
    }
    // Central differences with h = 1e-6: measured 7.9e-10; 3x.
    assert!(
        worst < 2.5e-9,
        "tangent off its finite differences by {worst}"
    );
}

/// A node in no element tied to `0.25 a + 0.75 b` carries a force: the same as splitting the
/// force onto `a` and `b` by the weights.
#[test]
fn mpc_tie_transfers_force_and_follows_its_masters() {
    let base = || {
        let mesh = VolumeMesh::block([2.0, 1.0, 1.0], [2, 1, 1]);
        let mut problem = problem_on(mesh, 1.0, 10.0, true);
        for (k, p) in problem.mesh.positions.clone().iter().enumerate() {
            if p[0] == 0.0 {
                for dof in 0..3 {
                    problem.boundaries.push(Boundary {
                        node: k as u32,
                        dof,
                        value: 0.0,
                    });
                }
            }
        }
        problem
    };
    let find = |problem: &Problem, x: [f64; 3]| {
        problem.mesh.positions.iter().position(|p| *p == x).unwrap() as u32
    };
    let mut tied = base();
    let a = find(&tied, [2.0, 1.0, 1.0]);
    let b = find(&tied, [2.0, 0.0, 1.0]);
    let c = tied.mesh.push_node([2.0, 0.25, 1.0]);
    tie(&mut tied, c, [(a, 0.25), (b, 0.75)]);
    tied.forces.push(NodalForce {
        node: c,
        dof: 2,
        value: -0.2,
    });
    let u_tied = solve_with(&tied, 1.0, 10.0, &direct());
    let mut split = base();
    split.forces.push(NodalForce {
        node: a,
        dof: 2,
        value: -0.05,
    });
    split.forces.push(NodalForce {
        node: b,
        dof: 2,
        value: -0.15,
    });
    let u_split = solve_with(&split, 1.0, 10.0, &direct());
    // The same equations up to round-off: measured 2.2e-16 mm on displacements up to 2.5 mm;
    // bound 10 ulp of 2.5 (the factorisation's kernels differ by CPU).
    for k in 0..split.mesh.node_count() {
        for i in 0..3 {
            assert!((u_tied[k][i] - u_split[k][i]).abs() < 5e-15, "node {k}");
        }
    }
    // Exact by elimination (measured 0); bound a few ulp.
    let (ua, ub, uc) = (u_tied[a as usize], u_tied[b as usize], u_tied[c as usize]);
    for ((ta, tb), tc) in ua.iter().zip(&ub).zip(&uc) {
        assert!((tc - (0.25 * ta + 0.75 * tb)).abs() < 1e-15);
    }
    // Measured -2.45 mm.
    assert!(u_tied[c as usize][2] < -1.0, "{:?}", u_tied[c as usize]);
}

/// A cable pulled along its axis follows `u = F L / (E A)` (small strain and NLGEOM); pushed, it
/// has no stiffness and the solve reports it instead of returning a wrong answer.
#[test]
fn truss_carries_axial_load_and_cable_goes_slack_in_compression() {
    for nlgeom in [false, true] {
        let mut mesh = VolumeMesh::default();
        let a = mesh.push_node([0.0, 0.0, 0.0]);
        let b = mesh.push_node([10.0, 0.0, 0.0]);
        let mut problem = problem_on(mesh, 1.0, 10.0, nlgeom);
        for dof in 0..3 {
            problem.boundaries.push(Boundary {
                node: a,
                dof,
                value: 0.0,
            });
        }
        for dof in 1..3 {
            problem.boundaries.push(Boundary {
                node: b,
                dof,
                value: 0.0,
            });
        }
        problem.trusses.push(Truss {
            nodes: [a, b],
            area: 0.5,
            modulus: 200.0,
            tension_only: true,
        });
        problem.forces.push(NodalForce {
            node: b,
            dof: 0,
            value: 2.0,
        });
        let u = solve_with(&problem, 1.0, 10.0, &direct());
        let expected = 2.0 * 10.0 / (200.0 * 0.5);
        // Measured exact (0); bound 5 ulp.
        assert!(
            (u[b as usize][0] - expected).abs() < 1e-15 * expected,
            "{nlgeom}: {:?}",
            u[b as usize]
        );
        // In compression a cable has no stiffness: reported, not a wrong answer.
        problem.forces[0].value = -2.0;
        let result = Solver::with_materials(&problem, material(1.0, 10.0), &direct())
            .unwrap()
            .solve();
        assert!(
            result.is_err(),
            "{nlgeom}: a slack cable cannot hold a push"
        );
    }
}

/// A column under its own weight with nu = 0 on rollers: the 1D bar solution
/// `u(L) = rho g L^2 / (2 E)` is exact at the nodes with consistent loads.
#[test]
fn body_load_gives_the_self_weight_column_solution() {
    let (mu, bulk) = (1.0, 2.0 / 3.0); // E = 2 mu (1 + nu) = 2, nu = 0
    let mesh = VolumeMesh::block([1.0, 1.0, 4.0], [1, 1, 4]);
    let mut problem = problem_on(mesh, mu, bulk, false);
    problem.materials[0].density = 1e-3;
    problem.body_loads.push(BodyLoad {
        element_set: "ALL".into(),
        acceleration: [0.0, 0.0, -100.0],
    });
    for (k, p) in problem.mesh.positions.clone().iter().enumerate() {
        problem.boundaries.push(Boundary {
            node: k as u32,
            dof: 0,
            value: 0.0,
        });
        problem.boundaries.push(Boundary {
            node: k as u32,
            dof: 1,
            value: 0.0,
        });
        if p[2] == 0.0 {
            problem.boundaries.push(Boundary {
                node: k as u32,
                dof: 2,
                value: 0.0,
            });
        }
    }
    let u = solve_with(&problem, mu, bulk, &direct());
    let top = problem
        .mesh
        .positions
        .iter()
        .position(|p| p[2] == 4.0)
        .unwrap();
    // E_oedometric = K + 4/3 mu = 2 for nu = 0.
    let expected = -1e-3 * 100.0 * 16.0 / (2.0 * 2.0);
    // Measured 3.3e-16 mm off (round-off); 3x.
    assert!(
        (u[top][2] - expected).abs() < 1e-15,
        "{} vs {expected}",
        u[top][2]
    );
}

#[test]
fn pcg_with_a_reused_factorization_matches_the_direct_solve() {
    let problem = cantilever(2, 100.0, true, 2e-3);
    let direct_u = solve_with(&problem, 1.0, 100.0, &direct());
    // Measured 8.6e-15 (double) and 2.1e-13 (single) of the tip deflection; 3x.
    for (strategy, tolerance) in [
        (
            LinearStrategy::reused_factorization(facetwin::fem::Precision::Double),
            3e-14,
        ),
        (
            LinearStrategy::reused_factorization(facetwin::fem::Precision::Single),
            6e-13,
        ),
    ] {
        let options = SolverOptions {
            linear: strategy,
            ordering: facetwin::fem::OrderingChoice::NestedDissection,
            ..SolverOptions::default()
        };
        let u = solve_with(&problem, 1.0, 100.0, &options);
        let scale = tip_deflection(&problem, &direct_u);
        for (a, b) in u.iter().zip(&direct_u) {
            for i in 0..3 {
                assert!((a[i] - b[i]).abs() < tolerance * scale, "{strategy:?}");
            }
        }
    }
}

#[test]
fn projected_and_exact_tangents_reach_the_same_large_deflection() {
    // Bending a third of the length compresses one side: indefinite element tangents there.
    let problem = cantilever(2, 100.0, true, 0.05);
    let solve = |tangent| {
        let options = SolverOptions {
            tangent,
            ..direct()
        };
        Solver::with_materials(&problem, material(1.0, 100.0), &options)
            .unwrap()
            .solve()
            .unwrap()
    };
    let exact = solve(TangentTreatment::Exact);
    let projected = solve(TangentTreatment::Projected);
    let scale = tip_deflection(&problem, &exact.displacement);
    // Measured 3.65 mm: three quarters of the length.
    assert!(scale > 3.0, "tip deflection {scale}");
    // Only the Newton path differs: the residual, hence the equilibrium, is the same. Both
    // stop within the residual tolerance 1e-8: measured 2.7e-9 of the tip deflection; 3x.
    for (a, b) in projected.displacement.iter().zip(&exact.displacement) {
        for i in 0..3 {
            assert!((a[i] - b[i]).abs() < 8e-9 * scale, "{a:?} vs {b:?}");
        }
    }
    assert_eq!(projected.stats.indefinite_factorizations, 0);
}

#[test]
fn quasi_newton_on_a_reused_factorization_matches_the_direct_solve() {
    // A large tip load (deflection of three quarters of the length): strongly nonlinear.
    let problem = cantilever(2, 100.0, true, 0.05);
    let reference = Solver::with_materials(&problem, material(1.0, 100.0), &direct())
        .unwrap()
        .solve()
        .unwrap();
    let scale = tip_deflection(&problem, &reference.displacement);
    // Measured 3.65 mm.
    assert!(scale > 3.0, "tip deflection {scale}");
    // Both stop within the residual tolerance 1e-8: measured 3.9e-10 (BFGS) and 2.5e-11
    // (modified Newton) of the tip deflection; 3x.
    for (strategy, tolerance) in [
        (LinearStrategy::bfgs(), 1.2e-9),
        (LinearStrategy::modified_newton(), 7.5e-11),
    ] {
        let options = SolverOptions {
            linear: strategy,
            ..SolverOptions::default()
        };
        let solution = Solver::with_materials(&problem, material(1.0, 100.0), &options)
            .unwrap()
            .solve()
            .unwrap();
        for (a, b) in solution.displacement.iter().zip(&reference.displacement) {
            for i in 0..3 {
                assert!((a[i] - b[i]).abs() < tolerance * scale, "{strategy:?}");
            }
        }
        let stats = &solution.stats;
        // bulk / shear = 100: the default single-precision factor is good enough here.
        assert!(
            !stats
                .warnings
                .iter()
                .any(|w| w.contains("double precision")),
            "{:?}",
            stats.warnings
        );
        assert!(
            stats.factorizations < stats.newton_iterations,
            "{strategy:?}: {} factorizations for {} iterations",
            stats.factorizations,
            stats.newton_iterations
        );
    }
}

#[test]
fn single_precision_factor_falls_back_to_double_on_an_ill_conditioned_tangent() {
    // bulk / shear = 1e5: seven digits of f32 cannot solve this tangent to 1e-2.
    let bulk = 1e5;
    let problem = cantilever(2, bulk, true, 2e-3);
    let reference = solve_with(&problem, 1.0, bulk, &direct());
    let options = SolverOptions {
        linear: LinearStrategy::bfgs(),
        ..SolverOptions::default()
    };
    let solution = Solver::with_materials(&problem, material(1.0, bulk), &options)
        .unwrap()
        .solve()
        .unwrap();
    assert!(
        solution
            .stats
            .warnings
            .iter()
            .any(|w| w.contains("double precision")),
        "no fallback: {:?}",
        solution.stats.warnings
    );
    // Within the residual tolerance 1e-8: measured 2.1e-8 of the tip deflection; 3x.
    let scale = tip_deflection(&problem, &reference);
    for (a, b) in solution.displacement.iter().zip(&reference) {
        for i in 0..3 {
            assert!((a[i] - b[i]).abs() < 6e-8 * scale, "{a:?} vs {b:?}");
        }
    }
}

#[test]
fn a_reloaded_solver_gives_the_fresh_solvers_answer_and_refuses_a_new_structure() {
    // A sweep's second value: same mesh and supports, a larger tip load.
    let (first, second) = (
        cantilever(2, 100.0, true, 0.02),
        cantilever(2, 100.0, true, 0.05),
    );
    let options = SolverOptions::default();
    let mut solver = Solver::owning(first, &options).unwrap();
    let start = solver.solve().unwrap().displacement;
    solver.reload(second.clone()).unwrap();
    let continued = solver.solve_from(&start, 1.0).unwrap().displacement;
    let fresh = Solver::owning(second.clone(), &options)
        .unwrap()
        .solve()
        .unwrap()
        .displacement;
    // 2.5 times the load: well beyond the first state (geometric stiffening keeps it below 2.5).
    let (scale, before) = (
        tip_deflection(&second, &fresh),
        tip_deflection(&second, &start),
    );
    assert!(scale > 1.3 * before, "{scale} vs {before}");
    // Both within the residual tolerance 1e-8: measured 1.6e-10 of the tip deflection; 3x.
    for (a, b) in continued.iter().zip(&fresh) {
        for i in 0..3 {
            assert!((a[i] - b[i]).abs() < 5e-10 * scale, "{a:?} vs {b:?}");
        }
    }

    let finer = cantilever(3, 100.0, true, 0.05);
    let err = solver.reload(finer).unwrap_err();
    assert!(err.contains("differ"), "{err}");
    let mut more_supports = second;
    more_supports.boundaries.push(Boundary {
        node: (more_supports.mesh.node_count() - 1) as u32,
        dof: 0,
        value: 0.0,
    });
    let err = solver.reload(more_supports).unwrap_err();
    assert!(err.contains("fixed degrees of freedom"), "{err}");
}
