//! Kinematics shared by the isotropic invariant-based materials.
//!
//! For `W_iso(I1bar, I2bar)` with `I1bar = J^(-2/3) I1`, `I2bar = J^(-4/3) I2` (`C = F^T F`,
//! `I1 = tr C`, `I2 = (I1^2 - tr C^2) / 2`), the chain rule gives
//!
//! ```text
//! P = W1 G1 + W2 G2,          Ga = d Iabar / dF
//! A = W11 G1 x G1 + W12 (G1 x G2 + G2 x G1) + W22 G2 x G2 + W1 dG1/dF + W2 dG2/dF
//! ```
//!
//! with, for `H = F^-T`, `b = F F^T`:
//!
//! ```text
//! G1 = J^(-2/3) (2 F - 2/3 I1 H)
//! G2 = J^(-4/3) (B2 - 4/3 I2 H),   B2 = dI2/dF = 2 (I1 F - F C)
//! dH_ij/dF_kl = -H_il H_kj
//! ```
//!
//! so each material only supplies the scalar derivatives `W1, W2, W11, W12, W22`.

use nalgebra::{Matrix3, SVector};

use super::Tangent;

/// First and second derivatives of `W_iso` with respect to `I1bar` and `I2bar`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct InvariantDerivatives {
    pub w1: f64,
    pub w2: f64,
    pub w11: f64,
    pub w12: f64,
    pub w22: f64,
}

/// The isochoric invariants of one deformation gradient and their first derivatives.
#[derive(Clone, Copy, Debug)]
pub struct IsochoricKinematics {
    pub f: Matrix3<f64>,
    pub j: f64,
    /// `F^-T`.
    pub h: Matrix3<f64>,
    pub c: Matrix3<f64>,
    pub b: Matrix3<f64>,
    pub i1: f64,
    pub i2: f64,
    pub i1bar: f64,
    pub i2bar: f64,
    /// `dI1bar/dF`.
    pub g1: Matrix3<f64>,
    /// `dI2/dF` (not the isochoric one).
    pub b2: Matrix3<f64>,
    /// `dI2bar/dF`.
    pub g2: Matrix3<f64>,
}

/// The cofactor matrix `J F^-T`, defined (and smooth) for every `F`, singular or not.
pub fn cofactor(f: &Matrix3<f64>) -> Matrix3<f64> {
    let (c0, c1, c2) = (f.column(0), f.column(1), f.column(2));
    Matrix3::from_columns(&[c1.cross(&c2), c2.cross(&c0), c0.cross(&c1)])
}

/// `J^(-2/3)` by a cube root (cheaper than `powf`, and on every stress evaluation); NaN for
/// `J <= 0` as `powf` gives, so that an inverted point never yields a finite stress.
fn j_minus_two_thirds(j: f64) -> f64 {
    if j > 0.0 {
        let r = j.cbrt().recip();
        r * r
    } else {
        f64::NAN
    }
}

/// Only `I1bar` (cheaper than the full kinematics; for energies). NaN when `det F <= 0`.
pub fn i1bar(f: &Matrix3<f64>) -> f64 {
    j_minus_two_thirds(f.determinant()) * f.norm_squared()
}

/// `I1bar` and `G1 = dI1bar/dF = J^(-2/3) (2 F - 2/3 I1 F^-T)` alone: the stress of the
/// materials with `W2 = 0` (neo-Hookean, Yeoh, the muscle's matrix) is `W1 G1`, without the
/// second invariant's products that [`IsochoricKinematics::new`] forms for the tangent. NaN
/// when `det F <= 0`.
pub fn first_invariant(f: &Matrix3<f64>) -> (f64, Matrix3<f64>) {
    let j = f.determinant();
    let h = cofactor(f) / j;
    let i1 = f.norm_squared();
    let jm23 = j_minus_two_thirds(j);
    (jm23 * i1, (f * 2.0 - h * (2.0 / 3.0 * i1)) * jm23)
}

/// `I1bar` and `I2bar` (for energies). NaN when `det F <= 0`.
pub fn isochoric_invariants(f: &Matrix3<f64>) -> (f64, f64) {
    let j = f.determinant();
    let c = f.transpose() * f;
    let i1 = c.trace();
    let i2 = 0.5 * (i1 * i1 - (c * c).trace());
    let jm23 = j_minus_two_thirds(j);
    (jm23 * i1, jm23 * jm23 * i2)
}

impl IsochoricKinematics {
    /// The kinematics of `F`. Entries are NaN when `det F <= 0` (the element checks `J` first).
    pub fn new(f: &Matrix3<f64>) -> Self {
        let j = f.determinant();
        let h = cofactor(f) / j;
        let c = f.transpose() * f;
        let b = f * f.transpose();
        let i1 = c.trace();
        let i2 = 0.5 * (i1 * i1 - (c * c).trace());
        let jm23 = j_minus_two_thirds(j);
        let jm43 = jm23 * jm23;
        let g1 = (f * 2.0 - h * (2.0 / 3.0 * i1)) * jm23;
        let b2 = (f * i1 - f * c) * 2.0;
        let g2 = (b2 - h * (4.0 / 3.0 * i2)) * jm43;
        IsochoricKinematics {
            f: *f,
            j,
            h,
            c,
            b,
            i1,
            i2,
            i1bar: jm23 * i1,
            i2bar: jm43 * i2,
            g1,
            b2,
            g2,
        }
    }

