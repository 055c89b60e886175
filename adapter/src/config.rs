//! PPO hyperparameters and the two presets.

use serde::{Deserialize, Serialize};
use tch::Device;

use crate::AdapterError;

/// Most hidden layers [`PpoConfig::validate`] accepts (the presets have 2).
pub const MAX_HIDDEN_LAYERS: usize = 8;

/// Most env steps in one update's batch (`num_envs * num_steps`, checked by
/// [`crate::Trainer`] before its rollout buffers are allocated; 2^22 steps of a 64-value
/// observation are 1 GiB of f32), and so also the most steps per env in one rollout.
pub const MAX_BATCH_STEPS: usize = 1 << 22;

/// Widest hidden layer [`PpoConfig::validate`] accepts (the presets have 64): a corrupt
/// checkpoint header cannot make the loader allocate gigabytes of weights.
pub const MAX_HIDDEN_WIDTH: usize = 4096;

/// How the policy's Gaussian log standard deviation is produced.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "mode", rename_all = "snake_case")]
pub enum LogStd {
    /// One trainable parameter per action component, shared by all states (CleanRL's
    /// choice), initialised to `init`.
    StateIndependent {
        /// Initial log standard deviation (0: std 1; -0.5: std 0.61).
        init: f64,
    },
    /// A linear head on the actor's last hidden layer, clamped to `[-5, 2]`; its weights
    /// start near zero (orthogonal, gain 0.01) and its bias at `init`.
    StateDependent {
        /// Initial bias of the head, i.e. the initial log standard deviation.
        init: f64,
    },
}

/// Where the networks live. Both choices run the same code.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DeviceChoice {
    /// The CPU (bit-exact determinism and resume are guaranteed there).
    #[default]
    Cpu,
    /// The first CUDA GPU when there is one, the CPU otherwise.
    CudaIfAvailable,
}

impl DeviceChoice {
    /// The tch device.
    pub fn device(&self) -> Device {
        match self {
            Self::Cpu => Device::Cpu,
            Self::CudaIfAvailable => Device::cuda_if_available(),
        }
    }
}

/// PPO hyperparameters (names and meaning as in CleanRL's `ppo_continuous_action.py`).
///
/// The batch of one update is `num_envs * num_steps` env steps; `num_envs` is the
/// environment's, so the same config works for any number of envs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PpoConfig {
    /// Env steps of the whole run (all envs together); training stops once reached.
    pub total_steps: u64,
    /// Steps per env in one rollout.
    pub num_steps: usize,
    /// Adam's learning rate (at the start of the run when annealed).
    pub learning_rate: f64,
    /// Anneal the learning rate linearly to 0 over `total_steps`.
    pub anneal_lr: bool,
    /// Discount factor.
    pub gamma: f64,
    /// GAE's lambda.
    pub gae_lambda: f64,
    /// Minibatches per epoch (must divide the batch).
    pub num_minibatches: usize,
    /// Passes over the batch per update.
    pub update_epochs: usize,
    /// Normalise advantages per minibatch.
    pub norm_adv: bool,
    /// Scale rewards by the running standard deviation of the discounted return (and clip
    /// to +-10), as gymnasium's `NormalizeReward` in CleanRL's script: keeps the value
    /// targets near 1, so that the critic's gradients do not dominate the shared gradient
    /// clipping.
    pub norm_reward: bool,
    /// PPO's clipping coefficient (policy ratio, and value change when `clip_vloss`).
    pub clip_coef: f64,
    /// Clip the value loss as in the PPO implementation details.
    pub clip_vloss: bool,
    /// Entropy bonus coefficient.
    pub ent_coef: f64,
    /// Value loss coefficient.
    pub vf_coef: f64,
    /// Global gradient norm clipping threshold.
    pub max_grad_norm: f64,
    /// Stop an update's epochs early once an epoch's mean approximate KL exceeds this.
    pub target_kl: Option<f64>,
    /// Adam's epsilon (1e-5 as CleanRL, not torch's 1e-8).
    pub adam_eps: f64,
    /// Seed of everything random: initial weights, env resets, action noise, minibatches.
    pub seed: u64,
    /// Hidden layer sizes of the actor and of the critic (tanh activations): at most
    /// [`MAX_HIDDEN_LAYERS`] layers of 1 to [`MAX_HIDDEN_WIDTH`] units.
    pub hidden: Vec<usize>,
    /// Log standard deviation mode.
    pub log_std: LogStd,
    /// Device of the networks.
    pub device: DeviceChoice,
    /// libtorch intra-op threads (`tch::set_num_threads`, process-wide). Results are
    /// identical across runs with the same value, not across values.
    pub num_threads: usize,
}

impl PpoConfig {
    /// The paper's budget: 80,000 env steps at learning rate 1e-3; everything else as
    /// [`PpoConfig::default`]. With 128 envs an update is 8,192 steps and
    /// [`Trainer::train`](crate::Trainer::train) runs 10 of them (it stops once at least
    /// `total_steps` are done).
    pub fn paper() -> Self {
        Self {
            total_steps: 80_000,
            learning_rate: 1e-3,
            ..Self::default()
        }
    }

