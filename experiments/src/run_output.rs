//! The files of a simulated suite run, written alike by `gapsim simulate` and by
//! `gapsim merge-shards`: scenarios.csv (one row per scenario), summary.json (the final
//! score, scores per type, plan consistency and the run's configuration; a function of the
//! run alone, so that a merged sharded run writes the same bytes as one process) and
//! timing.json (wall time). A shard of a run (`simulate --shard I/N`) writes shard.json:
//! its rows as scenarios.csv would hold them, with what the summary needs.

use crate::suite_run::{final_score, SuiteRun};
use anyhow::{bail, Context, Result};
use gapsim_env::sim::PlanConsistency;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

/// Format tag of shard.json.
pub const SHARD_FORMAT: &str = "gapsim-simulate-shard/1";

/// What was run (summary.json's `config`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunConfig {
    /// Suite name or file.
    pub suite: String,
    /// Planner spec.
    pub planner: String,
    /// Tracker spec.
    pub tracker: String,
    /// Vehicle model name.
    pub vehicle_model: String,
    /// Agents: log or idm.
    pub agents: String,
    /// Simulation mode name.
    pub mode: String,
}

/// One scenario's row as scenarios.csv writes it (metric and score cells already
/// formatted, so that a merge reproduces the bytes).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RowCells {
    /// Scenario name.
    pub name: String,
    /// Scenario type.
    pub scenario_type: String,
    /// Metric cells (empty where the scenario failed).
    pub metrics: Vec<String>,
    /// Score cell (`None` where the scenario failed).
    pub score: Option<String>,
    /// Why it failed.
    pub error: Option<String>,
}

impl RowCells {
    /// The score as a number (`None` where the scenario failed).
    fn score_value(&self) -> Result<Option<f64>> {
        self.score
            .as_deref()
            .map(|s| {
                s.parse::<f64>()
                    .with_context(|| format!("scenario {}: score '{s}' is not a number", self.name))
            })
            .transpose()
    }
}

/// A whole run, or a shard of one, as the files hold it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunRecord {
    /// The configuration.
    pub config: RunConfig,
    /// OLS, NR-CLS or R-CLS.
    pub score_kind: String,
    /// Metric names of scenarios.csv's header (empty when every scenario failed).
    pub metric_names: Vec<String>,
    /// One row per scenario, in suite order.
    pub rows: Vec<RowCells>,
    /// Plan consistency per scenario (`None` where it failed).
    pub consistency: Vec<Option<PlanConsistency>>,
    /// Wall time [s].
    pub wall_time_s: f64,
}

/// shard.json: one shard of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ShardFile {
    /// [`SHARD_FORMAT`].
    pub format: String,
    /// This shard's index, from 0.
    pub shard: usize,
    /// Number of shards of the run.
    pub shards: usize,
    /// Scenarios of the whole suite.
    pub suite_scenarios: usize,
    /// Suite index of this shard's first scenario.
    pub first: usize,
    /// The shard's rows and what the summary needs of them.
    pub run: RunRecord,
}

/// A CSV field, quoted where it holds a comma, a quote or a newline.
fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_owned()
    }
}

impl RunRecord {
    /// The record of a run of `config` scored as `score_kind`.
    pub fn of_run(run: &SuiteRun, config: RunConfig, score_kind: &str) -> Self {
        let metric_names = run
            .rows
            .iter()
            .find(|r| r.error.is_none())
            .map(|r| r.metrics.iter().map(|m| m.0.to_owned()).collect())
            .unwrap_or_default();
        let rows = run
            .rows
            .iter()
            .map(|r| RowCells {
                name: r.name.clone(),
                scenario_type: r.scenario_type.clone(),
                metrics: r.metrics.iter().map(|m| format!("{}", m.1)).collect(),
                score: r.score.map(|s| s.to_string()),
                error: r.error.clone(),
            })
            .collect();
        Self {
            config,
            score_kind: score_kind.to_owned(),
            metric_names,
            rows,
            consistency: run.consistency.clone(),
            wall_time_s: run.wall_s,
        }
    }

