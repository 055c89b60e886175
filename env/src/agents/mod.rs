//! Reactive agents for R-CLS: nuPlan's IDM agents (spec section 6).
//!
//! Vehicles present at iteration 0 are snapped to their lane's baseline and follow their
//! lane graph with the Intelligent Driver Model; they never change lanes. Pedestrians and
//! static objects replay their logs; bicycles are absent, and so are vehicles that appear
//! later. Each step an agent extends its route while the path left ahead is shorter than
//! `min_path + v_target * headway` (through lanes with a GREEN light or without a light, the
//! straightest successor first), stops before a RED connector on its path, and follows the
//! nearest occupancy ahead along its path (other IDM agents, the ego, log-replay objects)
//! within its half width. Agents farther than `radius` from the ego hold their state.

use crate::geometry::{wrap_angle, OrientedBox, Pose};
use crate::map::{Map, Path};
use crate::scenario::{AgentKind, AgentState, LightState, Scenario};
use crate::state::EgoState;
use crate::vehicle::VehicleParameters;

/// nuPlan's IDM agent parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IdmParams {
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
    /// Agents farther than this from the ego are not propagated [m].
    pub radius: f64,
    /// Minimum path kept ahead [m].
    pub min_path: f64,
}

impl Default for IdmParams {
    fn default() -> Self {
        Self {
            target_velocity: 10.0,
            min_gap: 1.0,
            headway: 1.5,
            accel_max: 1.0,
            decel_max: 2.0,
            exponent: 4.0,
            radius: 100.0,
            min_path: 20.0,
        }
    }
}

#[derive(Debug, Clone)]
struct IdmAgent {
    lanes: Vec<u32>,
    path: Path,
    s: f64,
    v: f64,
    length: f64,
    width: f64,
}

impl IdmAgent {
    fn pose(&self) -> Pose {
        self.path.pose_at(self.s)
    }
}

/// The reactive agents of one scenario run.
#[derive(Debug, Clone)]
pub struct IdmAgents {
    params: IdmParams,
    agents: Vec<IdmAgent>,
    /// For each scenario agent: its IDM agent index, if it is one.
    idm_of: Vec<Option<usize>>,
}

fn agent_box(st: &AgentState, length: f64, width: f64) -> OrientedBox {
    OrientedBox::new(Pose::new(st.x, st.y, st.heading), length, width)
}

fn ego_box(e: &EgoState) -> OrientedBox {
    let v = VehicleParameters::pacifica();
    OrientedBox::new(e.center(v.rear_axle_to_center), v.length(), v.width)
}

impl IdmAgents {
    /// Turns the vehicles valid at `frame` into IDM agents, snapped to the nearest lane
    /// baseline with a matching heading; an agent whose snapped box would overlap the ego,
    /// a log-replay object or an earlier agent is dropped.
    pub fn new(scenario: &Scenario, frame: usize, ego: &EgoState, params: IdmParams) -> Self {
        let map = &scenario.map;
        let mut agents: Vec<IdmAgent> = Vec::new();
        let mut idm_of = vec![None; scenario.agents.len()];
        let eb = ego_box(ego);
        let objects: Vec<OrientedBox> = scenario
            .agents
            .iter()
            .filter(|a| matches!(a.kind, AgentKind::Pedestrian | AgentKind::StaticObject))
            .filter(|a| a.states[frame].valid)
            .map(|a| agent_box(&a.states[frame], a.length, a.width))
            .collect();
        for (i, a) in scenario.agents.iter().enumerate() {
            let st = a.states[frame];
            if a.kind != AgentKind::Vehicle || !st.valid {
                continue;
            }
            let p = [st.x, st.y];
            let lane = map
                .lanes_near(p, 3.0)
                .map(|l| (l, map.lane(l).baseline.project(p)))
                .filter(|(_, pr)| {
                    pr.distance < 3.0
                        && wrap_angle(pr.heading - st.heading).abs() < std::f64::consts::FRAC_PI_4
                })
                .min_by(|a, b| a.1.distance.total_cmp(&b.1.distance));
            let Some((lane, pr)) = lane else { continue };
            let path = Path::new(map, &[lane]);
            let agent = IdmAgent {
                lanes: vec![lane],
                path,
                s: pr.s,
                v: st.vx.hypot(st.vy),
                length: a.length,
                width: a.width,
            };
            let b = OrientedBox::new(agent.pose(), a.length, a.width);
            let overlaps = b.intersects(&eb)
                || objects.iter().any(|o| b.intersects(o))
                || agents
                    .iter()
                    .any(|o| b.intersects(&OrientedBox::new(o.pose(), o.length, o.width)));
            if !overlaps {
                idm_of[i] = Some(agents.len());
                agents.push(agent);
            }
        }
        Self {
            params,
            agents,
            idm_of,
        }
    }

    /// Number of IDM agents.
    pub fn len(&self) -> usize {
        self.agents.len()
    }

    /// True if there is no IDM agent.
    pub fn is_empty(&self) -> bool {
        self.agents.is_empty()
    }

    fn light_of(map: &Map, lane: u32, lights: &[(u32, LightState)]) -> Option<LightState> {
        map.lane(lane).traffic_light.map(|tl| {
            lights
                .iter()
                .find(|(id, _)| *id == tl)
                .map_or(LightState::Unknown, |x| x.1)
        })
    }

