//! `gapsim planner-table`: OLS / NR-CLS / R-CLS of planners behind trackers on suites, as
//! one markdown table and a CSV (the PlanTF tables of docs/plantf.md).

use crate::specs::{PlannerSpec, TorchThreads, TrackerSpec};
use crate::suite_run::{load_scenarios, run_suite};
use anyhow::{bail, Context, Result};
use clap::Args;
use gapsim_env::dynamics::VehicleModel;
use gapsim_env::scenario::write_atomic_bytes;
use gapsim_env::sim::SimMode;
use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `gapsim planner-table`.
#[derive(Args)]
pub struct PlannerTableArgs {
    /// Planners, comma-separated (log-replay, plantf:PATH, torchscript:PATH, ...).
    #[arg(long, value_delimiter = ',', required = true)]
    planners: Vec<String>,
    /// Row labels for the planners, comma-separated (default: the planner specs).
    #[arg(long, value_delimiter = ',')]
    labels: Vec<String>,
    /// planTF's replan interval for the network planners (plan every N iterations, follow
    /// the last plan in between; the rule-based planners plan every iteration).
    #[arg(long, default_value_t = 1)]
    replan_interval: usize,
    /// Trackers, comma-separated (perfect, lqr, ilqr, rl:PATH).
    #[arg(long, value_delimiter = ',', default_value = "lqr")]
    trackers: Vec<String>,
    /// Labels for the trackers (default: the tracker specs).
    #[arg(long, value_delimiter = ',')]
    tracker_labels: Vec<String>,
    /// Suites, comma-separated (names or files).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "synth-test14-random,synth-test14-hard"
    )]
    suites: Vec<String>,
    /// Leave out the open-loop score.
    #[arg(long)]
    no_ols: bool,
    /// Leave out the reactive (IDM agents) closed-loop score.
    #[arg(long)]
    no_reactive: bool,
    /// Suite seed when suites are given by name.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output folder: planner_table.md, planner_table.csv.
    #[arg(long, default_value = "out/planner-table")]
    out: PathBuf,
    #[command(flatten)]
    torch: TorchThreads,
}

fn labels(given: &[String], specs: &[String], what: &str) -> Result<Vec<String>> {
    if given.is_empty() {
        return Ok(specs.to_vec());
    }
    if given.len() != specs.len() {
        bail!(
            "--{what}: {} labels for {} entries",
            given.len(),
            specs.len()
        );
    }
    Ok(given.to_vec())
}

/// `gapsim planner-table`.
pub fn planner_table(args: PlannerTableArgs) -> Result<ExitCode> {
    let planner_labels = labels(&args.labels, &args.planners, "labels")?;
    let tracker_labels = labels(&args.tracker_labels, &args.trackers, "tracker-labels")?;
    let planners: Vec<PlannerSpec> = args
        .planners
        .iter()
        .map(|p| {
            let spec = PlannerSpec::parse(p)?;
            match spec {
                PlannerSpec::PlanTf { .. } | PlannerSpec::TorchScript { .. } => spec
                    .with_replan_interval(args.replan_interval)
                    .with_context(|| format!("--planners {p}")),
                rule_based => Ok(rule_based),
            }
        })
        .collect::<Result<_>>()?;
    let trackers: Vec<TrackerSpec> = args
        .trackers
        .iter()
        .map(|t| TrackerSpec::parse(t))
        .collect::<Result<_>>()?;
    args.torch.apply(&trackers)?;
    let model = VehicleModel::from_name("kinematic").context("kinematic model")?;
    let mut modes = Vec::new();
    if !args.no_ols {
        modes.push(("OLS", SimMode::OpenLoop));
    }
    modes.push(("NR-CLS", SimMode::ClosedLoopNonReactive));
    if !args.no_reactive {
        modes.push(("R-CLS", SimMode::ClosedLoopReactive));
    }
    // rows: planner x tracker; OLS does not depend on the tracker (computed once)
    let mut cells: Vec<Vec<Option<f64>>> = vec![Vec::new(); planners.len() * trackers.len()];
    let mut csv = String::from("planner,tracker,suite,score_kind,score,failed,wall_s\n");
    let mut suite_names = Vec::new();
    for spec in &args.suites {
        let (suite, scenarios) = load_scenarios(spec, args.seed, None)?;
        if scenarios.is_empty() {
            bail!("{suite}: no scenarios");
        }
        suite_names.push(suite.clone());
        for (p, planner) in planners.iter().enumerate() {
            for (kind, mode) in &modes {
                let mut ols = None;
                for (t, tracker) in trackers.iter().enumerate() {
                    let score = match (mode, ols) {
                        (SimMode::OpenLoop, Some(s)) => s,
                        _ => {
                            let label = format!(
                                "{suite} {} {} {kind}",
                                planner_labels[p], tracker_labels[t]
                            );
                            let run = run_suite(
                                &scenarios, planner, tracker, &model, *mode, &label, None,
                            )?;
                            let failed = run.rows.iter().filter(|r| r.error.is_some()).count();
                            eprintln!(
                                "{label}: {:.2} ({:.1} s, {failed} failed)",
                                run.final_score, run.wall_s
                            );
                            let _ = writeln!(
                                csv,
                                "{},{},{suite},{kind},{:.2},{failed},{:.1}",
                                planner_labels[p], tracker_labels[t], run.final_score, run.wall_s
                            );
                            run.final_score
                        }
                    };
                    if *mode == SimMode::OpenLoop {
                        ols = Some(score);
                    }
                    cells[p * trackers.len() + t].push(Some(score));
                }
            }
        }
    }
    let mut md = String::from("| planner | tracker |");
    let mut rule = String::from("|---|---|");
    for s in &suite_names {
        for (kind, _) in &modes {
            let _ = write!(md, " {s} {kind} |");
            rule.push_str("---|");
        }
    }
    let _ = writeln!(md, "\n{rule}");
    for (p, pl) in planner_labels.iter().enumerate() {
        for (t, tl) in tracker_labels.iter().enumerate() {
            let _ = write!(md, "| {pl} | {tl} |");
            for v in &cells[p * trackers.len() + t] {
                let _ = write!(md, " {} |", v.map_or("-".into(), |x| format!("{x:.2}")));
            }
            md.push('\n');
        }
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    write_atomic_bytes(&args.out.join("planner_table.md"), md.as_bytes())?;
    write_atomic_bytes(&args.out.join("planner_table.csv"), csv.as_bytes())?;
    println!("{md}");
    println!(
        "wrote {}/planner_table.md, planner_table.csv",
        args.out.display()
    );
    Ok(ExitCode::SUCCESS)
}
