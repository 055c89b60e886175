//! Running a suite: loading it by name or file, simulating and scoring every scenario with
//! a progress bar, and the per-scenario outcomes with their summary.

use crate::generate::suite_path;
use crate::specs::{PlannerSpec, TrackerSpec};
use anyhow::{bail, Context, Result};
use gapsim_env::dynamics::VehicleModel;
use gapsim_env::metrics::closed_loop_score;
use gapsim_env::replay::{Replay, ReplayLabels};
use gapsim_env::scenario::generate::{generate_suite, suite_size};
use gapsim_env::scenario::{load_scenario, load_suite, save_suite, Scenario};
use gapsim_env::sim::{run_batch, run_batch_lockstep, PlanConsistency, SimMode, SimulationHistory};
use gapsim_env::tracker::Controller;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::Path;
use std::sync::Mutex;
use std::time::Instant;

/// Per-scenario outcome: metric (name, score) pairs and the score, or the error.
pub struct Row {
    /// Scenario name.
    pub name: String,
    /// Scenario type (or `untagged`).
    pub scenario_type: String,
    /// (metric, score) pairs.
    pub metrics: Vec<(&'static str, f64)>,
    /// The scenario's score, if it ran.
    pub score: Option<f64>,
    /// Why it failed.
    pub error: Option<String>,
}

/// Per-scenario outcomes of a suite run and its nuPlan summary.
pub struct SuiteRun {
    /// One row per scenario, in suite order.
    pub rows: Vec<Row>,
    /// Final score (failed scenarios score 0), in [0, 100].
    pub final_score: f64,
    /// Wall time [s].
    pub wall_s: f64,
    /// How much consecutive plans disagreed, over the scenarios that ran.
    pub plan_consistency: PlanConsistency,
    /// The same per scenario, in suite order (`None` where it failed), for sharded runs.
    pub consistency: Vec<Option<PlanConsistency>>,
}

/// nuPlan's final score of scenario scores in suite order (a failed scenario, `None`,
/// scores 0), in [0, 100].
pub fn final_score(scores: impl ExactSizeIterator<Item = Option<f64>>) -> f64 {
    let n = scores.len().max(1) as f64;
    100.0 * scores.map(|s| s.unwrap_or(0.0)).sum::<f64>() / n
}

impl SuiteRun {
    /// Mean of each metric over the scenarios that ran, by name.
    pub fn metric_means(&self) -> Vec<(&'static str, f64)> {
        let ok: Vec<&Row> = self.rows.iter().filter(|r| r.error.is_none()).collect();
        let Some(first) = ok.first() else {
            return Vec::new();
        };
        first
            .metrics
            .iter()
            .enumerate()
            .map(|(j, (name, _))| {
                (
                    *name,
                    ok.iter().map(|r| r.metrics[j].1).sum::<f64>() / ok.len() as f64,
                )
            })
            .collect()
    }
}

/// Where a run's replays go (`simulate --record DIR`): one `SCENARIO.json` per scenario.
pub struct Recording<'a> {
    /// The folder.
    pub dir: &'a Path,
    /// The run's configuration, written into every replay.
    pub labels: ReplayLabels,
}

/// The replay file of scenario `name` in a `--record` folder: `NAME.json`, with every
/// character but ASCII letters, digits, `-`, `_` and `.` replaced by `_`.
pub fn replay_file_name(name: &str) -> String {
    let safe: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.') {
                c
            } else {
                '_'
            }
        })
        .collect();
    format!("{safe}.json")
}