    /// Checks every field, naming the first invalid one.
    pub fn validate(&self) -> Result<(), AdapterError> {
        let bad = |field: &'static str, problem: &str| {
            Err(AdapterError::Config {
                field,
                problem: problem.to_string(),
            })
        };
        let positive = |x: f64| x.is_finite() && x > 0.0;
        let fraction = |x: f64| (0.0..=1.0).contains(&x);
        let non_negative = |x: f64| x.is_finite() && x >= 0.0;
        if self.total_steps == 0 {
            return bad("total_steps", "must be positive");
        }
        if !(1..=MAX_BATCH_STEPS).contains(&self.num_steps) {
            return bad(
                "num_steps",
                &format!("is {}, expected 1 to {MAX_BATCH_STEPS}", self.num_steps),
            );
        }
        if !positive(self.learning_rate) {
            return bad("learning_rate", "must be positive and finite");
        }
        if !fraction(self.gamma) {
            return bad("gamma", "must be in [0, 1]");
        }
        if !fraction(self.gae_lambda) {
            return bad("gae_lambda", "must be in [0, 1]");
        }
        if self.num_minibatches == 0 {
            return bad("num_minibatches", "must be positive");
        }
        if self.update_epochs == 0 {
            return bad("update_epochs", "must be positive");
        }
        if !positive(self.clip_coef) {
            return bad("clip_coef", "must be positive and finite");
        }
        if !non_negative(self.ent_coef) {
            return bad("ent_coef", "must be non-negative and finite");
        }
        if !non_negative(self.vf_coef) {
            return bad("vf_coef", "must be non-negative and finite");
        }
        if !positive(self.max_grad_norm) {
            return bad("max_grad_norm", "must be positive and finite");
        }
        if self.target_kl.is_some_and(|kl| !positive(kl)) {
            return bad("target_kl", "must be positive and finite when set");
        }
        if !positive(self.adam_eps) {
            return bad("adam_eps", "must be positive and finite");
        }
        if self.hidden.len() > MAX_HIDDEN_LAYERS {
            return bad(
                "hidden",
                &format!(
                    "has {} layers, at most {MAX_HIDDEN_LAYERS} are allowed",
                    self.hidden.len()
                ),
            );
        }
        if let Some((i, &w)) = self
            .hidden
            .iter()
            .enumerate()
            .find(|&(_, &w)| !(1..=MAX_HIDDEN_WIDTH).contains(&w))
        {
            return bad(
                "hidden",
                &format!("layer {i} has {w} units, expected 1 to {MAX_HIDDEN_WIDTH}"),
            );
        }
        let log_std_init = match self.log_std {
            LogStd::StateIndependent { init } | LogStd::StateDependent { init } => init,
        };
        if !log_std_init.is_finite() {
            return bad("log_std", "init must be finite");
        }
        if self.num_threads == 0 {
            return bad("num_threads", "must be at least 1");
        }
        Ok(())
    }
}

impl Default for PpoConfig {
    /// A run that trains the adapter well on this machine in minutes: 10,000,000 env steps
    /// (the paper's 80,000 are about 500 episodes of 15 s, too few for PPO to converge on
    /// precise tracking); rollouts of 64 steps per env (with the command line's 128 envs,
    /// 8,192 steps per update); 4 minibatches of 2,048 and 5 epochs (large minibatches
    /// keep the update to about a third of the time of a rollout on two CPU cores,
    /// CleanRL's 32 x 10 would spend 90 % of the time in tiny optimiser steps); learning
    /// rate 3e-4 annealed; rewards scaled by the return's running std; an initial action
    /// noise of std 0.1 (log std -2.3) in the normalised action space, i.e. 0.5 m/s^2 and
    /// 0.1 rad/s: CleanRL's std 1 would be +-5 m/s^2 of noise, ending most episodes within
    /// a second (docs/rl-adapter.md has the runs behind these choices).
    fn default() -> Self {
        Self {
            total_steps: 10_000_000,
            num_steps: 64,
            learning_rate: 3e-4,
            anneal_lr: true,
            gamma: 0.99,
            gae_lambda: 0.95,
            num_minibatches: 4,
            update_epochs: 5,
            norm_adv: true,
            norm_reward: true,
            clip_coef: 0.2,
            clip_vloss: true,
            ent_coef: 0.0,
            vf_coef: 0.5,
            max_grad_norm: 0.5,
            target_kl: None,
            adam_eps: 1e-5,
            seed: 1,
            hidden: vec![64, 64],
            log_std: LogStd::StateIndependent { init: -2.3 },
            device: DeviceChoice::Cpu,
            num_threads: 1,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_are_valid_and_round_trip_through_json() {
        for config in [PpoConfig::default(), PpoConfig::paper()] {
            config.validate().unwrap();
            let json = serde_json::to_string(&config).unwrap();
            assert_eq!(serde_json::from_str::<PpoConfig>(&json).unwrap(), config);
        }
        assert_eq!(PpoConfig::paper().total_steps, 80_000);
        assert_eq!(PpoConfig::paper().learning_rate, 1e-3);
    }

    #[test]
    fn validation_names_the_field() {
        let config = PpoConfig {
            gae_lambda: 1.5,
            ..PpoConfig::default()
        };
        let err = config.validate().unwrap_err().to_string();
        assert!(err.contains("gae_lambda"), "{err}");
    }

    #[test]
    fn hidden_layers_are_bounded() {
        let with = |hidden: Vec<usize>| {
            PpoConfig {
                hidden,
                ..PpoConfig::default()
            }
            .validate()
        };
        with(vec![MAX_HIDDEN_WIDTH; MAX_HIDDEN_LAYERS]).unwrap();
        with(vec![]).unwrap();
        for (hidden, problem) in [
            (
                vec![50_000, 50_000],
                "layer 0 has 50000 units, expected 1 to 4096",
            ),
            (vec![64, 0], "layer 1 has 0 units"),
            (vec![16; 9], "has 9 layers, at most 8"),
        ] {
            let err = with(hidden).unwrap_err().to_string();
            assert!(err.contains("`hidden`") && err.contains(problem), "{err}");
        }
    }
}
