//! Imitation training of PlanTF on gapsim's scenario logs (spec section 4, "Training"):
//! AdamW with planTF's weight-decay groups, warm-up + cosine schedule, gradient clipping,
//! the state perturbation + re-normalisation augmentation, validation minADE / minFDE /
//! miss rate, and checkpoints that resume exactly at an epoch boundary.
//!
//! Determinism: epoch `e` shuffles with stream `e` of a ChaCha8 RNG seeded with the
//! config's seed, augments sample `i` of it with stream `(e << 32) | i`, and seeds torch's
//! generator (dropout, drop path, state dropout) with `seed + e`; the initial weights come
//! from `tch::manual_seed(seed)`. An epoch is therefore a function of the seed, the epoch
//! index and the trainer's state (weights, AdamW moments, step), which a checkpoint holds
//! (on the CPU with the same thread count).

pub mod dagger;
pub mod optim;
pub mod stream;

use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use tch::{nn::VarStore, Device, Tensor};

use gapsim_env::scenario::Scenario;

use crate::checkpoint::{PlanTfHeader, WeightsFile, OPTIM_M, OPTIM_V};
use crate::config::PlanTfConfig;
use crate::error::PlannerError;
use crate::features::{
    collate, training_frames, AugmentConfig, Augmenter, FeatureBuilder, FeatureConfig,
    SceneFeatures,
};
use crate::model::{loss, PlanTf};
use gapsim_optim::AdamW;
use optim::{decays, warmup_cosine, EPS};

/// Training hyper-parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    /// The network.
    pub model: PlanTfConfig,
    /// The features.
    pub features: FeatureConfig,
    /// The state perturbation.
    pub augmentation: AugmentConfig,
    /// Passes over the training samples.
    pub epochs: usize,
    /// Samples per optimiser step.
    pub batch_size: usize,
    /// Peak learning rate.
    pub lr: f64,
    /// Final learning rate of the cosine.
    pub min_lr: f64,
    /// AdamW weight decay (weights of Linear, Conv and attention layers only).
    pub weight_decay: f64,
    /// Epochs of linear warm-up.
    pub warmup_epochs: usize,
    /// Global gradient-norm clip.
    pub grad_clip: f64,
    /// Frames between two samples of a scenario log (10 Hz logs: 5 is every 0.5 s).
    pub sample_every: usize,
    /// Fraction of the scenarios held out for validation.
    pub val_fraction: f64,
    /// Seed of the initial weights, the split, the shuffles and the augmentation.
    pub seed: u64,
    /// Train on freshly generated scenarios every epoch ([`stream`]) instead of a suite.
    pub stream: Option<stream::StreamConfig>,
    /// Takeover samples of the generator's expert in the epochs of a streamed run
    /// ([`dagger`]).
    pub dagger: Option<dagger::DaggerConfig>,
}

/// Largest `batch_size` (the presets use 32 and 128; one batch's activations and
/// gradients live in memory together, so a typo cannot ask for the whole data set at once).
pub const MAX_TRAIN_BATCH: usize = 1024;

impl Default for TrainConfig {
    fn default() -> Self {
        Self::small()
    }
}

impl TrainConfig {
    /// The paper's schedule for a GPU: the released network, 25 epochs of batch 128,
    /// AdamW lr 1e-3, weight decay 1e-4, 3 warm-up epochs, cosine to 1e-6, clip 5.
    pub fn paper() -> Self {
        Self {
            model: PlanTfConfig::paper(),
            features: FeatureConfig::default(),
            augmentation: AugmentConfig::default(),
            epochs: 25,
            batch_size: 128,
            lr: 1e-3,
            min_lr: 1e-6,
            weight_decay: 1e-4,
            warmup_epochs: 3,
            grad_clip: 5.0,
            sample_every: 2,
            val_fraction: 0.1,
            seed: 0,
            stream: None,
            dagger: None,
        }
    }

    /// A preset that trains a useful planner on a 2-core CPU in under 30 minutes: the
    /// paper's architecture at half width with 2 fusion layers, a sample every
    /// second of each log, 8 epochs (with `train-planner`'s default suite of 1,120
    /// scenarios: 18,144 training samples; 28 minutes with both cores' libtorch threads).
    pub fn small() -> Self {
        Self {
            model: PlanTfConfig {
                dim: 64,
                encoder_depth: 2,
                num_heads: 4,
                drop_path: 0.1,
                ..PlanTfConfig::paper()
            },
            epochs: 8,
            batch_size: 32,
            warmup_epochs: 1,
            sample_every: 10,
            ..Self::paper()
        }
    }

