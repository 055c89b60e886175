//! Closed-loop simulation with nuPlan's timing (spec section 5) and a batched runner.
//!
//! One iteration: build the planner input (history buffer, traffic lights at the current
//! frame) -> planner -> record the plan -> the controller propagates the ego to the next
//! iteration time (or, open loop, the ego follows the log) -> agents update (log replay)
//! -> append to the history.

mod history;
mod runner;

pub use history::{AgentInfo, SimulationHistory};
pub use runner::run_batch;

use crate::agents::{IdmAgents, IdmParams};
use crate::planner::{PlanError, Planner, PlannerInput, HISTORY_ENTRIES};
use crate::scenario::{AgentState, LightState, Scenario};
use crate::state::{us_to_s, EgoState};
use crate::tracker::{Controller, TrackError};
use crate::trajectory::Trajectory;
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

impl SimMode {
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

fn agent_row(s: &Scenario, frame: usize) -> Vec<AgentState> {
    s.agents.iter().map(|a| a.states[frame]).collect()
}

/// Simulates `scenario` for all its iterations with `planner` and `controller`.
pub fn simulate(
    scenario: &Scenario,
    planner: &mut dyn Planner,
    controller: &mut dyn Controller,
    mode: SimMode,
) -> Result<SimulationHistory, SimError> {
    let first = scenario.history_frames;
    let n = scenario.iterations;
    if first + n >= scenario.frames() {
        return Err(SimError::TooShort {
            frames: scenario.frames(),
            needed: first + n + 1,
            iterations: n,
        });
    }
    let t0 = scenario.ego[first].time_us;
    let time_s = |k: usize| us_to_s(scenario.ego[first + k].time_us - t0);

    // The history buffer: the logged frames before iteration 0, then the simulated ones.
    // The planner sees the last `HISTORY_ENTRIES` of them.
    let h0 = (first + 1).saturating_sub(HISTORY_ENTRIES);
    let prefix = first - h0;
    let mut ego_all: Vec<EgoState> = Vec::with_capacity(prefix + n + 1);
    ego_all.extend_from_slice(&scenario.ego[h0..=first]);
    let mut agents_all: Vec<Vec<AgentState>> = Vec::with_capacity(prefix + n + 1);
    agents_all.extend((h0..=first).map(|f| agent_row(scenario, f)));

    let mut ego = scenario.ego[first];
    controller.reset(&ego);
    let mut idm = (mode == SimMode::ClosedLoopReactive)
        .then(|| IdmAgents::new(scenario, first, &ego, IdmParams::default()));
    if let Some(idm) = &idm {
        // iteration 0 sees the snapped IDM vehicles
        if let Some(last) = agents_all.last_mut() {
            idm.row(scenario, first, last);
        }
    }
    let mut plans = Vec::with_capacity(n);
    let mut lights: Vec<(u32, LightState)> = Vec::with_capacity(scenario.traffic_lights.len());
    let mut trajectory = Trajectory::default();
    for k in 0..n {
        let frame = first + k;
        let now = scenario.ego[frame].time_us;
        let next = scenario.ego[frame + 1].time_us;
        lights.clear();
        lights.extend(
            scenario
                .traffic_lights
                .iter()
                .map(|t| (t.light, t.states[frame])),
        );
        let from = ego_all.len().saturating_sub(HISTORY_ENTRIES);
        let input = PlannerInput {
            iteration: k,
            time_us: now,
            scenario,
            frame,
            ego_history: &ego_all[from..],
            agent_history: &agents_all[from..],
            traffic_lights: &lights,
        };
        planner
            .plan(&input, &mut trajectory)
            .map_err(|source| SimError::Plan {
                iteration: k,
                time_s: time_s(k),
                source,
            })?;
        let control_err = |source| SimError::Control {
            iteration: k,
            time_s: time_s(k),
            source,
        };
        trajectory
            .check_covers(now)
            .and_then(|_| trajectory.check_covers(next))
            .map_err(|e| control_err(e.into()))?;
        plans.push(trajectory.clone());
        let ego_now = ego;
        ego = match mode {
            SimMode::OpenLoop => scenario.ego[frame + 1],
            SimMode::ClosedLoopNonReactive | SimMode::ClosedLoopReactive => controller
                .step(now, next, &ego, &trajectory)
                .map_err(control_err)?,
        };
        if !ego.is_finite() {
            return Err(SimError::NonFinite { iteration: k + 1 });
        }
        ego_all.push(ego);
        match &mut idm {
            Some(idm) => {
                idm.step(scenario, frame, &ego_now, &lights, us_to_s(next - now));
                let mut row = Vec::with_capacity(scenario.agents.len());
                idm.row(scenario, frame + 1, &mut row);
                agents_all.push(row);
            }
            None => agents_all.push(agent_row(scenario, frame + 1)),
        }
    }
    let history = SimulationHistory {
        dt_us: scenario.dt_us,
        first_frame: first,
        ego: ego_all.split_off(prefix),
        agent_info: scenario
            .agents
            .iter()
            .map(|a| AgentInfo {
                id: a.id,
                kind: a.kind,
                length: a.length,
                width: a.width,
            })
            .collect(),
        agents: agents_all.split_off(prefix),
        plans,
    };
    Ok(history)
}