/// Runs every scenario with the planner, tracker and vehicle model in `mode`, with a
/// progress bar labelled `label`, and scores it (CLS, or OLS in open loop); with `record`,
/// writes each closed-loop run's replay as it is scored.
pub fn run_suite(
    scenarios: &[Scenario],
    planner: &PlannerSpec,
    tracker: &TrackerSpec,
    model: &VehicleModel,
    mode: SimMode,
    label: &str,
    record: Option<&Recording>,
) -> Result<SuiteRun> {
    // surface a tracker that cannot be built before the batch starts
    drop(tracker.build(model)?);
    if let Some(r) = record {
        if mode == SimMode::OpenLoop {
            bail!("--record needs a closed-loop run (--mode closed)");
        }
        std::fs::create_dir_all(r.dir)
            .with_context(|| format!("--record: cannot create {}", r.dir.display()))?;
    }
    let record_error: Mutex<Option<String>> = Mutex::new(None);
    let bar = ProgressBar::new(scenarios.len() as u64);
    bar.set_style(
        ProgressStyle::with_template(&format!(
            "{label} [{{bar:40}}] {{pos}}/{{len}} scenarios ({{elapsed}}, eta {{eta}})"
        ))
        .context("progress template")?
        .progress_chars("=> "),
    );
    let start = Instant::now();
    let make_controller = || -> Box<dyn Controller> {
        tracker
            .build(model)
            .expect("the tracker was built once above from the same checkpoint bytes")
    };
    let evaluate = |s: &Scenario, h: &SimulationHistory| {
        let scored = match record {
            Some(r) => {
                let c = closed_loop_score(s, h);
                let replay = Replay::new(s, h, &c, r.labels.clone());
                let path = r.dir.join(replay_file_name(&s.name));
                let written = serde_json::to_vec(&replay)
                    .map_err(|e| e.to_string())
                    .and_then(|bytes| {
                        gapsim_env::atomic_file::write(&path, &bytes).map_err(|e| e.to_string())
                    });
                if let Err(e) = written {
                    let mut first = record_error.lock().unwrap_or_else(|p| p.into_inner());
                    first.get_or_insert(format!("--record: cannot write {}: {e}", path.display()));
                }
                let parts = c.metrics().iter().map(|m| (m.name, m.score)).collect();
                (parts, c.score)
            }
            None => gapsim_env::metrics::score_run(mode, s, h),
        };
        (scored, PlanConsistency::of_run(h))
    };
    let progress = |done: usize, _: usize| bar.set_position(done as u64);
    let results = match planner.batch_planner()? {
        Some(mut batched) => run_batch_lockstep(
            scenarios,
            mode,
            batched.as_mut(),
            &make_controller,
            &evaluate,
            &progress,
        ),
        None => {
            // surface a planner that cannot be built before the batch starts
            drop(planner.make()?);
            run_batch(
                scenarios,
                mode,
                &|| planner.make().expect("the planner was built once above"),
                &make_controller,
                &evaluate,
                &progress,
            )
        }
    };
    bar.finish_and_clear();
    if let Some(e) = record_error.into_inner().unwrap_or_else(|p| p.into_inner()) {
        bail!(e);
    }
    let wall_s = start.elapsed().as_secs_f64();
    // merged in suite order: the same sums on any thread count
    let mut plan_consistency = PlanConsistency::default();
    let mut per_scenario = Vec::with_capacity(scenarios.len());
    let rows: Vec<Row> = scenarios
        .iter()
        .zip(results)
        .map(|(s, r)| {
            let scenario_type = s.scenario_type.map_or("untagged", |t| t.name()).to_owned();
            match r {
                Ok(((metrics, score), consistency)) => {
                    plan_consistency.merge(&consistency);
                    per_scenario.push(Some(consistency));
                    Row {
                        name: s.name.clone(),
                        scenario_type,
                        metrics,
                        score: Some(score),
                        error: None,
                    }
                }
                Err(e) => {
                    per_scenario.push(None);
                    Row {
                        name: s.name.clone(),
                        scenario_type,
                        metrics: vec![],
                        score: None,
                        error: Some(e.to_string()),
                    }
                }
            }
        })
        .collect();
    let final_score = final_score(rows.iter().map(|r| r.score));
    Ok(SuiteRun {
        rows,
        final_score,
        wall_s,
        plan_consistency,
        consistency: per_scenario,
    })
}

/// Loads a suite by name (generated into data/suites if missing; `per_type` sizes
/// synth-train), or a suite or scenario file.
pub fn load_scenarios(
    spec: &str,
    seed: u64,
    per_type: Option<usize>,
) -> Result<(String, Vec<Scenario>)> {
    let path = Path::new(spec);
    if path.is_file() {
        let bytes = std::fs::read(path).with_context(|| format!("cannot read {spec}"))?;
        let scenarios = if bytes.starts_with(b"GAPSUITE") {
            load_suite(path)?.scenarios
        } else {
            vec![load_scenario(path)?]
        };
        return Ok((spec.to_owned(), scenarios));
    }
    // synth-test14-hard is selected from synth-val14 by `gapsim generate`, 20 per type
    let per_type = if spec == "synth-test14-hard" {
        20
    } else {
        suite_size(spec, per_type).with_context(|| {
            format!("--suite '{spec}' is neither a file nor a suite name (synth-test14-random, synth-test14-hard, synth-val14, synth-train)")
        })?
    };
    let file = suite_path(Path::new("data/suites"), spec, seed, per_type);
    if file.is_file() {
        return Ok((spec.to_owned(), load_suite(&file)?.scenarios));
    }
    if spec == "synth-test14-hard" {
        bail!("{} is missing: run `gapsim generate --suite synth-test14-hard` first (it runs PDM-Closed on synth-val14)", file.display());
    }
    eprintln!("generating {spec} (seed {seed}) into {}", file.display());
    let suite = generate_suite(spec, seed, per_type, &|_, _| {})?;
    save_suite(&file, &suite)?;
    Ok((spec.to_owned(), suite.scenarios))
}
