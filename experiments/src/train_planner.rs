//! `gapsim train-planner`: PlanTF imitation training on a suite's logs, with progress bars,
//! a per-epoch CSV log, a loss-curve PNG and atomic checkpoints that resume exactly.

use crate::chart::{line_chart, Line};
use crate::simulate::load_scenarios;
use anyhow::{bail, Context, Result};
use clap::Args;
use gapsim_env::scenario::write_atomic_bytes;
use gapsim_planner::checkpoint::WeightsFile;
use gapsim_planner::features::PerturbationMode;
use gapsim_planner::train::{
    split_scenarios, Dataset, EpochStats, EvalStats, TrainConfig, Trainer,
};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

/// Arguments of `gapsim train-planner`.
#[derive(Args)]
pub struct TrainPlannerArgs {
    /// Training suite: a suite name (synth-train, ...) or a suite file; a fraction of its
    /// scenarios is held out for validation (--config val_fraction).
    #[arg(long, default_value = "synth-train")]
    suite: String,
    /// Scenarios per type when the suite is synth-train (80: 1,120 scenarios; data matter
    /// more than epochs, docs/plantf.md).
    #[arg(long, default_value_t = 80)]
    per_type: usize,
    /// Seed of the suite when it is given by name.
    #[arg(long, default_value_t = 1)]
    suite_seed: u64,
    /// Preset: small (CPU, under 30 min on 2 cores) or paper (the paper's schedule, a GPU).
    #[arg(long, default_value = "small")]
    preset: String,
    /// Training config from a JSON file (fields of `TrainConfig`, nested `model`,
    /// `features`, `augmentation`; missing ones keep the preset's), before the flags below.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Epochs (overrides the preset).
    #[arg(long)]
    epochs: Option<usize>,
    /// Batch size (overrides the preset).
    #[arg(long)]
    batch_size: Option<usize>,
    /// Ego state scalars given to the network: 3 (x, y, yaw) to 6 (+ v, a, steering).
    #[arg(long)]
    state_channel: Option<i64>,
    /// Encode the ego state with an MLP instead of the state attention dropout encoder.
    #[arg(long)]
    no_sde: bool,
    /// State dropout rate of the SDE.
    #[arg(long)]
    state_dropout: Option<f64>,
    /// Feed the ego's history to the history encoder.
    #[arg(long)]
    ego_history: bool,
    /// State perturbation: renormalize (PlanTF: perturb and re-normalise the sample to the
    /// perturbed pose), no-renormalize (perturb the current state only) or off.
    #[arg(long)]
    augmentation: Option<String>,
    /// Training seed (weights, split, shuffles, augmentation).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// cpu, or cuda (the first GPU when there is one, else the CPU).
    #[arg(long, default_value = "cpu")]
    device: String,
    /// Output folder: checkpoint.safetensors, log.csv, loss_curve.png, config.json.
    #[arg(long, default_value = "out/planner")]
    out: PathBuf,
    /// Continue the run in --out from its checkpoint (same results as an uninterrupted run).
    #[arg(long)]
    resume: bool,
    /// libtorch threads (default: libtorch's choice, one per core; 1 is faster on a busy
    /// machine).
    #[arg(long)]
    torch_threads: Option<i32>,
    /// Stop (with a checkpoint) after this many epochs of this invocation.
    #[arg(long)]
    stop_after: Option<usize>,
}

/// Merges the JSON object `patch` into `base` (objects field by field).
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

