//! `gapsim train-adapter`: PPO on the vectorized tracking env behind a frozen planner, with
//! a progress bar, a per-update CSV log, a learning-curve PNG and atomic, resumable
//! checkpoints.

use crate::chart::{line_chart, Line};
use crate::specs::PlannerSpec;
use crate::suite_run::load_scenarios;
use anyhow::{bail, Context, Result};
use clap::Args;
use gapsim_adapter::tracker::ENV_CONFIG_KEY;
use gapsim_adapter::{DeviceChoice, PpoConfig, RolloutPart, Trainer, UpdateStats};
use gapsim_env::rl::{observation_layout, AutoresetMode, EnvConfig, VecEnv, REWARD_TERM_NAMES};
use gapsim_env::scenario::write_atomic_bytes;
use gapsim_env::sim::SimMode;
use indicatif::{ProgressBar, ProgressStyle};
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Arguments of `gapsim train-adapter`.
#[derive(Args)]
pub struct TrainArgs {
    /// Training suite: a suite name (synth-train, synth-val14, ...) or a suite file.
    #[arg(long, default_value = "synth-train")]
    suite: String,
    /// Scenarios per type when the suite is synth-train.
    #[arg(long, default_value_t = 20)]
    per_type: usize,
    /// Seed of the suite when it is given by name.
    #[arg(long, default_value_t = 1)]
    suite_seed: u64,
    /// The frozen planner: log-replay, idm, pdm-closed, plantf:PATH or torchscript:PATH.
    #[arg(long, default_value = "log-replay")]
    planner: String,
    /// planTF's replan interval for a network planner: plan every N iterations and follow
    /// the last plan in between (1: every iteration, as planTF's default).
    #[arg(long, default_value_t = 1)]
    replan_interval: usize,
    /// Vehicle model: kinematic or dynamic.
    #[arg(long, default_value = "kinematic")]
    vehicle_model: String,
    /// Agents: log (log replay) or idm (reactive).
    #[arg(long, default_value = "log")]
    agents: String,
    /// The env configuration from a JSON file (fields of `EnvConfig`; missing ones take
    /// the training defaults), replacing --vehicle-model and --agents. Autoreset is always
    /// same-step.
    #[arg(long)]
    env: Option<PathBuf>,
    /// PPO preset: default (trains well) or paper (the paper's 80K steps, learning rate 1e-3).
    #[arg(long, default_value = "default")]
    preset: String,
    /// Total env steps (overrides the preset).
    #[arg(long)]
    steps: Option<u64>,
    /// PPO hyperparameters from a JSON file (fields of `PpoConfig`; missing ones take the
    /// default preset), replacing the preset; --steps, --seed and --device still apply.
    #[arg(long)]
    ppo: Option<PathBuf>,
    /// Envs stepped together.
    #[arg(long, default_value_t = 128)]
    num_envs: usize,
    /// Training seed (weights, action noise, minibatches, episodes).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// cpu, or cuda (the first GPU when there is one, else the CPU).
    #[arg(long, default_value = "cpu")]
    device: String,
    /// Output folder: checkpoint.safetensors, log.csv, learning_curve.png, run.json.
    #[arg(long, default_value = "out/adapter")]
    out: PathBuf,
    /// Continue the run in --out from its checkpoint (same results as an uninterrupted run).
    #[arg(long)]
    resume: bool,
    /// Start from this adapter checkpoint's policy and normalisers (fine-tuning, e.g. an
    /// adapter trained behind log replay adapted to PlanTF's trajectories); the PPO
    /// schedule starts anew.
    #[arg(long)]
    init_from: Option<PathBuf>,
    /// Save a checkpoint every this many updates (and at the end).
    #[arg(long, default_value_t = 10)]
    checkpoint_every: u64,
    /// Stop (with a checkpoint) after this many updates of this invocation.
    #[arg(long)]
    stop_after: Option<u64>,
    /// Collect no rollouts here: workers (`gapsim adapter-worker`) do, driven by
    /// `python -m gapsim.distributed train-adapter`. Each update writes the run's state to
    /// OUT/rollout-weights.safetensors, prints a JSON request line on stdout and reads a
    /// JSON line `{"parts": [PATH, ...]}` (the workers' parts, in worker order, --num-envs
    /// envs together) from stdin; other output goes to stderr.
    #[arg(long)]
    external_rollouts: bool,
}

