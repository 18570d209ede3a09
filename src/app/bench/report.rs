//! What every benchmark records: the machine, the commit, the commands, and each figure beside
//! its peer's figure from the same run, as a ratio; and the summary of a folder of such reports.

use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::process::Command;
/// The file, in a benchmark folder, that summarises the others.
pub const SUMMARY_FILE: &str = "summary.json";

/// One measured figure and what it is compared with.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Figure {
    /// What was measured, e.g. "wall time, facetwin solve".
    pub name: String,
    /// The unit of `value` and `peer_value` ("s", "MiB", "mm", "%", "1" for counts).
    pub unit: String,
    /// `None` when the measurement failed (the report's `error` says why).
    pub value: Option<f64>,
    /// What `peer_value` is: a peer tool run in the same benchmark run on the same input (e.g.
    /// "ccx 2.20 C3D8"), or "target" where the issue states a bound and no tool compares.
    pub peer: Option<String>,
    pub peer_value: Option<f64>,
    /// `value / peer_value`.
    pub ratio: Option<f64>,
}

impl Figure {
    /// A figure with nothing to compare it with.
    pub fn alone(name: &str, unit: &str, value: Option<f64>) -> Self {
        Figure {
            name: name.into(),
            unit: unit.into(),
            value,
            peer: None,
            peer_value: None,
            ratio: None,
        }
    }

    /// A figure beside its peer's (or the target), with their ratio.
    pub fn against(
        name: &str,
        unit: &str,
        value: Option<f64>,
        peer: &str,
        peer_value: Option<f64>,
    ) -> Self {
        let ratio = match (value, peer_value) {
            (Some(v), Some(p)) if p != 0.0 && v.is_finite() && p.is_finite() => Some(v / p),
            _ => None,
        };
        Figure {
            peer: Some(peer.into()),
            peer_value,
            ratio,
            ..Figure::alone(name, unit, value)
        }
    }
}

/// One benchmark's report: `<benchmark>.json` in the benchmark folder.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct BenchmarkReport {
    /// Its name, which is also its file's name without `.json`.
    pub benchmark: String,
    /// What it measures, in a sentence.
    pub about: String,
    /// The commands it ran, in order, to reproduce it.
    pub commands: Vec<String>,
    pub commit: String,
    pub started_utc: String,
    pub wall_seconds: f64,
    /// Why it failed, when it did (its figures are then partial or empty).
    pub error: Option<String>,
    pub figures: Vec<Figure>,
    /// The measured programs' own JSON output, unchanged.
    pub details: serde_json::Value,
}

impl BenchmarkReport {
    /// Writes it as `<benchmark>.json` in `dir`, atomically.
    pub fn write(&self, dir: &Path) -> Result<PathBuf> {
        let path = dir.join(format!("{}.json", self.benchmark));
        let text = serde_json::to_string_pretty(self)
            .map_err(|e| Error::Invalid(format!("{}: {e}", path.display())))?;
        crate::files::write_atomically(&path, text.as_bytes())?;
        Ok(path)
    }
}

/// The machine the figures were measured on: CPU model, cores, memory and load when asked.
pub fn machine() -> serde_json::Value {
    let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let field = |key: &str| {
        cpuinfo
            .lines()
            .find(|l| l.starts_with(key))
            .and_then(|l| l.split_once(':'))
            .map(|(_, v)| v.trim().to_string())
    };
    let memory_gib = std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("MemTotal:"))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|kib| kib.parse::<f64>().ok())
        })
        .map(|kib| kib / (1024.0 * 1024.0));
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    serde_json::json!({
        "cpu": field("model name").unwrap_or_else(|| "unknown".into()),
        "cpu_family_model": format!("{} / {}", field("cpu family").unwrap_or_default(),
                                    field("model\t").unwrap_or_default()),
        "cores": std::thread::available_parallelism().map_or(1, |n| n.get()),
        "memory_gib": memory_gib,
        "loadavg": load.split_whitespace().take(3).collect::<Vec<_>>().join(" "),
    })
}

/// The checked-out commit (`git rev-parse HEAD`), with `-dirty` when tracked files differ from
/// it; `FACETWIN_COMMIT` when set (a build outside a checkout); else "unknown".
pub fn commit() -> String {
    if let Ok(commit) = std::env::var("FACETWIN_COMMIT") {
        return commit;
    }
    let git = |args: &[&str]| {
        Command::new("git")
            .args(args)
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
    };
    match git(&["rev-parse", "HEAD"]) {
        Some(hash) => match git(&["status", "--porcelain", "--untracked-files=no"]) {
            Some(changes) if !changes.is_empty() => format!("{hash}-dirty"),
            _ => hash,
        },
        None => "unknown".into(),
    }
}