    /// scenarios.csv.
    pub fn csv(&self) -> String {
        let n = self.metric_names.len();
        let mut csv = String::new();
        let _ = writeln!(
            csv,
            "scenario,scenario_type,{},score,error",
            self.metric_names.join(",")
        );
        for r in &self.rows {
            let cells = if r.metrics.is_empty() {
                vec![String::new(); n]
            } else {
                r.metrics.clone()
            };
            let _ = writeln!(
                csv,
                "{},{},{},{},{}",
                csv_field(&r.name),
                r.scenario_type,
                cells.join(","),
                r.score.as_deref().unwrap_or_default(),
                csv_field(r.error.as_deref().unwrap_or(""))
            );
        }
        csv
    }

    /// Plan consistency over the scenarios that ran, merged in suite order.
    pub fn plan_consistency(&self) -> PlanConsistency {
        let mut c = PlanConsistency::default();
        for s in self.consistency.iter().flatten() {
            c.merge(s);
        }
        c
    }

    /// summary.json.
    pub fn summary(&self) -> Result<serde_json::Value> {
        let scores = self
            .rows
            .iter()
            .map(RowCells::score_value)
            .collect::<Result<Vec<_>>>()?;
        let mut per_type: BTreeMap<&str, (f64, usize)> = BTreeMap::new();
        for (r, s) in self.rows.iter().zip(&scores) {
            let e = per_type.entry(&r.scenario_type).or_default();
            e.0 += s.unwrap_or(0.0);
            e.1 += 1;
        }
        let per_type: serde_json::Map<String, serde_json::Value> = per_type
            .iter()
            .map(|(t, (sum, n))| ((*t).to_owned(), serde_json::json!(100.0 * sum / *n as f64)))
            .collect();
        Ok(serde_json::json!({
            "final_score": final_score(scores.iter().copied()),
            "score_kind": self.score_kind,
            "per_type": per_type,
            "scenarios": self.rows.len(),
            "failed": self.rows.iter().filter(|r| r.error.is_some()).count(),
            "config": self.config,
            "plan_consistency": self.plan_consistency().report(),
        }))
    }

    /// Writes scenarios.csv, summary.json and timing.json into `dir`.
    pub fn write(&self, dir: &Path) -> Result<()> {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        let write = |name: &str, bytes: &[u8]| {
            let path = dir.join(name);
            gapsim_env::atomic_file::write(&path, bytes)
                .with_context(|| format!("cannot write {}", path.display()))
        };
        write("scenarios.csv", self.csv().as_bytes())?;
        write(
            "summary.json",
            serde_json::to_string_pretty(&self.summary()?)?.as_bytes(),
        )?;
        let timing = serde_json::json!({ "wall_time_s": self.wall_time_s });
        write(
            "timing.json",
            serde_json::to_string_pretty(&timing)?.as_bytes(),
        )
    }
}

/// The scenario index range of shard `shard` of `shards` over `len` scenarios: contiguous,
/// in suite order, sizes differing by at most one.
pub fn shard_range(shard: usize, shards: usize, len: usize) -> std::ops::Range<usize> {
    (shard * len / shards)..((shard + 1) * len / shards)
}

/// Parses `--shard I/N` (0 <= I < N).
pub fn parse_shard(spec: &str) -> Result<(usize, usize)> {
    let parse = || -> Option<(usize, usize)> {
        let (i, n) = spec.split_once('/')?;
        Some((i.trim().parse().ok()?, n.trim().parse().ok()?))
    };
    match parse() {
        Some((i, n)) if n >= 1 && i < n => Ok((i, n)),
        _ => bail!("--shard '{spec}': expected I/N with 0 <= I < N, e.g. 0/4"),
    }
}

