//! nuPlan's scenario metrics: the closed-loop score (CLS, spec section 7) and the open-loop
//! score (OLS, spec section 8), computed from a [`SimulationHistory`] and its [`Scenario`].
//!
//! Every closed-loop metric reports its score and a per-iteration series (iterations
//! 0..=N, the history's ego states). Where the spec is terse the behaviour follows
//! nuplan-devkit's metric code:
//! - the ego box is centred 1.461 m ahead of the rear axle with the scenario's `ego_size`;
//!   directions "ahead" / "behind" are measured from the rear-axle pose;
//! - the lanes the ego centre is in and whether its four corners lie in one lane or in
//!   connected lanes are found as nuPlan's `route_extractor` does;
//! - accelerations, jerks and yaw derivatives for comfort are Savitzky-Golay filtered and
//!   rounded to 8 decimals as nuPlan's `state_extractors` do; the yaw rate and yaw
//!   acceleration are derivatives of the unwrapped heading.

mod collisions;
mod comfort;
mod compliance;
mod lanes;
mod ols;
mod progress;
mod savgol;
mod ttc;

#[cfg(test)]
mod tests;

pub use ols::{open_loop_score, OpenLoopScore};
pub use savgol::savgol;

use crate::geometry::{OrientedBox, Pose};
use crate::map::Map;
use crate::scenario::{AgentState, Scenario};
use crate::sim::{AgentInfo, SimulationHistory};
use crate::state::EgoState;
use crate::vehicle::VehicleParameters;

/// One metric's result for a scenario: its score in [0, 1] and its per-iteration series
/// (the quantity the metric thresholds, one value per iteration 0..=N, NaN where undefined).
#[derive(Debug, Clone, PartialEq)]
pub struct MetricResult {
    /// nuPlan's metric name.
    pub name: &'static str,
    /// Score in [0, 1].
    pub score: f64,
    /// Per-iteration series.
    pub series: Vec<f64>,
}

/// The CLS metrics of spec section 7 and the combined score.
#[derive(Debug, Clone, PartialEq)]
pub struct ClosedLoopScore {
    /// Multiplier: at-fault collisions (series: 1 at an at-fault collision, else 0).
    pub no_ego_at_fault_collisions: MetricResult,
    /// Multiplier: corners at most 0.3 m outside the drivable area (series: the largest
    /// distance of a corner outside it, capped at 1 m).
    pub drivable_area_compliance: MetricResult,
    /// Multiplier: progress against the lane direction (series: progress along the lane
    /// baseline over the trailing 1 s).
    pub driving_direction_compliance: MetricResult,
    /// Multiplier: progress ratio at least 0.2 (series: the same as the progress metric).
    pub ego_is_making_progress: MetricResult,
    /// Weight 5: progress along the expert route relative to the expert's (series: the ego's
    /// cumulative progress along the route).
    pub ego_progress_along_expert_route: MetricResult,
    /// Weight 5: time to collision above 0.95 s (series: TTC, infinite when none).
    pub time_to_collision_within_bound: MetricResult,
    /// Weight 4: overspeed integral (series: speed above the limit).
    pub speed_limit_compliance: MetricResult,
    /// Weight 2: comfort bounds (series: 1 where every bound holds, else 0).
    pub ego_is_comfortable: MetricResult,
    /// multipliers x weighted average, in [0, 1] (spec: product of the 4 multipliers times (5 progress + 5 TTC + 4 speed + 2 comfort)/16)
    pub score: f64,
}

impl ClosedLoopScore {
    /// The eight metrics in declaration order.
    pub fn metrics(&self) -> [&MetricResult; 8] {
        [
            &self.no_ego_at_fault_collisions,
            &self.drivable_area_compliance,
            &self.driving_direction_compliance,
            &self.ego_is_making_progress,
            &self.ego_progress_along_expert_route,
            &self.time_to_collision_within_bound,
            &self.speed_limit_compliance,
            &self.ego_is_comfortable,
        ]
    }
}

