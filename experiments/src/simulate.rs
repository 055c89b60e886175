//! `gapsim simulate`: a suite x planner x tracker x vehicle model run, scored with nuPlan's
//! CLS (closed loop) or OLS (open loop).

use crate::specs::{PlannerSpec, TorchThreads, TrackerSpec};
use crate::suite_run::{load_scenarios, run_suite};
use anyhow::{bail, Context, Result};
use clap::Args;
use gapsim_env::dynamics::VehicleModel;
use gapsim_env::sim::SimMode;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;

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

/// A CSV field, quoted where it holds a comma, a quote or a newline.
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
    let mode = SimMode::from_names(&args.mode, &args.agents)
        .with_context(|| format!("--mode {} --agents {}", args.mode, args.agents))?;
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
