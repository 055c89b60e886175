//! `gapsim imitation-gap`: the paper's imitation-gap table for gapsim's suites. The
//! log-replay planner (a perfect imitation) behind perfect tracking, LQR, iLQR and the RL
//! adapter, NR-CLS and R-CLS per suite, with the per-metric breakdown; and the same on the
//! dynamic bicycle, where the LQR (tuned for the kinematic model) meets a vehicle it does
//! not model and an adapter trained on that vehicle does not. `--planners` adds frozen
//! planners (PlanTF) behind the same trackers: planner x tracker x vehicle model.

use crate::chart::bar_chart;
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

/// Arguments of `gapsim imitation-gap`.
#[derive(Args)]
pub struct GapArgs {
    /// Suites, comma-separated (names or files).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "synth-test14-random,synth-test14-hard"
    )]
    suites: Vec<String>,
    /// Planners, comma-separated: log-replay (the paper's experiment) and frozen planners
    /// such as plantf:PATH, each behind every tracker.
    #[arg(long, value_delimiter = ',', default_value = "log-replay")]
    planners: Vec<String>,
    /// planTF's replan interval for the network planners.
    #[arg(long, default_value_t = 1)]
    replan_interval: usize,
    /// RL adapter checkpoint trained on the kinematic bicycle (omit to leave it out).
    #[arg(long)]
    adapter: Option<PathBuf>,
    /// RL adapter checkpoint trained on the dynamic bicycle, for the dynamic-model rows.
    #[arg(long)]
    adapter_dynamic: Option<PathBuf>,
    /// Skip the dynamic-model rows.
    #[arg(long)]
    no_dynamic: bool,
    /// Suite seed when suites are given by name.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output folder: imitation_gap.csv, imitation_gap.md, imitation_gap.png.
    #[arg(long, default_value = "out/imitation-gap")]
    out: PathBuf,
    #[command(flatten)]
    torch: TorchThreads,
}

/// A tracker with the name the table gives it.
type Named = (String, TrackerSpec);

