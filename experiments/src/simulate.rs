//! `gapsim simulate`: a suite x planner x tracker x vehicle model run, scored with nuPlan's
//! CLS (closed loop) or OLS (open loop).

use crate::generate::suite_path;
use anyhow::{bail, Context, Result};
use clap::Args;
use gapsim_adapter::AdapterCheckpoint;
use gapsim_env::dynamics::{ActuatorConfig, VehicleModel};
use gapsim_env::planner::{BatchPlanner, IdmPlanner, LogReplay, PdmClosed, Planner};
use gapsim_env::rl::EnvPlanner;
use gapsim_env::scenario::generate::{generate_suite, suite_size};
use gapsim_env::scenario::{load_scenario, load_suite, save_suite, Scenario};
use gapsim_env::sim::{run_batch, run_batch_lockstep, PlanConsistency, SimMode, SimulationHistory};
use gapsim_env::tracker::{Controller, ControllerKind, TwoStageController};
use gapsim_planner::checkpoint::WeightsFile;
use gapsim_planner::neural::{NeuralPlanner, MAX_REPLAN_INTERVAL};
use gapsim_planner::plantf::{plantf_planner, PlanTfPlanner, MAX_BATCH};
use gapsim_planner::torchscript::TorchScriptNetwork;
use indicatif::{ProgressBar, ProgressStyle};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::time::Instant;

/// Arguments of `gapsim simulate`.
#[derive(Args)]
pub struct SimulateArgs {
    /// A suite name (synth-test14-random, synth-val14; generated into data/suites if missing),
    /// a suite file, or a scenario JSON file.
    #[arg(long)]
    suite: String,
    /// Planner: log-replay, idm, pdm-closed, plantf:PATH (a PlanTF checkpoint) or
    /// torchscript:PATH (a TorchScript planner).
    #[arg(long, default_value = "log-replay")]
    planner: String,
    /// planTF's replan interval for a network planner: plan every N iterations and follow
    /// the last plan in between (1: every iteration, as planTF's default).
    #[arg(long, default_value_t = 1)]
    replan_interval: usize,
    /// Tracker: perfect, lqr, ilqr, or rl:PATH (an RL adapter checkpoint).
    #[arg(long, default_value = "lqr")]
    tracker: String,
    /// Vehicle model: kinematic or dynamic.
    #[arg(long, default_value = "kinematic")]
    vehicle_model: String,
    /// Agents: log (log replay, NR-CLS) or idm (reactive IDM vehicles, R-CLS).
    #[arg(long, default_value = "log")]
    agents: String,
    /// closed (CLS, the default) or open (the ego follows the log; OLS).
    #[arg(long, default_value = "closed")]
    mode: String,
    /// Write scenarios.csv and summary.json here.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Suite seed when the suite is given by name.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[command(flatten)]
    torch: TorchThreads,
}

/// libtorch's thread count, for the commands that run networks over a suite.
#[derive(Args, Debug, Clone, Copy)]
pub struct TorchThreads {
    /// libtorch threads per network (default: 1 when RL adapters track the scenarios, one
    /// network on each rayon thread; otherwise libtorch's choice, one per core)
    #[arg(long)]
    torch_threads: Option<i32>,
}

impl TorchThreads {
    /// Sets libtorch's thread count for a run whose trackers are `trackers`.
    pub fn apply<'a>(self, trackers: impl IntoIterator<Item = &'a TrackerSpec>) -> Result<()> {
        let threads = match self.torch_threads {
            Some(t) if t < 1 => bail!("--torch-threads {t}: expected at least 1"),
            Some(t) => t,
            None if trackers
                .into_iter()
                .any(|t| matches!(t, TrackerSpec::Rl(_))) =>
            {
                1
            }
            None => return Ok(()),
        };
        tch::set_num_threads(threads);
        Ok(())
    }
}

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

/// The planners selectable by name.
#[derive(Debug, Clone)]
pub enum PlannerSpec {
    /// nuPlan's log-replay planner.
    LogReplay,
    /// The IDM planner.
    Idm,
    /// PDM-Closed.
    PdmClosed,
    /// PlanTF from a weights file (`plantf:PATH`: a `gapsim train-planner` checkpoint or a
    /// converted release), replanning every `replan_interval` iterations.
    PlanTf {
        /// The weights.
        file: Arc<WeightsFile>,
        /// planTF's replan interval (1: every iteration).
        replan_interval: usize,
    },
    /// A TorchScript planner exported from Python (`torchscript:PATH`), replanning every
    /// `replan_interval` iterations.
    TorchScript {
        /// The exported module.
        path: PathBuf,
        /// planTF's replan interval (1: every iteration).
        replan_interval: usize,
    },
}

