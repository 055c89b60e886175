//! Procedural generation of nuPlan-style scenarios.

pub mod layout;
