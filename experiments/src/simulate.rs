//! `gapsim simulate`: a suite x planner x tracker x vehicle model run, scored with nuPlan's
//! CLS (closed loop) or OLS (open loop).

use crate::generate::suite_path;
use anyhow::{bail, Context, Result};
use clap::Args;
use gapsim_env::dynamics::{ActuatorConfig, VehicleModel};
use gapsim_env::metrics::{closed_loop_score, open_loop_score};
use gapsim_env::planner::{IdmPlanner, LogReplay, PdmClosed, Planner};
use gapsim_env::scenario::generate::{generate_suite, suite_size};
use gapsim_env::scenario::{load_scenario, load_suite, save_suite, Scenario};
use gapsim_env::sim::{run_batch, SimMode};
use gapsim_env::tracker::{Controller, ControllerKind};
use indicatif::{ProgressBar, ProgressStyle};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

/// Arguments of `gapsim simulate`.
#[derive(Args)]
pub struct SimulateArgs {
    /// A suite name (synth-test14-random, synth-val14; generated into data/suites if missing),
    /// a suite file, or a scenario JSON file.
    #[arg(long)]
    suite: String,
    /// Planner: log-replay, idm or pdm-closed.
    #[arg(long, default_value = "log-replay")]
    planner: String,
    /// Tracker: perfect, lqr or ilqr.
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
}

/// Per-scenario outcome: metric (name, score) pairs and the score, or the error.
struct Row {
    name: String,
    scenario_type: String,
    metrics: Vec<(&'static str, f64)>,
    score: Option<f64>,
    error: Option<String>,
}

fn load_scenarios(spec: &str, seed: u64) -> Result<(String, Vec<Scenario>)> {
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
    let per_type = suite_size(spec, None)
        .with_context(|| format!("--suite '{spec}' is neither a file nor a suite name"))?;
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
    let make_planner: fn() -> Box<dyn Planner> = match args.planner.as_str() {
        "log-replay" => || Box::new(LogReplay),
        "idm" => || Box::new(IdmPlanner::default()),
        "pdm-closed" => || Box::new(PdmClosed::default()),
        other => bail!("unknown --planner '{other}': expected log-replay, idm or pdm-closed"),
    };
    let kind = ControllerKind::from_name(&args.tracker).with_context(|| {
        format!(
            "unknown --tracker '{}': expected perfect, lqr or ilqr",
            args.tracker
        )
    })?;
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
    let (suite_name, scenarios) = load_scenarios(&args.suite, args.seed)?;
    if scenarios.is_empty() {
        bail!("{suite_name}: no scenarios");
    }
    let bar = ProgressBar::new(scenarios.len() as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "simulating [{bar:40}] {pos}/{len} scenarios ({elapsed}, eta {eta})",
        )
        .context("progress template")?
        .progress_chars("=> "),
    );
    let start = Instant::now();
    let make_controller = || -> Box<dyn Controller> {
        kind.build(model.clone(), ActuatorConfig::default())
            .expect("default controllers are valid")
    };
    let results = run_batch(
        &scenarios,
        mode,
        &make_planner,
        &make_controller,
        &|s, h| match mode {
            SimMode::OpenLoop => {
                let o = open_loop_score(s, h);
                (
                    vec![
                        ("ade", o.ade),
                        ("fde", o.fde),
                        ("ahe", o.ahe),
                        ("fhe", o.fhe),
                        ("miss", if o.miss { 1.0 } else { 0.0 }),
                    ],
                    o.score,
                )
            }
            SimMode::ClosedLoopNonReactive | SimMode::ClosedLoopReactive => {
                let c = closed_loop_score(s, h);
                (
                    c.metrics().iter().map(|m| (m.name, m.score)).collect(),
                    c.score,
                )
            }
        },
        &|done, _| bar.set_position(done as u64),
    );
    bar.finish_and_clear();
    let wall = start.elapsed().as_secs_f64();
    let rows: Vec<Row> = scenarios
        .iter()
        .zip(results)
        .map(|(s, r)| {
            let scenario_type = s.scenario_type.map_or("untagged", |t| t.name()).to_owned();
            match r {
                Ok((metrics, score)) => Row {
                    name: s.name.clone(),
                    scenario_type,
                    metrics,
                    score: Some(score),
                    error: None,
                },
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
    let mut per_type: BTreeMap<String, (f64, usize)> = BTreeMap::new();
    for r in &rows {
        let e = per_type.entry(r.scenario_type.clone()).or_default();
        e.0 += r.score.unwrap_or(0.0);
        e.1 += 1;
    }
    let final_score =
        100.0 * rows.iter().map(|r| r.score.unwrap_or(0.0)).sum::<f64>() / rows.len() as f64;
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
        kind.name(),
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
    // mean of each metric over the scenarios that ran
    let ok: Vec<&Row> = rows.iter().filter(|r| r.error.is_none()).collect();
    if let Some(first) = ok.first() {
        println!("metric means over {} scenarios:", ok.len());
        for (j, (name, _)) in first.metrics.iter().enumerate() {
            let mean = ok.iter().map(|r| r.metrics[j].1).sum::<f64>() / ok.len() as f64;
            println!("  {name:<40} {mean:.4}");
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
        for r in &rows {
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
                "tracker": kind.name(),
                "vehicle_model": model.name(),
                "agents": args.agents,
                "mode": mode.name(),
            },
            "wall_time_s": wall,
        });
        gapsim_env::scenario::write_atomic_bytes(
            &dir.join("summary.json"),
            serde_json::to_string_pretty(&summary)?.as_bytes(),
        )?;
        println!("wrote {}/scenarios.csv and summary.json", dir.display());
    }
    Ok(ExitCode::SUCCESS)
}
