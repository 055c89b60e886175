//! PPO (clipped surrogate, GAE, value clipping, per-minibatch advantage normalisation),
//! after CleanRL's `ppo_continuous_action.py`, against a [`VectorEnv`].
//!
//! One [`Trainer::update`] is one rollout of `num_steps` steps of every env followed by
//! `update_epochs` passes of minibatch Adam steps over it. The rollout starts with
//! `env.reset(seed_u)` and draws every random number (the env seed itself, action noise,
//! minibatch permutations) from a ChaCha RNG on stream `u` of `config.seed`, so update `u`
//! is a pure function of the seed, `u` and the trainer's state; saving that state
//! ([`Trainer::save`]) and loading it ([`Trainer::load`]) resumes a run exactly.

use std::path::Path;
use std::time::Instant;

use gapsim_env::rl::{AutoresetMode, EpisodeStats, StepView, VectorEnv, REWARD_TERMS};
use gapsim_optim::AdamW;
use rand::seq::SliceRandom;
use rand::{Rng, RngExt};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};
use tch::{Device, Kind, Tensor};

use crate::checkpoint::{Checkpoint, CheckpointHeader};
use crate::config::{PpoConfig, MAX_BATCH_STEPS};
use crate::gae::{gae, StepEnd};
use crate::inference::deterministic_actions;
use crate::normalizer::ObsNormalizer;
use crate::policy::ActorCritic;
use crate::rollout_part::{RolloutPart, MAX_WORKERS};
use crate::{init_rng, stream_rng, worker_rng, AdapterError};

/// What one update did and measured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UpdateStats {
    /// Index of the update (0 for the first of a run).
    pub update: u64,
    /// Env steps of the run after this update.
    pub global_step: u64,
    /// Episodes that finished during the rollout.
    pub episodes: usize,
    /// Mean return of those episodes.
    pub mean_return: Option<f64>,
    /// Mean length of those episodes.
    pub mean_length: Option<f64>,
    /// Mean per-step value of each reward term (an episode's term sum over its length,
    /// averaged over the episodes).
    pub mean_reward_terms: Option<[f64; REWARD_TERMS]>,
    /// Of the finished episodes, how many ended in a terminal state (not truncated).
    pub terminated: usize,
    /// Mean reward per step over the whole rollout (every step, finished episode or not).
    pub step_reward: f64,
    /// Mean of each weighted reward term per step over the whole rollout, when the env
    /// reports its terms ([`VectorEnv::reward_terms`]).
    pub step_reward_terms: Option<[f64; REWARD_TERMS]>,
    /// Clipped surrogate loss, mean over the minibatches.
    pub policy_loss: f64,
    /// Value loss (with the 0.5 factor), mean over the minibatches.
    pub value_loss: f64,
    /// Policy entropy, mean over the minibatches.
    pub entropy: f64,
    /// Approximate KL divergence `E[(r - 1) - ln r]` of the last epoch, mean over its
    /// minibatches (the quantity compared with `target_kl`).
    pub approx_kl: f64,
    /// Fraction of samples whose ratio was clipped, mean over the minibatches.
    pub clip_fraction: f64,
    /// `1 - Var(returns - values) / Var(returns)` over the rollout (None when the returns
    /// are constant).
    pub explained_variance: Option<f64>,
    /// Learning rate of this update.
    pub learning_rate: f64,
    /// Epochs run (fewer than `update_epochs` when `target_kl` stopped the update).
    pub epochs: usize,
    /// Wall-clock timings (the only fields that differ between identical runs).
    pub timing: UpdateTiming,
}

/// Wall-clock times of an update.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct UpdateTiming {
    /// Seconds collecting the rollout (env and policy).
    pub rollout_s: f64,
    /// Of `rollout_s`, seconds inside the env (reset and steps); the rest is the policy.
    pub env_s: f64,
    /// Seconds of GAE and the optimisation epochs.
    pub optimise_s: f64,
    /// Env steps per second of the rollout alone.
    pub rollout_steps_per_s: f64,
    /// Env steps per second of the whole update.
    pub steps_per_s: f64,
}

/// A PPO run: the policy, the observation normaliser, Adam and the update counter.
pub struct Trainer {
    config: PpoConfig,
    policy: ActorCritic,
    optimizer: AdamW,
    normalizer: ObsNormalizer,
    reward_normalizer: ObsNormalizer,
    update: u64,
    global_step: u64,
    rollout: Option<Rollout>,
    /// While a worker collects a part: the statistics of its rollout's rows alone.
    deltas: Option<Deltas>,
}

/// The normaliser statistics of one part's rows alone (what [`Trainer::update_from_parts`]
/// merges into the driver's when several workers collect).
struct Deltas {
    obs: ObsNormalizer,
    reward: ObsNormalizer,
}

