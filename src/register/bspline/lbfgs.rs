//! The optimizer of the registration: limited-memory BFGS with a backtracking line search.

/// Limited-memory BFGS (memory 7) with a backtracking Armijo line search; the first step moves
/// the largest coefficient by `first_step`. Returns the iterations done.
pub fn lbfgs(
    x: &mut [f64],
    objective: impl Fn(&[f64]) -> (f64, Vec<f64>),
    max_iterations: usize,
    first_step: f64,
) -> usize {
    const MEMORY: usize = 7;
    let (mut f, mut g) = objective(x);
    let mut history: Vec<(Vec<f64>, Vec<f64>, f64)> = Vec::new();
    let mut stalls = 0;
    for iteration in 0..max_iterations {
        let mut d: Vec<f64> = g.iter().map(|v| -v).collect();
        let mut alphas = Vec::with_capacity(history.len());
        for (s, y, rho) in history.iter().rev() {
            let a = rho * dotv(s, &d);
            for (di, yi) in d.iter_mut().zip(y) {
                *di -= a * yi;
            }
            alphas.push(a);
        }
        if let Some((s, y, _)) = history.last() {
            let gamma = dotv(s, y) / dotv(y, y);
            for di in &mut d {
                *di *= gamma;
            }
        } else {
            let max = d.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            if max == 0.0 {
                return iteration;
            }
            for di in &mut d {
                *di *= first_step / max;
            }
        }
        for ((s, y, rho), a) in history.iter().zip(alphas.iter().rev()) {
            let b = rho * dotv(y, &d);
            for (di, si) in d.iter_mut().zip(s) {
                *di += (a - b) * si;
            }
        }
        let mut slope = dotv(&g, &d);
        if slope >= 0.0 {
            // Not a descent direction: restart from steepest descent.
            history.clear();
            let max = g.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            d = g
                .iter()
                .map(|v| -v * first_step / max.max(1e-300))
                .collect();
            slope = dotv(&g, &d);
        }
        let mut step = 1.0;
        let mut accepted = None;
        for _ in 0..12 {
            let trial: Vec<f64> = x.iter().zip(&d).map(|(xi, di)| xi + step * di).collect();
            let (ft, gt) = objective(&trial);
            if ft <= f + 1e-4 * step * slope {
                accepted = Some((trial, ft, gt));
                break;
            }
            step *= 0.5;
        }
        let Some((trial, ft, gt)) = accepted else {
            return iteration;
        };
        let s: Vec<f64> = trial.iter().zip(x.iter()).map(|(a, b)| a - b).collect();
        let y: Vec<f64> = gt.iter().zip(&g).map(|(a, b)| a - b).collect();
        let sy = dotv(&s, &y);
        if sy > 1e-12 * dotv(&y, &y).sqrt() * dotv(&s, &s).sqrt() {
            history.push((s, y, 1.0 / sy));
            if history.len() > MEMORY {
                history.remove(0);
            }
        }
        let decrease = f - ft;
        x.copy_from_slice(&trial);
        f = ft;
        g = gt;
        if decrease <= 1e-6 * f.abs().max(1e-12) {
            stalls += 1;
            if stalls >= 3 {
                return iteration + 1;
            }
        } else {
            stalls = 0;
        }
    }
    max_iterations
}

pub(super) fn dotv(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}