impl PlannerSpec {
    /// The names `parse` accepts, for messages.
    pub const NAMES: &'static str = "log-replay, idm, pdm-closed, plantf:PATH or torchscript:PATH";

    /// The planner of that name (a network's file is read and the network built once here,
    /// so that a bad file fails before any simulation); networks replan every iteration.
    pub fn parse(name: &str) -> Result<Self> {
        if let Some(path) = name.strip_prefix("plantf:") {
            let file = WeightsFile::read(path).with_context(|| format!("--planner {name}"))?;
            plantf_planner(&file).with_context(|| format!("--planner {name}"))?;
            return Ok(Self::PlanTf {
                file: Arc::new(file),
                replan_interval: 1,
            });
        }
        if let Some(path) = name.strip_prefix("torchscript:") {
            TorchScriptNetwork::load(path).with_context(|| format!("--planner {name}"))?;
            return Ok(Self::TorchScript {
                path: PathBuf::from(path),
                replan_interval: 1,
            });
        }
        Ok(match name {
            "log-replay" => Self::LogReplay,
            "idm" => Self::Idm,
            "pdm-closed" => Self::PdmClosed,
            other => bail!("unknown --planner '{other}': expected {}", Self::NAMES),
        })
    }

    /// [`PlannerSpec::parse`] with planTF's replan interval (`--replan-interval`): a network
    /// plans every `interval` iterations and follows its last plan in between; the
    /// rule-based planners plan every iteration, and any other interval is an error for them.
    pub fn parse_with_replan(name: &str, interval: usize) -> Result<Self> {
        let spec = Self::parse(name)?;
        spec.with_replan_interval(interval)
            .with_context(|| format!("--planner {name} --replan-interval {interval}"))
    }

    /// This planner with `interval` as its replan interval (see
    /// [`PlannerSpec::parse_with_replan`]); a network checks the interval here.
    pub fn with_replan_interval(self, interval: usize) -> Result<Self> {
        let check = || -> Result<()> {
            if !(1..=MAX_REPLAN_INTERVAL).contains(&interval) {
                bail!("--replan-interval {interval}: expected 1 to {MAX_REPLAN_INTERVAL}");
            }
            Ok(())
        };
        Ok(match self {
            Self::PlanTf { file, .. } => {
                check()?;
                Self::PlanTf {
                    file,
                    replan_interval: interval,
                }
            }
            Self::TorchScript { path, .. } => {
                check()?;
                Self::TorchScript {
                    path,
                    replan_interval: interval,
                }
            }
            rule_based if interval == 1 => rule_based,
            _ => bail!(
                "--replan-interval {interval}: only network planners (plantf:, torchscript:) \
                 replan at an interval; the rule-based planners plan every iteration"
            ),
        })
    }

    /// The replan interval (1 for the rule-based planners).
    pub fn replan_interval(&self) -> usize {
        match self {
            Self::PlanTf {
                replan_interval, ..
            }
            | Self::TorchScript {
                replan_interval, ..
            } => *replan_interval,
            _ => 1,
        }
    }

    /// A planner for one scenario (IDM and PDM-Closed keep per-scenario state; a network
    /// is built from its file).
    pub fn make(&self) -> Result<Box<dyn Planner>> {
        Ok(match self {
            Self::LogReplay => Box::new(LogReplay),
            Self::Idm => Box::new(IdmPlanner::default()),
            Self::PdmClosed => Box::new(PdmClosed::default()),
            Self::PlanTf { file, .. } => Box::new(self.plantf(file)?),
            Self::TorchScript { path, .. } => Box::new(self.torchscript(path)?),
        })
    }

    /// For a network: one planner for a whole batch of scenarios (one forward pass per
    /// iteration); `None` for the rule-based planners.
    pub fn batch_planner(&self) -> Result<Option<Box<dyn BatchPlanner>>> {
        Ok(match self {
            Self::PlanTf { file, .. } => Some(Box::new(self.plantf(file)?)),
            Self::TorchScript { path, .. } => Some(Box::new(self.torchscript(path)?)),
            _ => None,
        })
    }

    fn plantf(&self, file: &WeightsFile) -> Result<PlanTfPlanner> {
        Ok(plantf_planner(file)?.with_replan_interval(self.replan_interval())?)
    }

    fn torchscript(&self, path: &Path) -> Result<NeuralPlanner<TorchScriptNetwork>> {
        Ok(
            NeuralPlanner::new(TorchScriptNetwork::load(path)?, MAX_BATCH)
                .with_replan_interval(self.replan_interval())?,
        )
    }

