//! The generator's world simulation at the log rate (10 Hz): IDM traffic along lane paths
//! with lane changes, pedestrians crossing at crosswalks, parked and static objects,
//! traffic-light cycles, and the expert ego: a human-like driver (IDM with human gaps,
//! curvature-limited speed, pure-pursuit steering with a reaction lag) driving the DYNAMIC
//! bicycle model, logged with localisation noise.

use crate::dynamics::{Command, DynamicBicycle, MotionModel};
use crate::geometry::{wrap_angle, OrientedBox, Point, Pose};
use crate::map::Map;
use crate::map::Path;
use crate::scenario::{AgentKind, AgentState, AgentTrack, LightState, TrafficLightTrack};
use crate::state::EgoState;
use crate::vehicle::VehicleParameters;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Log step [us].
pub const DT_US: i64 = 100_000;
const DT: f64 = 0.1;

/// IDM driver parameters (per driver).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Driver {
    /// Desired speed [m/s].
    pub desired_speed: f64,
    /// Time headway [s].
    pub headway: f64,
    /// Standstill gap to the leader's rear [m].
    pub min_gap: f64,
    /// Maximum acceleration [m/s^2].
    pub max_accel: f64,
    /// Comfortable deceleration [m/s^2].
    pub comfort_decel: f64,
    /// Largest lateral acceleration accepted in curves [m/s^2].
    pub max_lateral_accel: f64,
}

impl Driver {
    /// A driver drawn around typical human values, wanting `speed`.
    pub fn sample(rng: &mut ChaCha8Rng, speed: f64) -> Self {
        Self {
            desired_speed: speed * rng.random_range(0.85..1.05),
            headway: rng.random_range(1.1..1.8),
            min_gap: rng.random_range(1.5..3.0),
            max_accel: rng.random_range(1.0..1.8),
            comfort_decel: rng.random_range(1.8..2.6),
            max_lateral_accel: rng.random_range(1.8..2.4),
        }
    }

    /// IDM acceleration towards a leader `gap` metres ahead moving at `lead_v`.
    pub fn idm(&self, v: f64, desired: f64, gap: Option<(f64, f64)>) -> f64 {
        let v0 = desired.max(0.1);
        let free = 1.0 - (v.max(0.0) / v0).powi(4);
        let inter = match gap {
            Some((g, lead_v)) => {
                let s_star = self.min_gap
                    + (v * self.headway
                        + v * (v - lead_v) / (2.0 * (self.max_accel * self.comfort_decel).sqrt()))
                    .max(0.0);
                (s_star / g.max(0.1)).powi(2)
            }
            None => 0.0,
        };
        (self.max_accel * (free - inter)).clamp(-8.0, self.max_accel)
    }
}

/// A lane change from one path to a parallel one, blended over `duration` seconds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LaneChange {
    /// Target path.
    pub to_path: usize,
    /// Start time [s] from the start of the log.
    pub start: f64,
    /// Duration [s].
    pub duration: f64,
}

/// A vehicle driven along a path.
#[derive(Debug, Clone)]
pub struct Vehicle {
    /// Track id.
    pub id: u64,
    /// Path index.
    pub path: usize,
    /// Arc length on the path [m].
    pub s: f64,
    /// Speed [m/s].
    pub v: f64,
    /// Box length [m].
    pub length: f64,
    /// Box width [m].
    pub width: f64,
    /// Its driver.
    pub driver: Driver,
    /// Parked: never moves.
    pub parked: bool,
    /// Lateral offset from the path [m] (parked cars at the curb).
    pub offset: f64,
    /// A planned lane change.
    pub lane_change: Option<LaneChange>,
    /// Forced stop: brake to a halt between these times [s] (queues, braking leads).
    pub stop: Option<(f64, f64)>,
}

/// A pedestrian walking from `from` to `to` once `start` seconds have passed.
#[derive(Debug, Clone, Copy)]
pub struct Pedestrian {
    /// Track id.
    pub id: u64,
    /// Start point.
    pub from: Point,
    /// End point.
    pub to: Point,
    /// Walking speed [m/s].
    pub speed: f64,
    /// When it starts walking [s].
    pub start: f64,
    /// The crosswalk it uses: drivers yield to it from 6 s before it starts until it is across.
    pub crosswalk: Option<u32>,
}

