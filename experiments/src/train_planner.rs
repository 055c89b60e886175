//! `gapsim train-planner`: PlanTF imitation training on a suite's logs, with progress bars,
//! a per-epoch CSV log, a loss-curve PNG and atomic checkpoints that resume exactly.

use crate::chart::{line_chart, Line};
use crate::specs::{PlannerSpec, TrackerSpec};
use crate::suite_run::{load_scenarios, run_suite};
use anyhow::{bail, Context, Result};
use clap::Args;
use gapsim_env::dynamics::VehicleModel;
use gapsim_env::scenario::{write_atomic_bytes, Scenario};
use gapsim_env::sim::run_batch_lockstep;
use gapsim_env::sim::SimMode;
use gapsim_planner::checkpoint::WeightsFile;
use gapsim_planner::features::PerturbationMode;
use gapsim_planner::train::dagger::{
    dagger_jobs, replace_rng, takeover_samples, DaggerConfig, Takeovers,
};
use gapsim_planner::train::stream::{generate_jobs, validation_jobs, EpochStream, StreamConfig};
use gapsim_planner::train::{
    split_scenarios, Dataset, EpochStats, EvalStats, TrainConfig, Trainer,
};
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use std::collections::HashSet;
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
    /// Re-plan the first N ego target poses of a perturbed sample as a drivable path from
    /// the perturbed state to the expert's pose at step N (0: the expert's future
    /// unchanged, planTF's; 20 = 2 s).
    #[arg(long)]
    refine_steps: Option<usize>,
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
    /// Train on fresh scenarios every epoch (--per-type of each type, generated one epoch
    /// ahead while the current one trains, never a scenario of synth-test14-random or
    /// synth-val14) instead of passes over --suite.
    #[arg(long)]
    stream: bool,
    /// Threads generating the next epoch of a streamed run.
    #[arg(long, default_value_t = 1)]
    stream_threads: usize,
    /// Validation scenarios of each type of a streamed run (generated once).
    #[arg(long, default_value_t = 8)]
    stream_val_per_type: usize,
    /// Every this many epochs (and after the last), run the network behind LQR on
    /// validation scenarios in closed loop and record its NR-CLS (0: never).
    #[arg(long, default_value_t = 0)]
    eval_every: usize,
    /// Validation scenarios of each type in that closed-loop evaluation.
    #[arg(long, default_value_t = 4)]
    eval_per_type: usize,
    /// DAgger with the generator's expert (streamed runs): from epoch --dagger-from on, the
    /// network drives fresh scenarios behind LQR, the expert takes over every
    /// --dagger-every iterations, and its answers replace as many of the epoch's samples.
    #[arg(long)]
    dagger: bool,
    /// The first epoch (1-based) trained with takeover samples.
    #[arg(long, default_value_t = 3)]
    dagger_from: usize,
    /// Scenarios of each type driven per DAgger epoch.
    #[arg(long, default_value_t = 20)]
    dagger_per_type: usize,
    /// Iterations between two takeovers of a drive.
    #[arg(long, default_value_t = 10)]
    dagger_every: usize,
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
    if let Some(n) = args.refine_steps {
        config.augmentation.refine_steps = n;
    }
    if args.stream {
        config.stream = Some(StreamConfig {
            per_type: args.per_type,
            val_per_type: args.stream_val_per_type,
            threads: args.stream_threads,
        });
    }
    if args.dagger {
        if !args.stream {
            bail!("--dagger needs --stream: the takeover samples take the place of some of each epoch's fresh samples");
        }
        if args.dagger_from < 2 || args.dagger_from > config.epochs {
            bail!(
                "--dagger-from {}: expected 2 to {} (--epochs; epoch 1 trains the network that first drives)",
                args.dagger_from,
                config.epochs
            );
        }
        config.dagger = Some(DaggerConfig {
            from_epoch: args.dagger_from.saturating_sub(1),
            per_type: args.dagger_per_type,
            every: args.dagger_every,
        });
    }
    config.seed = args.seed;
    config.validate().context("training config")?;
    Ok(config)
}

const CSV_HEADER: &str = "epoch,step,samples,lr,loss,ego_reg,ego_cls,agent_reg,grad_norm,perturbed,samples_per_s,build_s,takeovers,val_loss,val_min_ade,val_min_fde,val_miss_rate,val_nr_cls\n";