/// The command line of this process, as typed.
pub fn this_command() -> String {
    std::env::args().collect::<Vec<_>>().join(" ")
}

/// Reads every benchmark report in `dir` and writes `summary.json` beside them: the machine,
/// the commit, the command, and every report's figures. Returns the summary's path.
pub fn summarise(dir: &Path, command: &str) -> Result<PathBuf> {
    let reports = read_reports(dir)?;
    let commit = commit();
    let commits: std::collections::BTreeSet<&str> =
        reports.iter().map(|r| r.commit.as_str()).collect();
    let benchmarks: Vec<serde_json::Value> = reports
        .iter()
        .map(|r| {
            serde_json::json!({
                "benchmark": r.benchmark, "file": format!("{}.json", r.benchmark),
                "about": r.about, "commit": r.commit, "started_utc": r.started_utc,
                "wall_seconds": r.wall_seconds, "error": r.error, "figures": r.figures,
            })
        })
        .collect();
    let summary = serde_json::json!({
        "about": "facetwin's benchmarks: each figure beside its peer's from the same run \
                  (ratio = value / peer_value; peer \"target\" is the issue's bound)",
        "machine": machine(),
        "commit": commit,
        "reports_from_other_commits": commits.iter().any(|c| *c != commit),
        "command": command,
        "written_utc": crate::rom::train::now_utc(),
        "wall_seconds": reports.iter().map(|r| r.wall_seconds).sum::<f64>(),
        "failed": reports.iter().filter(|r| r.error.is_some()).map(|r| &r.benchmark).collect::<Vec<_>>(),
        "benchmarks": benchmarks,
    });
    let path = dir.join(SUMMARY_FILE);
    let text = serde_json::to_string_pretty(&summary)
        .map_err(|e| Error::Invalid(format!("{}: {e}", path.display())))?;
    crate::files::write_atomically(&path, text.as_bytes())?;
    Ok(path)
}

/// The benchmark reports in `dir` (every `*.json` but the summary that parses as one), by name.
fn read_reports(dir: &Path) -> Result<Vec<BenchmarkReport>> {
    let entries = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    let mut reports = Vec::new();
    for entry in entries {
        let path = entry.map_err(|e| Error::io(dir, e))?.path();
        let is_report = path.extension().is_some_and(|e| e == "json")
            && path.file_name().is_some_and(|n| n != SUMMARY_FILE);
        if !is_report {
            continue;
        }
        let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
        if let Ok(report) = serde_json::from_str::<BenchmarkReport>(&text) {
            reports.push(report);
        }
    }
    reports.sort_by(|a, b| a.started_utc.cmp(&b.started_utc));
    Ok(reports)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_figure_against_its_peer_carries_the_ratio() {
        let f = Figure::against("wall", "s", Some(5.0), "ccx", Some(40.0));
        assert_eq!(f.ratio, Some(0.125));
        let missing = Figure::against("wall", "s", None, "ccx", Some(40.0));
        assert_eq!(missing.ratio, None);
        let zero = Figure::against("error", "mm", Some(1.0), "target", Some(0.0));
        assert_eq!(zero.ratio, None);
    }

    #[test]
    fn the_summary_gathers_the_reports_of_a_folder() {
        let dir = std::env::temp_dir().join(format!("facetwin-bench-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let report = BenchmarkReport {
            benchmark: "demo".into(),
            about: "a test".into(),
            commands: vec!["facetwin x".into()],
            commit: "abc".into(),
            started_utc: "2026-01-01T00:00:00Z".into(),
            wall_seconds: 2.5,
            error: None,
            figures: vec![Figure::against("t", "s", Some(1.0), "target", Some(2.0))],
            details: serde_json::Value::Null,
        };
        report.write(&dir).unwrap();
        std::fs::write(dir.join("other.json"), "{\"not\": \"a report\"}").unwrap();
        let path = summarise(&dir, "facetwin bench").unwrap();
        let summary: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
        assert_eq!(summary["benchmarks"].as_array().unwrap().len(), 1);
        assert_eq!(summary["benchmarks"][0]["figures"][0]["ratio"], 0.5);
        assert_eq!(summary["wall_seconds"], 2.5);
        assert_eq!(summary["command"], "facetwin bench");
        assert!(summary["machine"]["cores"].as_u64().unwrap() >= 1);
    }
}