/// A static object (cone, barrier) at a fixed pose.
#[derive(Debug, Clone, Copy)]
pub struct StaticObject {
    /// Track id.
    pub id: u64,
    /// Box centre pose.
    pub pose: Pose,
    /// Length and width [m].
    pub size: [f64; 2],
}

/// A traffic light's cycle: green, yellow, red durations and the offset into the cycle.
#[derive(Debug, Clone, Copy)]
pub struct SignalPlan {
    /// The light.
    pub light: u32,
    /// Seconds of green, yellow, red.
    pub durations: [f64; 3],
    /// Seconds into the cycle at time 0.
    pub offset: f64,
}

impl SignalPlan {
    /// State at time `t` [s].
    pub fn state(&self, t: f64) -> LightState {
        let cycle: f64 = self.durations.iter().sum();
        let u = (t + self.offset).rem_euclid(cycle);
        if u < self.durations[0] {
            LightState::Green
        } else if u < self.durations[0] + self.durations[1] {
            LightState::Yellow
        } else {
            LightState::Red
        }
    }
}

/// The expert ego's set-up.
#[derive(Debug, Clone)]
pub struct EgoSpec {
    /// Path index.
    pub path: usize,
    /// Start arc length [m].
    pub s: f64,
    /// Start speed [m/s].
    pub v: f64,
    /// Driver.
    pub driver: Driver,
    /// A planned lane change.
    pub lane_change: Option<LaneChange>,
}

/// Everything the generator simulates.
#[derive(Debug, Clone)]
pub struct World {
    /// The map.
    pub map: Map,
    /// Paths the vehicles and the ego follow.
    pub paths: Vec<Path>,
    /// Vehicles (parked ones included).
    pub vehicles: Vec<Vehicle>,
    /// Pedestrians.
    pub pedestrians: Vec<Pedestrian>,
    /// Static objects.
    pub statics: Vec<StaticObject>,
    /// Traffic-light plans.
    pub signals: Vec<SignalPlan>,
    /// The ego.
    pub ego: EgoSpec,
}

/// The recorded logs of a world run.
#[derive(Debug, Clone)]
pub struct Logs {
    /// Ego log (with localisation noise), rear axle.
    pub ego: Vec<EgoState>,
    /// The noise-free ego states.
    pub ego_true: Vec<EgoState>,
    /// Agent tracks.
    pub agents: Vec<AgentTrack>,
    /// Traffic-light tracks.
    pub lights: Vec<TrafficLightTrack>,
}

/// The expert taking over from another driver: at recorded frame `frame` the world's ego
/// is put in state `ego` (noise-free, rear axle) and the expert drives on from it.
#[derive(Debug, Clone, Copy)]
pub struct Takeover {
    /// The recorded frame of the takeover.
    pub frame: usize,
    /// The ego's state at that frame.
    pub ego: EgoState,
}

/// Localisation noise of the logged ego: AR(1) position noise and white heading noise.
#[derive(Debug, Clone, Copy)]
pub struct LogNoise {
    /// Stationary standard deviation of the position noise [m].
    pub position_sigma: f64,
    /// AR(1) correlation per frame.
    pub correlation: f64,
    /// Heading noise [rad].
    pub heading_sigma: f64,
    /// Speed noise [m/s].
    pub speed_sigma: f64,
}

impl Default for LogNoise {
    fn default() -> Self {
        Self {
            position_sigma: 0.04,
            correlation: 0.9,
            heading_sigma: 0.003,
            speed_sigma: 0.03,
        }
    }
}

