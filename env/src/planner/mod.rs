//! The planner interface and the log-replay planner.
//!
//! A planner sees what nuPlan's planners see at each iteration: the iteration and its time,
//! a history buffer of the last 2.1 s of ego and agent states (22 entries at 10 Hz, fewer at
//! the start of a short log), the map and route (through the scenario), and the traffic
//! lights' current states; it writes a trajectory of at least 8 s into a reused buffer.

mod idm;
mod pdm;

pub use idm::{IdmPlanner, IdmPlannerParams};
pub use pdm::{PdmClosed, PdmParams, Proposal};

use crate::scenario::{AgentState, LightState, Scenario};
use crate::state::EgoState;
use crate::trajectory::{Trajectory, TrajectoryError};
use std::ops::Range;
use thiserror::Error;

/// Entries of the history buffer (t - 2.1 s .. t).
pub const HISTORY_ENTRIES: usize = 22;
/// Horizon of the log-replay planner [us].
pub const LOG_REPLAY_HORIZON_US: i64 = 8_000_000;

/// Why a planner produced no trajectory.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum PlanError {
    /// The trajectory is not a valid trajectory (too short, non-increasing times, NaN).
    #[error("planner {planner}: {source}")]
    Trajectory {
        /// Planner name.
        planner: String,
        /// What is wrong.
        source: TrajectoryError,
    },
    /// Anything else the planner reports.
    #[error("planner {planner}: {reason}")]
    Failed {
        /// Planner name.
        planner: String,
        /// What happened.
        reason: String,
    },
}

/// What a planner receives at one iteration.
#[derive(Debug, Clone, Copy)]
pub struct PlannerInput<'a> {
    /// Iteration index (0-based).
    pub iteration: usize,
    /// Iterations since the episode started (0 at its first planning step, whatever its
    /// start iteration). From 1 on, the trajectory buffer a planner is given holds the plan it
    /// wrote for this episode at the previous iteration (planners that replan only every few
    /// iterations follow it in between).
    pub episode_step: usize,
    /// Time of the iteration [us] (the scenario log's clock).
    pub time_us: i64,
    /// The scenario: map, route and (for log replay) the expert log.
    pub scenario: &'a Scenario,
    /// Scenario frame of this iteration.
    pub frame: usize,
    /// Ego states of the history buffer, oldest first; the last is the current state.
    pub ego_history: &'a [EgoState],
    /// Agent states of the history buffer, oldest first (one row per entry).
    pub agent_history: &'a [Vec<AgentState>],
    /// Current state of each traffic light of the scenario, as (light id, state).
    pub traffic_lights: &'a [(u32, LightState)],
}

/// Plans a trajectory from the simulation state.
pub trait Planner: Send {
    /// The planner's name (as the command line spells it).
    fn name(&self) -> &str;
    /// Writes the trajectory for `input` into `out` (a buffer reused across iterations).
    fn plan(&mut self, input: &PlannerInput, out: &mut Trajectory) -> Result<(), PlanError>;

    /// For a planner whose plan is the expert's log itself, whatever the history (log
    /// replay): its horizon [us]. [`Planner::plan`] then writes exactly the logged ego states
    /// of [`log_replay_range`] over that horizon, and a caller may sample the log in place
    /// instead of calling it. `None` (the default): call [`Planner::plan`].
    fn log_horizon_us(&self) -> Option<i64> {
        None
    }
}

/// Plans a whole batch of episodes in one call (a neural network's forward pass over the
/// batch). The vectorized environment gives such a planner every episode that needs a plan
/// at a step, in env order.
pub trait BatchPlanner: Send {
    /// The planner's name.
    fn name(&self) -> &str;
    /// Writes `outs[i]` for `inputs[i]` (equal lengths).
    fn plan_batch(
        &mut self,
        inputs: &[PlannerInput<'_>],
        outs: &mut [&mut Trajectory],
    ) -> Result<(), PlanError>;
}

/// nuPlan's log-replay planner (`LogFuturePlanner`): the logged ego state at the current
/// time followed by the logged states of the next 8 s, wherever the simulated ego is.
#[derive(Debug, Clone, Copy, Default)]
pub struct LogReplay;

impl Planner for LogReplay {
    fn name(&self) -> &str {
        "log-replay"
    }

    fn plan(&mut self, input: &PlannerInput, out: &mut Trajectory) -> Result<(), PlanError> {
        let log = &input.scenario.ego;
        let range = log_replay_range(
            log,
            |s| s.time_us,
            (input.frame, input.time_us),
            input.scenario.dt_us,
            LOG_REPLAY_HORIZON_US,
        );
        out.assign(&log[range])
            .map_err(|source| PlanError::Trajectory {
                planner: self.name().to_owned(),
                source,
            })
    }

    fn log_horizon_us(&self) -> Option<i64> {
        Some(LOG_REPLAY_HORIZON_US)
    }
}

/// The log-replay plan in a `log` of states at times `time_us`, `dt_us` apart nominally, at
/// `(frame, now)` (the current frame and its time) over `horizon_us`: the range of the
/// logged state at `now` and those up to `now + horizon_us`.
pub fn log_replay_range<T>(
    log: &[T],
    time_us: impl Fn(&T) -> i64,
    (frame, now): (usize, i64),
    dt_us: i64,
    horizon_us: i64,
) -> Range<usize> {
    let t = |i: usize| time_us(&log[i]);
    let end = now + horizon_us;
    // the current frame's state is at `now`; search from there (same result as a
    // search of the whole log, without touching it)
    let lo = if log.get(frame).is_some_and(|s| time_us(s) == now)
        && (frame == 0 || t(frame - 1) < now)
    {
        frame
    } else {
        log.partition_point(|s| time_us(s) < now)
    };
    // the first state after the horizon: walk from where a uniform log puts it
    let steps = (horizon_us / dt_us.max(1)) as usize;
    let mut hi = (lo + steps + 1).min(log.len());
    while hi > lo && t(hi - 1) > end {
        hi -= 1;
    }
    while hi < log.len() && t(hi) <= end {
        hi += 1;
    }
    lo..hi
}