impl Trainer {
    /// A fresh run for observations of `obs_size` and actions of `action_size`; sets
    /// libtorch's thread count from the config.
    pub fn new(
        config: PpoConfig,
        obs_size: usize,
        action_size: usize,
    ) -> Result<Self, AdapterError> {
        config.validate()?;
        let policy = ActorCritic::new(
            obs_size,
            action_size,
            &config.hidden,
            config.log_std,
            config.device.device(),
            &mut init_rng(config.seed),
        )?;
        let optimizer = AdamW::new(policy.named_parameters(), config.adam_eps)?;
        tch::set_num_threads(i32::try_from(config.num_threads).unwrap_or(i32::MAX));
        Ok(Self {
            config,
            policy,
            optimizer,
            normalizer: ObsNormalizer::new(obs_size),
            reward_normalizer: ObsNormalizer::new(1),
            update: 0,
            global_step: 0,
            rollout: None,
            deltas: None,
        })
    }

    /// The hyperparameters.
    pub fn config(&self) -> &PpoConfig {
        &self.config
    }

    /// The actor-critic.
    pub fn policy(&self) -> &ActorCritic {
        &self.policy
    }

    /// The observation statistics.
    pub fn normalizer(&self) -> &ObsNormalizer {
        &self.normalizer
    }

    /// Number of updates done (the index of the next one).
    pub fn updates_done(&self) -> u64 {
        self.update
    }

    /// Env steps done.
    pub fn global_step(&self) -> u64 {
        self.global_step
    }

    /// The deterministic actions (normalised observation, mean action, clipped to
    /// [-1, 1]) of `n` observation rows into `out` (`n * action_size`), exactly as an
    /// [`InferencePolicy`](crate::InferencePolicy) loaded from this trainer's checkpoint.
    pub fn mean_action(&self, obs: &[f32], n: usize, out: &mut [f32]) -> Result<(), AdapterError> {
        deterministic_actions(&self.policy, &self.normalizer, obs, n, out)
    }

    /// Runs updates until `total_steps` env steps are done, calling `on_update` after each
    /// (to log, or to save checkpoints; an error stops the run).
    pub fn train(
        &mut self,
        env: &mut dyn VectorEnv,
        mut on_update: impl FnMut(&Self, &UpdateStats) -> Result<(), AdapterError>,
    ) -> Result<(), AdapterError> {
        while self.global_step < self.config.total_steps {
            let stats = self.update(env)?;
            on_update(self, &stats)?;
        }
        Ok(())
    }

    /// One update: a rollout of `num_steps` steps of every env from `env.reset(seed_u)`,
    /// then the PPO epochs over it. After an error (from the env, or non-finite values
    /// from it) the trainer may be part-way through the update: reload a checkpoint to
    /// keep the resume contract.
    pub fn update(&mut self, env: &mut dyn VectorEnv) -> Result<UpdateStats, AdapterError> {
        self.check_env(env)?;
        let num_envs = env.num_envs();
        let batch = self.check_batch(num_envs)?;
        let mut rollout = self.take_rollout(num_envs);
        let mut rng = stream_rng(self.config.seed, self.update);
        let start = Instant::now();
        let episodes = self.collect(env, &mut rng, &mut rollout)?;
        let rollout_s = start.elapsed().as_secs_f64();
        self.finish(rollout, batch, &mut rng, &episodes, rollout_s)
    }

    /// Worker `worker`'s share of the next update's rollout, for training with rollouts
    /// collected elsewhere ([`update_from_parts`](Self::update_from_parts) on the trainer
    /// this one was loaded from): `num_steps` steps of `env`, from `env.reset` with a
    /// seed of the worker's own random stream. Worker 0 draws exactly what
    /// [`update`](Self::update) draws, so one worker's part gives the update that one
    /// process makes. The trainer's normalisers take the rollout's rows, as in `update`;
    /// nothing else changes.
    pub fn collect_part(
        &mut self,
        env: &mut dyn VectorEnv,
        worker: u32,
    ) -> Result<RolloutPart, AdapterError> {
        self.check_env(env)?;
        if worker >= MAX_WORKERS {
            return Err(AdapterError::Rollout(format!(
                "worker {worker}: at most {MAX_WORKERS} workers"
            )));
        }
        let num_envs = env.num_envs();
        let mut rollout = self.take_rollout(num_envs);
        let mut rng = worker_rng(self.config.seed, self.update, worker);
        self.deltas = Some(Deltas {
            obs: ObsNormalizer::new(self.policy.obs_size()),
            reward: ObsNormalizer::new(1),
        });
        let start = Instant::now();
        let collected = self.collect(env, &mut rng, &mut rollout);
        let deltas = self.deltas.take();
        let episodes = collected?;
        let deltas = deltas.expect("set before the rollout");
        let part = RolloutPart {
            format: RolloutPart::FORMAT.to_owned(),
            update: self.update,
            worker,
            num_envs,
            steps: rollout.steps,
            obs_size: rollout.obs_size,
            action_size: rollout.action_size,
            obs: rollout.obs.clone(),
            actions: rollout.actions.clone(),
            log_probs: rollout.log_probs.clone(),
            values: rollout.values.clone(),
            rewards: rollout.rewards.clone(),
            ends: rollout.ends.clone(),
            next_values: rollout.next_values.clone(),
            normalizer: self.normalizer.clone(),
            reward_normalizer: self.reward_normalizer.clone(),
            normalizer_delta: deltas.obs,
            reward_normalizer_delta: deltas.reward,
            rng_word_pos: rng.get_word_pos(),
            episodes,
            rollout_s: start.elapsed().as_secs_f64(),
        };
        self.rollout = Some(rollout);
        Ok(part)
    }

