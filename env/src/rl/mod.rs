//! The vectorized tracking environment: N episodes stepped together, in parallel, over
//! contiguous struct-of-arrays buffers that are reused every step.
//!
//! Each episode is one scenario in closed loop: a frozen [`Planner`](crate::planner::Planner)
//! plans from the simulated state, the policy's action (acceleration, steering rate) drives
//! the vehicle model, agents replay their logs or follow IDM. It is the simulator of
//! [`crate::sim`] (the same [`Episode`](crate::sim::Episode) step), with the tracker replaced
//! by the action. See `docs/rl-env.md` for the observation layout, the reward and the
//! autoreset semantics.
//!
//! [`VectorEnv`] is the interface the PPO trainer and the Python bindings drive; [`VecEnv`]
//! implements it.

mod config;
mod env_planner;
mod observation;
mod plan_noise;
mod reward;
mod slot;
mod termination;
mod vec_env;

pub use config::{
    ActionConfig, BaseTracker, EnvConfig, EpisodeOrder, ObservationConfig, Perturbation, PlanNoise,
    RewardWeights, TerminationConfig, TrackingTarget,
};
pub use env_planner::{EnvPlanner, PlannerFactory};
pub use observation::{
    observation_layout, observation_size, tracking_observation, OBSERVATION_VERSION,
};
pub use reward::{
    comfort_excess, RewardInput, RewardTerms, MAX_TRACKING_HORIZON, REWARD_TERMS, REWARD_TERM_NAMES,
};
pub use vec_env::{VecEnv, MAX_NUM_ENVS};

use thiserror::Error;

/// What the environment returns for an episode that ended at the previous step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AutoresetMode {
    /// gymnasium's default and EnvPool's: the step that ends an episode returns its final
    /// observation; the NEXT `step` call ignores that env's action, resets it and returns
    /// the first observation of the new episode with reward 0 and both flags false.
    #[default]
    NextStep,
    /// The step that ends an episode resets it at once: it returns the new episode's first
    /// observation, and the final observation of the old one in `final_obs`.
    SameStep,
}

impl AutoresetMode {
    /// gymnasium's name of the mode (`AutoresetMode.NEXT_STEP.value` etc.).
    pub fn name(&self) -> &'static str {
        match self {
            Self::NextStep => "NextStep",
            Self::SameStep => "SameStep",
        }
    }
}

/// Why an episode ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DoneReason {
    /// The scenario's last iteration was reached (truncation).
    #[default]
    EndOfScenario,
    /// The ego deviated from the planned position beyond the bound (termination).
    Deviation,
    /// At-fault collision (termination).
    Collision,
    /// The ego left the drivable area (termination).
    OffRoad,
    /// The planner or the simulation failed (truncation; the message is in `error`).
    Failure,
}

impl DoneReason {
    /// Whether the episode was terminated (an MDP terminal state) rather than truncated.
    pub fn is_termination(&self) -> bool {
        matches!(self, Self::Deviation | Self::Collision | Self::OffRoad)
    }

    /// A short name.
    pub fn name(&self) -> &'static str {
        match self {
            Self::EndOfScenario => "end_of_scenario",
            Self::Deviation => "deviation",
            Self::Collision => "collision",
            Self::OffRoad => "off_road",
            Self::Failure => "failure",
        }
    }
}

/// Statistics of a finished episode.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct EpisodeStats {
    /// Index of the env (0..num_envs) the episode ran in.
    pub env: usize,
    /// Index of the scenario in the env's scenario list.
    pub scenario: usize,
    /// Sum of rewards.
    pub episode_return: f64,
    /// Number of steps.
    pub length: usize,
    /// Sum of each weighted reward term over the episode (order of [`REWARD_TERM_NAMES`]).
    pub terms: [f64; REWARD_TERMS],
    /// Why it ended.
    pub reason: DoneReason,
    /// The error message when `reason` is [`DoneReason::Failure`].
    pub error: Option<String>,
    /// nuPlan's closed-loop score of the episode (when [`EnvConfig::episode_metrics`] is set
    /// and the episode ran from iteration 0 to the end of its scenario).
    pub cls: Option<f64>,
}

/// The outputs of one `reset` or `step`, borrowed from the environment's buffers.
#[derive(Debug, Clone, Copy)]
pub struct StepView<'a> {
    /// Observations, `num_envs * observation_size`, row-major (one row per env).
    pub obs: &'a [f32],
    /// Rewards, one per env.
    pub reward: &'a [f32],
    /// Whether each env's episode reached a terminal state at this step.
    pub terminated: &'a [bool],
    /// Whether each env's episode was cut off (end of scenario, failure) at this step.
    pub truncated: &'a [bool],
    /// The final observation of each env whose episode ended at this step (row-major like
    /// `obs`; rows of other envs are unspecified). In [`AutoresetMode::NextStep`] it equals
    /// `obs` for those rows.
    pub final_obs: &'a [f32],
    /// The episodes that ended at this step, in env order.
    pub finished: &'a [EpisodeStats],
}

/// A batch of environments stepped together (the interface of the trainer and bindings).
pub trait VectorEnv: Send {
    /// Number of environments.
    fn num_envs(&self) -> usize;
    /// Length of one observation row.
    fn observation_size(&self) -> usize;
    /// Length of one action row.
    fn action_size(&self) -> usize;
    /// The autoreset mode.
    fn autoreset_mode(&self) -> AutoresetMode;
    /// Starts every env on a new episode; the same seed gives the same episodes.
    fn reset(&mut self, seed: u64) -> Result<StepView<'_>, RlError>;
    /// Applies one action row per env (`num_envs * action_size`, normalised to [-1, 1]).
    fn step(&mut self, actions: &[f32]) -> Result<StepView<'_>, RlError>;
    /// The weighted reward terms of the last step (`num_envs * REWARD_TERMS`, order of
    /// [`REWARD_TERM_NAMES`]), for envs that report them.
    fn reward_terms(&self) -> Option<&[f32]> {
        None
    }
}

/// Errors of the environment's API (bad arguments; failures inside an episode end that
/// episode instead, see [`DoneReason::Failure`]).
#[derive(Debug, Clone, PartialEq, Error)]
pub enum RlError {
    /// The action buffer has the wrong length.
    #[error("actions: expected {expected} values ({num_envs} envs x {action_size}), got {got}")]
    ActionShape {
        /// Expected length.
        expected: usize,
        /// Number of envs.
        num_envs: usize,
        /// Action size.
        action_size: usize,
        /// Length given.
        got: usize,
    },
    /// An action is NaN or infinite.
    #[error("action of env {env}, component {component} ({name}) is not finite: {value}")]
    NonFiniteAction {
        /// Env index.
        env: usize,
        /// Component index.
        component: usize,
        /// Component name.
        name: &'static str,
        /// The value.
        value: f32,
    },
    /// `step` was called before `reset`.
    #[error("step called before reset")]
    NotReset,
    /// The configuration is invalid.
    #[error("env config: `{field}` {problem}")]
    Config {
        /// The field.
        field: &'static str,
        /// What is wrong.
        problem: String,
    },
    /// A batch planner failed, or wrote a plan that does not cover the step.
    #[error("batch planner: {reason}")]
    Planner {
        /// Why.
        reason: String,
    },
    /// An episode could not start (every attempt to reset it failed).
    #[error("env {env}: cannot start an episode on scenario {scenario}: {reason}")]
    Reset {
        /// Env index.
        env: usize,
        /// Scenario index.
        scenario: usize,
        /// Why.
        reason: String,
    },
}