    /// The planner as the RL environment's frozen planner (networks plan the batch of envs).
    pub fn env_planner(self) -> Result<EnvPlanner> {
        if let Some(batched) = self.batch_planner()? {
            return Ok(EnvPlanner::Batched(batched));
        }
        Ok(EnvPlanner::PerEpisode(Arc::new(move |_: &Scenario| {
            self.make()
                .expect("rule-based planners are built without failing")
        })))
    }
}

/// The trackers selectable by name: nuPlan's controllers or a trained RL adapter.
#[derive(Debug, Clone)]
pub enum TrackerSpec {
    /// Perfect tracking, LQR or iLQR.
    Classic(ControllerKind),
    /// An RL adapter checkpoint (`rl:PATH`).
    Rl(Arc<AdapterCheckpoint>),
}

impl TrackerSpec {
    /// `perfect`, `lqr`, `ilqr` or `rl:PATH` (the checkpoint is read and checked here).
    pub fn parse(name: &str) -> Result<Self> {
        if let Some(path) = name.strip_prefix("rl:") {
            let checkpoint =
                AdapterCheckpoint::load(path).with_context(|| format!("--tracker {name}"))?;
            return Ok(Self::Rl(Arc::new(checkpoint)));
        }
        ControllerKind::from_name(name)
            .map(Self::Classic)
            .with_context(|| {
                format!("unknown --tracker '{name}': expected perfect, lqr, ilqr or rl:PATH")
            })
    }

    /// The name as reports print it (`rl` for an adapter).
    pub fn name(&self) -> &'static str {
        match self {
            Self::Classic(k) => k.name(),
            Self::Rl(_) => "rl-adapter",
        }
    }

    /// A controller driving `model`.
    pub fn build(&self, model: &VehicleModel) -> Result<Box<dyn Controller>> {
        Ok(match self {
            Self::Classic(k) => k.build(model.clone(), ActuatorConfig::default())?,
            Self::Rl(c) => Box::new(TwoStageController::new(c.tracker()?, model.clone())),
        })
    }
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

