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

impl Shard {
    /// The shard a batch scheduler's array task is, from its environment (`var` reads a
    /// variable): Slurm's `SLURM_ARRAY_TASK_ID` counted from `SLURM_ARRAY_TASK_MIN` (default 0)
    /// with `SLURM_ARRAY_TASK_COUNT` tasks (an array of step 1), or a Kubernetes Indexed Job's
    /// `JOB_COMPLETION_INDEX` (0-based). `count` (`--shard-count`, or `FACETWIN_SHARD_COUNT`)
    /// overrides the task count, and is needed for Kubernetes, which does not export the Job's
    /// completions.
    pub fn from_environment(
        count: Option<usize>,
        var: impl Fn(&str) -> Option<String>,
    ) -> Result<Self> {
        let number = |name: &str| -> Result<Option<usize>> {
            var(name)
                .map(|v| {
                    v.trim().parse::<usize>().map_err(|_| {
                        Error::Invalid(format!("--shard auto: {name}={v:?} is not a whole number"))
                    })
                })
                .transpose()
        };
        let count = match count {
            Some(n) => Some(n),
            None => number("FACETWIN_SHARD_COUNT")?,
        };
        let (index, count) = if let Some(id) = number("SLURM_ARRAY_TASK_ID")? {
            if number("SLURM_ARRAY_TASK_STEP")?.is_some_and(|step| step != 1) {
                return Err(Error::Invalid(
                    "--shard auto: the Slurm array has a step other than 1; use --array=1-N (or --shard I/N)".into(),
                ));
            }
            let min = number("SLURM_ARRAY_TASK_MIN")?.unwrap_or(0);
            let count = count.or(number("SLURM_ARRAY_TASK_COUNT")?);
            (id.checked_sub(min).map(|i| i + 1), count)
        } else if let Some(index) = number("JOB_COMPLETION_INDEX")? {
            (Some(index + 1), count)
        } else {
            return Err(Error::Invalid(
                "--shard auto: neither SLURM_ARRAY_TASK_ID (a Slurm job array) nor JOB_COMPLETION_INDEX (a Kubernetes Indexed Job) is set; give --shard I/N".into(),
            ));
        };
        let count = count.ok_or_else(|| {
            Error::Invalid(
                "--shard auto: the number of shards is not in the environment; give --shard-count N (or FACETWIN_SHARD_COUNT)".into(),
            )
        })?;
        match index {
            Some(index) if (1..=count).contains(&index) => Ok(Shard { index, count }),
            _ => Err(Error::Invalid(format!(
                "--shard auto: the task's index is outside 1..={count} shards (check the array's range and --shard-count)"
            ))),
        }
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

#[cfg(test)]
mod tests {
    use super::*;

    fn env<'a>(pairs: &'a [(&'a str, &'a str)]) -> impl Fn(&str) -> Option<String> + 'a {
        move |name| {
            pairs
                .iter()
                .find(|(n, _)| *n == name)
                .map(|(_, v)| v.to_string())
        }
    }

    /// Slurm arrays 0-3 and 1-4 both give shards 1..4 of 4; Kubernetes' 0-based index with the
    /// count given; what is missing or out of range is an error that names the fix.
    #[test]
    fn the_shard_comes_from_slurm_or_kubernetes() {
        let slurm0 = [
            ("SLURM_ARRAY_TASK_ID", "2"),
            ("SLURM_ARRAY_TASK_MIN", "0"),
            ("SLURM_ARRAY_TASK_COUNT", "4"),
        ];
        assert_eq!(
            Shard::from_environment(None, env(&slurm0)).unwrap(),
            Shard { index: 3, count: 4 }
        );
        let slurm1 = [
            ("SLURM_ARRAY_TASK_ID", "4"),
            ("SLURM_ARRAY_TASK_MIN", "1"),
            ("SLURM_ARRAY_TASK_COUNT", "4"),
        ];
        assert_eq!(
            Shard::from_environment(None, env(&slurm1)).unwrap(),
            Shard { index: 4, count: 4 }
        );
        let k8s = [("JOB_COMPLETION_INDEX", "0")];
        assert_eq!(
            Shard::from_environment(Some(3), env(&k8s)).unwrap(),
            Shard { index: 1, count: 3 }
        );
        let counted = [("JOB_COMPLETION_INDEX", "2"), ("FACETWIN_SHARD_COUNT", "3")];
        assert_eq!(
            Shard::from_environment(None, env(&counted)).unwrap(),
            Shard { index: 3, count: 3 }
        );
        let message = |pairs: &[(&str, &str)], count| {
            Shard::from_environment(count, env(pairs))
                .unwrap_err()
                .to_string()
        };
        assert!(message(&k8s, None).contains("--shard-count"));
        assert!(message(&[], None).contains("--shard I/N"));
        assert!(message(&[("JOB_COMPLETION_INDEX", "3")], Some(3)).contains("outside 1..=3"));
        assert!(message(&[("SLURM_ARRAY_TASK_ID", "x")], None).contains("whole number"));
        let stepped = [
            ("SLURM_ARRAY_TASK_ID", "2"),
            ("SLURM_ARRAY_TASK_STEP", "2"),
            ("SLURM_ARRAY_TASK_COUNT", "4"),
        ];
        assert!(message(&stepped, None).contains("step"));
    }
}