fn csv_row(e: &EpochStats, v: &Option<EvalStats>, samples_seen: usize) -> String {
    let val = match v {
        Some(v) => format!(
            "{},{},{},{},{}",
            v.loss,
            v.min_ade,
            v.min_fde,
            v.miss_rate,
            v.nr_cls.map_or(String::new(), |s| s.to_string())
        ),
        None => ",,,,".into(),
    };
    format!(
        "{},{},{samples_seen},{},{},{},{},{},{},{},{:.1},{:.1},{},{val}\n",
        e.epoch,
        e.step,
        e.lr,
        e.loss,
        e.ego_reg,
        e.ego_cls,
        e.agent_reg,
        e.grad_norm,
        e.perturbed,
        e.samples_per_s,
        e.build_s,
        e.takeovers
    )
}

/// The CSV log of a run's history (samples seen counted from the epochs' sizes).
fn csv_log(history: &[(EpochStats, Option<EvalStats>)]) -> String {
    let mut log = String::from(CSV_HEADER);
    let mut seen = 0;
    for (e, v) in history {
        seen += e.samples;
        log.push_str(&csv_row(e, v, seen));
    }
    log
}

/// The learning curve against samples seen: validation minADE, and the closed-loop NR-CLS
/// where it was measured.
fn learning_curve(history: &[(EpochStats, Option<EvalStats>)], out: &Path) -> Result<()> {
    let mut seen = 0.0;
    let mut ade = Vec::new();
    let mut cls = Vec::new();
    for (e, v) in history {
        seen += e.samples as f64;
        if let Some(v) = v {
            ade.push((seen, v.min_ade));
            if let Some(s) = v.nr_cls {
                cls.push((seen, s));
            }
        }
    }
    if ade.is_empty() {
        return Ok(());
    }
    line_chart(
        &out.join("learning_curve_min_ade.png"),
        "PlanTF: validation minADE",
        "training samples seen",
        "minADE [m]",
        &[Line {
            label: "validation minADE [m]".into(),
            points: ade,
        }],
    )?;
    if !cls.is_empty() {
        line_chart(
            &out.join("learning_curve_nr_cls.png"),
            "PlanTF + LQR: closed-loop NR-CLS on validation scenarios",
            "training samples seen",
            "NR-CLS",
            &[Line {
                label: "NR-CLS".into(),
                points: cls,
            }],
        )?;
    }
    Ok(())
}

/// What DAgger did in an epoch.
struct DaggerEpoch {
    drives: usize,
    failed: usize,
    /// The counts (its samples moved into the epoch's data).
    takeovers: Takeovers,
    /// The takeover samples made.
    samples: usize,
    /// How many of the epoch's samples they replaced (all of them unless they outnumber
    /// the epoch's).
    replaced: usize,
    seconds: f64,
}