/// Runs every scenario with the planner, tracker and vehicle model in `mode`, with a
/// progress bar labelled `label`, and scores it (CLS, or OLS in open loop).
pub fn run_suite(
    scenarios: &[Scenario],
    planner: &PlannerSpec,
    tracker: &TrackerSpec,
    model: &VehicleModel,
    mode: SimMode,
    label: &str,
) -> Result<SuiteRun> {
    // surface a tracker that cannot be built before the batch starts
    drop(tracker.build(model)?);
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
        (
            gapsim_env::metrics::score_run(mode, s, h),
            PlanConsistency::of_run(h),
        )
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
    let wall_s = start.elapsed().as_secs_f64();
    // merged in suite order: the same sums on any thread count
    let mut plan_consistency = PlanConsistency::default();
    let rows: Vec<Row> = scenarios
        .iter()
        .zip(results)
        .map(|(s, r)| {
            let scenario_type = s.scenario_type.map_or("untagged", |t| t.name()).to_owned();
            match r {
                Ok(((metrics, score), consistency)) => {
                    plan_consistency.merge(&consistency);
                    Row {
                        name: s.name.clone(),
                        scenario_type,
                        metrics,
                        score: Some(score),
                        error: None,
                    }
                }
                Err(e) => Row {
                    name: s.name.clone(),
                    scenario_type,
                    metrics: vec![],
                    score: None,
                    error: Some(e.to_string()),
                },
            }
        })
        .collect();
    // nuPlan's summary: a failed scenario scores 0.
    let final_score =
        100.0 * rows.iter().map(|r| r.score.unwrap_or(0.0)).sum::<f64>() / rows.len().max(1) as f64;
    Ok(SuiteRun {
        rows,
        final_score,
        wall_s,
        plan_consistency,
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

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_owned()
    }
}

/// `gapsim simulate`.
pub fn simulate(args: SimulateArgs) -> Result<ExitCode> {
    let planner = PlannerSpec::parse_with_replan(&args.planner, args.replan_interval)?;
    let tracker = TrackerSpec::parse(&args.tracker)?;
    args.torch.apply([&tracker])?;
    let model = VehicleModel::from_name(&args.vehicle_model).with_context(|| {
        format!(
            "unknown --vehicle-model '{}': expected one of {}",
            args.vehicle_model,
            VehicleModel::NAMES.join(", ")
        )
    })?;
    let reactive = match args.agents.as_str() {
        "log" => false,
        "idm" => true,
        other => bail!("unknown --agents '{other}': expected log or idm"),
    };
    let mode = match (args.mode.as_str(), reactive) {
        ("closed", false) => SimMode::ClosedLoopNonReactive,
        ("closed", true) => SimMode::ClosedLoopReactive,
        ("open", false) => SimMode::OpenLoop,
        ("open", true) => bail!("--mode open replays the log: it takes --agents log"),
        (other, _) => bail!("unknown --mode '{other}': expected closed or open"),
    };
    let (suite_name, scenarios) = load_scenarios(&args.suite, args.seed, None)?;
    if scenarios.is_empty() {
        bail!("{suite_name}: no scenarios");
    }
    let run = run_suite(&scenarios, &planner, &tracker, &model, mode, "simulating")?;
    let (rows, final_score, wall) = (&run.rows, run.final_score, run.wall_s);
    let mut per_type: BTreeMap<String, (f64, usize)> = BTreeMap::new();
    for r in rows {
        let e = per_type.entry(r.scenario_type.clone()).or_default();
        e.0 += r.score.unwrap_or(0.0);
        e.1 += 1;
    }
    let failed = rows.iter().filter(|r| r.error.is_some()).count();
    let label = match mode {
        SimMode::OpenLoop => "OLS",
        SimMode::ClosedLoopNonReactive => "NR-CLS",
        SimMode::ClosedLoopReactive => "R-CLS",
    };
    println!(
        "{suite_name}: {} scenarios, planner {}, tracker {}, vehicle {}, agents {} ({:.1} s)",
        rows.len(),
        args.planner,
        tracker.name(),
        model.name(),
        args.agents,
        wall
    );
    println!("{:<56} {:>6} {:>8}", "scenario type", "count", label);
    for (t, (sum, n)) in &per_type {
        println!("{t:<56} {n:>6} {:>8.2}", 100.0 * sum / *n as f64);
    }
    println!(
        "{:<56} {:>6} {:>8.2}",
        "final score",
        rows.len(),
        final_score
    );
    let means = run.metric_means();
    if !means.is_empty() {
        println!(
            "metric means over {} scenarios:",
            rows.iter().filter(|r| r.error.is_none()).count()
        );
        for (name, mean) in means {
            println!("  {name:<40} {mean:.4}");
        }
    }
    let consistency = run.plan_consistency.report();
    if !consistency.is_empty() {
        println!("consecutive plans' disagreement (RMS, in the older plan's frame):");
        for d in &consistency {
            println!(
                "  {:>4.1} s ahead: longitudinal {:.3} m, lateral {:.3} m, heading {:.4} rad ({} pairs)",
                d.lookahead_s, d.longitudinal_m, d.lateral_m, d.heading_rad, d.pairs
            );
        }
    }
    if failed > 0 {
        println!("{failed} scenarios failed (scored 0); see the error column of scenarios.csv");
        for r in rows.iter().filter(|r| r.error.is_some()).take(3) {
            println!("  {}: {}", r.name, r.error.as_deref().unwrap_or_default());
        }
    }

    if let Some(dir) = &args.out {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        let names: Vec<&str> = rows
            .iter()
            .find(|r| r.error.is_none())
            .map(|r| r.metrics.iter().map(|m| m.0).collect())
            .unwrap_or_default();
        let mut csv = String::new();
        let _ = writeln!(
            csv,
            "scenario,scenario_type,{},score,error",
            names.join(",")
        );
        for r in rows {
            let metric_cells: Vec<String> = if r.metrics.is_empty() {
                vec![String::new(); names.len()]
            } else {
                r.metrics.iter().map(|m| format!("{}", m.1)).collect()
            };
            let _ = writeln!(
                csv,
                "{},{},{},{},{}",
                csv_field(&r.name),
                r.scenario_type,
                metric_cells.join(","),
                r.score.map(|s| s.to_string()).unwrap_or_default(),
                csv_field(r.error.as_deref().unwrap_or(""))
            );
        }
        gapsim_env::scenario::write_atomic_bytes(&dir.join("scenarios.csv"), csv.as_bytes())?;
        let per_type_json: serde_json::Map<String, serde_json::Value> = per_type
            .iter()
            .map(|(t, (sum, n))| (t.clone(), serde_json::json!(100.0 * sum / *n as f64)))
            .collect();
        let summary = serde_json::json!({
            "final_score": final_score,
            "score_kind": label,
            "per_type": per_type_json,
            "scenarios": rows.len(),
            "failed": failed,
            "config": {
                "suite": suite_name,
                "planner": args.planner,
                "tracker": args.tracker,
                "vehicle_model": model.name(),
                "agents": args.agents,
                "mode": mode.name(),
            },
            "wall_time_s": wall,
            "plan_consistency": consistency,
        });
        gapsim_env::scenario::write_atomic_bytes(
            &dir.join("summary.json"),
            serde_json::to_string_pretty(&summary)?.as_bytes(),
        )?;
        println!("wrote {}/scenarios.csv and summary.json", dir.display());
    }
    Ok(ExitCode::SUCCESS)
}
