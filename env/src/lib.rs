//! gapsim-env: the simulator core of gapsim, free of torch, Python and the command line.
//!
//! The modules follow the data flow of one closed-loop step:
//! [`trajectory`] (what a planner returns) -> [`tracker`] (turns it into a [`dynamics::Command`])
//! -> [`dynamics`] (propagates the [`state::EgoState`] of a [`vehicle::VehicleParameters`]).
//! [`conformance`] reads and runs the tracker conformance cases produced by nuPlan's own
//! controllers. Time is kept in integer microseconds, as nuPlan's `TimePoint` does, so that
//! interpolation and resampling land on exactly the same instants.

pub mod agents;
pub mod atomic_file;
pub mod conformance;
pub mod dynamics;
pub mod geometry;
pub mod map;
pub mod metrics;
pub mod planner;
pub mod render;
pub mod replay;
pub mod rl;
pub mod scenario;
pub mod sim;
pub mod state;
pub mod tracker;
pub mod trajectory;
pub mod vehicle;