fn config_from_args(args: &TrainPlannerArgs) -> Result<TrainConfig> {
    let mut config = TrainConfig::preset(&args.preset).with_context(|| {
        format!(
            "unknown --preset '{}': expected small or paper",
            args.preset
        )
    })?;
    if let Some(path) = &args.config {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("--config: cannot read {}", path.display()))?;
        let patch: serde_json::Value = serde_json::from_str(&text)
            .with_context(|| format!("--config {}: not JSON", path.display()))?;
        let mut value = serde_json::to_value(&config)?;
        merge(&mut value, patch);
        config = serde_json::from_value(value)
            .with_context(|| format!("--config {}: not a training config", path.display()))?;
    }
    if let Some(e) = args.epochs {
        config.epochs = e;
    }
    if let Some(b) = args.batch_size {
        config.batch_size = b;
    }
    if let Some(c) = args.state_channel {
        config.model.state_channel = c;
    }
    if args.no_sde {
        config.model.state_attn_encoder = false;
    }
    if let Some(r) = args.state_dropout {
        config.model.state_dropout = r;
    }
    if args.ego_history {
        config.model.use_ego_history = true;
    }
    if let Some(mode) = &args.augmentation {
        config.augmentation.mode = match mode.as_str() {
            "renormalize" => PerturbationMode::Renormalize,
            "no-renormalize" => PerturbationMode::NoRenormalize,
            "off" => PerturbationMode::Off,
            other => bail!(
                "unknown --augmentation '{other}': expected renormalize, no-renormalize or off"
            ),
        };
    }
    config.seed = args.seed;
    config.validate().context("training config")?;
    Ok(config)
}

const CSV_HEADER: &str = "epoch,step,lr,loss,ego_reg,ego_cls,agent_reg,grad_norm,perturbed,samples_per_s,val_loss,val_min_ade,val_min_fde,val_miss_rate\n";

fn csv_row(e: &EpochStats, v: &Option<EvalStats>) -> String {
    let val = match v {
        Some(v) => format!("{},{},{},{}", v.loss, v.min_ade, v.min_fde, v.miss_rate),
        None => ",,,".into(),
    };
    format!(
        "{},{},{},{},{},{},{},{},{},{:.1},{val}\n",
        e.epoch,
        e.step,
        e.lr,
        e.loss,
        e.ego_reg,
        e.ego_cls,
        e.agent_reg,
        e.grad_norm,
        e.perturbed,
        e.samples_per_s
    )
}

fn loss_curve(history: &[(EpochStats, Option<EvalStats>)], path: &Path) -> Result<()> {
    let train: Vec<(f64, f64)> = history
        .iter()
        .map(|(e, _)| (e.epoch as f64 + 1.0, e.loss))
        .collect();
    let val: Vec<(f64, f64)> = history
        .iter()
        .filter_map(|(e, v)| v.map(|v| (e.epoch as f64 + 1.0, v.loss)))
        .collect();
    let ade: Vec<(f64, f64)> = history
        .iter()
        .filter_map(|(e, v)| v.map(|v| (e.epoch as f64 + 1.0, v.min_ade)))
        .collect();
    line_chart(
        path,
        "PlanTF imitation training",
        "epoch",
        "loss / minADE [m]",
        &[
            Line {
                label: "training loss".into(),
                points: train,
            },
            Line {
                label: "validation loss".into(),
                points: val,
            },
            Line {
                label: "validation minADE [m]".into(),
                points: ade,
            },
        ],
    )
}