    /// `P_iso = W1 G1 + W2 G2`.
    pub fn stress(&self, d: &InvariantDerivatives) -> Matrix3<f64> {
        self.g1 * d.w1 + self.g2 * d.w2
    }

    /// `A_iso = dP_iso/dF` over `vec(F)` column-major (index `i + 3 j`), written as a few outer
    /// products `X (x) Y` (`[i + 3 j, k + 3 l] = X_ij Y_kl`), transposition terms `T(X)`
    /// (`X_il X_kj`) and Kronecker terms (`delta_ik C_lj = kron(C, I)`, `b_ik delta_jl =
    /// kron(I, b)`), instead of 81 scalar expressions:
    ///
    /// ```text
    /// dG1/dF = -2/3 G1 (x) H + J^(-2/3) [2 I - 4/3 H (x) F + 2/3 I1 T(H)]
    /// dG2/dF = -4/3 G2 (x) H + J^(-4/3) [dB2/dF - 4/3 H (x) B2 + 4/3 I2 T(H)]
    /// dB2/dF = 2 [2 F (x) F + I1 I - kron(C, I) - T(F) - kron(I, b)]
    /// ```
    pub fn tangent(&self, d: &InvariantDerivatives) -> Tangent {
        let jm23 = j_minus_two_thirds(self.j);
        let jm43 = jm23 * jm23;
        let (g1, g2, h, f) = (vec9(&self.g1), vec9(&self.g2), vec9(&self.h), vec9(&self.f));
        let mut a = g1 * (g1 * d.w11 - h * (2.0 / 3.0 * d.w1)).transpose()
            + h * (f * (-4.0 / 3.0 * jm23 * d.w1)).transpose();
        let mut identity = 2.0 * d.w1 * jm23;
        let mut transposition_h = 2.0 / 3.0 * d.w1 * jm23 * self.i1;
        if d.w2 != 0.0 || d.w12 != 0.0 || d.w22 != 0.0 {
            let b2 = vec9(&self.b2);
            a += g1 * (g2 * d.w12).transpose()
                + g2 * (g1 * d.w12 + g2 * d.w22 - h * (4.0 / 3.0 * d.w2)).transpose()
                + f * (f * (4.0 * d.w2 * jm43)).transpose()
                + h * (b2 * (-4.0 / 3.0 * d.w2 * jm43)).transpose();
            let c2 = -2.0 * d.w2 * jm43;
            add_kronecker_with_identity(&mut a, &self.c, c2);
            add_identity_kronecker(&mut a, &self.b, c2);
            add_transposition(&mut a, &self.f, c2);
            identity += 2.0 * d.w2 * jm43 * self.i1;
            transposition_h += 4.0 / 3.0 * d.w2 * jm43 * self.i2;
        }
        add_transposition(&mut a, &self.h, transposition_h);
        for p in 0..9 {
            a[(p, p)] += identity;
        }
        a
    }
}

/// `vec(X)`, column-major.
pub fn vec9(x: &Matrix3<f64>) -> SVector<f64, 9> {
    SVector::<f64, 9>::from_column_slice(x.as_slice())
}

/// `A += scale * kron(X, I)`: `[i + 3 j, k + 3 l] += scale * delta_ik X_jl`.
pub fn add_kronecker_with_identity(a: &mut Tangent, x: &Matrix3<f64>, scale: f64) {
    for l in 0..3 {
        for j in 0..3 {
            let v = scale * x[(j, l)];
            for i in 0..3 {
                a[(i + 3 * j, i + 3 * l)] += v;
            }
        }
    }
}

/// `A += scale * kron(I, X)`: `[i + 3 j, k + 3 l] += scale * X_ik delta_jl`.
pub fn add_identity_kronecker(a: &mut Tangent, x: &Matrix3<f64>, scale: f64) {
    for j in 0..3 {
        for k in 0..3 {
            for i in 0..3 {
                a[(i + 3 * j, k + 3 * j)] += scale * x[(i, k)];
            }
        }
    }
}

/// `A += scale * T(X)`, `T(X)[i + 3 j, k + 3 l] = X_il X_kj` (the derivative of `X^-T`-like terms).
pub fn add_transposition(a: &mut Tangent, x: &Matrix3<f64>, scale: f64) {
    for l in 0..3 {
        for k in 0..3 {
            for j in 0..3 {
                let xkj = scale * x[(k, j)];
                for i in 0..3 {
                    a[(i + 3 * j, k + 3 * l)] += x[(i, l)] * xkj;
                }
            }
        }
    }
}

/// The volumetric stress `U'(J) J F^-T` and its tangent
/// `J (U'' J + U') H_ij H_kl - U' J H_il H_kj`, given `[U, U', U'']` at `J = det F`.
pub fn volumetric_stress_tangent(f: &Matrix3<f64>, u: [f64; 3]) -> (Matrix3<f64>, Tangent) {
    let j = f.determinant();
    let cof = cofactor(f);
    let h = cof / j;
    let p = cof * u[1];
    let hv = vec9(&h);
    let mut a = hv * (hv * (j * (u[2] * j + u[1]))).transpose();
    add_transposition(&mut a, &h, -u[1] * j);
    (p, a)
}