/// DAgger's part of `epoch`: the checkpoint at `ckpt` drives the epoch's DAgger scenarios
/// behind LQR (non-reactive agents, batched), and the expert's takeovers replace as many
/// of `data`'s samples. `reserved` are the seeds never driven (the evaluation suites').
fn dagger_epoch(
    ckpt: &Path,
    config: &TrainConfig,
    dagger: &DaggerConfig,
    epoch: usize,
    reserved: &HashSet<u64>,
    data: &mut Dataset,
) -> Result<DaggerEpoch> {
    let start = Instant::now();
    let jobs = dagger_jobs(config.seed, epoch, dagger.per_type, reserved);
    let scenarios = generate_jobs(&jobs)?;
    let planner = PlannerSpec::parse(&format!("plantf:{}", ckpt.display()))?;
    let mut batched = planner
        .batch_planner()?
        .context("a PlanTF checkpoint plans batched")?;
    let tracker = TrackerSpec::parse("lqr")?;
    let model = VehicleModel::from_name("kinematic").context("kinematic model")?;
    drop(tracker.build(&model)?);
    let bar = ProgressBar::new(scenarios.len() as u64);
    bar.set_style(
        ProgressStyle::with_template(&format!(
            "epoch {} DAgger drives [{{bar:40}}] {{pos}}/{{len}} scenarios ({{elapsed}}, eta {{eta}})",
            epoch + 1
        ))
        .context("progress template")?
        .progress_chars("=> "),
    );
    let drives = run_batch_lockstep(
        &scenarios,
        SimMode::ClosedLoopNonReactive,
        batched.as_mut(),
        &|| {
            tracker
                .build(&model)
                .expect("LQR was built once above for the same model")
        },
        &|_, h| (h.first_frame, h.ego.clone()),
        &|done, _| bar.set_position(done as u64),
    );
    bar.finish_and_clear();
    let failed = drives.iter().filter(|d| d.is_err()).count();
    let takeovers: Vec<Takeovers> = scenarios
        .par_iter()
        .zip(&drives)
        .filter_map(|(s, d)| d.as_ref().ok().map(|(first, ego)| (s, *first, ego)))
        .map(|(s, first, ego)| takeover_samples(s, first, ego, dagger.every, &config.features))
        .collect::<Result<_, _>>()?;
    let mut all = Takeovers::default();
    for t in takeovers {
        all.merge(t);
    }
    let samples = all.samples.len();
    let replaced = data.replace_some(
        std::mem::take(&mut all.samples),
        &mut replace_rng(config.seed, epoch),
    );
    Ok(DaggerEpoch {
        drives: scenarios.len(),
        failed,
        takeovers: all,
        samples,
        replaced,
        seconds: start.elapsed().as_secs_f64(),
    })
}

