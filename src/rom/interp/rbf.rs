//! The radial basis functions of several inputs: the cubic `r^3` with a linear tail through the
//! values, and its Hermite-Birkhoff form through the values and the gradients.

use nalgebra::DMatrix;

use super::{degenerate, solve_checked, Method};
use crate::rom::RomError;

/// The linear tail at `x`: `tail` holds the constant then one row per input, `outputs` each.
fn tail_evaluate(x: &[f64], tail: &[f64], outputs: usize, out: &mut [f64]) {
    out[..outputs].copy_from_slice(&tail[..outputs]);
    for (k, &xk) in x.iter().enumerate() {
        let row = &tail[(k + 1) * outputs..(k + 2) * outputs];
        for (o, &t) in out.iter_mut().zip(row) {
            *o += t * xk;
        }
    }
}

fn squared_distance(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(p, q)| (p - q) * (p - q)).sum()
}

/// The Hermite RBF at `x`: per centre the kernel `r^3` and its derivative towards each centre
/// coordinate `-3 r (x_k - c_k)`, each with its block of weights.
pub(super) fn hermite_rbf_evaluate(
    x: &[f64],
    centres: &[f64],
    weights: &[f64],
    tail: &[f64],
    outputs: usize,
    out: &mut [f64],
) {
    let d = x.len();
    tail_evaluate(x, tail, outputs, out);
    for (centre, w) in centres
        .chunks_exact(d)
        .zip(weights.chunks_exact((d + 1) * outputs))
    {
        let r = squared_distance(centre, x).sqrt();
        let (kernel, towards) = w.split_at(outputs);
        for (o, &wi) in out.iter_mut().zip(kernel) {
            *o += wi * r * r * r;
        }
        for (k, block) in towards.chunks_exact(outputs).enumerate() {
            let psi = -3.0 * r * (x[k] - centre[k]);
            for (o, &wi) in out.iter_mut().zip(block) {
                *o += wi * psi;
            }
        }
    }
}

pub(super) fn rbf_evaluate(
    x: &[f64],
    centres: &[f64],
    weights: &[f64],
    tail: &[f64],
    outputs: usize,
    out: &mut [f64],
) {
    let d = x.len();
    tail_evaluate(x, tail, outputs, out);
    for (centre, w) in centres.chunks_exact(d).zip(weights.chunks_exact(outputs)) {
        let r2 = squared_distance(centre, x);
        let phi = r2 * r2.sqrt();
        for (o, &wi) in out.iter_mut().zip(w) {
            *o += wi * phi;
        }
    }
}

pub(super) fn rbf(
    centres: &[f64],
    d: usize,
    values: &[f64],
    outputs: usize,
) -> Result<Method, RomError> {
    let s = checked_sample_count(centres, d)?;
    let point = |i: usize| &centres[i * d..(i + 1) * d];
    let size = s + d + 1;
    let mut a = DMatrix::<f64>::zeros(size, size);
    let mut rhs = DMatrix::<f64>::zeros(size, outputs);
    for i in 0..s {
        for j in 0..s {
            let r2: f64 = point(i)
                .iter()
                .zip(point(j))
                .map(|(a, b)| (a - b) * (a - b))
                .sum();
            a[(i, j)] = r2 * r2.sqrt();
        }
        a[(i, s)] = 1.0;
        a[(s, i)] = 1.0;
        for k in 0..d {
            a[(i, s + 1 + k)] = point(i)[k];
            a[(s + 1 + k, i)] = point(i)[k];
        }
        for o in 0..outputs {
            rhs[(i, o)] = values[i * outputs + o];
        }
    }
    let solution = solve_checked(a, rhs, "radial basis function")?;
    let (weights, tail) = weights_and_tail(&solution, s, d);
    Ok(Method::Rbf {
        centres: centres.to_vec(),
        weights,
        tail,
    })
}

