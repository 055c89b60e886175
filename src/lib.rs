//! gapsim: a nuPlan-style closed-loop driving simulator for the imitation-gap study.
//!
//! This facade re-exports the workspace crates so that users depend on one crate:
//! [`env`] is the torch-free simulator core (geometry, vehicle dynamics, trajectories,
//! trackers and the tracker conformance format).

pub use gapsim_env as env;
