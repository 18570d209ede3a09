//! What a solve did: counts of iterations, factorizations and assemblies, seconds per phase,
//! the converged increments and the reasons of the failed ones.

use serde::Serialize;

/// Wall-clock seconds per phase.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Seconds {
    pub total: f64,
    /// DOF map, element geometry, pattern, colouring, symbolic analysis.
    pub setup: f64,
    pub assemble: f64,
    pub factor: f64,
    pub solve: f64,
}

/// One converged load increment.
#[derive(Clone, Debug, Default, Serialize)]
pub struct IncrementRecord {
    pub load_fraction: f64,
    pub iterations: usize,
    /// Residual 2-norms (N) at every Newton iteration, the first before any correction.
    pub residuals: Vec<f64>,
}

/// What a solve did.
#[derive(Clone, Debug, Default, Serialize)]
pub struct SolveStats {
    pub nodes: usize,
    pub elements: usize,
    pub trusses: usize,
    /// Reduced unknowns (free DOFs after constraints).
    pub dofs: usize,
    pub matrix_nnz: usize,
    pub factor_nnz: usize,
    pub load_steps: usize,
    pub cutbacks: usize,
    /// Why each failed increment was undone (load fraction tried, reason), in order.
    pub cutback_reasons: Vec<String>,
    pub newton_iterations: usize,
    pub factorizations: usize,
    pub indefinite_factorizations: usize,
    /// Assemblies of the residual alone (line-search trials) and with the tangent.
    pub residual_assemblies: usize,
    pub tangent_assemblies: usize,
    pub cg_iterations: usize,
    pub seconds: Seconds,
    pub max_displacement_mm: f64,
    /// The load fraction reached (1 when converged).
    pub converged_fraction: f64,
    pub increments: Vec<IncrementRecord>,
    pub warnings: Vec<String>,
}

impl SolveStats {
    /// Adds the work counted in `other` (iterations, factorizations, assemblies, seconds,
    /// increments, cutbacks) to this one's; sizes and the final state stay this one's.
    pub fn absorb(&mut self, other: &SolveStats) {
        self.load_steps += other.load_steps;
        self.cutbacks += other.cutbacks;
        self.cutback_reasons
            .extend(other.cutback_reasons.iter().cloned());
        self.newton_iterations += other.newton_iterations;
        self.factorizations += other.factorizations;
        self.indefinite_factorizations += other.indefinite_factorizations;
        self.residual_assemblies += other.residual_assemblies;
        self.tangent_assemblies += other.tangent_assemblies;
        self.cg_iterations += other.cg_iterations;
        let (s, o) = (&mut self.seconds, &other.seconds);
        s.total += o.total;
        s.setup += o.setup;
        s.assemble += o.assemble;
        s.factor += o.factor;
        s.solve += o.solve;
        self.increments.extend(other.increments.iter().cloned());
    }
}
