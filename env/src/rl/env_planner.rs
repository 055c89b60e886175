//! The frozen planner of the environment: one per episode (from a factory) or one for the
//! whole batch.

use crate::planner::{BatchPlanner, LogReplay, Planner};
use crate::scenario::Scenario;
use std::sync::Arc;

/// Builds the planner of an episode on a scenario (called at every episode start, since
/// planners such as PDM-Closed keep per-scenario state).
pub type PlannerFactory = Arc<dyn Fn(&Scenario) -> Box<dyn Planner> + Send + Sync>;

/// The frozen planner of the environment.
pub enum EnvPlanner {
    /// One planner per episode, planning in parallel.
    PerEpisode(PlannerFactory),
    /// One planner for the whole batch: every episode that needs a plan at a step, in one
    /// call (a neural network).
    Batched(Box<dyn BatchPlanner>),
}

impl EnvPlanner {
    /// nuPlan's log-replay planner for every episode.
    pub fn log_replay() -> Self {
        Self::PerEpisode(Arc::new(|_: &Scenario| {
            Box::new(LogReplay) as Box<dyn Planner>
        }))
    }

    /// The planner's name.
    pub fn name(&self, scenarios: &[Scenario]) -> String {
        match self {
            Self::PerEpisode(f) => scenarios
                .first()
                .map_or_else(|| "unknown".into(), |s| f(s).name().to_owned()),
            Self::Batched(p) => p.name().to_owned(),
        }
    }
}
