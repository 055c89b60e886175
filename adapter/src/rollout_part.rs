//! One worker's share of an update's rollout, for PPO with rollouts collected in other
//! processes or on other machines (`python -m gapsim.distributed train-adapter`, on Ray).
//!
//! A worker loads the driver's current checkpoint, collects `num_steps` steps of its own
//! envs with [`Trainer::collect_part`](crate::Trainer::collect_part) and sends the part
//! back as bytes ([`RolloutPart::to_bytes`], postcard); the driver joins the parts of all
//! workers with [`Trainer::update_from_parts`](crate::Trainer::update_from_parts) and runs
//! the PPO epochs. Each worker draws from its own part of the update's random stream, so a
//! run is a function of the seed and the number of workers and their envs, whatever the
//! timing; one worker gives exactly the single-process run.

use serde::{Deserialize, Serialize};

use crate::gae::StepEnd;
use crate::normalizer::ObsNormalizer;
use crate::ppo::EpisodeTotals;
use crate::AdapterError;

/// The most rollout workers one update takes (each owns 2^60 words of the update's
/// 2^68-word random stream).
pub const MAX_WORKERS: u32 = 256;

/// One worker's rollout of an update: `steps` steps of `num_envs` envs, laid out
/// step-major as the trainer's own buffers, with the normaliser statistics it left.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RolloutPart {
    pub(crate) format: String,
    pub(crate) update: u64,
    pub(crate) worker: u32,
    pub(crate) num_envs: usize,
    pub(crate) steps: usize,
    pub(crate) obs_size: usize,
    pub(crate) action_size: usize,
    /// Normalised observations, `steps + 1` blocks of `num_envs` rows.
    pub(crate) obs: Vec<f32>,
    pub(crate) actions: Vec<f32>,
    pub(crate) log_probs: Vec<f32>,
    pub(crate) values: Vec<f32>,
    pub(crate) rewards: Vec<f32>,
    pub(crate) ends: Vec<StepEnd>,
    pub(crate) next_values: Vec<f32>,
    /// The worker's normalisers after the rollout (the driver's state plus this part's
    /// rows).
    pub(crate) normalizer: ObsNormalizer,
    pub(crate) reward_normalizer: ObsNormalizer,
    /// The statistics of this part's rows alone.
    pub(crate) normalizer_delta: ObsNormalizer,
    pub(crate) reward_normalizer_delta: ObsNormalizer,
    /// Where the worker's random stream stood after the rollout (worker 0's continues
    /// into the driver's minibatch permutations).
    pub(crate) rng_word_pos: u128,
    pub(crate) episodes: EpisodeTotals,
    /// Seconds the worker spent collecting.
    pub(crate) rollout_s: f64,
}

impl RolloutPart {
    /// The format tag the bytes start with.
    pub const FORMAT: &'static str = "gapsim-rollout-part/1";

    /// The update the part was collected for.
    pub fn update(&self) -> u64 {
        self.update
    }

    /// The worker that collected it.
    pub fn worker(&self) -> u32 {
        self.worker
    }

    /// Envs of the part.
    pub fn num_envs(&self) -> usize {
        self.num_envs
    }

    /// Env steps the part holds (`num_envs x steps`).
    pub fn env_steps(&self) -> usize {
        self.num_envs * self.steps
    }

    /// Seconds the worker spent collecting it.
    pub fn rollout_seconds(&self) -> f64 {
        self.rollout_s
    }

    /// The part as bytes (postcard).
    pub fn to_bytes(&self) -> Result<Vec<u8>, AdapterError> {
        postcard::to_stdvec(self).map_err(|e| {
            AdapterError::Rollout(format!("cannot encode worker {}'s part: {e}", self.worker))
        })
    }

    /// A part read back from [`to_bytes`](Self::to_bytes)'s bytes, checked for consistency;
    /// `what` names the bytes in errors (a file, a worker).
    pub fn from_bytes(bytes: &[u8], what: &str) -> Result<Self, AdapterError> {
        let part: Self = postcard::from_bytes(bytes).map_err(|e| {
            AdapterError::Rollout(format!("{what}: not a {} rollout part: {e}", Self::FORMAT))
        })?;
        part.check()
            .map_err(|e| AdapterError::Rollout(format!("{what}: {e}")))?;
        Ok(part)
    }

    /// Checks the format tag, the buffer lengths against the sizes and that every value
    /// is finite.
    pub(crate) fn check(&self) -> Result<(), AdapterError> {
        let bad = |problem: String| Err(AdapterError::Rollout(problem));
        if self.format != Self::FORMAT {
            return bad(format!(
                "format `{}`, expected `{}`",
                self.format,
                Self::FORMAT
            ));
        }
        if self.worker >= MAX_WORKERS {
            return bad(format!(
                "worker {} (at most {MAX_WORKERS} workers)",
                self.worker
            ));
        }
        let (n, t, o, a) = (self.num_envs, self.steps, self.obs_size, self.action_size);
        let len = n
            .checked_mul(t)
            .filter(|_| n > 0 && t > 0 && o > 0 && a > 0);
        let Some(len) = len else {
            return bad(format!(
                "{n} envs x {t} steps of observations of {o}, actions of {a}"
            ));
        };
        for (what, got, expected) in [
            ("observations", self.obs.len(), (t + 1) * n * o),
            ("actions", self.actions.len(), len * a),
            ("log probabilities", self.log_probs.len(), len),
            ("values", self.values.len(), len),
            ("rewards", self.rewards.len(), len),
            ("step ends", self.ends.len(), len),
            ("next values", self.next_values.len(), n),
            ("normaliser", self.normalizer.size(), o),
            ("normaliser delta", self.normalizer_delta.size(), o),
            ("reward normaliser", self.reward_normalizer.size(), 1),
            (
                "reward normaliser delta",
                self.reward_normalizer_delta.size(),
                1,
            ),
        ] {
            if got != expected {
                return bad(format!(
                    "worker {}: {got} {what}, expected {expected}",
                    self.worker
                ));
            }
        }
        let finite = [
            &self.obs,
            &self.actions,
            &self.log_probs,
            &self.values,
            &self.rewards,
            &self.next_values,
        ]
        .iter()
        .all(|v| v.iter().all(|x| x.is_finite()))
            && self.ends.iter().all(|e| match e {
                StepEnd::Truncated { bootstrap } => bootstrap.is_finite(),
                _ => true,
            });
        let valid = [
            &self.normalizer,
            &self.reward_normalizer,
            &self.normalizer_delta,
            &self.reward_normalizer_delta,
        ]
        .iter()
        .all(|s| s.is_valid());
        if !finite || !valid {
            return bad(format!(
                "worker {}: a value or a statistic is not finite",
                self.worker
            ));
        }
        Ok(())
    }
}