    /// One update from rollouts collected by workers ([`collect_part`](Self::collect_part)
    /// on trainers loaded from this one's current state), in worker order 0, 1, ...:
    /// their envs side by side as one rollout, the normalisers merged (one part: the
    /// worker's, exactly), then the PPO epochs with the RNG that worker 0's collection
    /// left. One part gives exactly the update [`update`](Self::update) gives on the
    /// worker's env.
    pub fn update_from_parts(
        &mut self,
        parts: &[RolloutPart],
    ) -> Result<UpdateStats, AdapterError> {
        let (o, a) = (self.policy.obs_size(), self.policy.action_size());
        if parts.is_empty() {
            return Err(AdapterError::Rollout("no rollout parts".into()));
        }
        for (i, p) in parts.iter().enumerate() {
            p.check()?;
            let problem = if p.worker as usize != i {
                Some(format!(
                    "part {i} is worker {}'s: pass the parts in worker order",
                    p.worker
                ))
            } else if p.update != self.update {
                Some(format!(
                    "worker {} collected for update {}, the trainer is at update {}",
                    p.worker, p.update, self.update
                ))
            } else if (p.obs_size, p.action_size, p.steps) != (o, a, self.config.num_steps) {
                Some(format!(
                    "worker {}: observations of {}, actions of {}, {} steps; the trainer has {o}, {a}, {}",
                    p.worker, p.obs_size, p.action_size, p.steps, self.config.num_steps
                ))
            } else {
                None
            };
            if let Some(problem) = problem {
                return Err(AdapterError::Rollout(problem));
            }
        }
        let num_envs = parts.iter().map(|p| p.num_envs).sum();
        let batch = self.check_batch(num_envs)?;
        let mut rollout = self.take_rollout(num_envs);
        let mut env0 = 0;
        for p in parts {
            let k = p.num_envs;
            for t in 0..=p.steps {
                let (from, to) = (t * k * o, (t * num_envs + env0) * o);
                rollout.obs[to..to + k * o].copy_from_slice(&p.obs[from..from + k * o]);
                if t == p.steps {
                    break;
                }
                let (from, to) = (t * k, t * num_envs + env0);
                rollout.actions[to * a..(to + k) * a]
                    .copy_from_slice(&p.actions[from * a..(from + k) * a]);
                rollout.log_probs[to..to + k].copy_from_slice(&p.log_probs[from..from + k]);
                rollout.values[to..to + k].copy_from_slice(&p.values[from..from + k]);
                rollout.rewards[to..to + k].copy_from_slice(&p.rewards[from..from + k]);
                rollout.ends[to..to + k].copy_from_slice(&p.ends[from..from + k]);
            }
            rollout.next_values[env0..env0 + k].copy_from_slice(&p.next_values);
            env0 += k;
        }
        if let [p] = parts {
            self.normalizer = p.normalizer.clone();
            self.reward_normalizer = p.reward_normalizer.clone();
        } else {
            for p in parts {
                self.normalizer.merge(&p.normalizer_delta);
                self.reward_normalizer.merge(&p.reward_normalizer_delta);
            }
        }
        let mut episodes = EpisodeTotals::default();
        for p in parts {
            episodes.merge(&p.episodes);
        }
        let rollout_s = parts.iter().map(|p| p.rollout_s).fold(0.0, f64::max);
        let mut rng = stream_rng(self.config.seed, self.update);
        rng.set_word_pos(parts[0].rng_word_pos);
        self.finish(rollout, batch, &mut rng, &episodes, rollout_s)
    }

    /// Checks that `env` has the policy's observation and action sizes and autoresets in
    /// the same step.
    fn check_env(&self, env: &dyn VectorEnv) -> Result<(), AdapterError> {
        let mode = env.autoreset_mode();
        if mode != AutoresetMode::SameStep {
            return Err(AdapterError::AutoresetMode(mode.name()));
        }
        let (obs_size, action_size) = (self.policy.obs_size(), self.policy.action_size());
        for (what, expected, got) in [
            ("env observation size", obs_size, env.observation_size()),
            ("env action size", action_size, env.action_size()),
        ] {
            if expected != got {
                return Err(AdapterError::Shape {
                    what,
                    expected,
                    got,
                });
            }
        }
        Ok(())
    }