/// What fixes a run: stored in run.json, checked on resume (and read by the rollout
/// workers of a distributed run).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct RunSpec {
    pub(crate) suite: String,
    pub(crate) per_type: usize,
    pub(crate) suite_seed: u64,
    pub(crate) planner: String,
    #[serde(default = "every_iteration")]
    pub(crate) replan_interval: usize,
    pub(crate) num_envs: usize,
    pub(crate) env: EnvConfig,
    pub(crate) ppo: PpoConfig,
    #[serde(default)]
    pub(crate) init_from: Option<PathBuf>,
}

/// The replan interval of run descriptions written before it was recorded.
fn every_iteration() -> usize {
    1
}

/// The training env configuration: same-step autoreset (what PPO needs), random start
/// iterations (to visit every part of a scenario in short rollouts), the paper's reward
/// and termination. No start-state perturbation: starting off the plan makes the tracking
/// reward, exp(-15 d), nearly zero, and runs with it trained worse (docs/rl-adapter.md);
/// `--env` can set one.
pub fn training_env(vehicle_model: &str, reactive: bool) -> EnvConfig {
    EnvConfig {
        vehicle_model: vehicle_model.to_owned(),
        reactive_agents: reactive,
        autoreset: AutoresetMode::SameStep,
        random_start: true,
        perturbation: None,
        ..EnvConfig::default()
    }
}

/// Merges the JSON object `patch` into `base` (objects field by field, other values
/// replaced).
fn merge(base: &mut serde_json::Value, patch: serde_json::Value) {
    match (base, patch) {
        (serde_json::Value::Object(b), serde_json::Value::Object(p)) => {
            for (k, v) in p {
                merge(b.entry(k).or_insert(serde_json::Value::Null), v);
            }
        }
        (b, p) => *b = p,
    }
}

/// The git revision of the working directory (with `-dirty` when it has changes).
fn git_revision() -> String {
    let run = |args: &[&str]| {
        std::process::Command::new("git")
            .args(args)
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_owned())
    };
    match run(&["rev-parse", "HEAD"]) {
        Some(rev) => match run(&["status", "--porcelain", "--untracked-files=no"]) {
            Some(s) if !s.is_empty() => format!("{rev}-dirty"),
            _ => rev,
        },
        None => "unknown".into(),
    }
}

const CSV_HEADER: &str = "update,global_step,episodes,terminated,mean_return,mean_length";
const CSV_TAIL: &str = "step_reward,step_tracking,policy_loss,value_loss,entropy,approx_kl,clip_fraction,explained_variance,learning_rate,epochs,rollout_s,optimise_s,steps_per_s";

fn csv_header() -> String {
    format!("{CSV_HEADER},{},{CSV_TAIL}\n", REWARD_TERM_NAMES.join(","))
}

fn opt(x: Option<f64>) -> String {
    x.map(|v| v.to_string()).unwrap_or_default()
}

fn csv_row(s: &UpdateStats) -> String {
    let terms = match s.mean_reward_terms {
        Some(t) => t
            .iter()
            .map(|v| v.to_string())
            .collect::<Vec<_>>()
            .join(","),
        None => vec![""; REWARD_TERM_NAMES.len()].join(","),
    };
    format!(
        "{},{},{},{},{},{},{terms},{},{},{},{},{},{},{},{},{},{},{:.4},{:.4},{:.0}\n",
        s.update,
        s.global_step,
        s.episodes,
        s.terminated,
        opt(s.mean_return),
        opt(s.mean_length),
        s.step_reward,
        opt(s.step_reward_terms.map(|t| t[0])),
        s.policy_loss,
        s.value_loss,
        s.entropy,
        s.approx_kl,
        s.clip_fraction,
        opt(s.explained_variance),
        s.learning_rate,
        s.epochs,
        s.timing.rollout_s,
        s.timing.optimise_s,
        s.timing.steps_per_s
    )
}

