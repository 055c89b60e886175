//! The PlanTF feature builder: what the network sees of a scene, as plain (torch-free)
//! arrays, its training augmentation and its collation into a [`Batch`](crate::Batch).
//!
//! | module | what |
//! |---|---|
//! | [`map`] | [`MapCache`]: every lane, connector and crosswalk of a scenario resampled once, in the global frame |
//! | [`agents`] | agent selection (the 32 nearest to the ego centre) and categories |
//! | [`scene`] | [`SceneFeatures`] (one scene in the ego frame) and [`FeatureBuilder`] (simulation and log paths) |
//! | [`augment`] | PlanTF's state perturbation with (or without) re-normalisation |
//! | [`collate`](mod@collate) | [`collate`](fn@collate): scenes into one padded [`Batch`](crate::Batch) |
//!
//! Frame: the ego's current rear axle is the origin, x along its heading. Headings are
//! relative to the ego heading and not wrapped (the network only takes cos / sin of them).
//! Invalid agent steps are zero in the ego frame (the original pipeline leaves huge values
//! there; the network masks them either way).
//!
//! The simulator calls [`FeatureBuilder::build`] every 0.1 s step: the map part only selects
//! cached polygons near the ego and transforms their 3 x 20 points (no resampling per step).

pub mod agents;
pub mod augment;
pub mod collate;
pub mod map;
pub mod sample;
pub mod scene;

pub use agents::{
    category_of, CATEGORY_BICYCLE, CATEGORY_EGO, CATEGORY_PEDESTRIAN, CATEGORY_VEHICLE,
};
pub use augment::{AugmentConfig, Augmenter, Perturbation, PerturbationMode, StateNoise};
pub use collate::collate;
pub use map::{CachedPolygon, MapCache, PolygonType};
pub use sample::{SceneFeatures, SceneTargets};
pub use scene::FeatureBuilder;

use gapsim_env::geometry::wrap_angle;
use gapsim_env::scenario::{LightState, Scenario};
use gapsim_env::state::EgoState;
use gapsim_env::vehicle::VehicleParameters;
use serde::{Deserialize, Serialize};

use crate::config::{MAX_FUTURE_STEPS, MAX_HISTORY_STEPS};
use crate::error::PlannerError;

/// Most points per polygon side (the released model has 20).
pub const MAX_POINTS_PER_SIDE: usize = 1000;

/// Sizes and ranges of the PlanTF features. The defaults are the released model's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FeatureConfig {
    /// Agents besides the ego: the nearest ones to the ego's box centre (32).
    pub max_agents: usize,
    /// History frames T, the current one last (21: 2 s at 10 Hz).
    pub history_steps: usize,
    /// Future frames F of the training targets (80: 8 s at 10 Hz).
    pub future_steps: usize,
    /// Polygons whose geometry comes within this distance of the ego rear axle are
    /// queried [m] (100).
    pub map_radius: f64,
    /// Points P per polygon side: each side is resampled to P + 1 points by arc length and
    /// the first P points (with their P vectors to the next point) are kept (20).
    pub points_per_side: usize,
    /// Half size of the validity box: a centre-line point is valid when |x|, |y| < this in
    /// the ego frame [m] (100).
    pub valid_box: f64,
    /// Drop the queried polygons none of whose centre-line points is valid, as the original
    /// `normalize(first_time=True)` does (true).
    pub drop_invalid_polygons: bool,
    /// The ego vehicle: rear axle to box centre (agent selection, augmentation) and wheel
    /// base (steering angle) (nuPlan's Pacifica).
    pub vehicle: VehicleParameters,
}

impl Default for FeatureConfig {
    fn default() -> Self {
        Self {
            max_agents: 32,
            history_steps: 21,
            future_steps: 80,
            map_radius: 100.0,
            points_per_side: 20,
            valid_box: 100.0,
            drop_invalid_polygons: true,
            vehicle: VehicleParameters::pacifica(),
        }
    }
}

