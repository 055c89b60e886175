//! What a simulation run records, iteration by iteration: the input of the metrics.

use crate::scenario::{AgentKind, AgentState};
use crate::state::EgoState;
use crate::trajectory::Trajectory;

/// The fixed attributes of a simulated agent.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AgentInfo {
    /// Track id (the scenario's).
    pub id: u64,
    /// Kind.
    pub kind: AgentKind,
    /// Box length [m].
    pub length: f64,
    /// Box width [m].
    pub width: f64,
}

/// A closed- or open-loop run of one scenario.
///
/// Iteration `k` (0..=N) happens at scenario frame `first_frame + k`; `ego[k]` and
/// `agents[k]` are the states at that iteration (rear-axle ego; agents' box centres and
/// global velocities, `valid = false` where an agent is absent). `plans[k]` (k < N) is the
/// planner's trajectory at iteration k.
#[derive(Debug, Clone, Default)]
pub struct SimulationHistory {
    /// Step [us].
    pub dt_us: i64,
    /// Scenario frame of iteration 0.
    pub first_frame: usize,
    /// Ego states, one per iteration (N + 1).
    pub ego: Vec<EgoState>,
    /// Agent attributes; `agents[k][i]` is agent `i`'s state at iteration k.
    pub agent_info: Vec<AgentInfo>,
    /// Agent states per iteration (N + 1 rows of `agent_info.len()`).
    pub agents: Vec<Vec<AgentState>>,
    /// Planner trajectories, one per iteration but the last (N).
    pub plans: Vec<Trajectory>,
}

impl SimulationHistory {
    /// Number of simulated steps N.
    pub fn steps(&self) -> usize {
        self.ego.len().saturating_sub(1)
    }
}