    /// The preset of that name (`small`, `paper`).
    pub fn preset(name: &str) -> Option<Self> {
        match name {
            "small" => Some(Self::small()),
            "paper" => Some(Self::paper()),
            _ => None,
        }
    }

    /// Checks the values.
    pub fn validate(&self) -> Result<(), PlannerError> {
        self.model.validate()?;
        self.features.validate()?;
        let bad =
            |field: &'static str, problem: String| Err(PlannerError::Config { field, problem });
        if self.epochs == 0 {
            return bad("epochs", "must be at least 1".into());
        }
        if !(1..=MAX_TRAIN_BATCH).contains(&self.batch_size) {
            return bad(
                "batch_size",
                format!("is {}, expected 1 to {MAX_TRAIN_BATCH}", self.batch_size),
            );
        }
        let lr_ok =
            self.lr > 0.0 && self.lr.is_finite() && self.min_lr >= 0.0 && self.min_lr <= self.lr;
        if !lr_ok {
            return bad(
                "lr/min_lr",
                format!(
                    "need 0 <= min_lr <= lr, lr > 0; got {} / {}",
                    self.lr, self.min_lr
                ),
            );
        }
        let decay_ok = self.weight_decay >= 0.0 && self.grad_clip > 0.0;
        if !decay_ok {
            return bad(
                "weight_decay/grad_clip",
                "need weight_decay >= 0 and grad_clip > 0".into(),
            );
        }
        if let Some(stream) = &self.stream {
            stream.validate()?;
        }
        if let Some(dagger) = &self.dagger {
            if self.stream.is_none() {
                return bad(
                    "dagger",
                    "needs a streamed run (--stream): the takeover samples take the place of some of each epoch's fresh samples".into(),
                );
            }
            dagger.validate(self.epochs)?;
        }
        if self.sample_every == 0 {
            return bad("sample_every", "must be at least 1".into());
        }
        if !(0.0..1.0).contains(&self.val_fraction) {
            return bad(
                "val_fraction",
                format!("must be in [0, 1), got {}", self.val_fraction),
            );
        }
        if self.model.history_steps as usize != self.features.history_steps
            || self.model.future_steps as usize != self.features.future_steps
        {
            return bad(
                "features",
                format!(
                    "history/future steps {}/{} differ from the network's {}/{}",
                    self.features.history_steps,
                    self.features.future_steps,
                    self.model.history_steps,
                    self.model.future_steps
                ),
            );
        }
        let refine = self.augmentation.refine_steps;
        if refine > 0 && refine >= self.features.future_steps.saturating_sub(1) {
            return bad(
                "augmentation.refine_steps",
                format!(
                    "must be below future_steps - 1 = {} (the end state needs the step after), got {refine}",
                    self.features.future_steps.saturating_sub(1)
                ),
            );
        }
        Ok(())
    }
}

/// Training samples: scene features with targets, from scenario logs.
pub struct Dataset {
    samples: Vec<SceneFeatures>,
    scenarios: usize,
}

impl Dataset {
    /// Samples every `sample_every` frames of each scenario's log where a full ego future
    /// exists (scenarios in parallel; the order is the scenarios', then the frames').
    pub fn from_scenarios(
        scenarios: &[&Scenario],
        features: &FeatureConfig,
        sample_every: usize,
    ) -> Result<Self, PlannerError> {
        let per: Vec<Vec<SceneFeatures>> = scenarios
            .par_iter()
            .map(|s| {
                let mut builder = FeatureBuilder::new(s, features.clone())?;
                training_frames(s, features)
                    .step_by(sample_every.max(1))
                    .map(|f| builder.from_log(s, f))
                    .collect::<Result<Vec<_>, _>>()
            })
            .collect::<Result<_, _>>()?;
        Ok(Self {
            samples: per.into_iter().flatten().collect(),
            scenarios: scenarios.len(),
        })
    }

    /// Samples.
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    /// True without samples.
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// Scenarios the samples come from.
    pub fn scenarios(&self) -> usize {
        self.scenarios
    }

    /// The samples.
    pub fn samples(&self) -> &[SceneFeatures] {
        &self.samples
    }
}

