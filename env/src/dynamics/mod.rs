//! Vehicle motion models: nuPlan's kinematic bicycle (the default, reproduced exactly), a
//! dynamic single-track bicycle with linear tires for the adapter study, and an optional
//! actuator stage (transport delay and saturation) in front of either.
//!
//! A [`MotionModel`] is stateless: everything it needs is in the [`EgoState`], so one model
//! can propagate any number of episodes. The only per-episode memory, the actuator's delay
//! line, lives in [`Actuator`].

mod actuator;
mod dynamic;
mod kinematic;

pub use actuator::{Actuator, ActuatorConfig, ActuatorError};
pub use dynamic::{DynamicBicycle, DynamicBicycleParams};
pub use kinematic::{KinematicBicycle, KinematicBicycleParams};

use crate::state::EgoState;
use serde::{Deserialize, Serialize};

/// A control command: what a tracker asks of the vehicle.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Command {
    /// Longitudinal acceleration [m/s^2].
    pub accel: f64,
    /// Steering angle rate [rad/s].
    pub steering_rate: f64,
}

impl Command {
    /// A command from its two components.
    pub const fn new(accel: f64, steering_rate: f64) -> Self {
        Self {
            accel,
            steering_rate,
        }
    }
}

impl std::ops::Add for Command {
    type Output = Self;

    /// Component-wise sum (a residual on top of a base command).
    fn add(self, other: Self) -> Self {
        Self::new(
            self.accel + other.accel,
            self.steering_rate + other.steering_rate,
        )
    }
}

/// Propagates an ego state by one step under a command.
pub trait MotionModel: Send + Sync {
    /// The state `dt_us` microseconds later, after applying `command` from `state`.
    fn propagate(&self, state: &EgoState, command: Command, dt_us: i64) -> EgoState;
}

/// The vehicle models selectable by name (command line, Python, configs).
#[derive(Debug, Clone, PartialEq)]
pub enum VehicleModel {
    /// nuPlan's kinematic bicycle.
    Kinematic(KinematicBicycle),
    /// Dynamic single-track bicycle with linear tires.
    Dynamic(DynamicBicycle),
}

impl VehicleModel {
    /// The names accepted by [`VehicleModel::from_name`].
    pub const NAMES: [&'static str; 2] = ["kinematic", "dynamic"];

    /// The model of that name with its default (Pacifica) parameters.
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "kinematic" => Some(Self::Kinematic(KinematicBicycle::default())),
            "dynamic" => Some(Self::Dynamic(DynamicBicycle::default())),
            _ => None,
        }
    }

    /// This model's name.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Kinematic(_) => "kinematic",
            Self::Dynamic(_) => "dynamic",
        }
    }
}

impl Default for VehicleModel {
    fn default() -> Self {
        Self::Kinematic(KinematicBicycle::default())
    }
}

impl MotionModel for VehicleModel {
    #[inline]
    fn propagate(&self, state: &EgoState, command: Command, dt_us: i64) -> EgoState {
        match self {
            Self::Kinematic(m) => m.propagate(state, command, dt_us),
            Self::Dynamic(m) => m.propagate(state, command, dt_us),
        }
    }
}