    /// The env steps of an update of `num_envs` envs, checked against the bounds and the
    /// minibatch split.
    fn check_batch(&self, num_envs: usize) -> Result<usize, AdapterError> {
        let batch = num_envs
            .checked_mul(self.config.num_steps)
            .filter(|&b| b <= MAX_BATCH_STEPS)
            .ok_or_else(|| AdapterError::Config {
                field: "num_steps",
                problem: format!(
                    "{num_envs} envs x {} steps exceed the {MAX_BATCH_STEPS} env steps one \
                     update may hold",
                    self.config.num_steps
                ),
            })?;
        let minibatches = self.config.num_minibatches;
        if num_envs == 0 || !batch.is_multiple_of(minibatches) || batch / minibatches < 2 {
            return Err(AdapterError::Config {
                field: "num_minibatches",
                problem: format!(
                    "{minibatches} does not split a batch of {batch} ({num_envs} envs x {} \
                     steps) into equal minibatches of at least 2",
                    self.config.num_steps
                ),
            });
        }
        Ok(batch)
    }

    /// The rollout buffers for `num_envs` envs (last update's, when they fit).
    fn take_rollout(&mut self, num_envs: usize) -> Rollout {
        match self.rollout.take() {
            Some(r) if r.num_envs == num_envs => r,
            _ => Rollout::new(
                num_envs,
                self.config.num_steps,
                self.policy.obs_size(),
                self.policy.action_size(),
            ),
        }
    }

    /// GAE and the PPO epochs over a collected rollout; the update's statistics.
    fn finish(
        &mut self,
        mut rollout: Rollout,
        batch: usize,
        rng: &mut ChaCha8Rng,
        episodes: &EpisodeTotals,
        rollout_s: f64,
    ) -> Result<UpdateStats, AdapterError> {
        let learning_rate = if self.config.anneal_lr {
            let done = self.global_step as f64 / self.config.total_steps as f64;
            self.config.learning_rate * (1.0 - done).max(0.0)
        } else {
            self.config.learning_rate
        };
        let start = Instant::now();
        gae(
            &rollout.rewards,
            &rollout.values,
            &rollout.ends,
            &rollout.next_values,
            self.config.gamma,
            self.config.gae_lambda,
            &mut rollout.advantages,
            &mut rollout.returns,
        );
        let losses = self.optimise(&mut rollout, rng, learning_rate)?;
        let optimise_s = start.elapsed().as_secs_f64();
        let total_s = rollout_s + optimise_s;

        let stats = UpdateStats {
            update: self.update,
            global_step: self.global_step + batch as u64,
            episodes: episodes.count,
            mean_return: episodes.mean(episodes.returns),
            mean_length: episodes.mean(episodes.lengths),
            terminated: episodes.terminated,
            step_reward: episodes.raw_reward / batch as f64,
            step_reward_terms: episodes.step_terms.map(|t| t.map(|v| v / batch as f64)),
            mean_reward_terms: (episodes.count > 0)
                .then(|| episodes.terms.map(|t| t / episodes.count as f64)),
            policy_loss: losses.policy,
            value_loss: losses.value,
            entropy: losses.entropy,
            approx_kl: losses.approx_kl,
            clip_fraction: losses.clip_fraction,
            explained_variance: explained_variance(&rollout.values, &rollout.returns),
            learning_rate,
            epochs: losses.epochs,
            timing: UpdateTiming {
                rollout_s,
                env_s: episodes.env_s,
                optimise_s,
                rollout_steps_per_s: batch as f64 / rollout_s,
                steps_per_s: batch as f64 / total_s,
            },
        };
        self.rollout = Some(rollout);
        self.update += 1;
        self.global_step += batch as u64;
        Ok(stats)
    }

