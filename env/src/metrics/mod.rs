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

pub use ols::{open_loop_score, OpenLoopScore};
pub use savgol::savgol;

use crate::geometry::{OrientedBox, Pose};
use crate::map::Map;
use crate::scenario::{AgentState, Scenario};
use crate::sim::{AgentInfo, SimMode, SimulationHistory};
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
    /// progress along the route per sample, nuPlan's time series).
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

/// Why nuPlan's metric engine would fail on a history (it then scores no metric of the
/// scenario, `metric_engine.py:116-119`).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MetricFailure {
    /// `speed_limit_compliance` met a route entry of several objects whose first is a lane
    /// (nuPlan: `assert len(...) == 1`; nuPlan maps connect lanes only through connectors).
    #[error(
        "speed_limit_compliance: at sample {sample} the ego centre is in lane {lane} and {others} more lane(s)/connector(s) (nuPlan asserts a single lane)"
    )]
    SeveralObjectsWithLane {
        /// The history sample.
        sample: usize,
        /// The first object, a lane.
        lane: u32,
        /// How many more objects the entry holds.
        others: usize,
    },
    /// `speed_limit_compliance`: the ego centre is in lane connectors none of which has an
    /// incoming or outgoing lane (nuPlan takes the `max` of no limits).
    #[error("speed_limit_compliance: at sample {sample} the ego centre is in connectors without incoming or outgoing lanes")]
    ConnectorWithoutEdges {
        /// The history sample.
        sample: usize,
    },
    /// `ego_progress_along_expert_route`: the expert's centre is in no lane or connector at
    /// any state, so nuPlan's route linked list is empty and its progress computer fails.
    #[error(
        "ego_progress_along_expert_route: the expert's centre is never in a lane or connector"
    )]
    NoExpertRoute,
}

/// The score of a simulation run in `mode`, with what it is made of as (name, value)
/// pairs: the open-loop score with its errors (ade, fde, ahe, fhe, miss as 0/1), or the
/// closed-loop score with its eight metrics.
pub fn score_run(
    mode: SimMode,
    scenario: &Scenario,
    history: &SimulationHistory,
) -> (Vec<(&'static str, f64)>, f64) {
    match mode {
        SimMode::OpenLoop => {
            let o = open_loop_score(scenario, history);
            let miss = if o.miss { 1.0 } else { 0.0 };
            let parts = vec![
                ("ade", o.ade),
                ("fde", o.fde),
                ("ahe", o.ahe),
                ("fhe", o.fhe),
                ("miss", miss),
            ];
            (parts, o.score)
        }
        SimMode::ClosedLoopNonReactive | SimMode::ClosedLoopReactive => {
            let c = closed_loop_score(scenario, history);
            let parts = c.metrics().iter().map(|m| (m.name, m.score)).collect();
            (parts, c.score)
        }
    }
}

/// Computes the closed-loop score of a simulated scenario.
///
/// The history is scored as nuPlan's `SimulationHistory` of the same run: nuPlan records a
/// sample only before each step, so the state reached by the last step is not scored
/// (a run of N steps gives N samples, iterations 0..N-1), while the expert is the log from
/// the first iteration on, one state longer (see [`score_samples`]). Where nuPlan's metric
/// engine would fail ([`MetricFailure`]), this falls back as [`try_closed_loop_score`]
/// documents for `lenient` scoring: the first object's speed limit, full progress.
pub fn closed_loop_score(scenario: &Scenario, history: &SimulationHistory) -> ClosedLoopScore {
    score(scenario, &Samples::of_run(history), false).expect("lenient scoring does not fail")
}

/// Like [`closed_loop_score`], but fails where nuPlan's metric engine fails.
pub fn try_closed_loop_score(
    scenario: &Scenario,
    history: &SimulationHistory,
) -> Result<ClosedLoopScore, MetricFailure> {
    score(scenario, &Samples::of_run(history), true)
}

/// Scores `history` as nuPlan's simulation history itself: every ego state of it is a
/// sample (`history.ego[k]` at scenario frame `history.first_frame + k`), the expert is
/// `scenario.ego[first_frame ..= first_frame + K]` for K samples (K + 1 states, fewer where
/// the log ends earlier). Fails where nuPlan's metric engine fails.
pub fn score_samples(
    scenario: &Scenario,
    history: &SimulationHistory,
) -> Result<ClosedLoopScore, MetricFailure> {
    score(scenario, &Samples::all(history), true)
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

fn score(
    scenario: &Scenario,
    samples: &Samples,
    strict: bool,
) -> Result<ClosedLoopScore, MetricFailure> {
    let ctx = Context::new(scenario, samples);
    let collisions = collisions::at_fault_collisions(&ctx);
    let drivable = compliance::drivable_area(&ctx);
    let direction = compliance::driving_direction(&ctx);
    let (progress, making_progress) = progress::progress_along_route(&ctx, strict)?;
    let ttc = ttc::time_to_collision(&ctx, &collisions);
    let speed = compliance::speed_limit(&ctx, strict)?;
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
    Ok(ClosedLoopScore {
        no_ego_at_fault_collisions: collisions.result,
        drivable_area_compliance: drivable,
        driving_direction_compliance: direction,
        ego_is_making_progress: making_progress,
        ego_progress_along_expert_route: progress,
        time_to_collision_within_bound: ttc,
        speed_limit_compliance: speed,
        ego_is_comfortable: comfort,
        score,
    })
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