/// The mean reward per step and its tracking term over training, from the CSV log.
fn learning_curve(log: &str, path: &Path) -> Result<()> {
    let mut lines = log.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name);
    let (Some(step), Some(reward), Some(tracking)) =
        (col("global_step"), col("step_reward"), col("step_tracking"))
    else {
        bail!("log.csv: missing columns");
    };
    let (mut r, mut t) = (Vec::new(), Vec::new());
    for line in lines {
        let cells: Vec<&str> = line.split(',').collect();
        let get = |i: usize| cells.get(i).and_then(|c| c.parse::<f64>().ok());
        if let Some(x) = get(step) {
            if let Some(y) = get(reward) {
                r.push((x, y));
            }
            if let Some(y) = get(tracking) {
                t.push((x, y));
            }
        }
    }
    line_chart(
        path,
        "RL adapter training: mean reward per env step",
        "env steps",
        "reward per step",
        &[
            Line {
                label: "total reward".into(),
                points: r,
            },
            Line {
                label: "tracking term".into(),
                points: t,
            },
        ],
    )
}

/// `gapsim train-adapter`.
pub fn train(args: TrainArgs) -> Result<ExitCode> {
    let reactive = SimMode::reactive_agents(&args.agents)
        .with_context(|| format!("--agents {}", args.agents))?;
    let planner = PlannerSpec::parse_with_replan(&args.planner, args.replan_interval)?;
    let mut ppo = match args.preset.as_str() {
        "default" => PpoConfig::default(),
        "paper" => PpoConfig::paper(),
        other => bail!("unknown --preset '{other}': expected default or paper"),
    };
    if let Some(path) = &args.ppo {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("--ppo: cannot read {}", path.display()))?;
        ppo = serde_json::from_str(&text)
            .with_context(|| format!("--ppo {}: not a PPO config", path.display()))?;
    }
    if let Some(steps) = args.steps {
        ppo.total_steps = steps;
    }
    ppo.seed = args.seed;
    ppo.device = match args.device.as_str() {
        "cpu" => DeviceChoice::Cpu,
        "cuda" => DeviceChoice::CudaIfAvailable,
        other => bail!("unknown --device '{other}': expected cpu or cuda"),
    };
    let mut env_config = training_env(&args.vehicle_model, reactive);
    if let Some(path) = &args.env {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("--env: cannot read {}", path.display()))?;
        let mut value: serde_json::Value = serde_json::to_value(&env_config)?;
        let patch: serde_json::Value = serde_json::from_str(&text)
            .with_context(|| format!("--env {}: not JSON", path.display()))?;
        merge(&mut value, patch);
        env_config = serde_json::from_value(value)
            .with_context(|| format!("--env {}: not an env config", path.display()))?;
        env_config.autoreset = AutoresetMode::SameStep;
    }
    env_config.validate().with_context(|| {
        format!(
            "env config {}",
            serde_json::to_string(&env_config).unwrap_or_default()
        )
    })?;
    let spec = RunSpec {
        suite: args.suite.clone(),
        per_type: args.per_type,
        suite_seed: args.suite_seed,
        planner: args.planner.clone(),
        replan_interval: args.replan_interval,
        num_envs: args.num_envs,
        env: env_config.clone(),
        ppo: ppo.clone(),
        init_from: args.init_from.clone(),
    };
    let layout = observation_layout(&env_config.observation);
    let ckpt = args.out.join("checkpoint.safetensors");
    let run_json = args.out.join("run.json");
    let log_path = args.out.join("log.csv");
    let curve_path = args.out.join("learning_curve.png");

    let (mut trainer, mut log) = if args.resume {
        let stored: RunSpec = serde_json::from_slice(
            &std::fs::read(&run_json)
                .with_context(|| format!("--resume: cannot read {}", run_json.display()))?,
        )
        .with_context(|| format!("--resume: {} is not a run description", run_json.display()))?;
        if stored != spec {
            bail!(
                "--resume: the arguments differ from the run in {} (stored: {}); resume with the same arguments",
                args.out.display(),
                serde_json::to_string(&stored)?
            );
        }
        let trainer = Trainer::load(&ckpt, &layout)?;
        // keep the log rows of the updates the checkpoint holds
        let old = std::fs::read_to_string(&log_path).unwrap_or_default();
        let mut log = csv_header();
        for line in old.lines().skip(1) {
            let update: u64 = line
                .split(',')
                .next()
                .and_then(|c| c.parse().ok())
                .unwrap_or(u64::MAX);
            if update < trainer.updates_done() {
                log.push_str(line);
                log.push('\n');
            }
        }
        eprintln!(
            "resuming {} at update {} ({} env steps)",
            args.out.display(),
            trainer.updates_done(),
            trainer.global_step()
        );
        (trainer, log)
    } else {
        if ckpt.exists() {
            bail!(
                "{} already holds a run: pass --resume to continue it, or choose another --out",
                args.out.display()
            );
        }
        std::fs::create_dir_all(&args.out)
            .with_context(|| format!("cannot create {}", args.out.display()))?;
        write_atomic_bytes(&run_json, serde_json::to_string_pretty(&spec)?.as_bytes())?;
        let trainer = match &args.init_from {
            Some(init) => Trainer::fine_tune(ppo.clone(), init, &layout)
                .with_context(|| format!("--init-from {}", init.display()))?,
            None => Trainer::new(
                ppo.clone(),
                gapsim_env::rl::observation_size(&env_config.observation),
                2,
            )?,
        };
        (trainer, csv_header())
    };

    // in a distributed run the human-readable lines go to stderr: stdout carries requests
    let say = |line: String| {
        if args.external_rollouts {
            eprintln!("{line}");
        } else {
            println!("{line}");
        }
    };
    let (suite_name, mut source, scenario_count) = if args.external_rollouts {
        let weights = args.out.join("rollout-weights.safetensors");
        (args.suite.clone(), Rollouts::External { weights }, None)
    } else {
        let (suite_name, scenarios) =
            load_scenarios(&args.suite, args.suite_seed, Some(args.per_type))?;
        if scenarios.is_empty() {
            bail!("{suite_name}: no scenarios");
        }
        let count = scenarios.len();
        let env = VecEnv::new(
            scenarios.into(),
            planner.env_planner()?,
            args.num_envs,
            env_config.clone(),
        )?;
        (suite_name, Rollouts::Local(Box::new(env)), Some(count))
    };
    let meta = serde_json::json!({
        ENV_CONFIG_KEY: env_config,
        "git_revision": git_revision(),
        "suite": suite_name,
        "planner": args.planner,
        "replan_interval": args.replan_interval,
        "num_envs": args.num_envs,
    });
    say(format!(
        "training the RL adapter: {} of {suite_name}, planner {}, {} vehicle, {} agents, {} envs, {} env steps ({} preset), seed {}",
        scenario_count.map_or("the scenarios".into(), |n| format!("{n} scenarios")),
        args.planner,
        env_config.vehicle_model,
        if env_config.reactive_agents { "idm" } else { "log" },
        args.num_envs,
        ppo.total_steps,
        args.preset,
        args.seed
    ));
    let bar = ProgressBar::new(ppo.total_steps);
    bar.set_style(
        ProgressStyle::with_template(
            "[{bar:40}] {human_pos}/{human_len} steps ({elapsed}, eta {eta}) {msg}",
        )
        .context("progress template")?
        .progress_chars("=> "),
    );
    bar.set_position(trainer.global_step());
    // the log before the checkpoint: a run killed between the two writes resumes from the
    // older checkpoint and drops the log's newer rows, so no row is lost
    let save = |trainer: &Trainer, log: &str| -> Result<()> {
        write_atomic_bytes(&log_path, log.as_bytes())?;
        trainer.save(&ckpt, &layout, &meta)?;
        learning_curve(log, &curve_path)
    };
    let mut this_run = 0;
    let mut last: Option<UpdateStats> = None;
    while trainer.global_step() < ppo.total_steps {
        let stats = match &mut source {
            Rollouts::Local(env) => trainer.update(env.as_mut())?,
            Rollouts::External { weights } => {
                match external_update(&mut trainer, weights, &layout, &meta, args.num_envs)? {
                    Some(stats) => stats,
                    None => {
                        say(format!(
                            "stdin closed at update {}: stopping",
                            trainer.updates_done()
                        ));
                        break;
                    }
                }
            }
        };
        log.push_str(&csv_row(&stats));
        bar.set_position(stats.global_step.min(ppo.total_steps));
        let mut msg = format!("{:.0} steps/s", stats.timing.steps_per_s);
        let _ = write!(msg, ", reward/step {:.3}", stats.step_reward);
        if let Some(t) = stats.step_reward_terms {
            let _ = write!(msg, " (tracking {:.3})", t[0]);
        }
        bar.set_message(msg);
        this_run += 1;
        let stop = args.stop_after.is_some_and(|n| this_run >= n);
        if trainer.updates_done() % args.checkpoint_every.max(1) == 0 || stop {
            save(&trainer, &log)?;
        }
        last = Some(stats);
        if stop {
            break;
        }
    }
    save(&trainer, &log)?;
    bar.finish_and_clear();
    if let Some(s) = last {
        say(format!(
            "update {}: {} env steps, {} episodes, mean return {}, {:.0} env steps/s",
            s.update,
            s.global_step,
            s.episodes,
            s.mean_return.map_or("-".into(), |r| format!("{r:.2}")),
            s.timing.steps_per_s
        ));
    }
    say(format!(
        "wrote {} ({}), log.csv, learning_curve.png, run.json",
        ckpt.display(),
        if trainer.global_step() >= ppo.total_steps {
            "final"
        } else {
            "resume with --resume"
        }
    ));
    Ok(ExitCode::SUCCESS)
}

