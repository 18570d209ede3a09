#![cfg(not(target_arch = "wasm32"))]
//! Hyperelastic materials: closed-form stresses, finite-difference tangents and energies,
//! objectivity, the small-strain limit, parameter checks and the muscle's fibre behaviour.
//!
//! The closed forms here are derived independently of the implementation (which assembles
//! `P = dW/dF` from invariant derivatives): incompressible Cauchy stress differences from
//! `sigma = -p I + 2 W1 b - 2 W2 b^-1`, and the compressible decoupled Cauchy stress
//! `sigma = 2/J dev[(W1 + I1bar W2) bbar - W2 bbar^2] + U'(J) I`.

use facetwin::fem::material::{
    Hyperelastic, MaterialModel, MaterialPoint, Muscle, Tangent, Tissue,
};
use nalgebra::{Matrix3, Rotation3, Vector3};

// ---------------------------------------------------------------- test materials (MPa, 1/MPa)

const C10: f64 = 0.0025;
const C01: f64 = 0.0008;
const C20: f64 = 0.001175;
const C30: f64 = 0.0004;
const D1: f64 = 8.0;
const D2: f64 = 20.0;
const D3: f64 = 50.0;

fn neo_hookean() -> MaterialModel {
    MaterialModel::NeoHookean { c10: C10, d1: D1 }
}

fn mooney_rivlin() -> MaterialModel {
    MaterialModel::MooneyRivlin {
        c10: C10,
        c01: C01,
        d1: D1,
    }
}

fn yeoh() -> MaterialModel {
    MaterialModel::Yeoh {
        c10: C10,
        c20: C20,
        c30: C30,
        d1: D1,
        d2: D2,
        d3: D3,
    }
}

fn linear() -> MaterialModel {
    MaterialModel::LinearElastic {
        youngs_modulus: 0.015,
        poisson_ratio: 0.49,
    }
}

const E_REST: f64 = 0.006;
const E_ACTIVE: f64 = 0.110;
const SIGMA_MAX: f64 = 0.3;

fn muscle() -> MaterialModel {
    MaterialModel::Muscle {
        c10: 0.001,
        d1: D1,
        fibre_modulus_rest: E_REST,
        fibre_modulus_active: E_ACTIVE,
        max_active_stress: SIGMA_MAX,
    }
}

/// Every material with the points it is tested at (the muscle with and without fibre).
fn cases() -> Vec<(&'static str, Box<dyn Hyperelastic>, MaterialPoint)> {
    let at_rest = MaterialPoint::default();
    let fibre = MaterialPoint {
        fibre: Some(Vector3::new(1.0, 2.0, 2.0) / 3.0),
        activation: 0.4,
    };
    vec![
        ("linear", linear().build().unwrap(), at_rest),
        ("neo-Hookean", neo_hookean().build().unwrap(), at_rest),
        ("Mooney-Rivlin", mooney_rivlin().build().unwrap(), at_rest),
        ("Yeoh", yeoh().build().unwrap(), at_rest),
        ("muscle without fibre", muscle().build().unwrap(), at_rest),
        ("muscle with fibre", muscle().build().unwrap(), fibre),
        (
            "muscle, optimal stretch 0.9",
            Box::new(Muscle {
                optimal_stretch: 0.9,
                ..Muscle::new(0.001, D1, E_REST, E_ACTIVE, SIGMA_MAX)
            }),
            MaterialPoint {
                activation: 0.8,
                ..fibre
            },
        ),
    ]
}

// ---------------------------------------------------------------- independent closed forms

/// `(W1, W2)` of the isotropic part, written out per model from its energy.
fn invariant_slopes(model: &MaterialModel, i1bar: f64) -> (f64, f64) {
    let x = i1bar - 3.0;
    match *model {
        MaterialModel::NeoHookean { c10, .. } | MaterialModel::Muscle { c10, .. } => (c10, 0.0),
        MaterialModel::MooneyRivlin { c10, c01, .. } => (c10, c01),
        MaterialModel::Yeoh { c10, c20, c30, .. } => (c10 + 2.0 * c20 * x + 3.0 * c30 * x * x, 0.0),
        MaterialModel::LinearElastic {
            youngs_modulus: e,
            poisson_ratio: nu,
        } => (e / (4.0 * (1.0 + nu)), 0.0),
    }
}

/// `U'(J)` written out per model.
fn pressure(model: &MaterialModel, j: f64) -> f64 {
    let e = j - 1.0;
    match *model {
        MaterialModel::NeoHookean { d1, .. }
        | MaterialModel::MooneyRivlin { d1, .. }
        | MaterialModel::Muscle { d1, .. } => 2.0 * e / d1,
        MaterialModel::Yeoh { d1, d2, d3, .. } => {
            2.0 * e / d1 + 4.0 * e.powi(3) / d2 + 6.0 * e.powi(5) / d3
        }
        MaterialModel::LinearElastic {
            youngs_modulus: e_mod,
            poisson_ratio: nu,
        } => e * e_mod / (3.0 * (1.0 - 2.0 * nu)),
    }
}

/// The decoupled compressible Cauchy stress of the isotropic models for any `F`.
fn cauchy_closed_form(model: &MaterialModel, f: &Matrix3<f64>) -> Matrix3<f64> {
    let j = f.determinant();
    let bbar = f * f.transpose() * j.powf(-2.0 / 3.0);
    let i1bar = bbar.trace();
    let (w1, w2) = invariant_slopes(model, i1bar);
    let bbar2 = bbar * bbar;
    let dev = |m: Matrix3<f64>| m - Matrix3::identity() * (m.trace() / 3.0);
    dev(bbar * (w1 + i1bar * w2) - bbar2 * w2) * (2.0 / j)
        + Matrix3::identity() * pressure(model, j)
}

fn cauchy(material: &dyn Hyperelastic, f: &Matrix3<f64>, at: &MaterialPoint) -> Matrix3<f64> {
    material.stress(f, at) * f.transpose() / f.determinant()
}

fn uniaxial(lambda: f64) -> Matrix3<f64> {
    Matrix3::from_diagonal(&Vector3::new(lambda, lambda.powf(-0.5), lambda.powf(-0.5)))
}

fn equibiaxial(lambda: f64) -> Matrix3<f64> {
    Matrix3::from_diagonal(&Vector3::new(lambda, lambda, lambda.powi(-2)))
}