/// One cell of the study: a planner x suite x agents x vehicle model x tracker run.
struct Entry {
    planner: String,
    suite: String,
    agents: &'static str,
    vehicle_model: &'static str,
    tracker: String,
    score: f64,
    failed: usize,
    metrics: Vec<(&'static str, f64)>,
}

/// The paper's nuPlan figures (log replay +), by tracker: Test14-random NR-CLS, R-CLS,
/// Test14-hard NR-CLS, R-CLS.
const PAPER: [(&str, [f64; 4]); 3] = [
    ("perfect", [96.63, 77.38, 91.61, 71.34]),
    ("lqr", [94.03, 75.86, 85.96, 68.80]),
    ("rl-adapter", [96.3, 77.13, 91.65, 71.62]),
];

/// `gapsim imitation-gap`.
pub fn imitation_gap(args: GapArgs) -> Result<ExitCode> {
    let mut trackers: Vec<(String, TrackerSpec)> = ["perfect", "lqr", "ilqr"]
        .iter()
        .map(|n| Ok((n.to_string(), TrackerSpec::parse(n)?)))
        .collect::<Result<_>>()?;
    let rl = |p: &PathBuf| TrackerSpec::parse(&format!("rl:{}", p.display()));
    if let Some(p) = &args.adapter {
        trackers.push(("rl-adapter".into(), rl(p)?));
    }
    let mut dynamic: Vec<(String, TrackerSpec)> = Vec::new();
    if !args.no_dynamic {
        dynamic.push(("lqr".into(), TrackerSpec::parse("lqr")?));
        dynamic.push(("ilqr".into(), TrackerSpec::parse("ilqr")?));
        if let Some(p) = &args.adapter {
            dynamic.push(("rl-adapter (kinematic-trained)".into(), rl(p)?));
        }
        if let Some(p) = &args.adapter_dynamic {
            dynamic.push(("rl-adapter (dynamic-trained)".into(), rl(p)?));
        }
    }
    if args.suites.is_empty() {
        bail!("--suites: give at least one suite");
    }
    if args.planners.is_empty() {
        bail!("--planners: give at least one planner");
    }
    let planners: Vec<(String, PlannerSpec)> = args
        .planners
        .iter()
        .map(|name| {
            let spec = match PlannerSpec::parse(name)? {
                rule_based @ (PlannerSpec::LogReplay
                | PlannerSpec::Idm
                | PlannerSpec::PdmClosed) => rule_based,
                network => network
                    .with_replan_interval(args.replan_interval)
                    .with_context(|| format!("--planners {name}"))?,
            };
            Ok((planner_label(name), spec))
        })
        .collect::<Result<_>>()?;
    args.torch
        .apply(trackers.iter().chain(&dynamic).map(|(_, t)| t))?;
    let kinematic = VehicleModel::from_name("kinematic").context("kinematic model")?;
    let dynamic_model = VehicleModel::from_name("dynamic").context("dynamic model")?;
    let mut entries = Vec::new();
    for spec in &args.suites {
        let (suite, scenarios) = load_scenarios(spec, args.seed, None)?;
        if scenarios.is_empty() {
            bail!("{suite}: no scenarios");
        }
        let sets: [(&'static str, &[Named], &VehicleModel); 2] = [
            ("kinematic", &trackers, &kinematic),
            ("dynamic", &dynamic, &dynamic_model),
        ];
        for ((vehicle_model, list, model), (planner, spec)) in sets
            .iter()
            .flat_map(|set| planners.iter().map(move |p| (set, p)))
        {
            for (agents, mode) in [
                ("log", SimMode::ClosedLoopNonReactive),
                ("idm", SimMode::ClosedLoopReactive),
            ] {
                for (name, tracker) in list.iter() {
                    let label = format!("{planner} {suite} {agents} {vehicle_model} {name}");
                    let run = run_suite(&scenarios, spec, tracker, model, mode, &label, None)?;
                    let failed = run.rows.iter().filter(|r| r.error.is_some()).count();
                    eprintln!("{label}: {:.2} ({:.1} s)", run.final_score, run.wall_s);
                    entries.push(Entry {
                        planner: planner.clone(),
                        suite: suite.clone(),
                        agents,
                        vehicle_model,
                        tracker: name.clone(),
                        score: run.final_score,
                        failed,
                        metrics: run.metric_means(),
                    });
                }
            }
        }
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let csv = to_csv(&entries);
    write_atomic_bytes(&args.out.join("imitation_gap.csv"), csv.as_bytes())?;
    let md = to_markdown(&entries, &args);
    write_atomic_bytes(&args.out.join("imitation_gap.md"), md.as_bytes())?;
    chart(&entries, &args)?;
    println!("{md}");
    println!(
        "wrote {}/imitation_gap.csv, imitation_gap.md, imitation_gap.png",
        args.out.display()
    );
    Ok(ExitCode::SUCCESS)
}

/// The name a planner goes by in the tables: log-replay, idm, pdm-closed, or the kind of
/// network and its checkpoint's folder (`plantf:out/plantf/s2/checkpoint.safetensors` ->
/// `plantf:s2`).
fn planner_label(name: &str) -> String {
    match name.split_once(':') {
        Some((kind, path)) => {
            let path = std::path::Path::new(path);
            let folder = path
                .parent()
                .and_then(|p| p.file_name())
                .or_else(|| path.file_stem())
                .map_or_else(
                    || path.display().to_string(),
                    |f| f.to_string_lossy().into_owned(),
                );
            format!("{kind}:{folder}")
        }
        None => name.to_owned(),
    }
}

fn to_csv(entries: &[Entry]) -> String {
    let names: Vec<&str> = entries
        .iter()
        .find(|e| !e.metrics.is_empty())
        .map(|e| e.metrics.iter().map(|m| m.0).collect())
        .unwrap_or_default();
    let mut csv = format!(
        "planner,suite,agents,vehicle_model,tracker,score,failed,{}\n",
        names.join(",")
    );
    for e in entries {
        let cells: Vec<String> = names
            .iter()
            .map(|n| {
                e.metrics
                    .iter()
                    .find(|m| m.0 == *n)
                    .map(|m| format!("{:.4}", m.1))
                    .unwrap_or_default()
            })
            .collect();
        let _ = writeln!(
            csv,
            "{},{},{},{},{},{:.2},{},{}",
            e.planner,
            e.suite,
            e.agents,
            e.vehicle_model,
            e.tracker,
            e.score,
            e.failed,
            cells.join(",")
        );
    }
    csv
}

fn score_of(
    entries: &[Entry],
    planner: &str,
    suite: &str,
    agents: &str,
    model: &str,
    tracker: &str,
) -> Option<f64> {
    entries
        .iter()
        .find(|e| {
            e.planner == planner
                && e.suite == suite
                && e.agents == agents
                && e.vehicle_model == model
                && e.tracker == tracker
        })
        .map(|e| e.score)
}

/// The distinct values of `key` over `entries`, in order of first appearance.
fn distinct(entries: &[Entry], key: impl Fn(&Entry) -> &String) -> Vec<String> {
    let mut v: Vec<String> = Vec::new();
    for e in entries {
        if !v.contains(key(e)) {
            v.push(key(e).clone());
        }
    }
    v
}

fn to_markdown(entries: &[Entry], args: &GapArgs) -> String {
    let suites = distinct(entries, |e| &e.suite);
    let cell = |v: Option<f64>| v.map_or("-".to_string(), |x| format!("{x:.2}"));
    let mut md = String::new();
    for planner in distinct(entries, |e| &e.planner) {
        let paper = planner == "log-replay";
        for model in ["kinematic", "dynamic"] {
            let of_model: Vec<&Entry> = entries
                .iter()
                .filter(|e| e.planner == planner && e.vehicle_model == model)
                .collect();
            if of_model.is_empty() {
                continue;
            }
            let title = if planner == "log-replay" {
                "Log replay".to_string()
            } else {
                planner.clone()
            };
            let _ = writeln!(md, "## {title} + tracker, {model} bicycle\n");
            let mut head = format!("| {planner} + |");
            let mut rule = "|---|".to_string();
            for s in &suites {
                let _ = write!(head, " {s} NR-CLS | R-CLS |");
                rule.push_str("---|---|");
            }
            let with_paper = paper && model == "kinematic";
            if with_paper {
                head.push_str(" paper (nuPlan) Test14-random NR / R | Test14-hard NR / R |");
                rule.push_str("---|---|");
            }
            let _ = writeln!(md, "{head}\n{rule}");
            let mut trackers: Vec<&String> = Vec::new();
            for e in &of_model {
                if !trackers.contains(&&e.tracker) {
                    trackers.push(&e.tracker);
                }
            }
            for t in trackers {
                let _ = write!(md, "| {t} |");
                for s in &suites {
                    let _ = write!(
                        md,
                        " {} | {} |",
                        cell(score_of(entries, &planner, s, "log", model, t)),
                        cell(score_of(entries, &planner, s, "idm", model, t))
                    );
                }
                if with_paper {
                    match PAPER.iter().find(|p| p.0 == t) {
                        Some((_, p)) => {
                            let _ = write!(md, " {} / {} | {} / {} |", p[0], p[1], p[2], p[3]);
                        }
                        None => md.push_str(" - | - |"),
                    }
                }
                md.push('\n');
            }
            md.push('\n');
        }
    }
    let _ = writeln!(md, "Per-metric means (NR-CLS runs, kinematic bicycle):\n");
    let names: Vec<&str> = entries
        .iter()
        .find(|e| !e.metrics.is_empty())
        .map(|e| e.metrics.iter().map(|m| m.0).collect())
        .unwrap_or_default();
    let mut head = "| planner | suite | tracker |".to_string();
    let mut rule = "|---|---|---|".to_string();
    for n in &names {
        let _ = write!(head, " {n} |");
        rule.push_str("---|");
    }
    let _ = writeln!(md, "{head}\n{rule}");
    for e in entries
        .iter()
        .filter(|e| e.agents == "log" && e.vehicle_model == "kinematic")
    {
        let _ = write!(md, "| {} | {} | {} |", e.planner, e.suite, e.tracker);
        for n in &names {
            let v = e.metrics.iter().find(|m| m.0 == *n).map(|m| m.1);
            let _ = write!(md, " {} |", v.map_or("-".into(), |x| format!("{x:.4}")));
        }
        md.push('\n');
    }
    let failed: usize = entries.iter().map(|e| e.failed).sum();
    if failed > 0 {
        let _ = writeln!(md, "\n{failed} scenario runs failed and scored 0.");
    }
    let _ = writeln!(
        md,
        "\nProduced by `gapsim imitation-gap --suites {}{}{}{}{}`.",
        args.suites.join(","),
        if args.planners == ["log-replay"] {
            String::new()
        } else {
            format!(
                " --planners {} --replan-interval {}",
                args.planners.join(","),
                args.replan_interval
            )
        },
        args.adapter
            .as_ref()
            .map_or(String::new(), |p| format!(" --adapter {}", p.display())),
        args.adapter_dynamic
            .as_ref()
            .map_or(String::new(), |p| format!(
                " --adapter-dynamic {}",
                p.display()
            )),
        if args.no_dynamic { " --no-dynamic" } else { "" }
    );
    md
}

fn chart(entries: &[Entry], args: &GapArgs) -> Result<()> {
    let several = distinct(entries, |e| &e.planner).len() > 1;
    let mut groups: Vec<(String, String, String, &'static str)> = Vec::new();
    let mut trackers: Vec<String> = Vec::new();
    for e in entries.iter().filter(|e| e.vehicle_model == "kinematic") {
        let kind = if e.agents == "log" { "NR-CLS" } else { "R-CLS" };
        let label = if several {
            format!("{} {} {kind}", e.planner, e.suite)
        } else {
            format!("{} {kind}", e.suite)
        };
        let key = (e.planner.clone(), e.suite.clone(), label, e.agents);
        if !groups.contains(&key) {
            groups.push(key);
        }
        if !trackers.contains(&e.tracker) {
            trackers.push(e.tracker.clone());
        }
    }
    let series: Vec<(String, Vec<f64>)> = trackers
        .iter()
        .map(|t| {
            let values = groups
                .iter()
                .map(|(p, s, _, a)| score_of(entries, p, s, a, "kinematic", t).unwrap_or(f64::NAN))
                .collect();
            (t.clone(), values)
        })
        .collect();
    let labels: Vec<String> = groups.iter().map(|g| g.2.clone()).collect();
    let low = entries.iter().map(|e| e.score).fold(100.0f64, f64::min);
    bar_chart(
        &args.out.join("imitation_gap.png"),
        if several {
            "The imitation gap: each planner behind each tracker (kinematic bicycle)"
        } else {
            "The imitation gap: log replay behind each tracker (kinematic bicycle)"
        },
        "closed-loop score",
        &labels,
        &series,
        (((low - 5.0) / 5.0).floor().max(0.0) * 5.0, 101.0),
    )
}