fn gaussian(rng: &mut ChaCha8Rng) -> f64 {
    // Box-Muller.
    let u1: f64 = rng.random_range(1e-12..1.0);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// Smooth 0 -> 1 blend.
fn smoothstep(u: f64) -> f64 {
    let u = u.clamp(0.0, 1.0);
    u * u * (3.0 - 2.0 * u)
}

/// An obstacle on a path: arc length of its rear and its speed.
#[derive(Debug, Clone, Copy)]
struct Obstacle {
    s: f64,
    v: f64,
}

impl World {
    fn vehicle_pose(&self, v: &Vehicle, t: f64) -> Pose {
        let p = &self.paths[v.path];
        let base = p.offset_pose(v.s, v.offset);
        match v.lane_change {
            Some(lc) if t > lc.start => {
                let w = smoothstep((t - lc.start) / lc.duration);
                let target = &self.paths[lc.to_path];
                let s2 = target.line.project([base.x, base.y]).s;
                let q = target.pose_at(s2);
                blend(base, q, w)
            }
            _ => base,
        }
    }

    /// The nearest obstacle ahead of arc length `s_self` on `path`: vehicles (their poses
    /// this step in `poses`) within 1 m of the path, the ego, static objects, red and
    /// yellow lights, and pedestrians on or about to enter the path.
    #[allow(clippy::too_many_arguments)]
    fn obstacles_on(
        &self,
        path: usize,
        s_self: f64,
        t: f64,
        lights: &[LightState],
        exclude: Option<usize>,
        ego_pose: Option<(Pose, f64)>,
        poses: &[Pose],
    ) -> Option<Obstacle> {
        let p = &self.paths[path];
        let me = p.pose_at(s_self);
        let (hs, hc) = me.heading.sin_cos();
        let horizon = 100.0;
        let mut best: Option<Obstacle> = None;
        let mut consider = |s: f64, v: f64| {
            if s > s_self && best.is_none_or(|b| s < b.s) {
                best = Some(Obstacle { s, v });
            }
        };
        let ahead = |q: &Pose| {
            let (dx, dy) = (q.x - me.x, q.y - me.y);
            dx * hc + dy * hs > -6.0 && dx.hypot(dy) < horizon
        };
        for (i, o) in self.vehicles.iter().enumerate() {
            if Some(i) == exclude {
                continue;
            }
            if o.path == path && o.lane_change.is_none() && o.offset == 0.0 {
                consider(o.s - o.length / 2.0, o.v);
                continue;
            }
            let pose = &poses[i];
            if !ahead(pose) {
                continue;
            }
            let pr = p
                .line
                .project_window([pose.x, pose.y], s_self - 10.0, s_self + horizon);
            if pr.distance < (o.width / 2.0 + 1.0)
                && wrap_angle(pose.heading - pr.heading).abs() < 1.2
            {
                consider(
                    pr.s - o.length / 2.0,
                    o.v * wrap_angle(pose.heading - pr.heading).cos(),
                );
            }
        }
        if let Some((pose, v)) = ego_pose {
            if ahead(&pose) {
                let pr = p
                    .line
                    .project_window([pose.x, pose.y], s_self - 10.0, s_self + horizon);
                if pr.distance < 2.2 && wrap_angle(pose.heading - pr.heading).abs() < 1.2 {
                    consider(pr.s - 2.6, v);
                }
            }
        }
        for o in &self.statics {
            let pr = p.line.project([o.pose.x, o.pose.y]);
            if pr.distance < o.size[1] / 2.0 + 1.2 {
                consider(pr.s - o.size[0] / 2.0, 0.0);
            }
        }
        // Red and yellow lights: stop before the connector they control.
        for sp in &p.spans {
            let lane = self.map.lane(sp.lane);
            if let Some(light) = lane.traffic_light {
                let state = lights[light as usize];
                let stop = sp.start - 0.5;
                if s_self < stop && matches!(state, LightState::Red | LightState::Yellow) {
                    consider(stop, 0.0);
                }
            }
        }
        // Crosswalks with a pedestrian waiting at or walking on them: stop before them.
        for ped in &self.pedestrians {
            let Some(cw) = ped.crosswalk else { continue };
            let len = (ped.to[0] - ped.from[0]).hypot(ped.to[1] - ped.from[1]);
            let done = (t - ped.start) * ped.speed > len;
            if t + 6.0 < ped.start || done {
                continue;
            }
            let poly = &self.map.crosswalks[cw as usize];
            let entry = poly
                .vertices
                .iter()
                .map(|&q| p.line.project(q))
                .filter(|pr| pr.distance < 8.0)
                .map(|pr| pr.s)
                .fold(f64::INFINITY, f64::min);
            if entry.is_finite() {
                consider(entry - 1.0, 0.0);
            }
        }
        // Pedestrians on or about to enter the path ahead.
        for ped in &self.pedestrians {
            let pos = pedestrian_at(ped, t);
            let ahead = pedestrian_at(ped, t + 2.0);
            for q in [pos, ahead] {
                let pr = p.line.project(q);
                if pr.distance < 2.5 && pr.s > s_self && (ped_moving(ped, t) || pr.distance < 1.5) {
                    consider(pr.s - 2.0, 0.0);
                }
            }
        }
        best
    }

    /// Runs the world for `warmup + frames` steps and records the last `frames`. With a
    /// `takeover`, the expert ego is put in the takeover's state at that recorded frame
    /// (before it is recorded) and drives on from there; everything before is unchanged,
    /// and the log noise draws are the same.
    pub fn run(
        mut self,
        warmup: usize,
        frames: usize,
        noise: LogNoise,
        rng: &mut ChaCha8Rng,
        takeover: Option<&Takeover>,
    ) -> Logs {
        let ego_params = VehicleParameters::pacifica();
        let d = ego_params.rear_axle_to_center;
        let model = DynamicBicycle::default();
        let t0 = -(warmup as f64) * DT;
        // Ego initial state on its path (rear axle = centre moved back).
        let ego_path = self.ego.path;
        let c = self.paths[ego_path].pose_at(self.ego.s);
        let mut ego = EgoState {
            time_us: 0,
            x: c.x - d * c.heading.cos(),
            y: c.y - d * c.heading.sin(),
            heading: c.heading,
            vx: self.ego.v,
            ..Default::default()
        };
        let mut ego_lc = self.ego.lane_change;
        let mut ego_cur_path = ego_path;
        let mut logs = Logs {
            ego: Vec::with_capacity(frames),
            ego_true: Vec::with_capacity(frames),
            agents: self
                .vehicles
                .iter()
                .map(|v| AgentTrack {
                    id: v.id,
                    kind: AgentKind::Vehicle,
                    length: v.length,
                    width: v.width,
                    height: if v.length > 8.0 { 3.2 } else { 1.6 },
                    states: Vec::with_capacity(frames),
                })
                .chain(self.pedestrians.iter().map(|p| AgentTrack {
                    id: p.id,
                    kind: AgentKind::Pedestrian,
                    length: 0.5,
                    width: 0.5,
                    height: 1.7,
                    states: Vec::with_capacity(frames),
                }))
                .chain(self.statics.iter().map(|o| AgentTrack {
                    id: o.id,
                    kind: AgentKind::StaticObject,
                    length: o.size[0],
                    width: o.size[1],
                    height: 1.0,
                    states: Vec::with_capacity(frames),
                }))
                .collect(),
            lights: self
                .signals
                .iter()
                .map(|s| TrafficLightTrack {
                    light: s.light,
                    states: Vec::with_capacity(frames),
                })
                .collect(),
        };
        let mut lights = vec![LightState::Unknown; self.map.traffic_lights.len()];
        let (mut nx, mut ny) = (0.0f64, 0.0f64);
        let mut steer_cmd = 0.0f64;
        let mut poses: Vec<Pose> = Vec::with_capacity(self.vehicles.len());
        for step in 0..warmup + frames {
            let t = t0 + step as f64 * DT;
            for sp in &self.signals {
                lights[sp.light as usize] = sp.state(t);
            }
            if let Some(to) = takeover.filter(|to| step == warmup + to.frame) {
                ego = to.ego;
                // the driver's hands are where the wheels are
                steer_cmd = ego.steering_angle;
            }
            let ego_center = ego.center(d);
            let record = step >= warmup;
            if record {
                let k = step - warmup;
                let mut e = ego;
                e.time_us = k as i64 * DT_US;
                logs.ego_true.push(e);
                let rho = noise.correlation;
                let innov = noise.position_sigma * (1.0 - rho * rho).sqrt();
                nx = rho * nx + innov * gaussian(rng);
                ny = rho * ny + innov * gaussian(rng);
                let mut n = e;
                n.x += nx;
                n.y += ny;
                n.heading = wrap_angle(n.heading + noise.heading_sigma * gaussian(rng));
                // speed noise while moving (a standstill is detected as such)
                if e.vx.abs() > 0.1 {
                    n.vx += noise.speed_sigma * gaussian(rng);
                }
                logs.ego.push(n);
                for (i, v) in self.vehicles.iter().enumerate() {
                    let pose = self.vehicle_pose(v, t);
                    logs.agents[i].states.push(AgentState {
                        x: pose.x,
                        y: pose.y,
                        heading: pose.heading,
                        vx: v.v * pose.heading.cos(),
                        vy: v.v * pose.heading.sin(),
                        valid: true,
                    });
                }
                let nv = self.vehicles.len();
                for (j, p) in self.pedestrians.iter().enumerate() {
                    let q = pedestrian_at(p, t);
                    let dir = (p.to[1] - p.from[1]).atan2(p.to[0] - p.from[0]);
                    let sp = if ped_moving(p, t) { p.speed } else { 0.0 };
                    logs.agents[nv + j].states.push(AgentState {
                        x: q[0],
                        y: q[1],
                        heading: dir,
                        vx: sp * dir.cos(),
                        vy: sp * dir.sin(),
                        valid: true,
                    });
                }
                let np = nv + self.pedestrians.len();
                for (j, o) in self.statics.iter().enumerate() {
                    logs.agents[np + j].states.push(AgentState {
                        x: o.pose.x,
                        y: o.pose.y,
                        heading: o.pose.heading,
                        vx: 0.0,
                        vy: 0.0,
                        valid: true,
                    });
                }
                for (i, sp) in self.signals.iter().enumerate() {
                    logs.lights[i].states.push(lights[sp.light as usize]);
                }
            }

            // Vehicles.
            poses.clear();
            poses.extend(self.vehicles.iter().map(|v| self.vehicle_pose(v, t)));
            let mut accels = vec![0.0; self.vehicles.len()];
            for (i, v) in self.vehicles.iter().enumerate() {
                if v.parked {
                    continue;
                }
                let p = &self.paths[v.path];
                let front = v.s + v.length / 2.0;
                let mut obstacle = self.obstacles_on(
                    v.path,
                    front,
                    t,
                    &lights,
                    Some(i),
                    Some((ego_center, ego.vx)),
                    &poses,
                );
                if let Some(lc) = v.lane_change {
                    if t > lc.start - 1.0 {
                        let pose = poses[i];
                        let s2 = self.paths[lc.to_path].line.project([pose.x, pose.y]).s;
                        if let Some(o2) = self.obstacles_on(
                            lc.to_path,
                            s2 + v.length / 2.0,
                            t,
                            &lights,
                            Some(i),
                            Some((ego_center, ego.vx)),
                            &poses,
                        ) {
                            let o2 = Obstacle {
                                s: o2.s - s2 + v.s,
                                v: o2.v,
                            };
                            if obstacle.is_none_or(|o| o2.s < o.s) {
                                obstacle = Some(o2);
                            }
                        }
                    }
                }
                let desired = curve_speed(p, front, v.v, &v.driver);
                let gap = obstacle.map(|o| (o.s - front, o.v));
                let mut a = v.driver.idm(v.v, desired, gap);
                if v.stop.is_some_and(|(from, until)| t >= from && t < until) {
                    a = a.min(-v.driver.comfort_decel * 1.2);
                }
                if p.length() - front < v.v * v.v / 4.0 + 5.0 {
                    a = a.min(-2.0);
                }
                accels[i] = a;
            }
            for (i, v) in self.vehicles.iter_mut().enumerate() {
                if v.parked {
                    continue;
                }
                let a = accels[i];
                let nv = (v.v + a * DT).max(0.0);
                v.s += 0.5 * (v.v + nv) * DT;
                v.v = nv;
                if let Some(lc) = v.lane_change {
                    if t >= lc.start + lc.duration {
                        // Switch to the target path at the matching arc length.
                        let pose = {
                            let p = &self.paths[v.path];
                            p.offset_pose(v.s, 0.0)
                        };
                        v.s = self.paths[lc.to_path].line.project([pose.x, pose.y]).s;
                        v.path = lc.to_path;
                        v.lane_change = None;
                    }
                }
            }

            // The ego: human-like driver on the dynamic bicycle.
            let path = &self.paths[ego_cur_path];
            let pr = path.line.project([ego_center.x, ego_center.y]);
            let front_s = pr.s + ego_params.front_length - d;
            let mut obstacle =
                self.obstacles_on(ego_cur_path, front_s, t, &lights, None, None, &poses);
            let mut target_path = ego_cur_path;
            let mut w = 0.0;
            if let Some(lc) = ego_lc {
                if t > lc.start - 1.0 {
                    let s2 = self.paths[lc.to_path]
                        .line
                        .project([ego_center.x, ego_center.y])
                        .s;
                    if let Some(o2) =
                        self.obstacles_on(lc.to_path, s2 + 2.6, t, &lights, None, None, &poses)
                    {
                        let o2 = Obstacle {
                            s: o2.s - s2 + pr.s,
                            v: o2.v,
                        };
                        if obstacle.is_none_or(|o| o2.s < o.s) {
                            obstacle = Some(o2);
                        }
                    }
                }
                if t > lc.start {
                    w = smoothstep((t - lc.start) / lc.duration);
                    target_path = lc.to_path;
                }
                if t >= lc.start + lc.duration {
                    ego_cur_path = lc.to_path;
                    ego_lc = None;
                    w = 0.0;
                }
            }
            let desired = curve_speed(path, pr.s, ego.vx, &self.ego.driver);
            let gap = obstacle.map(|o| (o.s - front_s, o.v));
            let mut accel = self.ego.driver.idm(ego.vx, desired, gap);
            if path.length() - front_s < ego.vx * ego.vx / 4.0 + 5.0 {
                accel = accel.min(-2.0);
            }
            // Pure pursuit on the (blended) target path, lookahead 5 m + 0.8 s.
            let lookahead = 5.0 + 0.8 * ego.vx.max(0.0);
            let rear = [ego.x, ego.y];
            let base_s = path.line.project(rear).s;
            let mut goal = path.pose_at(base_s + lookahead);
            if w > 0.0 || target_path != ego_cur_path {
                let tp = &self.paths[target_path];
                let s2 = tp.line.project(rear).s;
                goal = blend(goal, tp.pose_at(s2 + lookahead), w);
            }
            let alpha = wrap_angle((goal.y - ego.y).atan2(goal.x - ego.x) - ego.heading);
            let ld = (goal.x - ego.x).hypot(goal.y - ego.y).max(1.0);
            let steer_target = (2.0 * ego_params.wheel_base * alpha.sin() / ld)
                .atan()
                .clamp(-0.6, 0.6);
            // Reaction lag of the driver's hands: first-order towards the target.
            steer_cmd += (steer_target - steer_cmd) * (DT / 0.15).min(1.0);
            let rate = ((steer_cmd - ego.steering_angle) / 0.2).clamp(-0.8, 0.8);
            // Human pedal: no reverse.
            let a_cmd = if ego.vx <= 0.05 && accel < 0.0 {
                -0.5 * ego.vx.max(0.0)
            } else {
                accel
            };
            let mut next = model.propagate(&ego, Command::new(a_cmd, rate), DT_US);
            if next.vx < 0.0 {
                next.vx = 0.0;
                next.ax = 0.0;
                next.vy = 0.0;
                next.yaw_rate = 0.0;
            }
            ego = next;
        }
        logs
    }
}

fn blend(a: Pose, b: Pose, w: f64) -> Pose {
    Pose::new(
        a.x + w * (b.x - a.x),
        a.y + w * (b.y - a.y),
        wrap_angle(a.heading + w * wrap_angle(b.heading - a.heading)),
    )
}

/// Desired speed limited by the curvature ahead (the next 3 s of travel).
fn curve_speed(p: &Path, s: f64, v: f64, d: &Driver) -> f64 {
    let mut desired = d.desired_speed;
    let reach = (3.0 * v).max(10.0);
    let mut u = 0.0;
    while u <= reach {
        let k = p.curvature_at(s + u, 3.0).abs();
        if k > 1e-4 {
            // Speed that keeps the lateral acceleration bounded, reached by braking comfortably.
            let vk = (d.max_lateral_accel / k).sqrt();
            let allowed = (vk * vk + 2.0 * d.comfort_decel * 0.6 * u).sqrt();
            desired = desired.min(allowed);
        }
        u += 2.0;
    }
    desired
}

fn ped_moving(p: &Pedestrian, t: f64) -> bool {
    let len = (p.to[0] - p.from[0]).hypot(p.to[1] - p.from[1]);
    t >= p.start && (t - p.start) * p.speed < len
}

/// Position of a pedestrian at time `t`.
pub fn pedestrian_at(p: &Pedestrian, t: f64) -> Point {
    let len = (p.to[0] - p.from[0]).hypot(p.to[1] - p.from[1]).max(1e-9);
    let walked = ((t - p.start).max(0.0) * p.speed).min(len);
    let u = walked / len;
    [
        p.from[0] + u * (p.to[0] - p.from[0]),
        p.from[1] + u * (p.to[1] - p.from[1]),
    ]
}

/// A deterministic random generator for one scenario.
pub fn rng_for(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

/// The ego's box at a logged state.
pub fn ego_box(s: &EgoState) -> OrientedBox {
    let v = VehicleParameters::pacifica();
    OrientedBox::new(s.center(v.rear_axle_to_center), v.length(), v.width)
}