/// Splits `scenarios` into training and validation scenarios (a seeded shuffle; at least
/// one validation scenario when the fraction is positive and there are two or more).
pub fn split_scenarios(
    scenarios: &[Scenario],
    val_fraction: f64,
    seed: u64,
) -> (Vec<&Scenario>, Vec<&Scenario>) {
    let mut order: Vec<usize> = (0..scenarios.len()).collect();
    order.shuffle(&mut ChaCha8Rng::seed_from_u64(seed ^ 0x5eed_5911));
    let mut n_val = (scenarios.len() as f64 * val_fraction).round() as usize;
    if val_fraction > 0.0 && scenarios.len() >= 2 {
        n_val = n_val.clamp(1, scenarios.len() - 1);
    }
    let (val, train) = order.split_at(n_val);
    let mut train: Vec<usize> = train.to_vec();
    let mut val: Vec<usize> = val.to_vec();
    train.sort_unstable();
    val.sort_unstable();
    (
        train.iter().map(|&i| &scenarios[i]).collect(),
        val.iter().map(|&i| &scenarios[i]).collect(),
    )
}

/// Means of one epoch of training.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct EpochStats {
    /// Epoch index (0-based).
    pub epoch: usize,
    /// Optimiser steps taken so far.
    pub step: u64,
    /// Learning rate at the epoch's last step.
    pub lr: f64,
    /// Total loss.
    pub loss: f64,
    /// Ego trajectory regression (smooth L1).
    pub ego_reg: f64,
    /// Mode classification (cross entropy).
    pub ego_cls: f64,
    /// Agent prediction (smooth L1).
    pub agent_reg: f64,
    /// Mean gradient norm before clipping.
    pub grad_norm: f64,
    /// Fraction of samples the augmentation perturbed.
    pub perturbed: f64,
    /// Samples per second.
    pub samples_per_s: f64,
    /// Samples of the epoch.
    #[serde(default)]
    pub samples: usize,
    /// Seconds the epoch's scenarios took to generate and sample (streamed runs, on the
    /// stream's own threads while the previous epoch trained).
    #[serde(default)]
    pub build_s: f64,
    /// Takeover samples among the epoch's samples (DAgger, [`dagger`]).
    #[serde(default)]
    pub takeovers: usize,
}

/// Validation means (eval mode).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct EvalStats {
    /// Total loss.
    pub loss: f64,
    /// Mean over samples of the best mode's average displacement error [m].
    pub min_ade: f64,
    /// Mean over samples of the best mode's final displacement error [m].
    pub min_fde: f64,
    /// Fraction of samples whose best final error exceeds 2 m.
    pub miss_rate: f64,
    /// Samples.
    pub samples: usize,
    /// Closed-loop NR-CLS [0, 100] of the network behind LQR on validation scenarios, where
    /// it was measured.
    #[serde(default)]
    pub nr_cls: Option<f64>,
}

/// What a checkpoint's header records of the run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainState {
    /// The configuration.
    pub config: TrainConfig,
    /// Epochs completed.
    pub epochs_done: usize,
    /// Optimiser steps taken.
    pub step: u64,
    /// Per-epoch statistics so far.
    pub history: Vec<(EpochStats, Option<EvalStats>)>,
}

/// The imitation trainer.
pub struct Trainer {
    state: TrainState,
    vs: VarStore,
    model: PlanTf,
    opt: AdamW,
}

impl Trainer {
    /// A fresh network (initial weights from `tch::manual_seed(config.seed)`) on `device`.
    pub fn new(config: TrainConfig, device: Device) -> Result<Self, PlannerError> {
        config.validate()?;
        tch::manual_seed(config.seed as i64);
        let vs = VarStore::new(device);
        let model = PlanTf::new(vs.root(), &config.model)?;
        let opt = AdamW::new(trainable(&vs), EPS)?.with_weight_decay(config.weight_decay, decays);
        Ok(Self {
            state: TrainState {
                config,
                epochs_done: 0,
                step: 0,
                history: Vec::new(),
            },
            vs,
            model,
            opt,
        })
    }

