//! PDM-Closed (tuplan_garage; winner of the 2023 nuPlan challenge; spec planners.md section
//! 3): 15 IDM proposals along the route centre line (speed fractions 0.2..1.0 of the limit x
//! lateral offsets 0, +1, -1 m), each forecast in closed loop with nuPlan's LQR and
//! kinematic bicycle against constant-velocity agents, scored like the CLS, the best one
//! extended to 8 s.
//!
//! Scoring of a proposal over its 4 s forecast: multipliers no at-fault collision (contact
//! with an agent ahead of the ego's rear axle, or with a static or stopped one), drivable
//! area (every corner within 0.3 m of it), driving direction (backwards over 2 m: 0.5,
//! over 6 m: 0) and making progress (at least 20 % of the best proposal's progress); then
//! (5 progress + 5 TTC + 2 comfort) / 12 with progress normalised by the best proposal, TTC
//! 1 when no projected contact within 1 s, comfort 1 within nuPlan's bounds.

use super::idm::{build_path, nearest_lead, RollOut};
use super::{IdmPlannerParams, PlanError, Planner, PlannerInput};
use crate::dynamics::{KinematicBicycle, MotionModel};
use crate::geometry::{OrientedBox, Pose};
use crate::map::Path;
use crate::scenario::AgentKind;
use crate::state::EgoState;
use crate::tracker::{LqrTracker, Tracker};
use crate::trajectory::Trajectory;
use crate::vehicle::VehicleParameters;

/// Parameters of PDM-Closed.
#[derive(Debug, Clone, PartialEq)]
pub struct PdmParams {
    /// IDM parameters of the proposals.
    pub idm: IdmPlannerParams,
    /// Target-speed fractions of the speed limit.
    pub speed_fractions: Vec<f64>,
    /// Lateral offsets of the centre line [m] (positive: left).
    pub lateral_offsets: Vec<f64>,
    /// Proposal (and forecast) horizon [s].
    pub proposal_horizon_s: f64,
}

impl Default for PdmParams {
    fn default() -> Self {
        Self {
            idm: IdmPlannerParams::default(),
            speed_fractions: vec![0.2, 0.4, 0.6, 0.8, 1.0],
            lateral_offsets: vec![0.0, 1.0, -1.0],
            proposal_horizon_s: 4.0,
        }
    }
}

/// A scored proposal (exposed for inspection and tests).
#[derive(Debug, Clone, PartialEq)]
pub struct Proposal {
    /// Target-speed fraction.
    pub speed_fraction: f64,
    /// Lateral offset [m].
    pub offset: f64,
    /// Its score in [0, 1].
    pub score: f64,
    /// Progress of the forecast along the centre line [m].
    pub progress: f64,
    /// Whether the forecast touches an agent at fault.
    pub collides: bool,
    /// Whether the forecast leaves the drivable area.
    pub off_road: bool,
}

/// PDM-Closed. One instance plans one scenario (it keeps its centre line).
#[derive(Debug, Clone, Default)]
pub struct PdmClosed {
    /// The parameters.
    pub params: PdmParams,
    path: Option<Path>,
    lqr: LqrTracker,
    model: KinematicBicycle,
    /// The proposals of the last call, best first order not implied.
    pub last_proposals: Vec<Proposal>,
    states: Vec<EgoState>,
    proposal: Vec<EgoState>,
    traj: Trajectory,
}

impl PdmClosed {
    /// PDM-Closed with the given parameters.
    pub fn new(params: PdmParams) -> Self {
        Self {
            params,
            ..Self::default()
        }
    }
}

/// Constant-velocity box of agent `i` at `t` seconds ahead.
fn agent_box_at(input: &PlannerInput, i: usize, t: f64) -> Option<(OrientedBox, f64, AgentKind)> {
    let a = &input.scenario.agents[i];
    let st = input.agent_history.last()?.get(i)?;
    if !st.valid {
        return None;
    }
    let pose = Pose::new(st.x + st.vx * t, st.y + st.vy * t, st.heading);
    Some((
        OrientedBox::new(pose, a.length, a.width),
        st.vx.hypot(st.vy),
        a.kind,
    ))
}

impl Planner for PdmClosed {
    fn name(&self) -> &str {
        "pdm-closed"
    }

