//! The names Python passes for planners, trackers, vehicle models and agent modes, as the
//! command line (`gapsim simulate`) spells them.

use crate::errors::value_error;
use gapsim_env::dynamics::VehicleModel;
use gapsim_env::planner::{IdmPlanner, LogReplay, PdmClosed, Planner};
use gapsim_env::rl::EnvPlanner;
use gapsim_env::scenario::Scenario;
use gapsim_env::sim::SimMode;
use gapsim_env::tracker::ControllerKind;
use pyo3::PyResult;
use std::sync::Arc;

/// Planner names.
pub const PLANNER_NAMES: [&str; 3] = ["log-replay", "idm", "pdm-closed"];
/// Tracker names of `simulate` (`rl:PATH` adapters need libtorch: use the command line).
pub const TRACKER_NAMES: [&str; 4] = ControllerKind::NAMES;
pub use gapsim_env::sim::{AGENT_NAMES, MODE_NAMES};

/// The planners selectable by name.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlannerSpec {
    /// nuPlan's log-replay planner.
    LogReplay,
    /// The IDM planner.
    Idm,
    /// PDM-Closed.
    PdmClosed,
}

impl PlannerSpec {
    /// The planner of that name (`ValueError` listing the names otherwise).
    pub fn parse(name: &str) -> PyResult<Self> {
        match name {
            "log-replay" => Ok(Self::LogReplay),
            "idm" => Ok(Self::Idm),
            "pdm-closed" => Ok(Self::PdmClosed),
            other => Err(value_error(format!(
                "unknown planner '{other}': expected one of {}",
                PLANNER_NAMES.join(", ")
            ))),
        }
    }

    /// A fresh planner (one per scenario: IDM and PDM-Closed keep per-scenario state).
    pub fn make(self) -> Box<dyn Planner> {
        match self {
            Self::LogReplay => Box::new(LogReplay),
            Self::Idm => Box::new(IdmPlanner::default()),
            Self::PdmClosed => Box::new(PdmClosed::default()),
        }
    }

    /// The planner as the environment's frozen planner (one per episode).
    pub fn env_planner(self) -> EnvPlanner {
        EnvPlanner::PerEpisode(Arc::new(move |_: &Scenario| self.make()))
    }
}

/// The controller of a tracker name (`perfect`, `lqr`, `ilqr`, `ilqr-lqr`).
pub fn controller_kind(name: &str) -> PyResult<ControllerKind> {
    if name.starts_with("rl:") {
        return Err(value_error(format!(
            "tracker '{name}': RL adapter checkpoints need libtorch and are not available from \
             Python; run `gapsim simulate --tracker {name}`"
        )));
    }
    ControllerKind::from_name(name).ok_or_else(|| {
        value_error(format!(
            "unknown tracker '{name}': expected one of {}",
            TRACKER_NAMES.join(", ")
        ))
    })
}

/// The vehicle model of that name (`kinematic`, `dynamic`).
pub fn vehicle_model(name: &str) -> PyResult<VehicleModel> {
    VehicleModel::from_name(name).ok_or_else(|| {
        value_error(format!(
            "unknown vehicle model '{name}': expected one of {}",
            VehicleModel::NAMES.join(", ")
        ))
    })
}

/// The simulation mode of an agents name and a mode name.
pub fn sim_mode(agents: &str, mode: &str) -> PyResult<SimMode> {
    SimMode::from_names(mode, agents).map_err(|e| value_error(e.to_string()))
}
