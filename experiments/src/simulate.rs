//! `gapsim simulate`: a suite x planner x tracker x vehicle model run, scored with nuPlan's
//! CLS (closed loop) or OLS (open loop).

use crate::run_output::{parse_shard, shard_range, RunConfig, RunRecord, ShardFile, SHARD_FORMAT};
use crate::specs::{PlannerSpec, TorchThreads, TrackerSpec};
use crate::suite_run::{load_scenarios, run_suite, Recording};
use anyhow::{bail, Context, Result};
use clap::Args;
use gapsim_env::dynamics::VehicleModel;
use gapsim_env::replay::ReplayLabels;
use gapsim_env::sim::SimMode;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `gapsim simulate`.
#[derive(Args)]
pub struct SimulateArgs {
    /// A suite name (synth-test14-random, synth-val14; generated into data/suites if missing),
    /// a suite file, or a scenario JSON file.
    #[arg(long)]
    suite: String,
    /// Planner: log-replay, idm, pdm-closed, plantf:PATH (a PlanTF checkpoint, or the train-planner folder holding it) or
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
    /// Write scenarios.csv, summary.json and timing.json here (with --shard: shard.json).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Write each scenario's replay here (`SCENARIO.json`: map, ego, expert, plans, agents,
    /// metric series), for `gapsim report` (closed loop only).
    #[arg(long)]
    record: Option<PathBuf>,
    /// Run only shard I of N of the suite (0 <= I < N; contiguous, in suite order) and
    /// write its shard.json into --out; `gapsim merge-shards` joins the shards into the
    /// files one run writes, byte for byte.
    #[arg(long, value_name = "I/N")]
    shard: Option<String>,
    /// The suite to record in summary.json instead of --suite (for runs on copies of the
    /// files, as `gapsim.distributed`'s workers make).
    #[arg(long, value_name = "NAME")]
    recorded_suite: Option<String>,
    /// The planner to record instead of --planner (see --recorded-suite).
    #[arg(long, value_name = "SPEC")]
    recorded_planner: Option<String>,
    /// The tracker to record instead of --tracker (see --recorded-suite).
    #[arg(long, value_name = "SPEC")]
    recorded_tracker: Option<String>,
    /// Suite seed when the suite is given by name.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[command(flatten)]
    torch: TorchThreads,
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
    let (suite_name, mut scenarios) = load_scenarios(&args.suite, args.seed, None)?;
    if scenarios.is_empty() {
        bail!("{suite_name}: no scenarios");
    }
    let suite_scenarios = scenarios.len();
    let shard = match &args.shard {
        Some(spec) => {
            let (i, n) = parse_shard(spec)?;
            if n > suite_scenarios {
                bail!("--shard {spec}: {suite_name} has only {suite_scenarios} scenarios");
            }
            if args.out.is_none() {
                bail!("--shard needs --out (the folder of the shard's shard.json)");
            }
            let range = shard_range(i, n, suite_scenarios);
            scenarios = scenarios.drain(range.clone()).collect();
            Some((i, n, range.start))
        }
        None => None,
    };
    let recording = args.record.as_deref().map(|dir| Recording {
        dir,
        labels: ReplayLabels {
            planner: args.planner.clone(),
            tracker: args.tracker.clone(),
            vehicle_model: model.name().to_owned(),
            agents: args.agents.clone(),
        },
    });
    let run = run_suite(
        &scenarios,
        &planner,
        &tracker,
        &model,
        mode,
        "simulating",
        recording.as_ref(),
    )?;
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
        let config = RunConfig {
            suite: args.recorded_suite.clone().unwrap_or(suite_name),
            planner: args
                .recorded_planner
                .clone()
                .unwrap_or(args.planner.clone()),
            tracker: args
                .recorded_tracker
                .clone()
                .unwrap_or(args.tracker.clone()),
            vehicle_model: model.name().to_owned(),
            agents: args.agents.clone(),
            mode: mode.name().to_owned(),
        };
        let record = RunRecord::of_run(&run, config, label);
        match shard {
            Some((shard, shards, first)) => {
                let file = ShardFile {
                    format: SHARD_FORMAT.to_owned(),
                    shard,
                    shards,
                    suite_scenarios,
                    first,
                    run: record,
                };
                std::fs::create_dir_all(dir)
                    .with_context(|| format!("cannot create {}", dir.display()))?;
                let path = dir.join("shard.json");
                gapsim_env::atomic_file::write(&path, serde_json::to_string(&file)?.as_bytes())
                    .with_context(|| format!("cannot write {}", path.display()))?;
                println!("wrote {}", path.display());
            }
            None => {
                record.write(dir)?;
                println!(
                    "wrote {}/scenarios.csv, summary.json and timing.json",
                    dir.display()
                );
            }
        }
    }
    Ok(ExitCode::SUCCESS)
}