    /// Collects one rollout into `buf`: normalised observations, sampled actions, their log
    /// probabilities, values, rewards and how each step ended.
    fn collect(
        &mut self,
        env: &mut dyn VectorEnv,
        rng: &mut ChaCha8Rng,
        buf: &mut Rollout,
    ) -> Result<EpisodeTotals, AdapterError> {
        let (n, o, a) = (buf.num_envs, buf.obs_size, buf.action_size);
        let device = self.policy.device();
        let row = n * o;
        let mut episodes = EpisodeTotals::default();
        buf.discounted.fill(0.0);
        let clock = Instant::now();
        let view = env.reset(rng.next_u64())?;
        episodes.env_s += clock.elapsed().as_secs_f64();
        check_view(&view, n, o)?;
        self.observe(view.obs, &mut buf.obs[..row])?;
        for t in 0..buf.steps {
            let obs = to_tensor(&buf.obs[t * row..(t + 1) * row], [n, o], device)?;
            for x in &mut buf.noise {
                *x = rng.sample(StandardNormal);
            }
            let noise = to_tensor(&buf.noise, [n, a], device)?;
            let (action, log_prob, value) = self.policy.act(&obs, &noise)?;
            let actions = &mut buf.actions[t * n * a..(t + 1) * n * a];
            action.f_copy_data(actions, n * a)?;
            log_prob.f_copy_data(&mut buf.log_probs[t * n..(t + 1) * n], n)?;
            value.f_copy_data(&mut buf.values[t * n..(t + 1) * n], n)?;
            for (clipped, &x) in buf.env_actions.iter_mut().zip(actions.iter()) {
                *clipped = x.clamp(-1.0, 1.0);
            }

            let clock = Instant::now();
            let view = env.step(&buf.env_actions)?;
            episodes.env_s += clock.elapsed().as_secs_f64();
            check_view(&view, n, o)?;
            check_finite("reward", view.reward, 1)?;
            episodes.raw_reward += view.reward.iter().map(|&r| f64::from(r)).sum::<f64>();
            buf.rewards[t * n..(t + 1) * n].copy_from_slice(view.reward);
            if self.config.norm_reward {
                self.scale_rewards(buf, t, view.terminated, view.truncated);
            }
            let ends = &mut buf.ends[t * n..(t + 1) * n];
            buf.truncated.clear();
            for (i, end) in ends.iter_mut().enumerate() {
                *end = if view.terminated[i] {
                    StepEnd::Terminated
                } else if view.truncated[i] {
                    buf.truncated.push(i);
                    StepEnd::Truncated { bootstrap: 0.0 }
                } else {
                    StepEnd::Continue
                };
            }
            if !buf.truncated.is_empty() {
                // Bootstrap the cut-off episodes with V(final observation), in one batch.
                let k = buf.truncated.len();
                for (j, &i) in buf.truncated.iter().enumerate() {
                    let final_obs = &view.final_obs[i * o..(i + 1) * o];
                    check_finite("final observation", final_obs, o)?;
                    self.normalizer
                        .normalize(final_obs, &mut buf.final_obs[j * o..(j + 1) * o]);
                }
                let final_obs = to_tensor(&buf.final_obs[..k * o], [k, o], device)?;
                self.policy
                    .value(&final_obs)?
                    .f_copy_data(&mut buf.final_values[..k], k)?;
                for (j, &i) in buf.truncated.iter().enumerate() {
                    ends[i] = StepEnd::Truncated {
                        bootstrap: buf.final_values[j],
                    };
                }
            }
            for episode in view.finished {
                episodes.add(episode);
            }
            self.observe(view.obs, &mut buf.obs[(t + 1) * row..(t + 2) * row])?;
            if let Some(terms) = env.reward_terms() {
                let sums = episodes.step_terms.get_or_insert([0.0; REWARD_TERMS]);
                for row in terms.chunks_exact(REWARD_TERMS) {
                    for (sum, &t) in sums.iter_mut().zip(row) {
                        *sum += f64::from(t);
                    }
                }
            }
        }
        let last = &buf.obs[buf.steps * row..];
        self.policy
            .value(&to_tensor(last, [n, o], device)?)?
            .f_copy_data(&mut buf.next_values, n)?;
        Ok(episodes)
    }

    /// Scales step `t`'s rewards by the running standard deviation of the discounted
    /// return (updated with this step's returns first), clipped to +-10.
    fn scale_rewards(
        &mut self,
        buf: &mut Rollout,
        t: usize,
        terminated: &[bool],
        truncated: &[bool],
    ) {
        let n = buf.num_envs;
        let gamma = self.config.gamma;
        for i in 0..n {
            buf.discounted[i] = buf.discounted[i] * gamma + f64::from(buf.rewards[t * n + i]);
            buf.discounted_f32[i] = buf.discounted[i] as f32;
        }
        self.reward_normalizer.update(&buf.discounted_f32);
        if let Some(d) = &mut self.deltas {
            d.reward.update(&buf.discounted_f32);
        }
        let scale = (self.reward_normalizer.var()[0] + crate::normalizer::EPSILON).sqrt();
        let clip = crate::normalizer::CLIP;
        for i in 0..n {
            let r = &mut buf.rewards[t * n + i];
            *r = (f64::from(*r) / scale).clamp(-clip, clip) as f32;
            if terminated[i] || truncated[i] {
                buf.discounted[i] = 0.0;
            }
        }
    }

    /// Updates the normaliser with raw observations and writes them normalised to `out`.
    fn observe(&mut self, obs: &[f32], out: &mut [f32]) -> Result<(), AdapterError> {
        check_finite("observation", obs, self.normalizer.size())?;
        self.normalizer.update(obs);
        if let Some(d) = &mut self.deltas {
            d.obs.update(obs);
        }
        self.normalizer.normalize(obs, out);
        Ok(())
    }

