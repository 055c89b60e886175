//! Closed-loop simulation with nuPlan's timing (spec section 5) and a batched runner.
//!
//! One iteration: build the planner input (history buffer, traffic lights at the current
//! frame) -> planner -> record the plan -> the controller propagates the ego to the next
//! iteration time (or, open loop, the ego follows the log) -> agents update (log replay)
//! -> append to the history.

mod episode;
mod history;
mod plan_consistency;
mod runner;
mod shared_log;

pub use episode::Episode;
pub use history::{AgentInfo, SimulationHistory};
pub use plan_consistency::{Disagreement, PlanConsistency, LOOKAHEADS_S};
pub use runner::{run_batch, run_batch_lockstep};
pub(crate) use shared_log::SharedLog;

use crate::planner::{PlanError, Planner};
use crate::scenario::Scenario;
use crate::tracker::{Controller, TrackError};
use thiserror::Error;

/// How the ego and the agents move.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SimMode {
    /// The ego follows its log (for the open-loop score); agents replay their logs.
    OpenLoop,
    /// The controller drives the ego; agents replay their logs (NR-CLS).
    ClosedLoopNonReactive,
    /// The controller drives the ego; vehicles are IDM agents (R-CLS).
    ClosedLoopReactive,
}

/// Agent names, as the command line (`--agents`) and Python spell them: log replay (NR-CLS)
/// or reactive IDM vehicles (R-CLS).
pub const AGENT_NAMES: [&str; 2] = ["log", "idm"];
/// Mode names (`--mode`): closed loop (CLS) or open loop (OLS).
pub const MODE_NAMES: [&str; 2] = ["closed", "open"];

/// Why a (mode, agents) name pair names no [`SimMode`].
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum ModeNameError {
    /// Not one of [`AGENT_NAMES`].
    #[error("unknown agents '{0}': expected one of log, idm")]
    Agents(String),
    /// Not one of [`MODE_NAMES`].
    #[error("unknown mode '{0}': expected one of closed, open")]
    Mode(String),
    /// Open loop replays the logs: no IDM agents.
    #[error("agents 'idm' needs mode 'closed' (open loop replays the logs)")]
    OpenWithIdm,
}

impl SimMode {
    /// The mode of a mode name (`closed`, `open`) and an agents name (`log`, `idm`).
    pub fn from_names(mode: &str, agents: &str) -> Result<Self, ModeNameError> {
        let reactive = Self::reactive_agents(agents)?;
        match (mode, reactive) {
            ("closed", false) => Ok(Self::ClosedLoopNonReactive),
            ("closed", true) => Ok(Self::ClosedLoopReactive),
            ("open", false) => Ok(Self::OpenLoop),
            ("open", true) => Err(ModeNameError::OpenWithIdm),
            (other, _) => Err(ModeNameError::Mode(other.to_owned())),
        }
    }

    /// Whether an agents name (`log`, `idm`) makes the vehicles reactive.
    pub fn reactive_agents(agents: &str) -> Result<bool, ModeNameError> {
        match agents {
            "log" => Ok(false),
            "idm" => Ok(true),
            other => Err(ModeNameError::Agents(other.to_owned())),
        }
    }

    /// The mode's name.
    pub fn name(&self) -> &'static str {
        match self {
            Self::OpenLoop => "open_loop_boxes",
            Self::ClosedLoopNonReactive => "closed_loop_nonreactive_agents",
            Self::ClosedLoopReactive => "closed_loop_reactive_agents",
        }
    }
}

/// Why a scenario's simulation stopped.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum SimError {
    /// The planner failed.
    #[error("iteration {iteration} (t = {time_s:.1} s): {source}")]
    Plan {
        /// Iteration.
        iteration: usize,
        /// Time from iteration 0 [s].
        time_s: f64,
        /// The planner's error.
        source: PlanError,
    },
    /// The plan does not reach the next iteration, or the controller failed.
    #[error("iteration {iteration} (t = {time_s:.1} s): {source}")]
    Control {
        /// Iteration.
        iteration: usize,
        /// Time from iteration 0 [s].
        time_s: f64,
        /// The controller's error.
        source: TrackError,
    },
    /// The simulated ego state became non-finite.
    #[error("iteration {iteration}: the ego state became non-finite")]
    NonFinite {
        /// Iteration.
        iteration: usize,
    },
    /// A bug: the simulation panicked (caught by the runner so that the batch goes on).
    #[error("internal error (please report): {0}")]
    Panic(String),
    /// The scenario is too short to simulate.
    #[error("scenario has {frames} frames, {needed} are needed for its {iterations} iterations")]
    TooShort {
        /// Frames in the log.
        frames: usize,
        /// Frames needed.
        needed: usize,
        /// Iterations asked for.
        iterations: usize,
    },
}

/// Simulates `scenario` for all its iterations with `planner` and `controller`.
pub fn simulate(
    scenario: &Scenario,
    planner: &mut dyn Planner,
    controller: &mut dyn Controller,
    mode: SimMode,
) -> Result<SimulationHistory, SimError> {
    let mut episode = Episode::new();
    episode.reset(scenario, mode, 0, None, true)?;
    controller.reset(episode.ego());
    while !episode.is_over() {
        episode.plan(scenario, planner)?;
        episode.drive(scenario, mode, controller)?;
    }
    Ok(episode
        .take_history(scenario)
        .expect("the episode was reset to record"))
}
