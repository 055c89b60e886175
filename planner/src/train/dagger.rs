//! DAgger (Ross et al. 2011) with the generator's expert: the network drives fresh training
//! scenarios in closed loop, and every few iterations the generator's expert takes over
//! from the state the network led the ego to ([`expert_takeover`]). Each takeover is a
//! training sample: the history the network made, and as target the expert's answer from
//! there. nuPlan's logs cannot answer such a question; this world's driver model can.
//!
//! A DAgger epoch of a streamed run trains on as many samples as any other: the takeover
//! samples take the place of randomly chosen samples of the epoch's logs, so the learning
//! rate schedule and the optimiser steps are those of the same run without DAgger.
//!
//! Epoch `e >= from_epoch` drives the network trained through epoch `e - 1` on the
//! scenarios of [`dagger_jobs`] (`per_type` of each type, seeds of their own stream, never
//! an evaluation suite's), and the replaced samples are drawn with stream `2^48 + e` of the
//! run's seed.

use std::collections::HashSet;

use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use gapsim_env::scenario::generate::{expert_takeover, mix, Contact, TakeoverLog, MAX_PER_TYPE};
use gapsim_env::scenario::{Scenario, ScenarioType};
use gapsim_env::state::EgoState;

use super::stream::epoch_jobs;
use super::Dataset;
use crate::error::PlannerError;
use crate::features::{FeatureBuilder, FeatureConfig, SceneFeatures};

/// The stream of the scenarios DAgger drives (apart from the training epochs' streams).
const DAGGER_STREAM: u64 = 0xDA66_E500;

/// How a streamed run gathers takeover samples.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DaggerConfig {
    /// The first epoch (0-based) that trains with takeover samples; the network of the
    /// epochs before it drives.
    pub from_epoch: usize,
    /// Scenarios of each of the 14 types driven per DAgger epoch.
    pub per_type: usize,
    /// Iterations between two takeovers of one drive (0.1 s each).
    pub every: usize,
}

impl Default for DaggerConfig {
    fn default() -> Self {
        Self {
            from_epoch: 2,
            per_type: 20,
            every: 10,
        }
    }
}

impl DaggerConfig {
    /// Checks the values against the run's `epochs`.
    pub fn validate(&self, epochs: usize) -> Result<(), PlannerError> {
        let bad = |problem: String| {
            Err(PlannerError::Config {
                field: "dagger",
                problem,
            })
        };
        if self.from_epoch == 0 || self.from_epoch >= epochs {
            return bad(format!(
                "from_epoch must be in 1..{epochs} (a trained network drives, and an epoch is left to train on its takeovers), got {}",
                self.from_epoch
            ));
        }
        if !(1..=MAX_PER_TYPE).contains(&self.per_type) {
            return bad(format!(
                "per_type must be in 1..={MAX_PER_TYPE}, got {}",
                self.per_type
            ));
        }
        if !(1..=150).contains(&self.every) {
            return bad(format!(
                "every must be in 1..=150 iterations, got {}",
                self.every
            ));
        }
        Ok(())
    }
}

/// The (type, seed) pairs DAgger drives in epoch `epoch` of a run with `seed`: those of
/// the stream with a seed of their own.
pub fn dagger_jobs(
    seed: u64,
    epoch: usize,
    per_type: usize,
    reserved: &HashSet<u64>,
) -> Vec<(ScenarioType, u64)> {
    epoch_jobs(mix(seed, DAGGER_STREAM), epoch, per_type, reserved)
}

/// The takeover samples of one closed-loop drive.
#[derive(Debug, Default)]
pub struct Takeovers {
    /// The samples.
    pub samples: Vec<SceneFeatures>,
    /// Takeovers whose expert continuation touched an agent (no sample).
    pub unclean_agent: usize,
    /// Takeovers whose expert continuation left the drivable area (no sample).
    pub unclean_off_road: usize,
    /// Of the unclean ones, those whose contact is already at the first frame after the
    /// takeover: the drive's state itself was in it.
    pub unclean_at_once: usize,
}

impl Takeovers {
    /// All unclean takeovers.
    pub fn unclean(&self) -> usize {
        self.unclean_agent + self.unclean_off_road
    }

    /// Adds `other`'s samples and counts.
    pub fn merge(&mut self, other: Takeovers) {
        self.samples.extend(other.samples);
        self.unclean_agent += other.unclean_agent;
        self.unclean_off_road += other.unclean_off_road;
        self.unclean_at_once += other.unclean_at_once;
    }
}

/// The takeover samples of `drive`, the ego states of a closed-loop run of `scenario` (one
/// per iteration, iteration 0 at frame `first_frame`): at iterations
/// `every`, `2 every`, ... the expert takes over from the drive's state, with the drive's
/// states as the ego's history (the log's before iteration 0), and the sample is built
/// there as from any log. Takeovers without the features' full future after them are not
/// made.
pub fn takeover_samples(
    scenario: &Scenario,
    first_frame: usize,
    drive: &[EgoState],
    every: usize,
    features: &FeatureConfig,
) -> Result<Takeovers, PlannerError> {
    let mut out = Takeovers::default();
    let mut builder = FeatureBuilder::new(scenario, features.clone())?;
    let (history, future) = (features.history_steps, features.future_steps);
    for k in (every..drive.len()).step_by(every.max(1)) {
        let frame = first_frame + k;
        if frame + future >= scenario.frames() {
            break;
        }
        let own = &drive[(k + 1).saturating_sub(history)..=k];
        let log =
            expert_takeover(scenario, frame, own, future).map_err(|e| PlannerError::Scenario {
                scenario: scenario.name.clone(),
                problem: e.problem,
            })?;
        match log {
            TakeoverLog::Clean(taken) => out.samples.push(builder.from_log(&taken, frame)?),
            TakeoverLog::Unclean(contact) => {
                let at = match contact {
                    Contact::Agent { frame, .. } => {
                        out.unclean_agent += 1;
                        frame
                    }
                    Contact::OffRoad { frame } => {
                        out.unclean_off_road += 1;
                        frame
                    }
                };
                out.unclean_at_once += usize::from(at == frame + 1);
            }
        }
    }
    Ok(out)
}

impl Dataset {
    /// Puts `extra` in the place of as many samples, drawn at random with `rng` (all of
    /// them when `extra` has more; then the surplus of `extra` is left out).
    pub fn replace_some(&mut self, mut extra: Vec<SceneFeatures>, rng: &mut ChaCha8Rng) -> usize {
        let mut slots: Vec<usize> = (0..self.samples.len()).collect();
        slots.shuffle(rng);
        extra.truncate(slots.len());
        let n = extra.len();
        for (slot, sample) in slots.into_iter().zip(extra) {
            self.samples[slot] = sample;
        }
        n
    }
}

/// The RNG that draws the samples DAgger replaces in epoch `epoch` of a run with `seed`.
pub fn replace_rng(seed: u64, epoch: usize) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream((1 << 48) + epoch as u64);
    rng
}