/// Reads a shard folder's shard.json.
pub fn read_shard(dir: &Path) -> Result<ShardFile> {
    let path = dir.join("shard.json");
    let bytes = std::fs::read(&path).with_context(|| format!("cannot read {}", path.display()))?;
    let shard: ShardFile = serde_json::from_slice(&bytes)
        .with_context(|| format!("{}: not a shard file", path.display()))?;
    if shard.format != SHARD_FORMAT {
        bail!(
            "{}: format '{}', expected '{SHARD_FORMAT}'",
            path.display(),
            shard.format
        );
    }
    let expected = shard_range(shard.shard, shard.shards, shard.suite_scenarios);
    if shard.shard >= shard.shards
        || shard.first != expected.start
        || shard.run.rows.len() != expected.len()
        || shard.run.consistency.len() != expected.len()
    {
        bail!(
            "{}: shard {} of {} over {} scenarios should hold scenarios {}..{}, it holds {} from {}",
            path.display(),
            shard.shard,
            shard.shards,
            shard.suite_scenarios,
            expected.start,
            expected.end,
            shard.run.rows.len(),
            shard.first
        );
    }
    let n = shard.run.metric_names.len();
    if let Some(r) = shard
        .run
        .rows
        .iter()
        .find(|r| !r.metrics.is_empty() && r.metrics.len() != n)
    {
        bail!(
            "{}: scenario {} has {} metric values, the header {n}",
            path.display(),
            r.name,
            r.metrics.len()
        );
    }
    Ok(shard)
}

/// Merges the shards of one run (any order) into the record of the whole run.
pub fn merge_shards(mut shards: Vec<(std::path::PathBuf, ShardFile)>) -> Result<RunRecord> {
    let Some((first_path, first)) = shards.first().cloned() else {
        bail!("no shards to merge");
    };
    shards.sort_by_key(|(_, s)| s.shard);
    for (path, s) in &shards {
        let same = s.shards == first.shards
            && s.suite_scenarios == first.suite_scenarios
            && s.run.config == first.run.config
            && s.run.score_kind == first.run.score_kind;
        if !same {
            bail!(
                "{} is a shard of another run than {} (suite, shard count, planner, tracker, vehicle model, agents or mode differ)",
                path.display(),
                first_path.display()
            );
        }
    }
    let have: Vec<usize> = shards.iter().map(|(_, s)| s.shard).collect();
    if have != (0..first.shards).collect::<Vec<_>>() {
        bail!(
            "the run has {} shards, got shards {:?}: every shard exactly once",
            first.shards,
            have
        );
    }
    let metric_names = shards
        .iter()
        .map(|(_, s)| &s.run.metric_names)
        .find(|n| !n.is_empty())
        .cloned()
        .unwrap_or_default();
    for (path, s) in &shards {
        if !s.run.metric_names.is_empty() && s.run.metric_names != metric_names {
            bail!(
                "{}: its metrics differ from the other shards'",
                path.display()
            );
        }
    }
    let mut merged = RunRecord {
        config: first.run.config.clone(),
        score_kind: first.run.score_kind.clone(),
        metric_names,
        rows: Vec::with_capacity(first.suite_scenarios),
        consistency: Vec::with_capacity(first.suite_scenarios),
        wall_time_s: 0.0,
    };
    for (_, s) in shards {
        merged.rows.extend(s.run.rows);
        merged.consistency.extend(s.run.consistency);
        merged.wall_time_s += s.run.wall_time_s;
    }
    Ok(merged)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_tile_the_suite() {
        for len in [1, 7, 280] {
            for n in 1..=len.min(9) {
                let ranges: Vec<_> = (0..n).map(|i| shard_range(i, n, len)).collect();
                assert_eq!(ranges[0].start, 0);
                assert_eq!(ranges[n - 1].end, len);
                for w in ranges.windows(2) {
                    assert_eq!(w[0].end, w[1].start);
                }
                let sizes: Vec<usize> = ranges.iter().map(|r| r.len()).collect();
                assert!(sizes.iter().max().unwrap() - sizes.iter().min().unwrap() <= 1);
            }
        }
    }

    #[test]
    fn shard_specs_are_checked() {
        assert_eq!(parse_shard("0/4").unwrap(), (0, 4));
        assert_eq!(parse_shard("3/4").unwrap(), (3, 4));
        for bad in ["4/4", "1/0", "a/2", "2", "-1/3"] {
            let e = parse_shard(bad).unwrap_err().to_string();
            assert!(e.contains("expected I/N"), "{bad}: {e}");
        }
    }
}