fn simple_shear(gamma: f64) -> Matrix3<f64> {
    let mut f = Matrix3::identity();
    f[(0, 1)] = gamma;
    f
}

fn isotropic_models() -> Vec<(&'static str, MaterialModel)> {
    vec![
        ("linear", linear()),
        ("neo-Hookean", neo_hookean()),
        ("Mooney-Rivlin", mooney_rivlin()),
        ("Yeoh", yeoh()),
        ("muscle without fibre", muscle()),
    ]
}

fn assert_close(what: &str, got: f64, want: f64, scale: f64, tol: f64) {
    assert!(
        (got - want).abs() <= tol * scale,
        "{what}: got {got:.9e}, want {want:.9e} (scale {scale:.3e})"
    );
}

#[test]
fn incompressible_stress_differences_match_closed_forms() {
    let at = MaterialPoint::default();
    for (name, model) in isotropic_models() {
        let material = model.build().unwrap();
        for step in 1..=10 {
            let lambda = 1.0 + 0.1 * f64::from(step); // up to 2
                                                      // Uniaxial: I1 = l^2 + 2/l, sigma11 - sigma22 = 2 (l^2 - 1/l) (W1 + W2 / l).
            let (w1, w2) = invariant_slopes(&model, lambda * lambda + 2.0 / lambda);
            let s = cauchy(&*material, &uniaxial(lambda), &at);
            let want = 2.0 * (lambda * lambda - 1.0 / lambda) * (w1 + w2 / lambda);
            // Measured 1.6e-15 (round-off) on these closed forms; 3x. The others: measured at
            // most 5e-16, bound 10 ulp (the round-off floor used in this file).
            assert_close(name, s[(0, 0)] - s[(1, 1)], want, want.abs(), 5e-15);
            assert_close(name, s[(1, 1)] - s[(2, 2)], 0.0, want.abs(), 2e-15);
            // Equibiaxial: I1 = 2 l^2 + l^-4, sigma11 - sigma33 = 2 (l^2 - l^-4) (W1 + l^2 W2).
            let (w1, w2) = invariant_slopes(&model, 2.0 * lambda * lambda + lambda.powi(-4));
            let s = cauchy(&*material, &equibiaxial(lambda), &at);
            let want = 2.0 * (lambda * lambda - lambda.powi(-4)) * (w1 + lambda * lambda * w2);
            assert_close(name, s[(0, 0)] - s[(2, 2)], want, want.abs(), 2e-15);
            assert_close(name, s[(0, 0)] - s[(1, 1)], 0.0, want.abs(), 2e-15);
        }
        for step in 1..=10 {
            let gamma = 0.1 * f64::from(step); // up to 1
                                               // Simple shear: I1 = I2 = 3 + g^2, sigma12 = 2 g (W1 + W2),
                                               // sigma11 - sigma22 = 2 g^2 (W1 + W2), sigma22 - sigma33 = -2 g^2 W2.
            let (w1, w2) = invariant_slopes(&model, 3.0 + gamma * gamma);
            let s = cauchy(&*material, &simple_shear(gamma), &at);
            let shear = 2.0 * gamma * (w1 + w2);
            // Measured at most 2.2e-16: bound 10 ulp.
            assert_close(name, s[(0, 1)], shear, shear, 2e-15);
            assert_close(name, s[(1, 0)], shear, shear, 2e-15);
            assert_close(name, s[(0, 0)] - s[(1, 1)], gamma * shear, shear, 2e-15);
            assert_close(
                name,
                s[(1, 1)] - s[(2, 2)],
                -2.0 * gamma * gamma * w2,
                shear,
                2e-15,
            );
            assert_close(name, s[(0, 2)], 0.0, shear, 2e-15);
        }
    }
}

#[test]
fn compressible_stress_matches_decoupled_closed_form() {
    let at = MaterialPoint::default();
    for (name, model) in isotropic_models() {
        let material = model.build().unwrap();
        let mut deformations = Vec::new();
        for step in 1..=5 {
            let lambda = 1.0 + 0.2 * f64::from(step);
            // Volume-changing versions of the three tests.
            deformations.push(Matrix3::from_diagonal(&Vector3::new(lambda, 1.0, 1.0)));
            deformations.push(Matrix3::from_diagonal(&Vector3::new(lambda, lambda, 1.0)));
            deformations.push(simple_shear(0.2 * f64::from(step)) * 1.05);
            deformations.push(Matrix3::from_diagonal(&Vector3::new(
                1.0 / lambda,
                1.0,
                1.0,
            )));
        }
        deformations.extend((0..10).map(random_deformation));
        for f in deformations {
            let got = cauchy(&*material, &f, &at);
            let want = cauchy_closed_form(&model, &f);
            let scale = want.norm();
            // Measured 3.6e-16: bound 10 ulp.
            assert!(
                (got - want).norm() <= 2e-15 * scale,
                "{name} at F = {f}: got {got}, want {want}"
            );
        }
    }
}

// ---------------------------------------------------------------- finite differences

