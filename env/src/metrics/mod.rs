//! nuPlan's scenario metrics: the closed-loop score (CLS, spec section 7) and the open-loop
//! score (OLS, spec section 8), computed from a [`SimulationHistory`] and its [`Scenario`].
//!
//! Every closed-loop metric reports its score and a per-sample series (one value per
//! history sample: nuPlan's samples, the states before each step of a run). Where the spec is terse the behaviour follows
//! nuplan-devkit's metric code:
//! - the ego box is centred 1.461 m ahead of the rear axle with the scenario's `ego_size`;
//!   directions "ahead" / "behind" are measured from the rear-axle pose;
//! - the lanes the ego centre is in and whether its four corners lie in one lane or in
//!   connected lanes are found as nuPlan's `route_extractor` does;
//! - accelerations, jerks and yaw derivatives for comfort are Savitzky-Golay filtered and
//!   rounded to 8 decimals as nuPlan's `state_extractors` do; the yaw rate and yaw
//!   acceleration are derivatives of the unwrapped heading.

pub mod case;
mod cls;
mod collisions;
pub mod comfort;
mod compliance;
mod lanes;
mod ols;
mod progress;
mod savgol;
mod ttc;

#[cfg(test)]
mod tests;

pub use cls::{
    closed_loop_score, combine_cls, score_run, score_samples, try_closed_loop_score,
    ClosedLoopScore, MetricFailure,
};
pub use ols::{open_loop_score, OpenLoopScore};
pub use savgol::savgol;

use crate::geometry::{OrientedBox, Pose};
use crate::map::Map;
use crate::scenario::{AgentState, Scenario};
use crate::sim::{AgentInfo, SimulationHistory};
use crate::state::EgoState;
use crate::vehicle::VehicleParameters;

/// One metric's result for a scenario: its score in [0, 1] and its per-sample series
/// (the quantity the metric thresholds, one value per scored history sample, NaN where
/// undefined).
#[derive(Debug, Clone, PartialEq)]
pub struct MetricResult {
    /// nuPlan's metric name.
    pub name: &'static str,
    /// Score in [0, 1].
    pub score: f64,
    /// Per-sample series.
    pub series: Vec<f64>,
}

/// The history samples the metrics read (nuPlan's `SimulationHistory.data`).
struct Samples<'a> {
    /// Scenario frame of sample 0.
    first_frame: usize,
    /// Nominal step [us].
    dt_us: i64,
    /// Ego state per sample.
    ego: &'a [EgoState],
    /// Agent attributes.
    agent_info: &'a [AgentInfo],
    /// Agent states per sample.
    agents: &'a [Vec<AgentState>],
}

impl<'a> Samples<'a> {
    /// Every state of the history.
    fn all(h: &'a SimulationHistory) -> Self {
        Self {
            first_frame: h.first_frame,
            dt_us: h.dt_us,
            ego: &h.ego,
            agent_info: &h.agent_info,
            agents: &h.agents,
        }
    }

    /// The states before each step of a recorded run (all but the last; a run without a
    /// step keeps its one state).
    fn of_run(h: &'a SimulationHistory) -> Self {
        let n = if h.ego.len() > 1 {
            h.ego.len() - 1
        } else {
            h.ego.len()
        };
        Self {
            ego: &h.ego[..n],
            agents: &h.agents[..n.min(h.agents.len())],
            ..Self::all(h)
        }
    }
}

/// What every closed-loop metric reads: the ego per iteration and where it is on the map.
struct Context<'a> {
    map: &'a Map,
    scenario: &'a Scenario,
    /// Scenario frame of sample 0.
    first_frame: usize,
    /// Ego state per sample.
    ego: &'a [EgoState],
    /// Agent attributes.
    agent_info: &'a [AgentInfo],
    /// Agent states per sample.
    agents: &'a [Vec<AgentState>],
    /// Rear axle to box centre [m].
    rear_to_center: f64,
    /// Box-centre poses.
    centers: Vec<Pose>,
    /// Ego boxes.
    boxes: Vec<OrientedBox>,
    /// Mean step between iterations [us].
    dt_us: f64,
    /// The same in seconds.
    dt_s: f64,
    /// Lanes / connectors containing the box centre, per iteration.
    route: Vec<Vec<u32>>,
    /// Whether the corners lie in one lane or in connected lanes, per iteration.
    in_one_lane: Vec<bool>,
}