    fn extend_route(&mut self, map: &Map, lights: &[(u32, LightState)]) {
        let p = self.params;
        for a in &mut self.agents {
            let target = map
                .lane(a.path.lane_at(a.s))
                .speed_limit
                .unwrap_or(p.target_velocity);
            while a.path.length() - a.s < p.min_path + target * p.headway {
                let last = *a.lanes.last().unwrap_or(&0);
                let end_h = {
                    let b = &map.lane(last).baseline;
                    b.heading_at(b.length())
                };
                let next = map
                    .lane(last)
                    .successors
                    .iter()
                    .copied()
                    .filter(|&l| match Self::light_of(map, l, lights) {
                        None => true,
                        Some(state) => state == LightState::Green,
                    })
                    .min_by(|&x, &y| {
                        let turn = |l: u32| {
                            let b = &map.lane(l).baseline;
                            wrap_angle(b.heading_at(b.length()) - end_h).abs()
                        };
                        turn(x).total_cmp(&turn(y))
                    });
                match next {
                    Some(l) if a.lanes.len() < 64 => {
                        a.lanes.push(l);
                        a.path = Path::new(map, &a.lanes);
                    }
                    _ => break,
                }
            }
        }
    }

    /// Advances every agent within `radius` of the ego by one step of `dt` seconds, given the
    /// ego and the log-replay objects at the current frame and the lights' states.
    pub fn step(
        &mut self,
        scenario: &Scenario,
        frame: usize,
        ego: &EgoState,
        lights: &[(u32, LightState)],
        dt: f64,
    ) {
        let map = &scenario.map;
        self.extend_route(map, lights);
        let p = self.params;
        let ego_c = ego.center(VehicleParameters::pacifica().rear_axle_to_center);
        let ego_len = VehicleParameters::pacifica().length();
        let poses: Vec<Pose> = self.agents.iter().map(IdmAgent::pose).collect();
        let mut accels = vec![0.0; self.agents.len()];
        for (i, a) in self.agents.iter().enumerate() {
            if (poses[i].x - ego_c.x).hypot(poses[i].y - ego_c.y) > p.radius {
                continue;
            }
            let horizon = a.path.length();
            // nearest occupancy ahead: (distance along the path from the agent's centre, speed)
            let mut lead: Option<(f64, f64)> = None;
            let mut consider = |s_occ: f64, v: f64| {
                let d = s_occ - a.s;
                if d > 0.0 && lead.is_none_or(|l| d < l.0) {
                    lead = Some((d, v));
                }
            };
            let mut occupant = |pose: Pose, length: f64, width: f64, speed: f64| {
                let q = [pose.x, pose.y];
                let pr = a.path.line.project_window(q, a.s, horizon);
                if pr.s > a.s && pr.distance < a.width / 2.0 + width / 2.0 {
                    let rel = wrap_angle(pose.heading - pr.heading);
                    consider(pr.s - length / 2.0, speed * rel.cos());
                }
            };
            occupant(
                ego_c,
                ego_len,
                VehicleParameters::pacifica().width,
                ego.speed(),
            );
            for (j, o) in self.agents.iter().enumerate() {
                if j != i {
                    occupant(poses[j], o.length, o.width, o.v);
                }
            }
            for t in &scenario.agents {
                if matches!(t.kind, AgentKind::Pedestrian | AgentKind::StaticObject) {
                    let st = t.states[frame];
                    if st.valid {
                        occupant(Pose::new(st.x, st.y, st.heading), t.length, t.width, 0.0);
                    }
                }
            }
            // RED connectors on the path: a stop-line obstacle at their start.
            for sp in &a.path.spans {
                if sp.start > a.s && Self::light_of(map, sp.lane, lights) == Some(LightState::Red) {
                    consider(sp.start, 0.0);
                }
            }
            let (gap, v_lead) = lead.unwrap_or((a.path.length() - a.s, 0.0));
            let target = map
                .lane(a.path.lane_at(a.s))
                .speed_limit
                .unwrap_or(p.target_velocity);
            let s = (gap - a.length / 2.0).max(p.min_gap);
            let v = a.v;
            let s_star = p.min_gap
                + v * p.headway
                + v * (v - v_lead) / (2.0 * (p.accel_max * p.decel_max).sqrt());
            let acc = p.accel_max * (1.0 - (v / target).powf(p.exponent) - (s_star / s).powi(2));
            accels[i] = acc.clamp(-p.decel_max, p.accel_max);
        }
        for (i, a) in self.agents.iter_mut().enumerate() {
            if (poses[i].x - ego_c.x).hypot(poses[i].y - ego_c.y) > p.radius {
                continue;
            }
            a.s += a.v * dt;
            a.v = (a.v + accels[i] * dt).max(0.0);
        }
    }

    /// The agent row of the scenario's agents at `frame`: IDM vehicles where they are,
    /// pedestrians and static objects from the log, everything else absent.
    pub fn row(&self, scenario: &Scenario, frame: usize, out: &mut Vec<AgentState>) {
        out.clear();
        for (i, t) in scenario.agents.iter().enumerate() {
            let st = match (self.idm_of[i], t.kind) {
                (Some(k), _) => {
                    let a = &self.agents[k];
                    let pose = a.pose();
                    AgentState {
                        x: pose.x,
                        y: pose.y,
                        heading: pose.heading,
                        vx: a.v * pose.heading.cos(),
                        vy: a.v * pose.heading.sin(),
                        valid: true,
                    }
                }
                (None, AgentKind::Pedestrian | AgentKind::StaticObject) => t.states[frame],
                _ => AgentState {
                    valid: false,
                    ..t.states[frame]
                },
            };
            out.push(st);
        }
    }
}