    /// The PPO epochs over a collected rollout (advantages and returns computed).
    fn optimise(
        &mut self,
        buf: &mut Rollout,
        rng: &mut ChaCha8Rng,
        learning_rate: f64,
    ) -> Result<Losses, AdapterError> {
        let c = &self.config;
        let (o, a) = (buf.obs_size, buf.action_size);
        let batch = buf.steps * buf.num_envs;
        let device = self.policy.device();
        let b_obs = to_tensor(&buf.obs[..batch * o], [batch, o], device)?;
        let b_actions = to_tensor(&buf.actions, [batch, a], device)?;
        let b_log_probs = to_tensor(&buf.log_probs, [batch], device)?;
        let b_advantages = to_tensor(&buf.advantages, [batch], device)?;
        let b_returns = to_tensor(&buf.returns, [batch], device)?;
        let b_values = to_tensor(&buf.values, [batch], device)?;
        let minibatch = batch / c.num_minibatches;
        let clip = c.clip_coef;

        let mut sums = [0.0f64; 5];
        let mut losses = Losses::default();
        // Start from the identity so that the permutations depend on this update's RNG only.
        for (k, index) in buf.indices.iter_mut().enumerate() {
            *index = k as i64;
        }
        for _ in 0..c.update_epochs {
            buf.indices.shuffle(rng);
            let mut epoch = Tensor::f_zeros([5], (Kind::Float, device))?;
            for chunk in buf.indices.chunks_exact(minibatch) {
                let mb = to_tensor(chunk, [minibatch], device)?;
                let (new_log_prob, entropy, new_value) = self
                    .policy
                    .evaluate(&b_obs.index_select(0, &mb), &b_actions.index_select(0, &mb))?;
                let log_ratio = new_log_prob - b_log_probs.index_select(0, &mb);
                let ratio = log_ratio.exp();
                let (approx_kl, clipped) = tch::no_grad(|| {
                    let approx_kl = ((&ratio - 1.0) - &log_ratio).mean(Kind::Float);
                    let clipped = (&ratio - 1.0)
                        .abs()
                        .gt(clip)
                        .to_kind(Kind::Float)
                        .mean(Kind::Float);
                    (approx_kl, clipped)
                });

                let mut advantages = b_advantages.index_select(0, &mb);
                if c.norm_adv {
                    advantages = (&advantages - advantages.mean(Kind::Float))
                        / (advantages.std(true) + 1e-8);
                }
                let policy_loss = (-&advantages * &ratio)
                    .maximum(&(-&advantages * ratio.clamp(1.0 - clip, 1.0 + clip)))
                    .mean(Kind::Float);

                let returns = b_returns.index_select(0, &mb);
                let value_loss = if c.clip_vloss {
                    let old = b_values.index_select(0, &mb);
                    let unclipped = (&new_value - &returns).square();
                    let clipped =
                        (&old + (&new_value - &old).clamp(-clip, clip) - &returns).square();
                    unclipped.maximum(&clipped).mean(Kind::Float) * 0.5
                } else {
                    (&new_value - &returns).square().mean(Kind::Float) * 0.5
                };
                let entropy = entropy.mean(Kind::Float);
                let loss = &policy_loss - &entropy * c.ent_coef + &value_loss * c.vf_coef;

                self.optimizer.zero_grad();
                loss.f_backward()?;
                let _ = self.optimizer.clip_grad_norm(c.max_grad_norm);
                self.optimizer.step(learning_rate);
                epoch += Tensor::stack(
                    &[
                        policy_loss.detach(),
                        value_loss.detach(),
                        entropy.detach(),
                        approx_kl,
                        clipped,
                    ],
                    0,
                );
            }
            let epoch = Vec::<f64>::try_from(&epoch.f_to_kind(Kind::Double)?)?;
            for (sum, x) in sums.iter_mut().zip(&epoch) {
                *sum += x / c.num_minibatches as f64;
            }
            losses.epochs += 1;
            losses.approx_kl = epoch[3] / c.num_minibatches as f64;
            if c.target_kl.is_some_and(|target| losses.approx_kl > target) {
                break;
            }
        }
        let epochs = losses.epochs as f64;
        losses.policy = sums[0] / epochs;
        losses.value = sums[1] / epochs;
        losses.entropy = sums[2] / epochs;
        losses.clip_fraction = sums[4] / epochs;
        Ok(losses)
    }

    /// Saves the run atomically (see [`crate::checkpoint`]): weights, Adam's state, the
    /// normaliser, the config and counters, with the caller's observation layout and
    /// free-form `meta` (git revision, env config, ...).
    pub fn save(
        &self,
        path: impl AsRef<Path>,
        observation_layout: &str,
        meta: &serde_json::Value,
    ) -> Result<(), AdapterError> {
        let header = CheckpointHeader {
            format: CheckpointHeader::FORMAT.to_string(),
            obs_size: self.policy.obs_size(),
            action_size: self.policy.action_size(),
            observation_layout: observation_layout.to_string(),
            config: self.config.clone(),
            normalizer: self.normalizer.clone(),
            reward_normalizer: self
                .config
                .norm_reward
                .then(|| self.reward_normalizer.clone()),
            updates_done: self.update,
            global_step: self.global_step,
            adam_step: self.optimizer.step_count(),
            meta: meta.clone(),
        };
        let mut tensors = self.policy.named_parameters();
        for (name, m, v) in self.optimizer.moments() {
            tensors.push((format!("{}{name}", Checkpoint::ADAM_M), m.shallow_clone()));
            tensors.push((format!("{}{name}", Checkpoint::ADAM_V), v.shallow_clone()));
        }
        Checkpoint::write(path.as_ref(), &header, &tensors)
    }