/// The RBF system's solution as its `rows` weights (row after row, every output) and the linear
/// tail after them (`inputs + 1` rows).
fn weights_and_tail(solution: &DMatrix<f64>, rows: usize, inputs: usize) -> (Vec<f64>, Vec<f64>) {
    let outputs = solution.ncols();
    let row = |r: usize| (0..outputs).map(move |o| solution[(r, o)]);
    let weights = (0..rows).flat_map(row).collect();
    let tail = (rows..=rows + inputs).flat_map(row).collect();
    (weights, tail)
}

/// The number of samples, checked: enough for the linear tail, and no two at the same inputs
/// (which no interpolant can tell apart).
fn checked_sample_count(centres: &[f64], d: usize) -> Result<usize, RomError> {
    let s = centres.len() / d;
    if s < d + 1 {
        return Err(degenerate(format!(
            "{s} samples for {d} inputs: radial basis functions with a linear tail need at least {}",
            d + 1
        )));
    }
    let point = |i: usize| &centres[i * d..(i + 1) * d];
    for i in 0..centres.len() / d {
        for j in 0..i {
            let r2: f64 = point(i)
                .iter()
                .zip(point(j))
                .map(|(a, b)| (a - b) * (a - b))
                .sum();
            if r2 <= 1e-24 {
                return Err(degenerate(format!(
                    "samples {j} and {i} are at the same inputs"
                )));
            }
        }
    }
    Ok(s)
}

/// The Hermite-Birkhoff RBF through values and gradients (in the warped scaled inputs): the
/// symmetric system of the functionals "value at c_i" and "derivative along x_l at c_i"
/// applied to the kernel `phi(x - y) = |x - y|^3` in both arguments, bordered by the linear
/// tail and its side conditions (the weights annihilate linear functions), so that the
/// interpolant is unique for distinct samples. Unknowns and rows per sample: the value, then
/// the `d` derivatives; then the tail's constant and `d` slopes.
pub(super) fn hermite_rbf(
    centres: &[f64],
    d: usize,
    values: &[f64],
    slopes: &[f64],
    outputs: usize,
) -> Result<Method, RomError> {
    let s = checked_sample_count(centres, d)?;
    let point = |i: usize| &centres[i * d..(i + 1) * d];
    let block = d + 1;
    let tail_row = s * block;
    let size = tail_row + d + 1;
    let mut a = DMatrix::<f64>::zeros(size, size);
    let mut rhs = DMatrix::<f64>::zeros(size, outputs);
    for i in 0..s {
        for j in 0..s {
            let z: Vec<f64> = point(i).iter().zip(point(j)).map(|(p, q)| p - q).collect();
            let r = z.iter().map(|v| v * v).sum::<f64>().sqrt();
            let (vi, vj) = (i * block, j * block);
            a[(vi, vj)] = r * r * r;
            for k in 0..d {
                // Value at c_i of the derivative basis of c_j, and its mirror.
                a[(vi, vj + 1 + k)] = -3.0 * r * z[k];
                a[(vi + 1 + k, vj)] = 3.0 * r * z[k];
                for l in 0..d {
                    let hessian = if r > 0.0 {
                        3.0 * (z[l] * z[k] / r + if l == k { r } else { 0.0 })
                    } else {
                        0.0
                    };
                    a[(vi + 1 + l, vj + 1 + k)] = -hessian;
                }
            }
        }
        let vi = i * block;
        a[(vi, tail_row)] = 1.0;
        a[(tail_row, vi)] = 1.0;
        for k in 0..d {
            a[(vi, tail_row + 1 + k)] = point(i)[k];
            a[(tail_row + 1 + k, vi)] = point(i)[k];
            a[(vi + 1 + k, tail_row + 1 + k)] = 1.0;
            a[(tail_row + 1 + k, vi + 1 + k)] = 1.0;
        }
        for o in 0..outputs {
            rhs[(vi, o)] = values[i * outputs + o];
            for k in 0..d {
                rhs[(vi + 1 + k, o)] = slopes[(i * d + k) * outputs + o];
            }
        }
    }
    let solution = solve_checked(a, rhs, "Hermite radial basis function")?;
    let (weights, tail) = weights_and_tail(&solution, tail_row, d);
    Ok(Method::HermiteRbf {
        centres: centres.to_vec(),
        weights,
        tail,
    })
}
