//! The observation: the plan ahead and the ego state, in the ego's rear-axle frame, plus
//! the optional nearby agents and lane points (layout in `docs/rl-env.md`, versioned by
//! [`OBSERVATION_VERSION`] and named exactly by [`observation_layout`]).
//!
//! Row layout (f32), in this order:
//! - for each time `t` of `plan_times_s`: the plan at `now + t` (clamped to the plan's end):
//!   `x, y` (ego frame) [m], `cos, sin` of the heading relative to the ego, speed [m/s];
//! - with `previous_plan`: the same samples of the previous plan (of the current plan at an
//!   episode's first step);
//! - the ego: longitudinal speed [m/s], acceleration [m/s^2], steering angle [rad], yaw
//!   rate [rad/s];
//! - the previous action (normalised, 0 at an episode's start);
//! - with `lqr_command`: nuPlan's LQR command for the plan from the current state,
//!   acceleration [m/s^2] and steering rate [rad/s];
//! - `agents` nearest agents within `agent_radius_m`, nearest first: `x, y`, `cos, sin` of
//!   the relative heading, `vx, vy` (ego frame) [m/s], length, width [m], `1` (present);
//!   absent slots are all 0;
//! - `lane_points` points of the nearest lane's centre line ahead of the ego, every
//!   `lane_spacing_m` along it (following its first successor): `x, y`, `1` (present).

use super::{ObservationConfig, RlError};
use crate::geometry::{wrap_angle, Pose};
use crate::scenario::Scenario;
use crate::state::EgoState;
use crate::trajectory::{PlanView, Trajectory};

/// Version of the observation layout; bumped whenever the meaning of a row changes.
pub const OBSERVATION_VERSION: &str = "gapsim-obs/1";

const PLAN_FEATURES: usize = 5;
const EGO_FEATURES: usize = 4;
const ACTION_FEATURES: usize = 2;
const COMMAND_FEATURES: usize = 2;
const AGENT_FEATURES: usize = 9;
const LANE_FEATURES: usize = 3;
const MAX_AGENTS: usize = 64;

/// Length of an observation row under `config`.
pub fn observation_size(config: &ObservationConfig) -> usize {
    let plans = if config.previous_plan { 2 } else { 1 };
    plans * config.plan_times_s.len() * PLAN_FEATURES
        + EGO_FEATURES
        + ACTION_FEATURES
        + if config.lqr_command {
            COMMAND_FEATURES
        } else {
            0
        }
        + config.agents * AGENT_FEATURES
        + config.lane_points * LANE_FEATURES
}

/// The exact name of the layout under `config`: the version and the configuration. Two
/// observations mean the same thing exactly when their layouts are equal; checkpoints store
/// it and refuse to drive an env of another layout.
pub fn observation_layout(config: &ObservationConfig) -> String {
    format!(
        "{OBSERVATION_VERSION} {}",
        serde_json::to_string(config).expect("the observation config serialises")
    )
}

/// The observation of a tracker that sees only the ego state and the plan (what the
/// `Tracker` interface gives): the layout must have no agents and no lane points.
/// `prev_action` is the previous normalised action (0 at an episode's start); `previous`
/// the previous plan (read only by a layout with `previous_plan`; `None` at an episode's
/// first step); `lqr_command` LQR's command for this state and plan (acceleration,
/// steering rate; read only by a layout with `lqr_command`).
#[allow(clippy::too_many_arguments)]
pub fn tracking_observation(
    config: &ObservationConfig,
    ego: &EgoState,
    plan: &Trajectory,
    previous: Option<&Trajectory>,
    now_us: i64,
    prev_action: [f64; 2],
    lqr_command: [f64; 2],
    out: &mut [f32],
) -> Result<(), RlError> {
    if config.agents > 0 || config.lane_points > 0 {
        return Err(RlError::Config {
            field: "observation",
            problem: format!(
                "a tracker sees no agents or lanes: needs agents = 0 and lane_points = 0, got {} and {}",
                config.agents, config.lane_points
            ),
        });
    }
    if out.len() != observation_size(config) {
        return Err(RlError::Config {
            field: "observation",
            problem: format!(
                "output row has {} values, the layout has {}",
                out.len(),
                observation_size(config)
            ),
        });
    }
    let input = ObservationInput {
        scenario: None,
        ego,
        agents: &[],
        plan: PlanView::Trajectory(plan),
        previous_plan: previous.map(PlanView::Trajectory),
        now_us,
        prev_action,
        lqr_command,
    };
    write_observation(config, &input, plan_offsets_us(config), out);
    Ok(())
}

/// The plan times of `config` as offsets from now [us], as the observation rounds them.
pub(crate) fn plan_offsets_us(
    config: &ObservationConfig,
) -> impl Iterator<Item = i64> + Clone + '_ {
    config
        .plan_times_s
        .iter()
        .map(|&t| (t * 1e6).round() as i64)
}

/// Everything an observation is computed from.
pub(crate) struct ObservationInput<'a> {
    /// The scenario (for lane points; `None` only when the layout has none).
    pub scenario: Option<&'a Scenario>,
    pub ego: &'a EgoState,
    pub agents: &'a [crate::scenario::AgentState],
    pub plan: PlanView<'a>,
    /// The previous plan, if the episode has one.
    pub previous_plan: Option<PlanView<'a>>,
    pub now_us: i64,
    pub prev_action: [f64; 2],
    /// LQR's command for the ego and the plan (written only with `lqr_command`).
    pub lqr_command: [f64; 2],
}

