//! `NAME=VALUE` arguments (`--set thread1.force=5`) of the commands over a scenario.

use crate::{Error, Result};

/// Parses `NAME=VALUE` pairs of `--set`.
pub fn parse_sets(sets: &[String]) -> Result<Vec<(String, f64)>> {
    sets.iter()
        .map(|s| {
            let (name, value) = s.split_once('=').ok_or_else(|| {
                Error::Invalid(format!(
                    "--set {s}: expected NAME=VALUE, e.g. thread1.force=5"
                ))
            })?;
            let value: f64 = value
                .trim()
                .parse()
                .map_err(|_| Error::Invalid(format!("--set {s}: '{value}' is not a number")))?;
            Ok((name.trim().to_string(), value))
        })
        .collect()
}