/// Where an update's rollout comes from.
enum Rollouts {
    /// This process's envs.
    Local(Box<VecEnv>),
    /// Workers in other processes (`--external-rollouts`), which load the run's state from
    /// `weights`.
    External { weights: PathBuf },
}

/// A request for the next update's rollout parts, one JSON line on stdout.
#[derive(Debug, Serialize, Deserialize)]
pub(crate) struct RolloutRequest {
    /// The update the parts are for.
    pub(crate) update: u64,
    /// The run's state, for the workers to load.
    pub(crate) weights: PathBuf,
}

/// The driver's answer, one JSON line on stdin.
#[derive(Debug, Deserialize)]
struct RolloutReply {
    /// The workers' part files, in worker order.
    parts: Vec<PathBuf>,
}

/// One update from external workers: the state to `weights`, a request on stdout, the
/// parts' paths from stdin. `None` when stdin is closed (the driver stopped). The timings
/// are the learner's wall clock: waiting for the parts (transport included) and the epochs.
fn external_update(
    trainer: &mut Trainer,
    weights: &Path,
    layout: &str,
    meta: &serde_json::Value,
    num_envs: usize,
) -> Result<Option<UpdateStats>> {
    use std::io::{BufRead, Write};
    let start = std::time::Instant::now();
    trainer.save(weights, layout, meta)?;
    let request = RolloutRequest {
        update: trainer.updates_done(),
        weights: weights.to_path_buf(),
    };
    let mut stdout = std::io::stdout().lock();
    writeln!(stdout, "{}", serde_json::to_string(&request)?)?;
    stdout.flush()?;
    let mut line = String::new();
    if std::io::stdin().lock().read_line(&mut line)? == 0 {
        return Ok(None);
    }
    let reply: RolloutReply = serde_json::from_str(&line).with_context(|| {
        format!("--external-rollouts: expected {{\"parts\": [PATH, ...]}} on stdin, got {line:?}")
    })?;
    let parts = reply
        .parts
        .iter()
        .map(|p| {
            let bytes = std::fs::read(p)
                .with_context(|| format!("cannot read the part {}", p.display()))?;
            Ok(RolloutPart::from_bytes(&bytes, &p.display().to_string())?)
        })
        .collect::<Result<Vec<_>>>()?;
    let envs: usize = parts.iter().map(RolloutPart::num_envs).sum();
    if envs != num_envs {
        bail!(
            "the workers' parts hold {envs} envs, the run has --num-envs {num_envs}: give the workers {num_envs} envs in all"
        );
    }
    let waited = start.elapsed().as_secs_f64();
    let mut stats = trainer.update_from_parts(&parts)?;
    let batch = parts.iter().map(RolloutPart::env_steps).sum::<usize>() as f64;
    let t = &mut stats.timing;
    t.rollout_s = waited;
    t.rollout_steps_per_s = batch / waited;
    t.steps_per_s = batch / (waited + t.optimise_s);
    Ok(Some(stats))
}
