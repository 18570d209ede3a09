//! The plan's solves split over machines (`rom train --shard I/N`, native only): each shard
//! solves its slice of the fixed plan into its own work directory, and `facetwin rom merge`
//! trains from the merged stores ([`super::train::train_from_store`]).

use super::plan::plan;
use super::store::SnapshotStore;
use super::train::{progress, required_slopes, SnapshotSource, TrainConfig};
use crate::{Error, Result};

/// Part `index` (1-based) of `count` of the plan's solves: points `i` with `i % count == index - 1`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl std::str::FromStr for Shard {
    type Err = Error;

    /// Parses `I/N` with `1 <= I <= N`.
    fn from_str(text: &str) -> Result<Self> {
        let bad = || {
            Error::Invalid(format!(
                "--shard {text}: expected I/N with 1 <= I <= N, e.g. 2/4"
            ))
        };
        let (i, n) = text.split_once('/').ok_or_else(bad)?;
        let index: usize = i.trim().parse().map_err(|_| bad())?;
        let count: usize = n.trim().parse().map_err(|_| bad())?;
        if index == 0 || index > count {
            return Err(bad());
        }
        Ok(Shard { index, count })
    }
}

/// What one shard did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ShardReport {
    pub assigned: usize,
    pub solved: usize,
    pub reused: usize,
}

/// Solves this shard's part of the whole plan (`config.max_solves` points and the validation
/// inputs) into `store`.
/// With `config.slopes`, each point's derivatives too: which points the greedy loop will train
/// on is not known before the merge.
pub fn solve_shard<F: SnapshotSource>(
    config: &TrainConfig,
    store: &SnapshotStore,
    shard: Shard,
    mut source: F,
) -> Result<ShardReport> {
    config.check()?;
    // The plan's points (with their derivatives), then the validation inputs (values only).
    let points = plan(&config.inputs, config.max_solves);
    let validation = config.validation.points(&config.inputs);
    let mine: Vec<(&Vec<f64>, bool)> = points
        .iter()
        .map(|p| (p, config.slopes))
        .chain(validation.iter().map(|p| (p, false)))
        .enumerate()
        .filter(|(i, _)| i % shard.count == shard.index - 1)
        .map(|(_, p)| p)
        .collect();
    let bar = progress(mine.len(), "solves");
    let mut report = ShardReport {
        assigned: mine.len(),
        solved: 0,
        reused: 0,
    };
    for (x, slopes) in mine {
        if store.load(x)?.is_some() {
            report.reused += 1;
        } else {
            let values = source.solve(x)?;
            store.save(x, &values)?;
            report.solved += 1;
        }
        if slopes && store.load_slope(x)?.is_none() {
            let slopes = required_slopes(&mut source, x)?;
            store.save_slope(x, &slopes)?;
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    Ok(report)
}