/// NR-CLS [0, 100] of the checkpoint at `ckpt` behind LQR on `scenarios`.
fn closed_loop(ckpt: &Path, scenarios: &[Scenario]) -> Result<f64> {
    let planner = PlannerSpec::parse(&format!("plantf:{}", ckpt.display()))?;
    let tracker = TrackerSpec::parse("lqr")?;
    let model = VehicleModel::from_name("kinematic").context("kinematic model")?;
    let run = run_suite(
        scenarios,
        &planner,
        &tracker,
        &model,
        SimMode::ClosedLoopNonReactive,
        "closed-loop validation",
        None,
    )?;
    Ok(run.final_score)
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

/// log.csv, loss_curve.png and the learning curves of the run so far.
fn write_outputs(trainer: &Trainer, out: &Path) -> Result<()> {
    let history = &trainer.state().history;
    write_atomic_bytes(&out.join("log.csv"), csv_log(history).as_bytes())?;
    loss_curve(history, &out.join("loss_curve.png"))?;
    learning_curve(history, out)
}

/// The first `n` scenarios of each type among `scenarios` (in their order).
fn first_of_each_type(scenarios: &[&Scenario], n: usize) -> Vec<Scenario> {
    let mut count = std::collections::HashMap::new();
    scenarios
        .iter()
        .filter(|s| {
            let c = count.entry(s.scenario_type).or_insert(0usize);
            *c += 1;
            *c <= n
        })
        .map(|s| (*s).clone())
        .collect()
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

    let t0 = Instant::now();
    // the training data: one suite split into training and validation scenarios, or a
    // stream of fresh scenarios per epoch with a fixed validation set
    let (source, mut fixed, mut stream, val, eval_scenarios) = match &config.stream {
        Some(sc) => {
            let stream = EpochStream::new(
                config.seed,
                sc.clone(),
                config.features.clone(),
                config.sample_every,
            )?;
            let val = stream.validation()?;
            let eval = if args.eval_every > 0 {
                generate_jobs(&validation_jobs(
                    config.seed,
                    args.eval_per_type.min(sc.val_per_type),
                    stream.reserved(),
                ))?
            } else {
                Vec::new()
            };
            let source = format!("a stream of {} fresh scenarios per epoch", 14 * sc.per_type);
            (source, None, Some(stream), val, eval)
        }
        None => {
            let (suite_name, scenarios) =
                load_scenarios(&args.suite, args.suite_seed, Some(args.per_type))?;
            if scenarios.is_empty() {
                bail!("{suite_name}: no scenarios");
            }
            let (train_s, val_s) = split_scenarios(&scenarios, config.val_fraction, config.seed);
            let train = Dataset::from_scenarios(&train_s, &config.features, config.sample_every)?;
            let val = Dataset::from_scenarios(&val_s, &config.features, config.sample_every)?;
            let eval = first_of_each_type(&val_s, args.eval_per_type);
            let source = format!("{suite_name} ({} training scenarios)", train.scenarios());
            (source, Some(train), None, val, eval)
        }
    };
    println!(
        "training PlanTF ({} parameters; state{}{}{}) on {source}, {} validation samples from {} scenarios ({:.1} s to build), {} epochs of batch {}, {} preset, seed {}, {device:?}",
        trainer.model().num_parameters(),
        config.model.state_channel,
        if config.model.state_attn_encoder { " + SDE" } else { "" },
        if config.model.use_ego_history { " + ego history" } else { "" },
        val.len(),
        val.scenarios(),
        t0.elapsed().as_secs_f64(),
        config.epochs,
        config.batch_size,
        args.preset,
        config.seed
    );
    let mut this_run = 0;
    while trainer.state().epochs_done < config.epochs {
        let epoch = trainer.state().epochs_done;
        let last = epoch + 1 == config.epochs;
        let mut streamed = match stream.as_mut() {
            Some(st) => Some(st.take(epoch, !last && args.stop_after != Some(this_run + 1))?),
            None => None,
        };
        let mut replaced = 0;
        if let (Some(d), Some(e), Some(st)) = (&config.dagger, streamed.as_mut(), stream.as_ref()) {
            if epoch >= d.from_epoch {
                let done = dagger_epoch(&ckpt, &config, d, epoch, st.reserved(), &mut e.data)?;
                let t = &done.takeovers;
                println!(
                    "epoch {}: DAgger drove {} scenarios ({} failed) in {:.0} s: {} takeover samples ({} unclean takeovers left out: {} touching an agent, {} off the drivable area, {} of them already at the takeover) in the place of {} of the epoch's {} samples",
                    epoch + 1,
                    done.drives,
                    done.failed,
                    done.seconds,
                    done.samples,
                    t.unclean(),
                    t.unclean_agent,
                    t.unclean_off_road,
                    t.unclean_at_once,
                    done.replaced,
                    e.data.len()
                );
                replaced = done.replaced;
            }
        }
        let train: &Dataset = match (&streamed, &mut fixed) {
            (Some(e), _) => &e.data,
            (None, Some(d)) => d,
            (None, None) => unreachable!("a run has a suite or a stream"),
        };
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
        let mut stats = trainer.train_epoch(train, &mut |step, steps, loss| {
            bar.set_length(steps as u64);
            bar.set_position(step as u64);
            bar.set_message(format!("loss {loss:.3}"));
        })?;
        bar.finish_and_clear();
        stats.build_s = streamed.as_ref().map_or(0.0, |e| e.build_s);
        stats.takeovers = replaced;
        let eval = if val.is_empty() {
            None
        } else {
            Some(trainer.evaluate(&val)?)
        };
        trainer.record(stats, eval);
        trainer.save(&ckpt)?;
        if args.eval_every > 0
            && !eval_scenarios.is_empty()
            && ((epoch + 1).is_multiple_of(args.eval_every) || last)
        {
            let score = closed_loop(&ckpt, &eval_scenarios)?;
            trainer.record_closed_loop(score);
            trainer.save(&ckpt)?;
            println!(
                "epoch {}: closed-loop NR-CLS {score:.2} behind LQR on {} validation scenarios",
                epoch + 1,
                eval_scenarios.len()
            );
        }
        write_outputs(&trainer, &args.out)?;
        match eval {
            Some(v) => println!(
                "epoch {}: loss {:.3} (reg {:.3}, cls {:.3}, agents {:.3}), lr {:.2e}, {:.0} samples/s{}; validation loss {:.3}, minADE {:.2} m, minFDE {:.2} m, miss rate {:.1} %",
                epoch + 1, stats.loss, stats.ego_reg, stats.ego_cls, stats.agent_reg, stats.lr, stats.samples_per_s,
                if streamed.is_some() { format!(" ({} fresh samples, built in {:.0} s beside training)", stats.samples, stats.build_s) } else { String::new() },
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
        // nothing left to train (--resume of a finished run): the log and the charts are
        // written again from the checkpoint's history
        write_outputs(&trainer, &args.out)?;
    }
    println!(
        "wrote {} ({}), log.csv, loss_curve.png, learning curves; plan with --planner plantf:{}",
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
