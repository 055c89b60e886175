//! nuPlan's IDM planner (spec planners.md section 2): follows the route's lane centre lines
//! at the IDM speed, stopping for red lights and for the agents ahead on its path.
//!
//! It lives in env because it needs no torch. At the first call it builds its path: the lane
//! containing the ego, then at each lane end the successor in the next route roadblock (the
//! straightest one when the route does not decide, or when the route ends). Each call then
//! projects the ego onto the path, finds the nearest occupancy ahead (agents whose box
//! reaches the path within half a lane, and the start of any connector with a RED light),
//! and rolls IDM forward for 8 s at 0.1 s with the leader at constant speed.

use super::{PlanError, Planner, PlannerInput};
use crate::geometry::wrap_angle;
use crate::map::{LaneKind, Map, Path};
use crate::scenario::{LightState, Scenario};
use crate::state::EgoState;
use crate::trajectory::Trajectory;
use crate::vehicle::VehicleParameters;

/// Parameters of the IDM planner (nuPlan's defaults).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IdmPlannerParams {
    /// Target speed when the lane has no limit [m/s].
    pub target_velocity: f64,
    /// Minimum gap [m].
    pub min_gap: f64,
    /// Time headway [s].
    pub headway: f64,
    /// Maximum acceleration [m/s^2].
    pub accel_max: f64,
    /// Maximum deceleration [m/s^2].
    pub decel_max: f64,
    /// IDM exponent.
    pub exponent: f64,
    /// Planning horizon [s].
    pub horizon_s: f64,
    /// Step of the plan [s].
    pub step_s: f64,
}

impl Default for IdmPlannerParams {
    fn default() -> Self {
        Self {
            target_velocity: 10.0,
            min_gap: 1.0,
            headway: 1.5,
            accel_max: 1.0,
            decel_max: 3.0,
            exponent: 4.0,
            horizon_s: 8.0,
            step_s: 0.1,
        }
    }
}

/// The IDM planner. One instance plans one scenario (it keeps its path).
#[derive(Debug, Clone, Default)]
pub struct IdmPlanner {
    /// The parameters.
    pub params: IdmPlannerParams,
    path: Option<Path>,
    states: Vec<EgoState>,
}

impl IdmPlanner {
    /// A planner with the given parameters.
    pub fn new(params: IdmPlannerParams) -> Self {
        Self {
            params,
            path: None,
            states: Vec::new(),
        }
    }
}

/// The ego's path: its lane, then successors along the route roadblocks (straightest on a tie).
pub(super) fn build_path(s: &Scenario, ego: &EgoState) -> Option<Path> {
    let map = &s.map;
    let c = ego.center(VehicleParameters::pacifica().rear_axle_to_center);
    let p = [c.x, c.y];
    let matching = |l: u32| {
        let pr = map.lane(l).baseline.project(p);
        (pr.distance, wrap_angle(pr.heading - ego.heading).abs())
    };
    let on_route = |l: u32| s.route.contains(&map.lane(l).roadblock);
    let start = map
        .lanes_near(p, 4.0)
        .filter(|&l| matching(l).0 < 4.0 && matching(l).1 < std::f64::consts::FRAC_PI_3)
        .min_by(|&a, &b| {
            // prefer lanes on the route, then the nearest
            (!on_route(a), matching(a).0)
                .partial_cmp(&(!on_route(b), matching(b).0))
                .unwrap_or(std::cmp::Ordering::Equal)
        })?;
    let mut lanes = vec![start];
    let mut length = map.lane(start).baseline.length();
    let mut route_pos = s.route.iter().position(|&r| r == map.lane(start).roadblock);
    while length < 400.0 && lanes.len() < 64 {
        let last = *lanes.last().unwrap_or(&start);
        let succ = &map.lane(last).successors;
        if succ.is_empty() {
            break;
        }
        let next_rb = route_pos.and_then(|i| s.route.get(i + 1)).copied();
        let straightest = |cands: &mut dyn Iterator<Item = u32>| {
            let end_h = {
                let b = &map.lane(last).baseline;
                b.heading_at(b.length())
            };
            cands.min_by(|&x, &y| {
                let turn = |l: u32| {
                    let b = &map.lane(l).baseline;
                    wrap_angle(b.heading_at(b.length()) - end_h).abs()
                };
                turn(x).total_cmp(&turn(y))
            })
        };
        let next = next_rb
            .and_then(|rb| {
                straightest(
                    &mut succ
                        .iter()
                        .copied()
                        .filter(|&l| map.lane(l).roadblock == rb),
                )
            })
            .or_else(|| straightest(&mut succ.iter().copied()));
        let Some(next) = next else { break };
        if let Some(i) = route_pos {
            if Some(map.lane(next).roadblock) == next_rb {
                route_pos = Some(i + 1);
            }
        }
        length += map.lane(next).baseline.length();
        lanes.push(next);
    }
    Some(Path::new(map, &lanes))
}