/// A deterministic, well-conditioned `F` with `det F > 0`: a rotation times a stretch
/// `I + 0.35 X` with `X` uniform in [-1, 1], redrawn until `det >= 0.3` and `cond <= 10`.
fn random_deformation(seed: u64) -> Matrix3<f64> {
    let mut state = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    let mut next = move || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((state >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    };
    loop {
        let stretch = Matrix3::identity() + Matrix3::from_fn(|_, _| 0.35 * next());
        let axis = Vector3::new(next(), next(), next());
        let f = Rotation3::from_scaled_axis(axis * 1.5).matrix() * stretch;
        let singular = f.singular_values();
        if f.determinant() >= 0.3 && singular.max() <= 10.0 * singular.min() {
            return f;
        }
    }
}

/// 20 random deformations (seeds from `first`) and the extreme standard ones, each rotated:
/// uniaxial stretch 2 and 0.5, equibiaxial 2, simple shear 1 (labelled by seeds 9000..).
fn test_deformations(first: u64) -> Vec<(u64, Matrix3<f64>)> {
    let q = *Rotation3::from_scaled_axis(Vector3::new(0.4, 0.9, -0.3)).matrix();
    let mut all: Vec<_> = (first..first + 20)
        .map(|seed| (seed, random_deformation(seed)))
        .collect();
    let extremes = [
        uniaxial(2.0),
        uniaxial(0.5),
        equibiaxial(2.0),
        simple_shear(1.0),
    ];
    all.extend((9000..).zip(extremes.map(|f| q * f)));
    all
}

/// Central differences of `stress` over `vec(F)` (column-major), step `h`.
fn fd_tangent(stress: impl Fn(&Matrix3<f64>) -> Matrix3<f64>, f: &Matrix3<f64>, h: f64) -> Tangent {
    let mut a = Tangent::zeros();
    for q in 0..9 {
        let mut plus = *f;
        let mut minus = *f;
        plus[q] += h;
        minus[q] -= h;
        let column = (stress(&plus) - stress(&minus)) / (2.0 * h);
        for p in 0..9 {
            a[(p, q)] = column[p];
        }
    }
    a
}

/// `||A - A_fd||_F / ||A||_F`. With the step `h = 1e-6` (F is of order 1) the truncation error
/// (`h^2` times the third derivative, up to `~1e4` in the fibre's 1 % smoothing zone: `~1e-8`)
/// and the round-off (`eps / h ~ 1e-10`) both stay far below the `1e-6` tolerance.
fn tangent_error(
    a: &Tangent,
    stress: impl Fn(&Matrix3<f64>) -> Matrix3<f64>,
    f: &Matrix3<f64>,
) -> f64 {
    (a - fd_tangent(stress, f, 1e-6)).norm() / a.norm()
}

#[test]
fn tangents_match_finite_differences() {
    for (name, material, at) in cases() {
        for (seed, f) in test_deformations(0) {
            let (_, a_iso) = material.iso_stress_tangent(&f, &at);
            let e = tangent_error(&a_iso, |g| material.iso_stress(g, &at), &f);
            // Central differences: measured 4.6e-10 (iso) and 2.6e-10 (total); 3x. Asymmetry
            // measured 1.7e-16: bound 10 ulp.
            assert!(
                e <= 1.5e-9,
                "{name}, seed {seed}: iso tangent error {e:.3e}"
            );
            let (_, a) = material.stress_tangent(&f, &at);
            let e = tangent_error(&a, |g| material.stress(g, &at), &f);
            assert!(
                e <= 8e-10,
                "{name}, seed {seed}: total tangent error {e:.3e}"
            );
            // Major symmetry: the tangent of an energy.
            let asym = (a_iso - a_iso.transpose()).norm() / a_iso.norm();
            assert!(
                asym <= 2e-15,
                "{name}, seed {seed}: asymmetric tangent {asym:.3e}"
            );
        }
    }
}

#[test]
fn muscle_tangent_matches_finite_differences_in_tension_and_compression() {
    let material = muscle().build().unwrap();
    let a0 = Vector3::new(0.0, 0.6, 0.8);
    // A stretch along the fibre (and the matching lateral contraction), then rotated: fibre
    // stretches from strong compression through the smoothing zone to large tension.
    let rotation = Rotation3::from_scaled_axis(Vector3::new(0.3, -0.2, 0.5));
    for &lambda in &[0.6f64, 0.8, 0.95, 0.999, 1.0015, 1.004, 1.02, 1.3, 1.7] {
        let along = a0 * a0.transpose();
        let stretch = along * lambda + (Matrix3::identity() - along) * lambda.powf(-0.45);
        let f = rotation.matrix() * stretch * simple_shear(0.05);
        for &activation in &[0.0, 0.3, 0.75, 1.0] {
            let at = MaterialPoint {
                fibre: Some(a0),
                activation,
            };
            let (_, a) = material.iso_stress_tangent(&f, &at);
            let e = tangent_error(&a, |g| material.iso_stress(g, &at), &f);
            // Measured 2.5e-8 (the smoothing zone's third derivative); 3x.
            assert!(
                e <= 7.5e-8,
                "lambda {lambda}, a {activation}: error {e:.3e}"
            );
        }
    }
}

/// Central differences of the energy over `vec(F)`.
fn fd_stress(energy: impl Fn(&Matrix3<f64>) -> f64, f: &Matrix3<f64>, h: f64) -> Matrix3<f64> {
    Matrix3::from_fn(|i, j| {
        let mut plus = *f;
        let mut minus = *f;
        plus[(i, j)] += h;
        minus[(i, j)] -= h;
        (energy(&plus) - energy(&minus)) / (2.0 * h)
    })
}

#[test]
fn stress_is_the_derivative_of_the_energy() {
    for (name, material, at) in cases() {
        for (seed, f) in test_deformations(100) {
            let p = material.iso_stress(&f, &at);
            let p_fd = fd_stress(|g| material.iso_energy(g, &at), &f, 1e-5);
            let e = (p - p_fd).norm() / p.norm();
            // Central differences with h = 1e-5: measured 1.5e-9; 3x.
            assert!(e <= 4.5e-9, "{name}, seed {seed}: iso stress error {e:.3e}");
            let p = material.stress(&f, &at);
            let p_fd = fd_stress(|g| material.energy(g, &at), &f, 1e-5);
            let e = (p - p_fd).norm() / p.norm();
            assert!(
                e <= 4.5e-9,
                "{name}, seed {seed}: total stress error {e:.3e}"
            );
        }
        // U' and U'' against differences of U.
        for &j in &[0.7, 0.95, 1.0, 1.1, 1.6] {
            let h = 1e-5;
            let [_, du, d2u] = material.volumetric(j);
            let [up, dup, _] = material.volumetric(j + h);
            let [um, dum, _] = material.volumetric(j - h);
            // Measured 4.0e-11 (U') and 1.2e-10 (U''); 3x.
            assert_close(
                name,
                du,
                (up - um) / (2.0 * h),
                d2u.abs().max(1e-9),
                1.2e-10,
            );
            assert_close(name, d2u, (dup - dum) / (2.0 * h), d2u.abs(), 4e-10);
        }
    }
}

#[test]
fn zero_energy_and_stress_in_the_reference_configuration() {
    for (name, material, at) in cases() {
        let at_rest = MaterialPoint {
            activation: 0.0,
            ..at
        };
        let i = Matrix3::identity();
        assert!(material.energy(&i, &at_rest).abs() < 1e-15, "{name}");
        assert!(material.stress(&i, &at_rest).norm() < 1e-14, "{name}");
        assert_eq!(material.volumetric(1.0)[..2], [0.0, 0.0], "{name}");
    }
}

#[test]
fn stress_is_objective() {
    for (name, material, at) in cases() {
        for seed in 200..210 {
            let f = random_deformation(seed);
            let q = *Rotation3::from_scaled_axis(Vector3::new(0.7, -1.1, 0.4)).matrix();
            let rotated = material.stress(&(q * f), &at);
            let want = q * material.stress(&f, &at);
            // Measured 1.3e-15 (stress) and 6.0e-15 (energy); 3x.
            assert!(
                (rotated - want).norm() <= 4e-15 * want.norm(),
                "{name}, seed {seed}"
            );
            let w = material.energy(&f, &at);
            assert_close(name, material.energy(&(q * f), &at), w, w.abs(), 1.8e-14);
        }
    }
}

#[test]
fn small_strain_tangent_is_isotropic_elasticity_with_the_stated_moduli() {
    // (mu, K) from the parameters, by hand.
    let expected = [
        ("linear", 0.015 / 2.98, 0.015 / (3.0 * 0.02)),
        ("neo-Hookean", 2.0 * C10, 2.0 / D1),
        ("Mooney-Rivlin", 2.0 * (C10 + C01), 2.0 / D1),
        ("Yeoh", 2.0 * C10, 2.0 / D1),
        ("muscle without fibre", 0.002, 2.0 / D1),
    ];
    let at = MaterialPoint::default();
    for ((name, mu, bulk), (_, model)) in expected.iter().zip(isotropic_models()) {
        let material = model.build().unwrap();
        let (m, k) = material.small_strain_moduli();
        // Measured at most 8.9e-16; 3.4x.
        assert_close(name, m, *mu, *mu, 3e-15);
        assert_close(name, k, *bulk, *bulk, 3e-15);
        let (m, k) = model.small_strain_moduli();
        assert_close(name, m, *mu, *mu, 3e-15);
        assert_close(name, k, *bulk, *bulk, 3e-15);
        let (_, a) = material.stress_tangent(&Matrix3::identity(), &at);
        let delta = |i: usize, j: usize| if i == j { 1.0 } else { 0.0 };
        let lame = bulk - 2.0 * mu / 3.0;
        for (i, j, k, l) in itertools(3) {
            let c = lame * delta(i, j) * delta(k, l)
                + mu * (delta(i, k) * delta(j, l) + delta(i, l) * delta(j, k));
            assert_close(name, a[(i + 3 * j, k + 3 * l)], c, *bulk, 3e-15);
        }
        // And a small strain: sigma = 2 mu eps_dev + K tr(eps) I.
        let eps = Matrix3::new(1.0, 0.3, -0.2, 0.3, -0.5, 0.1, -0.2, 0.1, 0.25) * 1e-7;
        let s = cauchy(&*material, &(Matrix3::identity() + eps), &at);
        let dev = eps - Matrix3::identity() * (eps.trace() / 3.0);
        let want = dev * (2.0 * mu) + Matrix3::identity() * (bulk * eps.trace());
        // Linearisation error O(eps) with eps = 1e-7: measured 6.8e-8; 2.9x.
        assert!(
            (s - want).norm() <= 2e-7 * want.norm(),
            "{name}: {s} vs {want}"
        );
    }
}

fn itertools(n: usize) -> impl Iterator<Item = (usize, usize, usize, usize)> {
    (0..n).flat_map(move |i| {
        (0..n).flat_map(move |j| (0..n).flat_map(move |k| (0..n).map(move |l| (i, j, k, l))))
    })
}

// ---------------------------------------------------------------- muscle

/// Incompressible uniaxial stretch `lambda` along `a0` (the fibre), lateral `lambda^-1/2`.
fn along_fibre(a0: &Vector3<f64>, lambda: f64) -> Matrix3<f64> {
    let along = a0 * a0.transpose();
    along * lambda + (Matrix3::identity() - along) * lambda.powf(-0.5)
}

/// The second Piola-Kirchhoff fibre stress `S_ff = a0 . S a0` of the fibre terms alone: the
/// muscle's stress minus the matrix's (the same muscle without a fibre).
fn fibre_pk2(material: &dyn Hyperelastic, f: &Matrix3<f64>, at: &MaterialPoint) -> f64 {
    let a0 = at.fibre.unwrap();
    let without = MaterialPoint { fibre: None, ..*at };
    let p_fibre = material.stress(f, at) - material.stress(f, &without);
    let s = f.try_inverse().unwrap() * p_fibre;
    a0.dot(&(s * a0))
}

#[test]
fn muscle_fibre_stiffness_is_6_kpa_at_rest_and_110_kpa_active() {
    // Stiffness: dS_ff / dE_ff of the passive fibre term, E_ff = (lambda^2 - 1) / 2, at a small
    // fibre strain past the 0.5 % smoothing zone. Active stress off to isolate the passive term.
    let passive_only = MaterialModel::Muscle {
        c10: 0.001,
        d1: D1,
        fibre_modulus_rest: E_REST,
        fibre_modulus_active: E_ACTIVE,
        max_active_stress: 0.0,
    }
    .build()
    .unwrap();
    let a0 = Vector3::new(0.0, 0.0, 1.0);
    for (activation, modulus) in [
        (0.0, E_REST),
        (0.5, 0.5 * (E_REST + E_ACTIVE)),
        (1.0, E_ACTIVE),
    ] {
        let at = MaterialPoint {
            fibre: Some(a0),
            activation,
        };
        let (l1, l2) = (1.01, 1.02);
        let s1 = fibre_pk2(&*passive_only, &along_fibre(&a0, l1), &at);
        let s2 = fibre_pk2(&*passive_only, &along_fibre(&a0, l2), &at);
        let de = 0.5 * (l2 * l2 - l1 * l1);
        // Measured 3.6e-16: bound 10 ulp.
        assert_close("dS/dE", (s2 - s1) / de, modulus, modulus, 2e-15);
        // The engineering view at 2 % strain: Cauchy fibre stress over strain is within 10 % of
        // the modulus (the large-strain measures differ by O(strain)).
        let f = along_fibre(&a0, l2);
        let without = MaterialPoint { fibre: None, ..at };
        let sigma = cauchy(&*passive_only, &f, &at) - cauchy(&*passive_only, &f, &without);
        let secant = a0.dot(&(sigma * a0)) / (l2 - 1.0);
        assert!(
            (secant / modulus - 1.0).abs() < 0.1,
            "secant {secant} vs {modulus}"
        );
    }
    // Tension only: no fibre stress in compression.
    let at = MaterialPoint {
        fibre: Some(a0),
        activation: 1.0,
    };
    assert_eq!(fibre_pk2(&*passive_only, &along_fibre(&a0, 0.9), &at), 0.0);
}

#[test]
fn muscle_active_stress_is_sigma_max_at_optimal_length() {
    let material = muscle().build().unwrap();
    let a0 = Vector3::new(1.0, 1.0, 0.0) / 2f64.sqrt();
    let at = MaterialPoint {
        fibre: Some(a0),
        activation: 1.0,
    };
    // At the reference (optimal) length the passive terms vanish: sigma_ff = sigma_max.
    let s = cauchy(&*material, &Matrix3::identity(), &at);
    // Measured 0 on these: bound 10 ulp.
    assert_close("sigma_ff", a0.dot(&(s * a0)), SIGMA_MAX, SIGMA_MAX, 2e-15);
    assert_close("sigma_tt", s[(2, 2)], 0.0, SIGMA_MAX, 2e-15);
    // Half activation, half the stress.
    let half = MaterialPoint {
        activation: 0.5,
        ..at
    };
    let s = cauchy(&*material, &Matrix3::identity(), &half);
    assert_close("half", a0.dot(&(s * a0)), 0.5 * SIGMA_MAX, SIGMA_MAX, 2e-15);
    // An optimal length other than the reference one: sigma_max there (isochoric stretch, so
    // J = 1).
    let shifted = Muscle {
        optimal_stretch: 1.1,
        ..Muscle::new(0.001, D1, 0.0, 0.0, SIGMA_MAX)
    };
    let fibre_stress = |lambda: f64| {
        let f = along_fibre(&a0, lambda);
        let without = MaterialPoint { fibre: None, ..at };
        let sigma = shifted.cauchy_stress(&f, &at) - shifted.cauchy_stress(&f, &without);
        a0.dot(&(sigma * a0))
    };
    assert_close(
        "shifted optimum",
        fibre_stress(1.1),
        SIGMA_MAX,
        SIGMA_MAX,
        2e-15,
    );
    // The force (per reference area, sigma J / lambda) peaks at the optimal length.
    let force = |lambda: f64| fibre_stress(lambda) / lambda;
    assert!(force(1.05) < force(1.1) && force(1.15) < force(1.1));
    // Away from the optimum: Cauchy fibre stress a sigma_max f(lambda) lambda / J plus the
    // passive part, f = (1 - u^2)^2, u = (lambda - 1) / 0.6, zero outside [0.4, 1.6].
    let a = 0.7;
    let at = MaterialPoint {
        activation: a,
        ..at
    };
    let without = MaterialPoint { fibre: None, ..at };
    for &lambda in &[0.3, 0.5, 0.8, 0.99, 1.25, 1.5, 1.7] {
        let f = along_fibre(&a0, lambda);
        let sigma = cauchy(&*material, &f, &at) - cauchy(&*material, &f, &without);
        let u: f64 = (lambda - 1.0) / 0.6;
        let fl = if u.abs() < 1.0 {
            (1.0 - u * u).powi(2)
        } else {
            0.0
        };
        let x = lambda * lambda - 1.0;
        let e_f = E_REST + a * (E_ACTIVE - E_REST);
        // Passive fibre Cauchy stress (E_f / 2) x lambda^2 beyond the smoothing zone (x > 0.01).
        let passive = if x > 0.01 {
            e_f / 2.0 * x * lambda * lambda
        } else {
            0.0
        };
        let want = a * SIGMA_MAX * fl * lambda + passive;
        // Measured 3.7e-16: bound 10 ulp.
        assert_close(
            "fibre stress",
            a0.dot(&(sigma * a0)),
            want,
            SIGMA_MAX,
            2e-15,
        );
    }
}

#[test]
fn muscle_without_fibre_is_its_neo_hookean_matrix() {
    let muscle = muscle().build().unwrap();
    let matrix = MaterialModel::NeoHookean { c10: 0.001, d1: D1 }
        .build()
        .unwrap();
    let zero_fibre = MaterialPoint {
        fibre: Some(Vector3::zeros()),
        activation: 1.0,
    };
    for seed in 300..305 {
        let f = random_deformation(seed);
        for at in [MaterialPoint::default(), zero_fibre] {
            let (p, a) = muscle.stress_tangent(&f, &at);
            let (p0, a0) = matrix.stress_tangent(&f, &MaterialPoint::default());
            assert!((p - p0).norm() <= 1e-15 * p0.norm());
            assert!((a - a0).norm() <= 1e-15 * a0.norm());
        }
    }
    assert!(muscle.uses_fibres() && !matrix.uses_fibres());
    let direct = Muscle::new(0.001, D1, E_REST, E_ACTIVE, SIGMA_MAX);
    assert_eq!(direct.force_length(1.0), 1.0);
    assert_eq!(direct.force_length(0.4), 0.0);
    assert_eq!(direct.fibre_modulus(2.0), E_ACTIVE);
}

// ---------------------------------------------------------------- parameter checks and defaults

fn error_of(model: MaterialModel) -> String {
    match model.build() {
        Ok(m) => panic!("{m:?} was accepted"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn bad_parameters_are_rejected_with_the_parameter_named() {
    let cases = [
        (MaterialModel::NeoHookean { c10: -1.0, d1: D1 }, "C10"),
        (MaterialModel::NeoHookean { c10: C10, d1: 0.0 }, "D1"),
        (
            MaterialModel::NeoHookean {
                c10: f64::NAN,
                d1: D1,
            },
            "C10",
        ),
        (
            MaterialModel::MooneyRivlin {
                c10: C10,
                c01: -C10,
                d1: D1,
            },
            "C10 + C01",
        ),
        (
            MaterialModel::Yeoh {
                c10: C10,
                c20: C20,
                c30: -1e-3,
                d1: D1,
                d2: 0.0,
                d3: 0.0,
            },
            "C30",
        ),
        (
            MaterialModel::Yeoh {
                c10: C10,
                c20: -C10,
                c30: 0.0,
                d1: D1,
                d2: 0.0,
                d3: 0.0,
            },
            "C20",
        ),
        (
            MaterialModel::Yeoh {
                c10: C10,
                c20: 0.0,
                c30: 0.0,
                d1: D1,
                d2: -1.0,
                d3: 0.0,
            },
            "D2",
        ),
        (
            MaterialModel::LinearElastic {
                youngs_modulus: 0.015,
                poisson_ratio: 0.5,
            },
            "Poisson",
        ),
        (
            MaterialModel::LinearElastic {
                youngs_modulus: 0.0,
                poisson_ratio: 0.3,
            },
            "Young",
        ),
        (
            MaterialModel::Muscle {
                c10: 0.001,
                d1: D1,
                fibre_modulus_rest: -0.006,
                fibre_modulus_active: E_ACTIVE,
                max_active_stress: SIGMA_MAX,
            },
            "fibre_modulus_rest",
        ),
    ];
    for (model, parameter) in cases {
        let message = error_of(model.clone());
        assert!(message.contains(parameter), "{model:?}: {message}");
    }
    // A stable Yeoh with negative C20 (S-shaped response) is accepted.
    let s_shaped = MaterialModel::Yeoh {
        c10: C10,
        c20: -0.3 * C10,
        c30: C10,
        d1: D1,
        d2: f64::INFINITY,
        d3: 0.0,
    };
    assert!(s_shaped.build().is_ok());
}

#[test]
fn tissue_defaults_are_valid_and_quasi_incompressible() {
    for tissue in Tissue::ALL {
        let model = tissue.default_material();
        let material = model.build().unwrap();
        let (mu, bulk) = material.small_strain_moduli();
        // Measured 0: bound 10 ulp of 500.
        assert!(
            (bulk / mu - 500.0).abs() < 1e-12,
            "{}: K / mu = {}",
            tissue.name(),
            bulk / mu
        );
        // Soft tissue: shear moduli between 0.1 kPa and 100 kPa.
        assert!(mu > 1e-4 && mu < 0.1, "{}: mu = {mu} MPa", tissue.name());
    }
    for tissue in Tissue::ALL {
        assert_eq!(
            Tissue::from_name(&tissue.name().to_uppercase()),
            Some(tissue)
        );
        let named = tissue.named_material();
        assert_eq!(named.name, tissue.name());
        // Soft tissue is 900-1200 kg/m^3 = 0.9e-9 to 1.2e-9 t/mm^3.
        assert!(named.density > 0.9e-9 && named.density < 1.2e-9);
    }
    assert_eq!(Tissue::from_name("fat"), Some(Tissue::Hypodermis));
    assert_eq!(Tissue::from_name("bone"), None);
    assert_eq!(
        Tissue::Dermis.default_material(),
        MaterialModel::Yeoh {
            c10: 0.0025,
            c20: 0.001175,
            c30: 0.0,
            d1: 2.0 / (500.0 * 0.005),
            d2: 0.0,
            d3: 0.0,
        }
    );
}

// ---------------------------------------------------------------- energy conservation, symmetry

/// `integral P : dF` along `F(t)`, t in [0, 1], by composite Simpson with `n` (even) intervals.
fn work_along(
    material: &dyn Hyperelastic,
    at: &MaterialPoint,
    path: impl Fn(f64) -> (Matrix3<f64>, Matrix3<f64>),
    n: usize,
) -> (f64, f64) {
    let mut work = 0.0;
    let mut magnitude = 0.0;
    for step in 0..=n {
        let t = step as f64 / n as f64;
        let (f, df) = path(t);
        let power = material.stress(&f, at).dot(&df);
        let weight = if step == 0 || step == n {
            1.0
        } else if step % 2 == 1 {
            4.0
        } else {
            2.0
        };
        work += weight * power;
        magnitude += weight * power.abs();
    }
    let h = 1.0 / n as f64;
    (work * h / 3.0, magnitude * h / 3.0)
}

/// A closed loop through large deformations: `F(t) = F0 + sin(2 pi t) A + (1 - cos(2 pi t)) B`.
fn closed_loop(seed: u64) -> impl Fn(f64) -> (Matrix3<f64>, Matrix3<f64>) {
    let f0 = random_deformation(seed);
    let a = (random_deformation(seed + 1000) - Matrix3::identity()) * 0.5;
    let b = (random_deformation(seed + 2000) - Matrix3::identity()) * 0.5;
    move |t: f64| {
        let w = 2.0 * std::f64::consts::PI;
        let f = f0 + a * (w * t).sin() + b * (1.0 - (w * t).cos());
        let df = a * (w * (w * t).cos()) + b * (w * (w * t).sin());
        (f, df)
    }
}

#[test]
fn no_energy_is_created_or_lost_around_closed_paths() {
    for (name, material, at) in cases() {
        let mut tested = 0;
        for seed in 400..410 {
            let path = closed_loop(seed);
            let min_det = (0..=200)
                .map(|s| path(f64::from(s) / 200.0).0.determinant())
                .fold(f64::INFINITY, f64::min);
            if min_det < 0.2 {
                continue; // this loop would pass near an inverted state
            }
            // The muscle's stress is only C1 where the fibre switches to tension or leaves the
            // force-length support, so Simpson's rule is O(h^3) there: 10^4 intervals.
            let (work, magnitude) = work_along(&*material, &at, path, 10_000);
            // Measured 1.7e-10 of the work done along the loop; 3x.
            assert!(
                work.abs() <= 5e-10 * magnitude,
                "{name}, seed {seed}: net work {work:.3e} of {magnitude:.3e}"
            );
            tested += 1;
        }
        assert!(
            tested >= 3,
            "{name}: only {tested} loops stayed well away from inversion"
        );
    }
}

#[test]
fn work_along_a_path_equals_the_energy_difference() {
    for (name, material, at) in cases() {
        let mut tested = 0;
        for seed in 500..510 {
            let f1 = random_deformation(seed);
            let bend = (random_deformation(seed + 7) - Matrix3::identity()) * 0.3;
            // From I to F1 along a curved path; the fibre crosses from compression to tension.
            let path = |t: f64| {
                let s = t * (1.0 - t);
                let f = Matrix3::identity() + (f1 - Matrix3::identity()) * t + bend * s;
                let df = f1 - Matrix3::identity() + bend * (1.0 - 2.0 * t);
                (f, df)
            };
            if (0..=100).any(|s| path(f64::from(s) / 100.0).0.determinant() < 0.2) {
                continue;
            }
            let (work, magnitude) = work_along(&*material, &at, path, 4000);
            let dw = material.energy(&f1, &at) - material.energy(&Matrix3::identity(), &at);
            // Measured 9.8e-11; 3x.
            assert!(
                (work - dw).abs() <= 3e-10 * magnitude,
                "{name}, seed {seed}: work {work:.9e}, energy change {dw:.9e}"
            );
            tested += 1;
        }
        assert!(
            tested >= 3,
            "{name}: only {tested} paths stayed well away from inversion"
        );
    }
}

#[test]
fn isotropic_and_transversely_isotropic_symmetry() {
    for (name, material, at) in cases() {
        // A rotation of the reference configuration: any for the isotropic materials, one
        // about the fibre for the muscle.
        let axis = at.fibre.unwrap_or(Vector3::new(0.2, -0.5, 0.8).normalize());
        let q = *Rotation3::from_scaled_axis(axis * 0.9).matrix();
        for seed in 600..605 {
            let f = random_deformation(seed);
            let w = material.energy(&f, &at);
            // Measured 6.0e-15 (energy) and 9.7e-15 (stress); 3x.
            assert_close(name, material.energy(&(f * q), &at), w, w.abs(), 1.8e-14);
            let p = material.stress(&f, &at);
            let pq = material.stress(&(f * q), &at);
            assert!(
                (pq - p * q).norm() <= 3e-14 * p.norm(),
                "{name}, seed {seed}"
            );
        }
    }
}

// ---------------------------------------------------------------- muscle details

#[test]
fn muscle_stress_and_tangent_are_continuous_through_the_tension_only_switch() {
    let material = muscle().build().unwrap();
    let a0 = Vector3::new(0.6, 0.0, 0.8);
    for activation in [0.0, 0.6] {
        let at = MaterialPoint {
            fibre: Some(a0),
            activation,
        };
        for x in [0.0, 0.01] {
            // Either side of the ends of the smoothing zone in I4 - 1.
            let below = along_fibre(&a0, (1.0 + x - 1e-9f64).sqrt());
            let above = along_fibre(&a0, (1.0 + x + 1e-9f64).sqrt());
            let (p0, a_below) = material.iso_stress_tangent(&below, &at);
            let (p1, a_above) = material.iso_stress_tangent(&above, &at);
            let scale = a_above.norm();
            assert!(
                (a_above - a_below).norm() <= 1e-6 * scale,
                "tangent jump at {x}"
            );
            // Measured 8.5e-10 of the tangent's scale; 2.9x.
            assert!((p1 - p0).norm() <= 2.5e-9 * scale, "stress jump at {x}");
        }
    }
}

#[test]
fn muscle_fibres_carry_load_under_pure_dilation() {
    // The full fibre invariant I4 = lambda^2 (not J^-2/3 I4): a uniform dilation s stretches the
    // fibres, so the fibre direction is stiffer: sigma_ff - sigma_tt = (E_f / 2) x s^2 / J with
    // x = s^2 - 1 (the isotropic parts cancel in the difference).
    let material = muscle().build().unwrap();
    let a0 = Vector3::new(0.0, 1.0, 0.0);
    let at = MaterialPoint {
        fibre: Some(a0),
        activation: 0.0,
    };
    let s: f64 = 1.05;
    let sigma = cauchy(&*material, &(Matrix3::identity() * s), &at);
    let x = s * s - 1.0;
    let want = E_REST / 2.0 * x * s * s / s.powi(3);
    // Measured 1.1e-15 and 0; 3x, and 10 ulp.
    assert_close(
        "sigma_ff - sigma_tt",
        sigma[(1, 1)] - sigma[(0, 0)],
        want,
        want,
        3.5e-15,
    );
    assert_close(
        "sigma_tt - sigma_tt",
        sigma[(0, 0)] - sigma[(2, 2)],
        0.0,
        want,
        2e-15,
    );
}

#[test]
fn muscle_activation_is_clamped() {
    let material = muscle().build().unwrap();
    let f = random_deformation(700);
    let fibre = Some(Vector3::new(0.0, 0.0, 1.0));
    let stress = |activation: f64| material.stress(&f, &MaterialPoint { fibre, activation });
    assert_eq!(stress(1.7), stress(1.0));
    assert_eq!(stress(-0.2), stress(0.0));
    assert_eq!(stress(f64::NAN), stress(0.0));
}

// ---------------------------------------------------------------- models, formats, edge cases

#[test]
fn linear_elastic_is_the_compressible_neo_hookean_with_the_same_moduli() {
    let (e, nu) = (0.015, 0.49);
    let (mu, bulk) = (e / (2.0 * (1.0 + nu)), e / (3.0 * (1.0 - 2.0 * nu)));
    let linear = linear().build().unwrap();
    let neo = MaterialModel::NeoHookean {
        c10: mu / 2.0,
        d1: 2.0 / bulk,
    }
    .build()
    .unwrap();
    let at = MaterialPoint::default();
    for seed in 800..805 {
        let f = random_deformation(seed);
        let (p, a) = linear.stress_tangent(&f, &at);
        let (p0, a0) = neo.stress_tangent(&f, &at);
        // Measured 0: bound 10 ulp.
        assert!((p - p0).norm() <= 2e-15 * p0.norm());
        assert!((a - a0).norm() <= 2e-15 * a0.norm());
    }
}

#[test]
fn absent_volumetric_terms_read_as_zero_or_infinite_d() {
    let with = |d2: f64, d3: f64| {
        MaterialModel::Yeoh {
            c10: C10,
            c20: C20,
            c30: C30,
            d1: D1,
            d2,
            d3,
        }
        .build()
        .unwrap()
    };
    let quadratic = MaterialModel::NeoHookean { c10: C10, d1: D1 }
        .build()
        .unwrap();
    for j in [0.8, 1.0, 1.3] {
        let want = quadratic.volumetric(j);
        assert_eq!(with(0.0, 0.0).volumetric(j), want);
        assert_eq!(with(f64::INFINITY, 0.0).volumetric(j), want);
        // (J - 1)^4 / D2 + (J - 1)^6 / D3 written out.
        let e: f64 = j - 1.0;
        let full = with(D2, D3).volumetric(j);
        let u = e * e / D1 + e.powi(4) / D2 + e.powi(6) / D3;
        // Measured 0: bound 10 ulp.
        assert_close("U", full[0], u, u.abs().max(1e-12), 2e-15);
    }
}

#[test]
fn material_models_round_trip_through_json() {
    for model in [linear(), neo_hookean(), mooney_rivlin(), yeoh(), muscle()] {
        let text = serde_json::to_string(&model).unwrap();
        let back: MaterialModel = serde_json::from_str(&text).unwrap();
        assert_eq!(back, model, "{text}");
    }
    let parsed: MaterialModel =
        serde_json::from_str(r#"{"type": "neo_hookean", "c10": 0.0025, "d1": 0.8}"#).unwrap();
    assert_eq!(
        parsed,
        MaterialModel::NeoHookean {
            c10: 0.0025,
            d1: 0.8
        }
    );
}

#[test]
fn inverted_or_singular_deformations_give_non_finite_results_not_a_panic() {
    let mut inverted = Matrix3::identity();
    inverted[(2, 2)] = -1.0;
    let singular = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, 0.0));
    for (name, material, at) in cases() {
        for f in [inverted, singular] {
            let (p, a) = material.stress_tangent(&f, &at);
            let w = material.energy(&f, &at);
            let finite = p.iter().chain(a.iter()).all(|v| v.is_finite()) && w.is_finite();
            assert!(
                !finite,
                "{name}: a finite answer at det F = {}",
                f.determinant()
            );
        }
    }
}

// ---------------------------------------------------------------- peer cross-check: CalculiX

/// One C3D8 unit cube with every node displaced by `(F - I) X` (a homogeneous `F`) in CalculiX:
/// the Cauchy stress at its first integration point (MPa). Panics, naming the fix, when `ccx` is
/// not installed or fails.
fn calculix_cauchy(keyword: &str, parameters: &[f64], f: &Matrix3<f64>, tag: &str) -> Matrix3<f64> {
    let dir = std::env::temp_dir().join(format!("facetwin-mat-ccx-{}-{tag}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let corners = [
        [0.0, 0.0, 0.0],
        [1.0, 0.0, 0.0],
        [1.0, 1.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0, 0.0, 1.0],
        [1.0, 0.0, 1.0],
        [1.0, 1.0, 1.0],
        [0.0, 1.0, 1.0],
    ];
    let mut inp = String::from("*NODE\n");
    for (n, x) in corners.iter().enumerate() {
        inp += &format!("{},{},{},{}\n", n + 1, x[0], x[1], x[2]);
    }
    inp += "*ELEMENT,TYPE=C3D8,ELSET=E\n1,1,2,3,4,5,6,7,8\n*MATERIAL,NAME=M\n";
    let values: Vec<String> = parameters.iter().map(|v| format!("{v:e}")).collect();
    inp += &format!("*HYPERELASTIC,{keyword}\n{}\n", values.join(","));
    inp +=
        "*SOLID SECTION,ELSET=E,MATERIAL=M\n*STEP,NLGEOM,INC=1000\n*STATIC\n0.1,1.0\n*BOUNDARY\n";
    for (n, x) in corners.iter().enumerate() {
        let u = (f - Matrix3::identity()) * Vector3::from(*x);
        for d in 0..3 {
            inp += &format!("{},{},{},{:.12e}\n", n + 1, d + 1, d + 1, u[d]);
        }
    }
    inp += "*EL PRINT,ELSET=E\nS\n*END STEP\n";
    std::fs::write(dir.join("cube.inp"), inp).unwrap();
    let run = std::process::Command::new("ccx")
        .arg("cube")
        .current_dir(&dir)
        .output();
    let output = run.unwrap_or_else(|e| {
        panic!("cannot run ccx (CalculiX) for the cross-check: {e}; `./build.sh deps` installs it (Debian calculix-ccx)")
    });
    assert!(
        output.status.success(),
        "ccx failed: {}",
        String::from_utf8_lossy(&output.stdout)
    );
    let dat = std::fs::read_to_string(dir.join("cube.dat")).unwrap();
    std::fs::remove_dir_all(&dir).ok();
    // The last block is the end of the step; its first line is integration point 1.
    let block = dat.rsplit("stresses (elem").next().unwrap();
    let s: Vec<f64> = block
        .lines()
        .map(|l| {
            l.split_whitespace()
                .map(str::parse::<f64>)
                .collect::<Vec<_>>()
        })
        .find(|fields| fields.len() == 8 && fields.iter().all(Result::is_ok))
        .expect("an integration point line in cube.dat")
        .into_iter()
        .skip(2)
        .map(Result::unwrap)
        .collect();
    Matrix3::new(s[0], s[3], s[4], s[3], s[1], s[5], s[4], s[5], s[2])
}

#[test]
fn cauchy_stress_matches_calculix() {
    let mut shear_stretch =
        simple_shear(0.6) * Matrix3::from_diagonal(&Vector3::new(1.3, 0.9, 1.1));
    shear_stretch[(2, 0)] = 0.15;
    let deformations = [
        (
            "uniaxial",
            Matrix3::from_diagonal(&Vector3::new(1.5, 1.0, 1.0)),
        ),
        (
            "biaxial",
            Matrix3::from_diagonal(&Vector3::new(1.4, 1.4, 0.6)),
        ),
        ("general", shear_stretch),
    ];
    let models = [
        ("NEO HOOKE", vec![C10, D1], neo_hookean()),
        ("MOONEY-RIVLIN", vec![C10, C01, D1], mooney_rivlin()),
        ("YEOH", vec![C10, C20, C30, D1, D2, D3], yeoh()),
    ];
    let at = MaterialPoint::default();
    for (keyword, parameters, model) in &models {
        let material = model.build().unwrap();
        for (name, f) in &deformations {
            let tag = format!("{}-{name}", keyword.replace(' ', "_"));
            let theirs = calculix_cauchy(keyword, parameters, f, &tag);
            let ours = material.cauchy_stress(f, &at);
            let e = (ours - theirs).norm() / ours.norm();
            println!("{keyword}, {name}: relative difference {e:.2e}");
            // ccx prints 7 significant digits (rounding up to 5e-7): measured 2.8e-7; 3.6x.
            assert!(
                e <= 1e-6,
                "{keyword}, {name}: ours {ours}, CalculiX {theirs}, error {e:.2e}"
            );
        }
    }
}

#[test]
fn scaled_models_scale_the_stress_everywhere() {
    for model in [linear(), neo_hookean(), mooney_rivlin(), yeoh(), muscle()] {
        let material = model.build().unwrap();
        let stiffer = model.scaled(1.7).build().unwrap();
        let at = MaterialPoint {
            fibre: Some(Vector3::new(0.0, 0.6, 0.8)),
            activation: 0.5,
        };
        for (_, f) in test_deformations(900) {
            let p = material.stress(&f, &at);
            let p_scaled = stiffer.stress(&f, &at);
            // Measured 6.5e-16: bound 10 ulp.
            assert!((p_scaled - p * 1.7).norm() <= 2e-15 * p.norm(), "{model:?}");
        }
    }
}
