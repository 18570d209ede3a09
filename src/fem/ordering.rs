//! Geometric nested dissection of the reduced unknowns, for meshes where a plane split gives
//! small separators (thin layered soft tissue, slabs). Each part is cut by a plane across its
//! principal direction or a coordinate axis, near the median (see `CUT_QUANTILES`), whichever
//! gives the best ratio of separator to part sizes; the nodes of one side that touch the other
//! form the separator, the smaller of the two sides' such sets, ordered last; both parts are
//! dissected recursively. The permutation goes to faer as a custom ordering. Several
//! candidate cuts, not the median across the principal direction alone: a curved shell's
//! principal direction is not always the cheapest cut, and the median is not always the place,
//! and the factor's fill (its memory and factorization time) follows the separators' sizes.

use super::assembly::Model;

/// Parts this small are ordered as they come. The leaf size barely changes the fill of the
/// default face, but on a small mesh tiny leaves turn most nodes into separators and the
/// single-precision factor of the reused-factorization test cantilever (`tests/fem_solver.rs`)
/// no longer solves its own tangent well enough to precondition it.
const LEAF_NODES: usize = 48;

/// The permutation `new -> old` of the reduced unknowns.
pub fn nested_dissection(model: &Model) -> Vec<usize> {
    let map = &model.map;
    let nodes = map.node_count;
    // Unknowns per node (in increasing order) and the node graph from the matrix pattern.
    let mut node_unknowns: Vec<Vec<usize>> = vec![Vec::new(); nodes];
    for (r, &d) in map.free_to_full.iter().enumerate() {
        node_unknowns[d as usize / 3].push(r);
    }
    let node_of: Vec<usize> = map.free_to_full.iter().map(|&d| d as usize / 3).collect();
    let mut adjacency: Vec<Vec<u32>> = vec![Vec::new(); nodes];
    let p = &model.pattern;
    for col in 0..p.n {
        for &row in &p.row_idx[p.col_ptr[col]..p.col_ptr[col + 1]] {
            let (a, b) = (node_of[row], node_of[col]);
            if a != b {
                adjacency[a].push(b as u32);
                adjacency[b].push(a as u32);
            }
        }
    }
    for list in &mut adjacency {
        list.sort_unstable();
        list.dedup();
    }
    let active: Vec<u32> = (0..nodes as u32)
        .filter(|&n| !node_unknowns[n as usize].is_empty())
        .collect();
    let mut dissection = Dissection {
        positions: &model.positions,
        adjacency: &adjacency,
        stamp: vec![0; nodes],
        next_stamp: 0,
        rank: vec![0; nodes],
        order: Vec::with_capacity(active.len()),
    };
    dissection.dissect(active);
    dissection
        .order
        .iter()
        .flat_map(|&n| node_unknowns[n as usize].iter().copied())
        .collect()
}

struct Dissection<'a> {
    positions: &'a [[f64; 3]],
    adjacency: &'a [Vec<u32>],
    stamp: Vec<u32>,
    next_stamp: u32,
    /// Each node's position in the part being scored ([`Dissection::score_cuts`]).
    rank: Vec<u32>,
    order: Vec<u32>,
}