/// The nearest occupancy ahead of `front` on `path` shifted `offset` metres to the left (the
/// ego at `s0`): agents whose box reaches within half a lane of that line (arc length of
/// their rear, speed along the path), and the start of any connector with a RED light.
pub(super) fn nearest_lead(
    input: &PlannerInput,
    path: &Path,
    s0: f64,
    front: f64,
    offset: f64,
) -> Option<(f64, f64)> {
    let map = &input.scenario.map;
    let c = path.pose_at(s0);
    let mut lead: Option<(f64, f64)> = None;
    let mut consider = |s: f64, v: f64| {
        if s > front && lead.is_none_or(|l| s < l.0) {
            lead = Some((s, v));
        }
    };
    if let Some(row) = input.agent_history.last() {
        for (a, st) in input.scenario.agents.iter().zip(row) {
            if !st.valid {
                continue;
            }
            let q = [st.x, st.y];
            if (q[0] - c.x).hypot(q[1] - c.y) > 120.0 {
                continue;
            }
            let pr = path.line.project_window(q, s0 - 5.0, s0 + 120.0);
            let half_lane = map.lane(path.lane_at(pr.s)).width / 2.0;
            if (pr.lateral - offset).abs() < half_lane + a.width / 2.0 - 0.5 {
                let rel = wrap_angle(st.heading - pr.heading);
                let speed = st.vx.hypot(st.vy) * rel.cos();
                consider(pr.s - a.length / 2.0, speed.max(0.0));
            }
        }
    }
    for sp in &path.spans {
        if map.lane(sp.lane).kind == LaneKind::Connector
            && light_state(map, sp.lane, input.traffic_lights) == Some(LightState::Red)
        {
            consider(sp.start, 0.0);
        }
    }
    lead
}

/// An IDM roll-out along `path` shifted `offset` metres to the left, from arc length `s0`,
/// with target speed `fraction` x the lane's limit and the leader at constant speed.
pub(super) struct RollOut {
    /// Start arc length of the ego's box centre [m].
    pub s0: f64,
    /// The leader (arc length of its rear, speed), if any.
    pub lead: Option<(f64, f64)>,
    /// Target-speed fraction of the speed limit.
    pub fraction: f64,
    /// Lateral offset [m].
    pub offset: f64,
    /// Steps of `step_s`.
    pub steps: usize,
}

impl RollOut {
    /// Writes `first` then `steps` rear-axle states into `out`, starting from `first`'s
    /// speed and time.
    pub(super) fn run(
        &self,
        path: &Path,
        map: &Map,
        p: &IdmPlannerParams,
        first: EgoState,
        out: &mut Vec<EgoState>,
    ) {
        let veh = VehicleParameters::pacifica();
        let d = veh.rear_axle_to_center;
        let dt = p.step_s;
        let step_us = (dt * 1e6).round() as i64;
        let (mut s, mut v) = (self.s0, first.vx.max(0.0));
        let (mut lead_s, lead_v) = self.lead.unwrap_or((path.length(), 0.0));
        out.clear();
        out.push(first);
        for k in 1..=self.steps {
            let limit = map
                .lane(path.lane_at(s))
                .speed_limit
                .unwrap_or(p.target_velocity);
            let gap = lead_s - (s + veh.front_length - d);
            let a = idm_accel(p, v, self.fraction * limit, gap, lead_v);
            s += v * dt;
            v = (v + a * dt).max(0.0);
            lead_s += lead_v * dt;
            let pose = path.offset_pose(s.min(path.length()), self.offset);
            out.push(EgoState {
                time_us: first.time_us + k as i64 * step_us,
                x: pose.x - d * pose.heading.cos(),
                y: pose.y - d * pose.heading.sin(),
                heading: pose.heading,
                vx: v,
                ax: a,
                ..Default::default()
            });
        }
    }
}

/// One IDM step: the acceleration towards `target` with a leader `gap` metres ahead at `lead_v`.
pub(super) fn idm_accel(p: &IdmPlannerParams, v: f64, target: f64, gap: f64, lead_v: f64) -> f64 {
    let s_star = p.min_gap
        + (v * p.headway + v * (v - lead_v) / (2.0 * (p.accel_max * p.decel_max).sqrt())).max(0.0);
    (p.accel_max * (1.0 - (v / target.max(0.1)).powf(p.exponent) - (s_star / gap.max(0.1)).powi(2)))
        .clamp(-p.decel_max, p.accel_max)
}

fn light_state(map: &Map, lane: u32, lights: &[(u32, LightState)]) -> Option<LightState> {
    map.lane(lane)
        .traffic_light
        .and_then(|tl| lights.iter().find(|(id, _)| *id == tl).map(|x| x.1))
}

impl Planner for IdmPlanner {
    fn name(&self) -> &str {
        "idm"
    }

    fn plan(&mut self, input: &PlannerInput, out: &mut Trajectory) -> Result<(), PlanError> {
        let ego = *input.ego_history.last().ok_or_else(|| PlanError::Failed {
            planner: "idm".into(),
            reason: "empty history buffer".into(),
        })?;
        if self.path.is_none() {
            self.path = build_path(input.scenario, &ego);
        }
        let Some(path) = &self.path else {
            return Err(PlanError::Failed {
                planner: "idm".into(),
                reason: format!(
                    "no lane within 4 m of the ego at ({:.1}, {:.1})",
                    ego.x, ego.y
                ),
            });
        };
        let p = self.params;
        let map = &input.scenario.map;
        let veh = VehicleParameters::pacifica();
        let d = veh.rear_axle_to_center;
        let c = ego.center(d);
        let s0 = path.line.project([c.x, c.y]).s;
        let front = s0 + veh.front_length - d;

        let lead = nearest_lead(input, path, s0, front, 0.0);
        let n = (p.horizon_s / p.step_s).round() as usize;
        let line = RollOut {
            s0,
            lead,
            fraction: 1.0,
            offset: 0.0,
            steps: n,
        };
        line.run(path, map, &p, ego, &mut self.states);
        out.assign(&self.states)
            .map_err(|source| PlanError::Trajectory {
                planner: "idm".into(),
                source,
            })
    }
}
