//! The RL adapter as a tracker: a trained checkpoint drives the closed-loop simulator
//! wherever LQR or iLQR can (`--tracker rl:PATH`).
//!
//! The tracker builds exactly the observation the training env built (the same function,
//! [`tracking_observation`], from the same state, plan, time and previous action), takes
//! the policy's mean action, clipped to [-1, 1], and scales it with the env's action
//! scales; with `action.residual_lqr` it adds the command to the base tracker's
//! (`action.base_tracker`: nuPlan's LQR or iLQR), which it computes as the env does (default
//! parameters, the same state and plan). The env configuration comes from the checkpoint's metadata (`env_config`,
//! written by `gapsim train-adapter`), so a checkpoint cannot be driven with another
//! observation layout or other action scales.

use crate::checkpoint::{read_file, Checkpoint};
use crate::{AdapterError, InferencePolicy};
use gapsim_env::dynamics::Command;
use gapsim_env::rl::{observation_layout, tracking_observation, EnvConfig};
use gapsim_env::state::EgoState;
use gapsim_env::tracker::{ClassicTracker, TrackError, Tracker};
use gapsim_env::trajectory::Trajectory;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Key of the env configuration in a checkpoint's metadata.
pub const ENV_CONFIG_KEY: &str = "env_config";

/// A checkpoint read once and checked, from which one [`RlAdapter`] per scenario is built
/// (cheaply: from memory).
#[derive(Debug, Clone)]
pub struct AdapterCheckpoint {
    bytes: Arc<[u8]>,
    path: PathBuf,
    env: EnvConfig,
}

impl AdapterCheckpoint {
    /// Reads the checkpoint at `path` and checks that it can drive as a tracker: it holds
    /// the env configuration it was trained with, its observation layout is the one this
    /// version of gapsim computes from that configuration, and the layout needs no
    /// scenario context (no agents, no lane points).
    pub fn load(path: impl AsRef<Path>) -> Result<Self, AdapterError> {
        let path = path.as_ref();
        let bytes: Arc<[u8]> = read_file(path)?.into();
        let checkpoint = Checkpoint::from_bytes(&bytes, path, None)?;
        let bad = |problem: String| AdapterError::Checkpoint {
            path: path.to_path_buf(),
            problem,
        };
        let env_json = checkpoint.header.meta.get(ENV_CONFIG_KEY).ok_or_else(|| {
            bad(format!(
                "no `{ENV_CONFIG_KEY}` in its metadata: not written by `gapsim train-adapter`"
            ))
        })?;
        let env: EnvConfig = serde_json::from_value(env_json.clone())
            .map_err(|e| bad(format!("invalid `{ENV_CONFIG_KEY}`: {e}")))?;
        env.validate()
            .map_err(|e| bad(format!("invalid `{ENV_CONFIG_KEY}`: {e}")))?;
        let layout = observation_layout(&env.observation);
        if layout != checkpoint.header.observation_layout {
            return Err(AdapterError::LayoutMismatch {
                path: path.to_path_buf(),
                stored: checkpoint.header.observation_layout,
                expected: layout,
            });
        }
        if env.observation.agents > 0 || env.observation.lane_points > 0 {
            return Err(bad(format!(
                "trained with agents ({}) or lane points ({}) in its observation; a tracker sees only the ego and the plan",
                env.observation.agents, env.observation.lane_points
            )));
        }
        if checkpoint.header.action_size != 2 {
            return Err(bad(format!(
                "its policy has {} action components, a tracker needs 2",
                checkpoint.header.action_size
            )));
        }
        Ok(Self {
            bytes,
            path: path.to_path_buf(),
            env,
        })
    }

    /// The env configuration the policy was trained with.
    pub fn env_config(&self) -> &EnvConfig {
        &self.env
    }

    /// The file the checkpoint was read from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// A fresh tracker driven by this checkpoint's policy.
    pub fn tracker(&self) -> Result<RlAdapter, AdapterError> {
        let layout = observation_layout(&self.env.observation);
        let checkpoint = Checkpoint::from_bytes(&self.bytes, &self.path, Some(&layout))?;
        let policy = InferencePolicy::from_checkpoint(checkpoint)?;
        Ok(RlAdapter {
            obs: vec![0.0; policy.obs_size()],
            policy,
            env: self.env.clone(),
            action: [0.0; 2],
            prev: [0.0; 2],
            plans: PlanPair::default(),
            base: (self.env.action.residual_lqr || self.env.observation.lqr_command)
                .then(|| self.env.action.base_tracker.build()),
        })
    }
}

/// The RL adapter: a trained policy as a [`Tracker`] (deterministic: the mean action).
pub struct RlAdapter {
    policy: InferencePolicy,
    env: EnvConfig,
    obs: Vec<f32>,
    action: [f32; 2],
    prev: [f64; 2],
    /// The last plan seen (its revision), and the one before it, for a layout with
    /// `previous_plan`.
    plans: PlanPair,
    /// The base tracker, for `action.residual_lqr` or `observation.lqr_command`.
    base: Option<ClassicTracker>,
}

/// The last two distinct plans a tracker was given (told apart by their revision).
#[derive(Debug, Default)]
struct PlanPair {
    last: Trajectory,
    last_revision: Option<u64>,
    previous: Trajectory,
    has_previous: bool,
}

impl PlanPair {
    /// Takes `plan` as the newest; returns the plan before it, if any.
    fn see(&mut self, plan: &Trajectory) -> Option<&Trajectory> {
        if self.last_revision != Some(plan.revision()) {
            if self.last_revision.is_some() {
                std::mem::swap(&mut self.previous, &mut self.last);
                self.has_previous = true;
            }
            if self.last.assign(plan.states()).is_err() {
                // not a valid trajectory (the tracker then fails on it): no plan held
                self.clear();
                return None;
            }
            self.last_revision = Some(plan.revision());
        }
        self.has_previous.then_some(&self.previous)
    }

    fn clear(&mut self) {
        self.last_revision = None;
        self.has_previous = false;
    }
}

impl RlAdapter {
    fn fail(reason: String) -> TrackError {
        TrackError::Solver {
            tracker: "rl-adapter",
            reason,
        }
    }
}

impl Tracker for RlAdapter {
    fn reset(&mut self) {
        self.prev = [0.0; 2];
        self.plans.clear();
    }

    fn track(
        &mut self,
        current_us: i64,
        next_us: i64,
        state: &EgoState,
        trajectory: &Trajectory,
    ) -> Result<Command, TrackError> {
        let base = match self.base.as_mut() {
            Some(tracker) => tracker.track(current_us, next_us, state, trajectory)?,
            None => Command::default(),
        };
        let previous = if self.env.observation.previous_plan {
            self.plans.see(trajectory)
        } else {
            None
        };
        tracking_observation(
            &self.env.observation,
            state,
            trajectory,
            previous,
            current_us,
            self.prev,
            [base.accel, base.steering_rate],
            &mut self.obs,
        )
        .map_err(|e| Self::fail(e.to_string()))?;
        self.policy
            .act(&self.obs, 1, &mut self.action)
            .map_err(|e| Self::fail(e.to_string()))?;
        let u = [f64::from(self.action[0]), f64::from(self.action[1])];
        self.prev = u;
        Ok(self.env.action.command(u, base))
    }
}