/// `gapsim train-planner`.
pub fn train_planner(args: TrainPlannerArgs) -> Result<ExitCode> {
    let device = match args.device.as_str() {
        "cpu" => tch::Device::Cpu,
        "cuda" => tch::Device::cuda_if_available(),
        other => bail!("unknown --device '{other}': expected cpu or cuda"),
    };
    if let Some(t) = args.torch_threads {
        tch::set_num_threads(t);
    }
    let ckpt = args.out.join("checkpoint.safetensors");
    let config_path = args.out.join("config.json");
    let mut trainer = if args.resume {
        let file =
            WeightsFile::read(&ckpt).with_context(|| format!("--resume: {}", ckpt.display()))?;
        let trainer = Trainer::resume(&file, device)?;
        let stored = &trainer.state().config;
        let asked = config_from_args(&args)?;
        if *stored != asked {
            bail!(
                "--resume: the arguments give another training config than the run in {} (stored: {}); resume with the same arguments",
                args.out.display(),
                serde_json::to_string(stored)?
            );
        }
        eprintln!(
            "resuming {} after epoch {}",
            args.out.display(),
            trainer.state().epochs_done
        );
        trainer
    } else {
        if ckpt.exists() {
            bail!(
                "{} already holds a run: pass --resume to continue it, or choose another --out",
                args.out.display()
            );
        }
        let config = config_from_args(&args)?;
        std::fs::create_dir_all(&args.out)
            .with_context(|| format!("cannot create {}", args.out.display()))?;
        write_atomic_bytes(
            &config_path,
            serde_json::to_string_pretty(&config)?.as_bytes(),
        )?;
        Trainer::new(config, device)?
    };
    let config = trainer.state().config.clone();

    let (suite_name, scenarios) =
        load_scenarios(&args.suite, args.suite_seed, Some(args.per_type))?;
    if scenarios.is_empty() {
        bail!("{suite_name}: no scenarios");
    }
    let (train_s, val_s) = split_scenarios(&scenarios, config.val_fraction, config.seed);
    let t0 = Instant::now();
    let train = Dataset::from_scenarios(&train_s, &config.features, config.sample_every)?;
    let val = Dataset::from_scenarios(&val_s, &config.features, config.sample_every)?;
    println!(
        "training PlanTF ({} parameters; state{}{}{}) on {suite_name}: {} samples from {} scenarios, {} validation samples from {} ({:.1} s to build), {} epochs of batch {}, {} preset, seed {}, {device:?}",
        trainer.model().num_parameters(),
        config.model.state_channel,
        if config.model.state_attn_encoder { " + SDE" } else { "" },
        if config.model.use_ego_history { " + ego history" } else { "" },
        train.len(),
        train.scenarios(),
        val.len(),
        val.scenarios(),
        t0.elapsed().as_secs_f64(),
        config.epochs,
        config.batch_size,
        args.preset,
        config.seed
    );
    let mut log = String::from(CSV_HEADER);
    for (e, v) in &trainer.state().history {
        log.push_str(&csv_row(e, v));
    }
    let mut this_run = 0;
    while trainer.state().epochs_done < config.epochs {
        let epoch = trainer.state().epochs_done;
        let bar = ProgressBar::new(1);
        bar.set_style(
            ProgressStyle::with_template(&format!(
                "epoch {}/{} [{{bar:40}}] {{pos}}/{{len}} steps ({{elapsed}}, eta {{eta}}) {{msg}}",
                epoch + 1,
                config.epochs
            ))
            .context("progress template")?
            .progress_chars("=> "),
        );
        let stats = trainer.train_epoch(&train, &mut |step, steps, loss| {
            bar.set_length(steps as u64);
            bar.set_position(step as u64);
            bar.set_message(format!("loss {loss:.3}"));
        })?;
        bar.finish_and_clear();
        let eval = if val.is_empty() {
            None
        } else {
            Some(trainer.evaluate(&val)?)
        };
        trainer.record(stats, eval);
        log.push_str(&csv_row(&stats, &eval));
        trainer.save(&ckpt)?;
        write_atomic_bytes(&args.out.join("log.csv"), log.as_bytes())?;
        loss_curve(&trainer.state().history, &args.out.join("loss_curve.png"))?;
        match eval {
            Some(v) => println!(
                "epoch {}: loss {:.3} (reg {:.3}, cls {:.3}, agents {:.3}), lr {:.2e}, {:.0} samples/s; validation loss {:.3}, minADE {:.2} m, minFDE {:.2} m, miss rate {:.1} %",
                epoch + 1, stats.loss, stats.ego_reg, stats.ego_cls, stats.agent_reg, stats.lr, stats.samples_per_s,
                v.loss, v.min_ade, v.min_fde, 100.0 * v.miss_rate
            ),
            None => println!("epoch {}: loss {:.3}, lr {:.2e}", epoch + 1, stats.loss, stats.lr),
        }
        this_run += 1;
        if args.stop_after.is_some_and(|n| this_run >= n) {
            break;
        }
    }
    if this_run == 0 {
        // nothing left to train (--resume of a finished run): the log and the chart are
        // written again from the checkpoint's history
        write_atomic_bytes(&args.out.join("log.csv"), log.as_bytes())?;
        loss_curve(&trainer.state().history, &args.out.join("loss_curve.png"))?;
    }
    println!(
        "wrote {} ({}), log.csv, loss_curve.png; plan with --planner plantf:{}",
        ckpt.display(),
        if trainer.state().epochs_done >= config.epochs {
            "final"
        } else {
            "resume with --resume"
        },
        ckpt.display()
    );
    Ok(ExitCode::SUCCESS)
}
