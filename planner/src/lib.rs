//! gapsim-planner: learned planners in tch.
//!
//! | module | what |
//! |---|---|
//! | [`config`] | [`PlanTfConfig`]: the released network's sizes and the ablation switches |
//! | [`batch`] | [`Batch`]: the network's input tensors, named as the original pipeline names them |
//! | [`features`] | the PlanTF feature builder (torch-free arrays), augmentation, collation into a [`Batch`] |
//! | [`model`] | the PlanTF network, weight for weight the released one, and its loss |
//! | [`conformance`] | checks the network against the original network's golden outputs |

#![warn(missing_docs)]

pub mod batch;
pub mod config;
pub mod conformance;
pub mod error;
pub mod model;

pub use batch::{Batch, Targets};
pub use config::PlanTfConfig;
pub use error::PlannerError;
pub use model::{ModelOutput, PlanTf};
