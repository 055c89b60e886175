//! gapsim-planner: learned planners in tch — PlanTF (the paper's imitation planner) and
//! planners exported from Python as TorchScript — with PlanTF's feature builder and its
//! imitation training. The rule-based planners (log replay, IDM, PDM-Closed) live in
//! `gapsim_env::planner`: they need no torch, and the environment uses log replay as its
//! default.
//!
//! | module | what |
//! |---|---|
//! | [`config`] | [`PlanTfConfig`]: the released network's sizes and the ablation switches |
//! | [`batch`] | [`Batch`]: the network's input tensors, named as the original pipeline names them |
//! | [`features`] | the PlanTF feature builder (torch-free arrays), augmentation, collation into a [`Batch`] |
//! | [`model`] | the PlanTF network, weight for weight the released one, and its loss |
//! | [`conformance`] | checks the network against the original network's golden outputs |
//! | [`checkpoint`] | weight files by original names; gapsim's training checkpoints |
//! | [`plan`] | the network's poses -> the simulator's 81-state trajectory |
//! | [`neural`] | any [`neural::PlanNetwork`] as a batched simulator planner |
//! | [`plantf`] | PlanTF as a frozen planner (`--planner plantf:PATH`) |
//! | [`torchscript`] | TorchScript planners exported from Python (`--planner torchscript:PATH`) |
//! | [`train`] | imitation training: AdamW, schedule, augmentation, validation, resumable checkpoints |

#![warn(missing_docs)]

pub mod batch;
pub mod checkpoint;
pub mod config;
pub mod conformance;
pub mod error;
pub mod features;
pub mod model;
pub mod neural;
pub mod plan;
pub mod plantf;
pub mod torchscript;
pub mod train;

pub use batch::{Batch, Targets};
pub use config::PlanTfConfig;
pub use error::PlannerError;
pub use features::{collate, FeatureBuilder, FeatureConfig, SceneFeatures};
pub use model::{ModelOutput, PlanTf};
