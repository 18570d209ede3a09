//! Load sensitivity of a converged state: `du/dp` for a parameter `p` that enters as nodal
//! forces (a thread's tension), from one exact-tangent factorization (single precision with
//! conjugate gradients on top; double precision when that does not apply).
//!
//! At equilibrium `R(u, p) = T^T f_int(T u + s) - T^T f_ext(p) = 0`; differentiating at fixed
//! constraints gives `K(u) du/dp = T^T df_ext/dp` with `K` the exact reduced tangent at the
//! converged state (not the projected one the scenarios iterate with: only the exact tangent is
//! the derivative of the residual). Near a stable equilibrium it is positive definite; if it is
//! not, the LDLT fallback of [`Cholesky::factorize`](crate::fem::linear::Cholesky::factorize) solves it and the result says so.
//! Prescribed motions do not depend on `p`, so `du_full/dp = T du_red/dp`. Units: mm per unit of
//! `p` (mm/N for a force).

use std::time::Instant;

use super::element::{TangentTreatment, Want};
use super::linear::{norm, Precision};
use super::problem::NodalForce;
use super::{SolveError, Solver};

/// `du/dp` at a converged state and how it was obtained.
#[derive(Clone, Debug)]
pub struct LoadSensitivity {
    /// Derivative of each node's displacement (mm per unit of the parameter).
    pub displacement: Vec<[f64; 3]>,
    /// The exact tangent was indefinite: solved by LDLT instead of Cholesky.
    pub indefinite: bool,
    /// `|K x - b| / |b|` of the linear solve after refinement.
    pub relative_residual: f64,
    /// Wall time (s): assembly, factorization, solves.
    pub seconds: f64,
}

/// Conjugate-gradient iterations allowed on a single-precision preconditioner before the
/// double-precision factorization takes over.
const CG_ITERATIONS: usize = 100;

/// `K x = b` for every `b` of `rhs` by conjugate gradients on the double-precision `K`,
/// preconditioned by its own single-precision factorization: a factorization with half the
/// memory traffic, and CG wins back the digits f32 loses, faster than a double-precision
/// factorization of the same tangent. `None` when `K` is not positive
/// definite (LDLT needed: CG would not apply) or CG does not reach the tolerance for some `b`;
/// the caller then factorizes in double precision.
fn solve_all_on_single_precision(
    cholesky: &mut super::linear::Cholesky,
    model: &super::assembly::Model,
    values: &[f64],
    rhs: &[Vec<f64>],
) -> Option<Vec<(Vec<f64>, f64)>> {
    let factored = cholesky
        .factorize(&model.pattern, values, Precision::Single)
        .is_ok();
    if !factored || cholesky.indefinite {
        return None;
    }
    rhs.iter()
        .map(|b| {
            let mut x = vec![0.0; b.len()];
            let outcome = super::linear::pcg(
                &model.pattern,
                values,
                cholesky,
                b,
                &mut x,
                LINEAR_TOLERANCE,
                CG_ITERATIONS,
            );
            outcome.converged.then_some((x, outcome.relative_residual))
        })
        .collect()
}

/// Refinement steps allowed on the linear solve (each is one extra triangular solve pair).
const REFINEMENTS: usize = 3;
/// Relative residual of the linear solve accepted without further refinement.
const LINEAR_TOLERANCE: f64 = 1e-10;

