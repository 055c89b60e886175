//! `gapsim adapter-worker`: collects rollout parts for a distributed adapter run
//! (`gapsim train-adapter --external-rollouts`, driven by
//! `python -m gapsim.distributed train-adapter`).
//!
//! The worker builds its envs once from the run's run.json and then answers requests, one
//! JSON line each on stdin, `{"weights": PATH, "out": PATH}`: it loads the run's state from
//! `weights`, collects its part of the update (`Trainer::collect_part`) and writes it to
//! `out` atomically, then prints one JSON line, `{"update": U, "env_steps": N,
//! "rollout_s": S}` or `{"error": "..."}`. It exits when stdin closes.

use crate::specs::PlannerSpec;
use crate::suite_run::load_scenarios;
use crate::train_adapter::RunSpec;
use anyhow::{bail, Context, Result};
use clap::Args;
use gapsim_adapter::Trainer;
use gapsim_env::rl::{observation_layout, VecEnv};
use gapsim_env::scenario::write_atomic_bytes;
use serde::Deserialize;
use std::io::{BufRead, Write};
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `gapsim adapter-worker`.
#[derive(Args)]
pub struct WorkerArgs {
    /// The run description (run.json) that `gapsim train-adapter --external-rollouts`
    /// wrote: suite, planner, env config, PPO config.
    #[arg(long)]
    run: PathBuf,
    /// This worker's index, 0 to 255: it picks the worker's part of each update's random
    /// stream (worker 0 draws what a single-process run draws).
    #[arg(long)]
    worker: u32,
    /// Envs of this worker (the workers' envs add up to the run's --num-envs).
    #[arg(long)]
    num_envs: usize,
    /// The suite file to use instead of the run's suite (a local copy of it).
    #[arg(long)]
    suite: Option<String>,
    /// The planner to use instead of the run's (e.g. plantf:PATH of a local copy of its
    /// checkpoint); the run's replan interval applies.
    #[arg(long)]
    planner: Option<String>,
}

/// One request of the learner's driver.
#[derive(Deserialize)]
struct Request {
    /// The run's state to load.
    weights: PathBuf,
    /// Where to write the part.
    out: PathBuf,
}

/// `gapsim adapter-worker`.
pub fn worker(args: WorkerArgs) -> Result<ExitCode> {
    let text = std::fs::read_to_string(&args.run)
        .with_context(|| format!("--run: cannot read {}", args.run.display()))?;
    let spec: RunSpec = serde_json::from_str(&text)
        .with_context(|| format!("--run {}: not a train-adapter run.json", args.run.display()))?;
    if args.worker >= gapsim_adapter::rollout_part::MAX_WORKERS {
        bail!(
            "--worker {}: expected 0 to {}",
            args.worker,
            gapsim_adapter::rollout_part::MAX_WORKERS - 1
        );
    }
    let suite = args.suite.clone().unwrap_or_else(|| spec.suite.clone());
    let planner = args.planner.clone().unwrap_or_else(|| spec.planner.clone());
    let planner = PlannerSpec::parse_with_replan(&planner, spec.replan_interval)?;
    let (suite_name, scenarios) = load_scenarios(&suite, spec.suite_seed, Some(spec.per_type))?;
    if scenarios.is_empty() {
        bail!("{suite_name}: no scenarios");
    }
    let mut env = VecEnv::new(
        scenarios.into(),
        planner.env_planner()?,
        args.num_envs,
        spec.env.clone(),
    )
    .with_context(|| format!("worker {}: the envs", args.worker))?;
    let layout = observation_layout(&spec.env.observation);
    let stdin = std::io::stdin();
    let mut stdout = std::io::stdout();
    for line in stdin.lock().lines() {
        let line = line.context("reading a request from stdin")?;
        if line.trim().is_empty() {
            continue;
        }
        let reply = match collect(&line, &mut env, &layout, args.worker) {
            Ok(reply) => reply,
            Err(e) => serde_json::json!({ "error": format!("worker {}: {e:#}", args.worker) }),
        };
        writeln!(stdout, "{reply}")?;
        stdout.flush()?;
    }
    Ok(ExitCode::SUCCESS)
}

/// Answers one request line: the part written, or the error.
fn collect(line: &str, env: &mut VecEnv, layout: &str, worker: u32) -> Result<serde_json::Value> {
    let request: Request = serde_json::from_str(line)
        .with_context(|| format!("expected {{\"weights\": PATH, \"out\": PATH}}, got {line:?}"))?;
    let mut trainer = Trainer::load(&request.weights, layout)?;
    let part = trainer.collect_part(env, worker)?;
    write_atomic_bytes(&request.out, &part.to_bytes()?)?;
    Ok(serde_json::json!({
        "update": part.update(),
        "env_steps": part.env_steps(),
        "rollout_s": part.rollout_seconds(),
    }))
}