impl FeatureConfig {
    /// Checks the values the builder relies on.
    pub fn validate(&self) -> Result<(), PlannerError> {
        let bad =
            |field: &'static str, problem: String| Err(PlannerError::Config { field, problem });
        let (max_history, max_future) = (MAX_HISTORY_STEPS as usize, MAX_FUTURE_STEPS as usize);
        if !(1..=max_history).contains(&self.history_steps) {
            return bad(
                "history_steps",
                format!("must be 1 to {max_history}, got {}", self.history_steps),
            );
        }
        if !(1..=max_future).contains(&self.future_steps) {
            return bad(
                "future_steps",
                format!("must be 1 to {max_future}, got {}", self.future_steps),
            );
        }
        if !(2..=MAX_POINTS_PER_SIDE).contains(&self.points_per_side) {
            return bad(
                "points_per_side",
                format!(
                    "must be 2 to {MAX_POINTS_PER_SIDE}, got {}",
                    self.points_per_side
                ),
            );
        }
        if !(self.map_radius.is_finite() && self.map_radius >= 0.0) {
            return bad(
                "map_radius",
                format!("must be finite and >= 0, got {}", self.map_radius),
            );
        }
        if !(self.valid_box.is_finite() && self.valid_box > 0.0) {
            return bad(
                "valid_box",
                format!("must be finite and positive, got {}", self.valid_box),
            );
        }
        if !(self.vehicle.wheel_base > 0.0 && self.vehicle.rear_axle_to_center.is_finite()) {
            return bad(
                "vehicle",
                "needs a positive wheel base and a finite rear axle to centre".to_owned(),
            );
        }
        Ok(())
    }
}

/// Frames of `scenario` that can give a training sample: those with `future_steps` logged
/// ego frames after them (missing history is allowed: it is marked invalid).
pub fn training_frames(scenario: &Scenario, config: &FeatureConfig) -> std::ops::Range<usize> {
    0..scenario.frames().saturating_sub(config.future_steps)
}

/// The traffic-light status code of the network: green 0, yellow 1, red 2, unknown 3.
pub fn light_code(state: LightState) -> u8 {
    match state {
        LightState::Green => 0,
        LightState::Yellow => 1,
        LightState::Red => 2,
        LightState::Unknown => 3,
    }
}

/// Time planTF assumes between two history states when it derives the yaw rate [s].
pub const YAW_RATE_DT_S: f64 = 0.1;
/// Below this rear-axle speed planTF's steering and yaw-rate features are 0 [m/s].
pub const TURN_FEATURE_MIN_SPEED: f64 = 0.2;
/// planTF clips the yaw-rate feature to +-this [rad/s].
pub const YAW_RATE_FEATURE_LIMIT: f64 = 0.95;

/// The steering angle and yaw rate of PlanTF's ego state (`current_state[5..7]`), as
/// planTF's feature builder derives them (`calculate_additional_ego_states`): never from the
/// state's own yaw-rate or steering fields, but from the heading change between the
/// `previous` and the `current` history state over 0.1 s (wrapped to [-pi, pi)); both are 0
/// when |v| < 0.2 m/s; otherwise the steering is `atan(yaw_rate * wheel_base / |v|)` (of the
/// unclipped yaw rate; planTF's clip to +-2 pi / 3 never binds on an arctangent) and the yaw
/// rate is clipped to +-0.95 rad/s. Without a previous state (the first frame of a log) the
/// yaw rate is 0. `v` is the current rear-axle longitudinal velocity.
pub fn steering_and_yaw_rate(
    current: &EgoState,
    previous: Option<&EgoState>,
    wheel_base: f64,
) -> (f64, f64) {
    let v = current.vx;
    if v.abs() < TURN_FEATURE_MIN_SPEED {
        return (0.0, 0.0);
    }
    let yaw_rate = previous.map_or(0.0, |p| {
        wrap_angle(current.heading - p.heading) / YAW_RATE_DT_S
    });
    let steering = (yaw_rate * wheel_base / v.abs()).atan();
    (
        steering,
        yaw_rate.clamp(-YAW_RATE_FEATURE_LIMIT, YAW_RATE_FEATURE_LIMIT),
    )
}

/// An SE(2) frame: expresses global points and vectors in the frame of a pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Frame {
    pub x: f64,
    pub y: f64,
    pub heading: f64,
    c: f64,
    s: f64,
}

impl Frame {
    pub fn new(x: f64, y: f64, heading: f64) -> Self {
        let (s, c) = heading.sin_cos();
        Self {
            x,
            y,
            heading,
            c,
            s,
        }
    }

    /// The point (x, y) in this frame.
    #[inline]
    pub fn point(&self, x: f64, y: f64) -> [f64; 2] {
        let (dx, dy) = (x - self.x, y - self.y);
        [self.c * dx + self.s * dy, -self.s * dx + self.c * dy]
    }

    /// The vector (x, y) in this frame.
    #[inline]
    pub fn vector(&self, x: f64, y: f64) -> [f64; 2] {
        [self.c * x + self.s * y, -self.s * x + self.c * y]
    }
}