    /// A fresh run of `config` whose policy and normalisers start from the checkpoint at
    /// `path` (fine-tuning: e.g. an adapter trained behind log replay, adapted to another
    /// planner's trajectories). Adam's state and the counters start anew; the network
    /// (`hidden`, `log_std`) must be the checkpoint's.
    pub fn fine_tune(
        config: PpoConfig,
        path: impl AsRef<Path>,
        expected_layout: &str,
    ) -> Result<Self, AdapterError> {
        let mut checkpoint = Checkpoint::read(path.as_ref(), expected_layout)?;
        let header = checkpoint.header.clone();
        if header.config.hidden != config.hidden || header.config.log_std != config.log_std {
            return Err(AdapterError::Config {
                field: "hidden/log_std",
                problem: format!(
                    "the checkpoint {} has hidden {:?} and log std {:?}, the config {:?} and {:?}",
                    path.as_ref().display(),
                    header.config.hidden,
                    header.config.log_std,
                    config.hidden,
                    config.log_std
                ),
            });
        }
        let mut trainer = Self::new(config, header.obs_size, header.action_size)?;
        trainer.policy = checkpoint.take_policy(trainer.config.device.device())?;
        trainer.optimizer = AdamW::new(trainer.policy.named_parameters(), trainer.config.adam_eps)?;
        trainer.normalizer = header.normalizer;
        if let Some(r) = header.reward_normalizer {
            trainer.reward_normalizer = r;
        }
        Ok(trainer)
    }

    /// Resumes a run saved by [`save`](Self::save), checking that it was trained on
    /// `expected_layout`. The next update is the one that followed the save.
    pub fn load(path: impl AsRef<Path>, expected_layout: &str) -> Result<Self, AdapterError> {
        let mut checkpoint = Checkpoint::read(path.as_ref(), expected_layout)?;
        let header = checkpoint.header.clone();
        let policy = checkpoint.take_policy(header.config.device.device())?;
        let mut optimizer = AdamW::new(policy.named_parameters(), header.config.adam_eps)?;
        let mut moments = Vec::new();
        for (name, param) in policy.named_parameters() {
            let m =
                checkpoint.take_tensor(&format!("{}{name}", Checkpoint::ADAM_M), &param.size())?;
            let v =
                checkpoint.take_tensor(&format!("{}{name}", Checkpoint::ADAM_V), &param.size())?;
            moments.push((m, v));
        }
        checkpoint.expect_no_more_tensors()?;
        optimizer.restore(header.adam_step, &moments)?;
        tch::set_num_threads(i32::try_from(header.config.num_threads).unwrap_or(i32::MAX));
        Ok(Self {
            config: header.config,
            policy,
            optimizer,
            normalizer: header.normalizer,
            reward_normalizer: header
                .reward_normalizer
                .unwrap_or_else(|| ObsNormalizer::new(1)),
            update: header.updates_done,
            global_step: header.global_step,
            rollout: None,
            deltas: None,
        })
    }
}

/// Preallocated rollout buffers, laid out step-major (`[step][env][component]`).
struct Rollout {
    num_envs: usize,
    steps: usize,
    obs_size: usize,
    action_size: usize,
    /// Normalised observations, `steps + 1` blocks: the last is the one after the rollout.
    obs: Vec<f32>,
    /// Sampled (unclipped) actions.
    actions: Vec<f32>,
    log_probs: Vec<f32>,
    values: Vec<f32>,
    rewards: Vec<f32>,
    ends: Vec<StepEnd>,
    advantages: Vec<f32>,
    returns: Vec<f32>,
    /// V of the observation after the last step, per env.
    next_values: Vec<f32>,
    /// One step's noise and clipped actions.
    noise: Vec<f32>,
    env_actions: Vec<f32>,
    /// The envs truncated at a step, their normalised final observations and values.
    truncated: Vec<usize>,
    /// Each env's discounted return so far (reward scaling; reset with the env).
    discounted: Vec<f64>,
    /// The same as f32, the normaliser's input.
    discounted_f32: Vec<f32>,
    final_obs: Vec<f32>,
    final_values: Vec<f32>,
    /// Sample indices, permuted each epoch (from the identity at each update).
    indices: Vec<i64>,
}