    fn plan(&mut self, input: &PlannerInput, out: &mut Trajectory) -> Result<(), PlanError> {
        let err = |reason: String| PlanError::Failed {
            planner: "pdm-closed".into(),
            reason,
        };
        let ego = *input
            .ego_history
            .last()
            .ok_or_else(|| err("empty history buffer".into()))?;
        if self.path.is_none() {
            self.path = build_path(input.scenario, &ego);
        }
        let path = self.path.clone().ok_or_else(|| {
            err(format!(
                "no lane within 4 m of the ego at ({:.1}, {:.1})",
                ego.x, ego.y
            ))
        })?;
        let p = self.params.clone();
        let veh = VehicleParameters::pacifica();
        let d = veh.rear_axle_to_center;
        let c = ego.center(d);
        let s0 = path.line.project([c.x, c.y]).s;
        let front = s0 + veh.front_length - d;
        // A proposal starts on its (offset) line at the ego's progress, so that the tracker
        // sees the lateral offset as an error to correct.
        let on_line = |offset: f64| {
            let start = path.offset_pose(s0.min(path.length()), offset);
            EgoState {
                x: start.x - d * start.heading.cos(),
                y: start.y - d * start.heading.sin(),
                heading: start.heading,
                ..ego
            }
        };
        let n = (p.proposal_horizon_s / p.idm.step_s).round() as usize;
        let map = &input.scenario.map;
        let n_agents = input.scenario.agents.len();

        self.last_proposals.clear();
        // per proposal: (multiplier, TTC score, comfort score, progress)
        let mut partial: Vec<[f64; 4]> = Vec::new();
        let mut leads = Vec::with_capacity(p.lateral_offsets.len());
        for &offset in &p.lateral_offsets {
            let lead = nearest_lead(input, &path, s0, front, offset);
            leads.push(lead);
            for &fraction in &p.speed_fractions {
                RollOut {
                    s0,
                    lead,
                    fraction,
                    offset,
                    steps: n,
                }
                .run(&path, map, &p.idm, on_line(offset), &mut self.proposal);
                self.traj
                    .assign(&self.proposal)
                    .map_err(|e| err(format!("proposal: {e}")))?;
                // closed-loop forecast with LQR + kinematic bicycle
                self.states.clear();
                let mut st = ego;
                self.states.push(st);
                for k in 0..n {
                    let now = self.proposal[k].time_us;
                    let next = self.proposal[k + 1].time_us;
                    let cmd = self
                        .lqr
                        .track(now, next, &st, &self.traj)
                        .map_err(|e| err(format!("forecast: {e}")))?;
                    st = self.model.propagate(&st, cmd, next - now);
                    self.states.push(st);
                }
                // score the forecast
                let (mut collides, mut off_road) = (false, false);
                let mut ttc_ok = true;
                let mut backwards: f64 = 0.0;
                let mut comfort = true;
                let mut prev_s = s0;
                for (k, e) in self.states.iter().enumerate() {
                    let t = k as f64 * p.idm.step_s;
                    let eb = OrientedBox::new(e.center(d), veh.length(), veh.width);
                    for corner in eb.corners() {
                        if map.distance_outside_drivable(corner, 1.0) >= 0.3 {
                            off_road = true;
                        }
                    }
                    let (hs, hc) = e.heading.sin_cos();
                    for i in 0..n_agents {
                        let Some((ab, speed, kind)) = agent_box_at(input, i, t) else {
                            continue;
                        };
                        let ahead = (ab.center.x - e.x) * hc + (ab.center.y - e.y) * hs > 0.0;
                        if eb.intersects(&ab)
                            && (ahead || speed < 0.05 || kind == AgentKind::StaticObject)
                        {
                            collides = true;
                        }
                        // TTC: ego and agent projected 1 s ahead at constant velocity
                        if ttc_ok && ahead && e.vx > 0.005 {
                            for step in 1..=10 {
                                let dtp = step as f64 * 0.1;
                                let ep = Pose::new(
                                    eb.center.x + e.vx * hc * dtp,
                                    eb.center.y + e.vx * hs * dtp,
                                    e.heading,
                                );
                                if let Some((ap, _, _)) = agent_box_at(input, i, t + dtp) {
                                    if OrientedBox::new(ep, veh.length(), veh.width).intersects(&ap)
                                    {
                                        ttc_ok = false;
                                        break;
                                    }
                                }
                            }
                        }
                    }
                    let cs = e.center(d);
                    let s_now = path
                        .line
                        .project_window([cs.x, cs.y], prev_s - 5.0, prev_s + 20.0)
                        .s;
                    backwards = backwards.max(prev_s - s_now);
                    prev_s = s_now.max(prev_s);
                    if k > 0 {
                        let jerk = (e.ax - self.states[k - 1].ax) / p.idm.step_s;
                        comfort &= e.ax > -4.05
                            && e.ax < 2.40
                            && e.yaw_rate.abs() < 0.95
                            && jerk.abs() < 4.13;
                    }
                }
                let end = self.states.last().map_or(c, |e| e.center(d));
                let progress = path.line.project([end.x, end.y]).s - s0;
                let direction = if backwards < 2.0 {
                    1.0
                } else if backwards < 6.0 {
                    0.5
                } else {
                    0.0
                };
                let multiplier =
                    f64::from(u8::from(!collides)) * f64::from(u8::from(!off_road)) * direction;
                partial.push([
                    multiplier,
                    f64::from(u8::from(ttc_ok)),
                    f64::from(u8::from(comfort)),
                    progress,
                ]);
                self.last_proposals.push(Proposal {
                    speed_fraction: fraction,
                    offset,
                    score: 0.0,
                    progress,
                    collides,
                    off_road,
                });
            }
        }
        // progress normalised by the best proposal that passes the multipliers
        let best_progress = partial
            .iter()
            .filter(|x| x[0] > 0.0)
            .map(|x| x[3])
            .fold(0.0f64, f64::max)
            .max(1e-6);
        let mut best = 0;
        for (i, &[mult, ttc, comfort, prog]) in partial.iter().enumerate() {
            let ratio = (prog.max(0.0) / best_progress).min(1.0);
            let making_progress = if best_progress < 1.0 || ratio >= 0.2 {
                1.0
            } else {
                0.0
            };
            let score = mult * making_progress * (5.0 * ratio + 5.0 * ttc + 2.0 * comfort) / 12.0;
            self.last_proposals[i].score = score;
            if score > self.last_proposals[best].score {
                best = i;
            }
        }
        let chosen = self.last_proposals[best].clone();
        let lead = leads[best / p.speed_fractions.len().max(1)];
        // the chosen proposal, extended to the full horizon
        let full = (p.idm.horizon_s / p.idm.step_s).round() as usize;
        RollOut {
            s0,
            lead,
            fraction: chosen.speed_fraction,
            offset: chosen.offset,
            steps: full,
        }
        .run(
            &path,
            map,
            &p.idm,
            on_line(chosen.offset),
            &mut self.proposal,
        );
        out.assign(&self.proposal)
            .map_err(|source| PlanError::Trajectory {
                planner: "pdm-closed".into(),
                source,
            })
    }
}
