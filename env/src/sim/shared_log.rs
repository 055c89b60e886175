//! A scenario's logs arranged for the episodes that read them in place.

use crate::scenario::{AgentState, Scenario};
use crate::trajectory::LogSamples;
use std::ops::RangeInclusive;

/// A scenario's logs arranged for reading in place, built once per scenario and shared by
/// the episodes that run it (`Episode::reset_with_shared_log`): the ego log for sampling
/// log-replay plans ([`LogSamples`]), and optionally the agents' states frame-major (row
/// `f` holds every agent's state at frame `f`, in the scenario's order) for the current
/// agents and the history window of agents that replay their logs, with their positions
/// alone, compactly, for proximity tests.
#[derive(Debug, Clone)]
pub(crate) struct SharedLog {
    ego: LogSamples,
    agents: Vec<Vec<AgentState>>,
    /// Frame-major: `[x, y]` of each agent, infinite where it is absent.
    positions: Vec<[f64; 2]>,
}

impl SharedLog {
    /// The logs of `scenario`, the agents' only with `agents` (simulated agents need none).
    pub(crate) fn new(scenario: &Scenario, agents: bool) -> Self {
        let rows = if agents { scenario.frames() } else { 0 };
        let agents: Vec<Vec<AgentState>> = (0..rows)
            .map(|f| scenario.agents.iter().map(|a| a.states[f]).collect())
            .collect();
        let positions = agents
            .iter()
            .flatten()
            .map(|a| {
                if a.valid {
                    [a.x, a.y]
                } else {
                    [f64::INFINITY; 2]
                }
            })
            .collect();
        Self {
            ego: LogSamples::new(&scenario.ego),
            agents,
            positions,
        }
    }

    /// The ego log.
    pub(crate) fn ego(&self) -> &LogSamples {
        &self.ego
    }

    /// Whether this holds the agents' states.
    pub(crate) fn has_agents(&self) -> bool {
        !self.agents.is_empty()
    }

    /// The agents' states at `frame`.
    pub(crate) fn agents(&self, frame: usize) -> &[AgentState] {
        &self.agents[frame]
    }

    /// The agents' positions at `frame` (`[x, y]`, infinite for absent agents).
    pub(crate) fn agent_positions(&self, frame: usize) -> &[[f64; 2]] {
        let n = self.agents.first().map_or(0, Vec::len);
        &self.positions[frame * n..(frame + 1) * n]
    }

    /// The agents' rows of `frames`.
    pub(crate) fn agent_rows(&self, frames: RangeInclusive<usize>) -> &[Vec<AgentState>] {
        &self.agents[frames]
    }

    /// Whether these are the logs of `scenario` (by their shape).
    pub(crate) fn fits(&self, scenario: &Scenario) -> bool {
        self.ego.len() == scenario.frames()
            && self
                .agents
                .first()
                .is_none_or(|r| r.len() == scenario.agents.len())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::planner::LogReplay;
    use crate::scenario::generate::generate;
    use crate::scenario::ScenarioType;
    use crate::sim::{Episode, SimMode};
    use std::sync::Arc;

    /// Episodes reading the shared log see what episodes copying the log see: the current
    /// agents, the planner's history window, the log-replay plan.
    #[test]
    fn reading_in_place_equals_copying() {
        let scenario = generate(ScenarioType::NearMultipleVehicles, 1).unwrap();
        let shared = Arc::new(SharedLog::new(&scenario, true));
        for start in [0, 5, 40] {
            let (mut copied, mut in_place) = (Episode::new(), Episode::new());
            let mode = SimMode::ClosedLoopNonReactive;
            copied.reset(&scenario, mode, start, None, false).unwrap();
            in_place
                .reset_with_shared_log(&scenario, &shared, mode, start, None, false)
                .unwrap();
            while !copied.is_over() {
                let (a, _) = copied.planner_io(&scenario);
                let (b, _) = in_place.planner_io(&scenario);
                assert_eq!(a.agent_history, b.agent_history);
                assert_eq!(copied.agents(), in_place.agents());
                copied.plan(&scenario, &mut LogReplay).unwrap();
                in_place.plan_windowed(&scenario, &mut LogReplay).unwrap();
                in_place.materialize_plan(&scenario);
                assert_eq!(copied.trajectory().states(), in_place.trajectory().states());
                let next = scenario.ego[copied.frame() + 1];
                copied.advance(&scenario, next).unwrap();
                in_place.advance(&scenario, next).unwrap();
            }
            assert!(in_place.is_over());
        }
    }
}