impl Solver<'_> {
    /// `du/dp` at the converged `state` (per mesh node, mm, at full load) of this solver's
    /// problem, where `d_forces` are the derivatives of its nodal forces (N per unit of `p`).
    pub fn load_sensitivity(
        &self,
        state: &[[f64; 3]],
        d_forces: &[NodalForce],
    ) -> Result<LoadSensitivity, SolveError> {
        let mut all = self.load_sensitivities(state, &[d_forces])?;
        Ok(all.remove(0))
    }

    /// `du/dp_k` for several parameters at once (`d_forces[k]` the derivatives of the nodal
    /// forces towards `p_k`), from one assembly and one factorization of the exact tangent. Each
    /// result's `seconds` is the whole call's, and `relative_residual` its own solve's.
    pub fn load_sensitivities(
        &self,
        state: &[[f64; 3]],
        d_forces: &[&[NodalForce]],
    ) -> Result<Vec<LoadSensitivity>, SolveError> {
        let start = Instant::now();
        let model = &self.model;
        if state.len() != model.map.node_count {
            return Err(SolveError::Input(format!(
                "the state has {} nodes, the mesh {}",
                state.len(),
                model.map.node_count
            )));
        }
        let rhs: Vec<Vec<f64>> = d_forces
            .iter()
            .map(|forces| self.force_vector(forces))
            .collect::<Result<_, _>>()?;
        let mut values = vec![0.0; model.pattern.nnz()];
        let mut residual = vec![0.0; model.unknowns()];
        model
            .assemble(
                state,
                Want::ForceTangent,
                TangentTreatment::Exact,
                &mut residual,
                Some(&mut values),
            )
            .map_err(|inv| SolveError::InvertedElement {
                element_id: super::assembly::element_id(&self.problem, inv.element),
                fraction: 1.0,
            })?;
        // A factorization of its own: the Newton solver's may be a reused one it relies on.
        let mut cholesky = self.newton.cholesky.sibling();
        let single = solve_all_on_single_precision(&mut cholesky, model, &values, &rhs);
        let solutions = match single {
            Some(solved) => solved,
            None => {
                cholesky
                    .factorize(&model.pattern, &values, Precision::Double)
                    .map_err(|p| self.singular_error(p.unknown))?;
                rhs.iter()
                    .map(|b| refine(&mut cholesky, model, &values, b))
                    .collect()
            }
        };
        let seconds = start.elapsed().as_secs_f64();
        Ok(solutions
            .into_iter()
            .map(|(solution, relative_residual)| {
                let mut displacement = vec![[0.0; 3]; model.map.node_count];
                // lambda 0: the prescribed values do not move with the parameter.
                model.map.expand(&solution, 0.0, &mut displacement);
                LoadSensitivity {
                    displacement,
                    indefinite: cholesky.indefinite,
                    relative_residual,
                    seconds,
                }
            })
            .collect())
    }

    /// The reduced right-hand side of nodal force derivatives.
    fn force_vector(&self, d_forces: &[NodalForce]) -> Result<Vec<f64>, SolveError> {
        let model = &self.model;
        let mut rhs = vec![0.0; model.unknowns()];
        for f in d_forces {
            if f.node as usize >= model.map.node_count || f.dof > 2 {
                return Err(SolveError::Input(format!(
                    "force derivative at node index {} dof {}: outside the mesh",
                    f.node, f.dof
                )));
            }
            model
                .map
                .scatter(3 * f.node as usize + f.dof as usize, f.value, &mut rhs);
        }
        Ok(rhs)
    }
}

/// Solves `K x = b` with the factorization, then iterative refinement on the double-precision
/// residual (LDLT of an indefinite matrix loses digits that one or two steps win back).
fn refine(
    cholesky: &mut super::linear::Cholesky,
    model: &super::assembly::Model,
    values: &[f64],
    rhs: &[f64],
) -> (Vec<f64>, f64) {
    let scale = norm(rhs).max(f64::MIN_POSITIVE);
    let mut x = rhs.to_vec();
    cholesky.solve_in_place(&mut x);
    let mut kx = vec![0.0; rhs.len()];
    let mut relative = f64::INFINITY;
    for _ in 0..=REFINEMENTS {
        model.pattern.multiply(values, &x, &mut kx);
        let mut r: Vec<f64> = rhs.iter().zip(&kx).map(|(b, k)| b - k).collect();
        relative = norm(&r) / scale;
        if relative <= LINEAR_TOLERANCE {
            break;
        }
        cholesky.solve_in_place(&mut r);
        for (xi, ri) in x.iter_mut().zip(&r) {
            *xi += ri;
        }
    }
    (x, relative)
}