impl<'a> Context<'a> {
    fn new(scenario: &'a Scenario, samples: &Samples<'a>) -> Self {
        let map = &scenario.map;
        let rear_to_center = VehicleParameters::pacifica().rear_axle_to_center;
        let [length, width] = scenario.ego_size;
        let centers: Vec<Pose> = samples
            .ego
            .iter()
            .map(|s| s.center(rear_to_center))
            .collect();
        let boxes: Vec<OrientedBox> = centers
            .iter()
            .map(|&c| OrientedBox::new(c, length, width))
            .collect();
        let points: Vec<[f64; 2]> = centers.iter().map(|c| [c.x, c.y]).collect();
        let dt_us = mean_step_us(samples.ego, samples.dt_us);
        Self {
            map,
            scenario,
            first_frame: samples.first_frame,
            ego: samples.ego,
            agent_info: samples.agent_info,
            agents: samples.agents,
            rear_to_center,
            route: lanes::driven_route(map, &points),
            in_one_lane: lanes::corners_in_one_lane(map, &boxes),
            dt_us,
            dt_s: dt_us * 1e-6,
            centers,
            boxes,
        }
    }

    /// The ego states, one per iteration.
    fn ego(&self) -> &'a [EgoState] {
        self.ego
    }

    /// Number of samples.
    fn len(&self) -> usize {
        self.ego.len()
    }

    /// The valid agents at iteration `k` with their index, attributes and state.
    fn agents_at(&self, k: usize) -> impl Iterator<Item = (usize, &'a AgentInfo, &'a AgentState)> {
        let states: &'a [AgentState] = self.agents.get(k).map_or(&[], Vec::as_slice);
        self.agent_info
            .iter()
            .zip(states)
            .enumerate()
            .filter(|(_, (_, s))| s.valid)
            .map(|(i, (info, s))| (i, info, s))
    }
}

/// The box of an agent state.
fn agent_box(info: &AgentInfo, s: &AgentState) -> OrientedBox {
    OrientedBox::new(Pose::new(s.x, s.y, s.heading), info.length, info.width)
}

/// Mean step between the states' times [us] (nuPlan's `np.mean(np.diff(t))`), falling back
/// to `fallback_us` (and then 0.1 s) for fewer than two states or non-increasing times.
fn mean_step_us(states: &[EgoState], fallback_us: i64) -> f64 {
    let mean = match (states.first(), states.last()) {
        (Some(a), Some(b)) if states.len() > 1 => {
            (b.time_us - a.time_us) as f64 / (states.len() - 1) as f64
        }
        _ => 0.0,
    };
    if mean > 0.0 {
        mean
    } else if fallback_us > 0 {
        fallback_us as f64
    } else {
        1e5
    }
}

/// The angle between the pose's heading and the direction from the pose to `p` [rad], as
/// nuPlan's `get_agent_relative_angle`: `arccos` of the unclamped cosine, so NaN when `p` is
/// the pose's position or when rounding puts the cosine beyond +-1 (`idm/utils.py:30`).
fn relative_angle(pose: &Pose, p: [f64; 2]) -> f64 {
    let (dx, dy) = (p[0] - pose.x, p[1] - pose.y);
    // numpy's `linalg.norm` of a 2-vector is `sqrt(dot(v, v))`, and the vector is divided
    // by it before the dot product with the heading.
    let norm = (dx * dx + dy * dy).sqrt();
    let (s, c) = pose.heading.sin_cos();
    (c * (dx / norm) + s * (dy / norm)).acos()
}
