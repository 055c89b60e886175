//! `gapsim`: the command line of the gapsim workspace.

mod adapter_worker;
mod bench;
mod bench_planner;
mod chart;
mod conformance;
mod generate;
mod imitation_gap;
mod import_scenarionet;
mod import_womd;
mod malloc;
mod merge_shards;
mod merge_suites;
mod planner_table;
mod plantf_conformance;
mod render;
mod report;
mod run_output;
mod scenario;
mod score;
mod simulate;
mod specs;
mod suite_run;
mod track;
mod train_adapter;
mod train_planner;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

#[cfg(feature = "count-allocations")]
#[global_allocator]
static ALLOCATOR: gapsim_alloc_count::Counting = gapsim_alloc_count::Counting;

/// gapsim: nuPlan-style closed-loop driving simulation for the imitation-gap study.
#[derive(Parser)]
#[command(name = "gapsim", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run one tracker conformance case through a controller and write the result.
    Track(track::TrackArgs),
    /// Run every conformance case of a folder against its expected files.
    Conformance(conformance::ConformanceArgs),
    /// Score a metric conformance case as nuPlan's metric code does (or check a folder of
    /// them against nuPlan's results).
    Score(score::ScoreArgs),
    /// Time whole jobs (suite generation and loading, simulation, the RL environment).
    #[command(subcommand)]
    Bench(bench::BenchCommand),
    /// Generate a scenario suite (cached; deterministic from the seed).
    Generate(generate::GenerateArgs),
    /// Import Waymo Open Motion scenarios (GPUDrive JSON layout).
    ImportWomd(import_womd::ImportArgs),
    /// Import ScenarioNet datasets (nuScenes, nuPlan, Waymo, Argoverse 2, Lyft pickles).
    ImportScenarionet(import_scenarionet::ImportScenarioNetArgs),
    /// Run a suite in closed loop (CLS) or open loop (OLS) and score it as nuPlan does.
    Simulate(simulate::SimulateArgs),
    /// Join the shards of a sharded simulate run (`simulate --shard I/N`) into one run's files.
    MergeShards(merge_shards::MergeShardsArgs),
    /// Join the parts of a suite generated in parts (`generate --shard I/N`) into one suite file.
    MergeSuites(merge_suites::MergeSuitesArgs),
    /// The imitation-gap table: log replay (and frozen planners such as PlanTF) behind perfect
    /// tracking, LQR, iLQR and the RL adapter.
    ImitationGap(imitation_gap::GapArgs),
    /// Train the RL adapter (PPO) behind a frozen planner; resumable.
    TrainAdapter(train_adapter::TrainArgs),
    /// Collect rollout parts for a distributed adapter run (`train-adapter
    /// --external-rollouts`), one per request line on stdin.
    AdapterWorker(adapter_worker::WorkerArgs),
    /// Train PlanTF by imitation of a suite's expert logs; resumable.
    TrainPlanner(train_planner::TrainPlannerArgs),
    /// Check gapsim's PlanTF network against the original network's golden outputs.
    PlantfConformance(plantf_conformance::ConformanceArgs),
    /// OLS / NR-CLS / R-CLS of planners behind trackers on suites, as one table.
    PlannerTable(planner_table::PlannerTableArgs),
    /// Inspect scenario files.
    #[command(subcommand)]
    Scenario(scenario::ScenarioCommand),
    /// A static HTML scenario browser of a `simulate --out` run (and its `--record` replays).
    Report(report::ReportArgs),
    /// Draw a scenario top-down (PNG at one time, or a GIF of the whole log).
    Render(render::RenderArgs),
}

fn main() -> ExitCode {
    malloc::tune_for_torch();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Track(args) => track::track(args),
        Command::Conformance(args) => conformance::conformance(args),
        Command::Score(args) => score::score(args),
        Command::Bench(cmd) => bench::bench(cmd),
        Command::Generate(args) => generate::generate(args),
        Command::ImportWomd(args) => import_womd::import(args),
        Command::ImportScenarionet(args) => import_scenarionet::import_scenarionet(args),
        Command::Scenario(cmd) => scenario::scenario(cmd),
        Command::Simulate(args) => simulate::simulate(args),
        Command::MergeShards(args) => merge_shards::merge(args),
        Command::MergeSuites(args) => merge_suites::merge(args),
        Command::Render(args) => render::render(args),
        Command::Report(args) => report::report(args),
        Command::TrainAdapter(args) => train_adapter::train(args),
        Command::AdapterWorker(args) => adapter_worker::worker(args),
        Command::ImitationGap(args) => imitation_gap::imitation_gap(args),
        Command::TrainPlanner(args) => train_planner::train_planner(args),
        Command::PlantfConformance(args) => plantf_conformance::conformance(args),
        Command::PlannerTable(args) => planner_table::planner_table(args),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {}", error_chain(&e));
            ExitCode::FAILURE
        }
    }
}

/// The error and its causes joined by ": ", as anyhow's `{:#}` prints them, leaving out a
/// cause whose text its parent already ends with (library errors that name their source
/// in their own message, such as "FILE: Is a directory (os error 21)").
fn error_chain(e: &anyhow::Error) -> String {
    let mut text = String::new();
    for cause in e.chain() {
        let cause = cause.to_string();
        if text.is_empty() {
            text = cause;
        } else if !text.ends_with(&cause) {
            text.push_str(": ");
            text.push_str(&cause);
        }
    }
    text
}