impl Rollout {
    fn new(num_envs: usize, steps: usize, obs_size: usize, action_size: usize) -> Self {
        let len = steps * num_envs;
        Self {
            num_envs,
            steps,
            obs_size,
            action_size,
            obs: vec![0.0; (steps + 1) * num_envs * obs_size],
            actions: vec![0.0; len * action_size],
            log_probs: vec![0.0; len],
            values: vec![0.0; len],
            rewards: vec![0.0; len],
            ends: vec![StepEnd::Continue; len],
            advantages: vec![0.0; len],
            returns: vec![0.0; len],
            next_values: vec![0.0; num_envs],
            noise: vec![0.0; num_envs * action_size],
            env_actions: vec![0.0; num_envs * action_size],
            truncated: Vec::with_capacity(num_envs),
            discounted: vec![0.0; num_envs],
            discounted_f32: vec![0.0; num_envs],
            final_obs: vec![0.0; num_envs * obs_size],
            final_values: vec![0.0; num_envs],
            indices: vec![0; len],
        }
    }
}

/// Sums over the episodes finished in a rollout.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub(crate) struct EpisodeTotals {
    count: usize,
    returns: f64,
    lengths: f64,
    terms: [f64; REWARD_TERMS],
    terminated: usize,
    /// Sum of the raw (unscaled) rewards of every step.
    raw_reward: f64,
    /// Seconds spent in the env.
    env_s: f64,
    /// Sums of each term over every step of the rollout.
    step_terms: Option<[f64; REWARD_TERMS]>,
}

impl EpisodeTotals {
    fn add(&mut self, episode: &EpisodeStats) {
        self.count += 1;
        self.terminated += usize::from(episode.reason.is_termination());
        self.returns += episode.episode_return;
        self.lengths += episode.length as f64;
        let steps = episode.length.max(1) as f64;
        for (sum, term) in self.terms.iter_mut().zip(&episode.terms) {
            *sum += term / steps;
        }
    }

    /// Adds another rollout's sums (the env seconds: the slower of the two).
    fn merge(&mut self, other: &EpisodeTotals) {
        self.count += other.count;
        self.returns += other.returns;
        self.lengths += other.lengths;
        for (sum, t) in self.terms.iter_mut().zip(&other.terms) {
            *sum += t;
        }
        self.terminated += other.terminated;
        self.raw_reward += other.raw_reward;
        self.env_s = self.env_s.max(other.env_s);
        if let Some(theirs) = other.step_terms {
            let sums = self.step_terms.get_or_insert([0.0; REWARD_TERMS]);
            for (sum, t) in sums.iter_mut().zip(&theirs) {
                *sum += t;
            }
        }
    }

    fn mean(&self, sum: f64) -> Option<f64> {
        (self.count > 0).then(|| sum / self.count as f64)
    }
}

/// Loss statistics of an update's epochs.
#[derive(Default)]
struct Losses {
    policy: f64,
    value: f64,
    entropy: f64,
    approx_kl: f64,
    clip_fraction: f64,
    epochs: usize,
}

/// A tensor of the given shape on `device`, copied from `data`.
fn to_tensor<T: tch::kind::Element, const D: usize>(
    data: &[T],
    shape: [usize; D],
    device: Device,
) -> Result<Tensor, tch::TchError> {
    Tensor::f_from_slice(data)?
        .f_view(&shape.map(|d| d as i64)[..])?
        .f_to_device(device)
}

/// Checks the lengths of an env's outputs for `n` envs and observations of `o`.
fn check_view(view: &StepView<'_>, n: usize, o: usize) -> Result<(), AdapterError> {
    for (what, expected, got) in [
        ("env observations", n * o, view.obs.len()),
        ("env final observations", n * o, view.final_obs.len()),
        ("env rewards", n, view.reward.len()),
        ("env terminated flags", n, view.terminated.len()),
        ("env truncated flags", n, view.truncated.len()),
    ] {
        if expected != got {
            return Err(AdapterError::Shape {
                what,
                expected,
                got,
            });
        }
    }
    Ok(())
}

/// Fails on the first NaN or infinite value of rows of `row_len`.
fn check_finite(what: &'static str, values: &[f32], row_len: usize) -> Result<(), AdapterError> {
    match values.iter().position(|x| !x.is_finite()) {
        None => Ok(()),
        Some(k) => Err(AdapterError::NonFinite {
            what,
            env: k / row_len,
            component: k % row_len,
            value: values[k],
        }),
    }
}

/// `1 - Var(returns - values) / Var(returns)`, None when the returns are constant.
fn explained_variance(values: &[f32], returns: &[f32]) -> Option<f64> {
    fn variance(xs: impl Iterator<Item = f64> + Clone) -> f64 {
        let n = xs.clone().count() as f64;
        let mean = xs.clone().sum::<f64>() / n;
        xs.map(|x| (x - mean) * (x - mean)).sum::<f64>() / n
    }
    let var_returns = variance(returns.iter().map(|&r| f64::from(r)));
    let var_residual = variance(
        returns
            .iter()
            .zip(values)
            .map(|(&r, &v)| f64::from(r) - f64::from(v)),
    );
    (var_returns > 0.0).then(|| 1.0 - var_residual / var_returns)
}