impl Dissection<'_> {
    fn dissect(&mut self, part: Vec<u32>) {
        if part.len() <= LEAF_NODES {
            self.order.extend(part);
            return;
        }
        let Some(cut) = self.best_cut(&part) else {
            // All nodes on one plane across every split direction: nothing to split.
            self.order.extend(part);
            return;
        };
        self.dissect(cut.first);
        self.dissect(cut.second);
        self.order.extend(cut.separator);
    }

    /// The plane cut of `part` of lowest [`ratio`], over the candidate directions (the
    /// principal one and the coordinate axes) and positions ([`CUT_QUANTILES`]). The
    /// candidates are scored by counts ([`Dissection::score_cuts`]); only the best is built.
    fn best_cut(&mut self, part: &[u32]) -> Option<Cut> {
        let mut directions = vec![self.principal_direction(part)];
        directions.extend([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]);
        let mut best: Option<(f64, Vec<u32>, usize)> = None;
        for direction in directions {
            let coordinate = |n: u32| dot(self.positions[n as usize], direction);
            let mut sorted = part.to_vec();
            sorted.sort_by(|&a, &b| coordinate(a).total_cmp(&coordinate(b)));
            let splits: Vec<usize> = CUT_QUANTILES
                .iter()
                .map(|q| {
                    let at = coordinate(sorted[(q * sorted.len() as f64) as usize]);
                    sorted.partition_point(|&n| coordinate(n) < at)
                })
                .filter(|&split| split > 0)
                .collect();
            for (split, ratio) in self.score_cuts(&sorted, &splits) {
                if best.as_ref().is_none_or(|b| ratio < b.0) {
                    best = Some((ratio, sorted.clone(), split));
                }
            }
        }
        best.map(|(_, sorted, split)| self.cut(&sorted, split))
    }

    /// The [`ratio`] of each cut of `sorted` before the indices `splits`, from each node's
    /// lowest and highest neighbour position in `sorted` (one pass over the adjacency for all
    /// the splits, where building each cut takes two).
    fn score_cuts(&mut self, sorted: &[u32], splits: &[usize]) -> Vec<(usize, f64)> {
        self.next_stamp += 1;
        let stamp = self.next_stamp;
        for (i, &n) in sorted.iter().enumerate() {
            self.stamp[n as usize] = stamp;
            self.rank[n as usize] = i as u32;
        }
        let (mut lowest, mut highest) = (vec![u32::MAX; sorted.len()], vec![0; sorted.len()]);
        for (i, &n) in sorted.iter().enumerate() {
            for &m in &self.adjacency[n as usize] {
                if self.stamp[m as usize] == stamp {
                    lowest[i] = lowest[i].min(self.rank[m as usize]);
                    highest[i] = highest[i].max(self.rank[m as usize]);
                }
            }
        }
        splits
            .iter()
            .map(|&split| {
                let at = split as u32;
                let low = highest[..split].iter().filter(|&&h| h >= at).count();
                let high = lowest[split..].iter().filter(|&&l| l < at).count();
                let (separator, first, second) = if low < high {
                    (low, split - low, sorted.len() - split)
                } else {
                    (high, split, sorted.len() - split - high)
                };
                (split, ratio(separator, first, second))
            })
            .collect()
    }

    /// The cut of `sorted` before index `split`: the separator is the smaller of the two
    /// sides' sets of nodes touching the other side.
    fn cut(&mut self, sorted: &[u32], split: usize) -> Cut {
        let (low, high) = sorted.split_at(split);
        let (high_separator, high_rest) = self.touching(high, low);
        let (low_separator, low_rest) = self.touching(low, high);
        if low_separator.len() < high_separator.len() {
            Cut {
                separator: low_separator,
                first: low_rest,
                second: high.to_vec(),
            }
        } else {
            Cut {
                separator: high_separator,
                first: low.to_vec(),
                second: high_rest,
            }
        }
    }

    /// Splits `side` into its nodes adjacent to `other` (a separator) and the rest.
    fn touching(&mut self, side: &[u32], other: &[u32]) -> (Vec<u32>, Vec<u32>) {
        self.next_stamp += 1;
        let stamp = self.next_stamp;
        for &n in other {
            self.stamp[n as usize] = stamp;
        }
        side.iter().partition(|&&n| {
            self.adjacency[n as usize]
                .iter()
                .any(|&m| self.stamp[m as usize] == stamp)
        })
    }

    /// The unit direction of the part's largest spread (the dominant eigenvector of the nodes'
    /// covariance, by power iteration from the longest coordinate axis).
    fn principal_direction(&self, part: &[u32]) -> [f64; 3] {
        let count = part.len() as f64;
        let mut mean = [0.0; 3];
        for &n in part {
            let x = self.positions[n as usize];
            for k in 0..3 {
                mean[k] += x[k] / count;
            }
        }
        let mut covariance = [[0.0; 3]; 3];
        for &n in part {
            let x = self.positions[n as usize];
            for i in 0..3 {
                for j in 0..3 {
                    covariance[i][j] += (x[i] - mean[i]) * (x[j] - mean[j]);
                }
            }
        }
        let mut direction = [0.0; 3];
        direction[self.longest_axis(part)] = 1.0;
        for _ in 0..POWER_ITERATIONS {
            let next = covariance.map(|row| dot(row, direction));
            let length = dot(next, next).sqrt();
            if length <= 0.0 {
                break;
            }
            direction = next.map(|v| v / length);
        }
        direction
    }

    fn longest_axis(&self, part: &[u32]) -> usize {
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for &n in part {
            let x = self.positions[n as usize];
            for k in 0..3 {
                lo[k] = lo[k].min(x[k]);
                hi[k] = hi[k].max(x[k]);
            }
        }
        (0..3)
            .max_by(|&a, &b| (hi[a] - lo[a]).total_cmp(&(hi[b] - lo[b])))
            .unwrap_or(0)
    }
}

/// One plane cut of a part: the separator (ordered last) and the two parts it separates.
struct Cut {
    separator: Vec<u32>,
    first: Vec<u32>,
    second: Vec<u32>,
}

/// Separator size over the product of the parts' sizes (a ratio cut): small separators that
/// leave two large parts, which gives less fill than the smallest separator alone.
fn ratio(separator: usize, first: usize, second: usize) -> f64 {
    separator as f64 / (first.max(1) * second.max(1)) as f64
}

/// Where a part may be cut along each direction, as quantiles of its nodes' coordinates: off
/// the median by up to a tenth (a wider or finer set of quantiles gives no less fill).
const CUT_QUANTILES: [f64; 5] = [0.4, 0.45, 0.5, 0.55, 0.6];

/// Power iterations for a part's principal direction: the covariance is 3x3 and a split needs
/// only a good plane, not the exact eigenvector.
const POWER_ITERATIONS: usize = 30;

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