    /// Resumes the run saved in `file` on `device`.
    pub fn resume(file: &WeightsFile, device: Device) -> Result<Self, PlannerError> {
        let bad = |problem: String| PlannerError::File {
            path: file.path().to_path_buf(),
            problem,
        };
        let training = file.header().training.clone().ok_or_else(|| {
            bad("not a training checkpoint (no training state): cannot resume".into())
        })?;
        let state: TrainState = serde_json::from_value(training)
            .map_err(|e| bad(format!("invalid training state: {e}")))?;
        let mut trainer = Self::new(state.config.clone(), device)?;
        file.load_into(&trainer.vs)?;
        let tensors = file.tensors()?;
        let mut moments = Vec::new();
        for (name, _, _) in trainer.opt.moments() {
            let [m, v] = [OPTIM_M, OPTIM_V].map(|prefix| {
                let key = format!("{prefix}{name}");
                tensors
                    .get(&key)
                    .map(|t| t.shallow_clone())
                    .ok_or_else(|| bad(format!("tensor `{key}` is missing")))
            });
            moments.push((m?, v?));
        }
        trainer
            .opt
            .restore(state.step, &moments)
            .map_err(|e| bad(e.to_string()))?;
        trainer.state = state;
        Ok(trainer)
    }

    /// The run's state.
    pub fn state(&self) -> &TrainState {
        &self.state
    }

    /// The network.
    pub fn model(&self) -> &PlanTf {
        &self.model
    }

    /// The variables.
    pub fn var_store(&self) -> &VarStore {
        &self.vs
    }

    /// Writes the checkpoint (weights, AdamW state, header with the run's state) atomically.
    pub fn save(&self, path: &std::path::Path) -> Result<(), PlannerError> {
        let mut header = PlanTfHeader::new(
            self.state.config.model.clone(),
            self.state.config.features.clone(),
        );
        header.training =
            Some(
                serde_json::to_value(&self.state).map_err(|e| PlannerError::File {
                    path: path.to_path_buf(),
                    problem: format!("cannot encode the training state: {e}"),
                })?,
            );
        let extra: Vec<(String, Tensor)> = self
            .opt
            .moments()
            .flat_map(|(n, m, v)| {
                [
                    (format!("{OPTIM_M}{n}"), m.shallow_clone()),
                    (format!("{OPTIM_V}{n}"), v.shallow_clone()),
                ]
            })
            .collect();
        WeightsFile::write(path, &header, &self.vs, &extra)
    }

    /// Optimiser steps per epoch over `data`.
    fn steps_per_epoch(&self, data: &Dataset) -> u64 {
        data.len().div_ceil(self.state.config.batch_size) as u64
    }

    /// Trains one epoch over `data`; `progress(step_in_epoch, steps, loss)` after each step.
    pub fn train_epoch(
        &mut self,
        data: &Dataset,
        progress: &mut dyn FnMut(usize, usize, f64),
    ) -> Result<EpochStats, PlannerError> {
        let cfg = self.state.config.clone();
        if data.is_empty() {
            return Err(PlannerError::Config {
                field: "suite",
                problem: "no training samples".into(),
            });
        }
        let epoch = self.state.epochs_done;
        let start = std::time::Instant::now();
        let per_epoch = self.steps_per_epoch(data);
        let total = per_epoch * cfg.epochs as u64;
        let warmup = per_epoch * cfg.warmup_epochs as u64;
        let mut order: Vec<usize> = (0..data.len()).collect();
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
        rng.set_stream(epoch as u64);
        order.shuffle(&mut rng);
        tch::manual_seed(cfg.seed as i64 + epoch as i64 + 1);
        let device = self.vs.device();
        let steps = order.len().div_ceil(cfg.batch_size);
        let mut sums = EpochStats::default();
        let mut perturbed = 0usize;
        let mut lr = cfg.lr;
        let augmenter = Augmenter::new(cfg.augmentation, &cfg.features);
        for (b, chunk) in order.chunks(cfg.batch_size).enumerate() {
            let scenes: Vec<(SceneFeatures, bool)> = chunk
                .par_iter()
                .enumerate()
                .map(|(j, &i)| {
                    let mut s = data.samples[i].clone();
                    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
                    rng.set_stream(((epoch as u64) << 32) | (b * cfg.batch_size + j) as u64);
                    let p = augmenter.augment(&mut s, &mut rng).is_some();
                    (s, p)
                })
                .collect();
            perturbed += scenes.iter().filter(|s| s.1).count();
            let refs: Vec<&SceneFeatures> = scenes.iter().map(|s| &s.0).collect();
            let batch = collate(&refs).to_device(device);
            let out = self.model.forward_t(&batch, true);
            let l = loss::batch_loss(&out, &batch)?;
            self.opt.zero_grad();
            l.total.backward();
            let norm = self
                .opt
                .clip_grad_norm(cfg.grad_clip)
                .map_or(0.0, |n| n.double_value(&[]));
            lr = warmup_cosine(self.state.step, warmup, total, cfg.lr, cfg.min_lr);
            self.opt.step(lr);
            self.state.step += 1;
            let total_loss = l.total.double_value(&[]);
            if !total_loss.is_finite() {
                return Err(PlannerError::Config {
                    field: "lr",
                    problem: format!(
                        "the loss became {total_loss} at step {} (lower the learning rate?)",
                        self.state.step
                    ),
                });
            }
            sums.loss += total_loss;
            sums.ego_reg += l.ego_reg.double_value(&[]);
            sums.ego_cls += l.ego_cls.double_value(&[]);
            sums.agent_reg += l.agent_reg.double_value(&[]);
            sums.grad_norm += norm;
            progress(b + 1, steps, total_loss);
        }
        let n = steps as f64;
        let stats = EpochStats {
            epoch,
            step: self.state.step,
            lr,
            loss: sums.loss / n,
            ego_reg: sums.ego_reg / n,
            ego_cls: sums.ego_cls / n,
            agent_reg: sums.agent_reg / n,
            grad_norm: sums.grad_norm / n,
            perturbed: perturbed as f64 / data.len() as f64,
            samples_per_s: data.len() as f64 / start.elapsed().as_secs_f64(),
            samples: data.len(),
            build_s: 0.0,
            takeovers: 0,
        };
        self.state.epochs_done += 1;
        Ok(stats)
    }