/// Computes the closed-loop score of a simulated scenario.
pub fn closed_loop_score(scenario: &Scenario, history: &SimulationHistory) -> ClosedLoopScore {
    let ctx = Context::new(scenario, history);
    let collisions = collisions::at_fault_collisions(&ctx);
    let drivable = compliance::drivable_area(&ctx);
    let direction = compliance::driving_direction(&ctx);
    let (progress, making_progress) = progress::progress_along_route(&ctx);
    let ttc = ttc::time_to_collision(&ctx, &collisions);
    let speed = compliance::speed_limit(&ctx);
    let comfort = comfort::ego_is_comfortable(&ctx);
    let score = combine_cls(
        [
            collisions.result.score,
            drivable.score,
            making_progress.score,
            direction.score,
        ],
        progress.score,
        ttc.score,
        speed.score,
        comfort.score,
    );
    ClosedLoopScore {
        no_ego_at_fault_collisions: collisions.result,
        drivable_area_compliance: drivable,
        driving_direction_compliance: direction,
        ego_is_making_progress: making_progress,
        ego_progress_along_expert_route: progress,
        time_to_collision_within_bound: ttc,
        speed_limit_compliance: speed,
        ego_is_comfortable: comfort,
        score,
    }
}

/// Combines metric scores as nuPlan does (exposed separately so it can be tested on its own).
///
/// `multipliers` are at-fault collisions, drivable area, making progress and driving
/// direction (their product scales the result); the others are averaged with weights 5
/// (progress), 5 (TTC), 4 (speed limit) and 2 (comfort).
pub fn combine_cls(
    multipliers: [f64; 4],
    progress: f64,
    ttc: f64,
    speed_limit: f64,
    comfort: f64,
) -> f64 {
    let product: f64 = multipliers.iter().product();
    product * (5.0 * progress + 5.0 * ttc + 4.0 * speed_limit + 2.0 * comfort) / 16.0
}

/// What every closed-loop metric reads: the ego per iteration and where it is on the map.
struct Context<'a> {
    map: &'a Map,
    scenario: &'a Scenario,
    history: &'a SimulationHistory,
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
    fn new(scenario: &'a Scenario, history: &'a SimulationHistory) -> Self {
        let map = &scenario.map;
        let rear_to_center = VehicleParameters::pacifica().rear_axle_to_center;
        let [length, width] = scenario.ego_size;
        let centers: Vec<Pose> = history
            .ego
            .iter()
            .map(|s| s.center(rear_to_center))
            .collect();
        let boxes: Vec<OrientedBox> = centers
            .iter()
            .map(|&c| OrientedBox::new(c, length, width))
            .collect();
        let points: Vec<[f64; 2]> = centers.iter().map(|c| [c.x, c.y]).collect();
        let dt_us = mean_step_us(&history.ego, history.dt_us);
        Self {
            map,
            scenario,
            history,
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
        &self.history.ego
    }

    /// Number of iterations (N + 1).
    fn len(&self) -> usize {
        self.history.ego.len()
    }

    /// The valid agents at iteration `k` with their index, attributes and state.
    fn agents_at(&self, k: usize) -> impl Iterator<Item = (usize, &'a AgentInfo, &'a AgentState)> {
        let states: &'a [AgentState] = self.history.agents.get(k).map_or(&[], Vec::as_slice);
        self.history
            .agent_info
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

/// The angle between the pose's heading and the direction from the pose to `p` [rad] (NaN
/// when `p` is the pose's position), as nuPlan's `get_agent_relative_angle`.
fn relative_angle(pose: &Pose, p: [f64; 2]) -> f64 {
    let (dx, dy) = (p[0] - pose.x, p[1] - pose.y);
    let norm = dx.hypot(dy);
    let (s, c) = pose.heading.sin_cos();
    ((c * dx + s * dy) / norm).clamp(-1.0, 1.0).acos()
}