/// Writes the observation row for `input` into `out` (`observation_size(config)` long);
/// `plan_offsets_us` are [`plan_offsets_us`] of `config`.
pub(crate) fn write_observation(
    config: &ObservationConfig,
    input: &ObservationInput,
    plan_offsets_us: impl Iterator<Item = i64> + Clone,
    out: &mut [f32],
) {
    debug_assert_eq!(out.len(), observation_size(config));
    let ego = input.ego;
    let frame = ego.rear_axle();
    let mut w = Writer { out, at: 0 };
    write_plan(
        ego,
        &input.plan,
        input.now_us,
        plan_offsets_us.clone(),
        &mut w,
    );
    if config.previous_plan {
        let previous = input.previous_plan.as_ref().unwrap_or(&input.plan);
        write_plan(ego, previous, input.now_us, plan_offsets_us, &mut w);
    }
    w.push(&[ego.vx, ego.ax, ego.steering_angle, ego.yaw_rate]);
    w.push(&input.prev_action);
    if config.lqr_command {
        w.push(&input.lqr_command);
    }
    if config.agents > 0 {
        write_agents(config, input, &frame, &mut w);
    }
    if let Some(scenario) = input.scenario.filter(|_| config.lane_points > 0) {
        write_lane(config, scenario, &frame, &mut w);
    }
    debug_assert_eq!(w.at, w.out.len());
}

/// Writes `plan`'s samples at `now + offset` (clamped to the plan) in `ego`'s frame.
fn write_plan(
    ego: &EgoState,
    plan: &PlanView,
    now_us: i64,
    plan_offsets_us: impl Iterator<Item = i64>,
    w: &mut Writer,
) {
    let (start, end) = (plan.start_us(), plan.end_us());
    let (sin, cos) = ego.heading.sin_cos();
    let mut sampler = plan.sampler();
    let mut last = i64::MIN;
    for offset in plan_offsets_us {
        let time = (now_us + offset).clamp(start, end);
        if time < last {
            sampler = plan.sampler();
        }
        last = time;
        match sampler.pose_and_speed(time) {
            Ok((p, v)) => {
                let (dx, dy) = (p.x - ego.x, p.y - ego.y);
                // the relative heading's cos/sin by the angle-difference identities
                let (s, c) = p.heading.sin_cos();
                w.push(&[
                    cos * dx + sin * dy,
                    -sin * dx + cos * dy,
                    c * cos + s * sin,
                    s * cos - c * sin,
                    v,
                ]);
            }
            Err(_) => w.push(&[0.0; PLAN_FEATURES]),
        }
    }
}

struct Writer<'a> {
    out: &'a mut [f32],
    at: usize,
}

impl Writer<'_> {
    fn push(&mut self, values: &[f64]) {
        for (o, &v) in self.out[self.at..self.at + values.len()]
            .iter_mut()
            .zip(values)
        {
            *o = v as f32;
        }
        self.at += values.len();
    }
}

fn write_agents(
    config: &ObservationConfig,
    input: &ObservationInput,
    frame: &Pose,
    w: &mut Writer,
) {
    let k = config.agents.min(MAX_AGENTS);
    let r2 = config.agent_radius_m * config.agent_radius_m;
    // the k nearest, by insertion into a fixed array (no allocation)
    let mut best = [(f64::INFINITY, usize::MAX); MAX_AGENTS];
    let mut found = 0;
    for (i, a) in input.agents.iter().enumerate() {
        if !a.valid {
            continue;
        }
        let d2 = (a.x - frame.x).powi(2) + (a.y - frame.y).powi(2);
        if d2 > r2 || (found == k && d2 >= best[k - 1].0) {
            continue;
        }
        let mut j = found.min(k - 1);
        while j > 0 && best[j - 1].0 > d2 {
            best[j] = best[j - 1];
            j -= 1;
        }
        best[j] = (d2, i);
        found = (found + 1).min(k);
    }
    let (s, c) = frame.heading.sin_cos();
    for &(_, i) in &best[..found] {
        let a = &input.agents[i];
        let Some(track) = input.scenario.map(|s| &s.agents[i]) else {
            continue;
        };
        let (x, y) = frame.to_local(a.x, a.y);
        let dh = wrap_angle(a.heading - frame.heading);
        let (vx, vy) = (c * a.vx + s * a.vy, -s * a.vx + c * a.vy);
        w.push(&[
            x,
            y,
            dh.cos(),
            dh.sin(),
            vx,
            vy,
            track.length,
            track.width,
            1.0,
        ]);
    }
    for _ in found..config.agents {
        w.push(&[0.0; AGENT_FEATURES]);
    }
}

fn write_lane(config: &ObservationConfig, scenario: &Scenario, frame: &Pose, w: &mut Writer) {
    let map = &scenario.map;
    let mut written = 0;
    if let Some((mut lane, pr)) = map.nearest_lane([frame.x, frame.y], 5.0) {
        let mut s = pr.s;
        'points: while written < config.lane_points {
            s += config.lane_spacing_m;
            let mut line = &map.lane(lane).baseline;
            while s > line.length() {
                let Some(&next) = map.lane(lane).successors.first() else {
                    break 'points;
                };
                s -= line.length();
                lane = next;
                line = &map.lane(lane).baseline;
            }
            let p = line.point_at(s);
            let (x, y) = frame.to_local(p[0], p[1]);
            w.push(&[x, y, 1.0]);
            written += 1;
        }
    }
    for _ in written..config.lane_points {
        w.push(&[0.0; LANE_FEATURES]);
    }
}