    /// Records an epoch's statistics in the run's state (saved with the checkpoint).
    pub fn record(&mut self, epoch: EpochStats, eval: Option<EvalStats>) {
        self.state.history.push((epoch, eval));
    }

    /// Adds a closed-loop score to the last recorded epoch's validation statistics.
    pub fn record_closed_loop(&mut self, nr_cls: f64) {
        if let Some((_, eval)) = self.state.history.last_mut() {
            eval.get_or_insert_with(EvalStats::default).nr_cls = Some(nr_cls);
        }
    }

    /// Loss and ego metrics over `data` in eval mode (no augmentation).
    pub fn evaluate(&self, data: &Dataset) -> Result<EvalStats, PlannerError> {
        evaluate(
            &self.model,
            data,
            self.state.config.batch_size,
            self.vs.device(),
        )
    }
}

/// Loss and ego metrics of `model` over `data` in eval mode.
pub fn evaluate(
    model: &PlanTf,
    data: &Dataset,
    batch_size: usize,
    device: Device,
) -> Result<EvalStats, PlannerError> {
    let mut s = EvalStats::default();
    tch::no_grad(|| -> Result<(), PlannerError> {
        for chunk in data.samples.chunks(batch_size.max(1)) {
            let refs: Vec<&SceneFeatures> = chunk.iter().collect();
            let batch = collate(&refs).to_device(device);
            let out = model.forward_t(&batch, false);
            let l = loss::batch_loss(&out, &batch)?;
            let targets = batch.target.as_ref().ok_or_else(|| PlannerError::Batch {
                field: "target".into(),
                problem: "validation samples have no targets".into(),
            })?;
            let m = loss::ego_metrics(&out, targets);
            let n = chunk.len() as f64;
            s.loss += l.total.double_value(&[]) * n;
            s.min_ade += m.min_ade * n;
            s.min_fde += m.min_fde * n;
            s.miss_rate += m.miss_rate * n;
            s.samples += chunk.len();
        }
        Ok(())
    })?;
    let n = s.samples.max(1) as f64;
    s.loss /= n;
    s.min_ade /= n;
    s.min_fde /= n;
    s.miss_rate /= n;
    Ok(s)
}

/// The trainable variables of `vs`, by name, sorted.
fn trainable(vs: &VarStore) -> Vec<(String, Tensor)> {
    let mut v: Vec<(String, Tensor)> = vs
        .variables()
        .into_iter()
        .filter(|(_, t)| t.requires_grad())
        .collect();
    v.sort_by(|a, b| a.0.cmp(&b.0));
    v
}
