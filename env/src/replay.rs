//! A simulated run as data for viewers: the map, the ego, the logged expert, each
//! iteration's plan, the agents and each CLS metric's per-sample series, on the
//! simulation's clock (`gapsim simulate --record DIR` writes one per scenario; `gapsim
//! report` turns them into an HTML scenario browser).
//!
//! Positions are box centres in the scenario's frame (metres, f32); iteration `k` is at
//! `k * dt_s` seconds.

use serde::{Deserialize, Serialize};

use crate::map::LaneKind;
use crate::metrics::ClosedLoopScore;
use crate::scenario::{AgentKind, LightState, Scenario};
use crate::sim::SimulationHistory;
use crate::vehicle::VehicleParameters;

/// Every how many poses a plan keeps (plus its last): 0.5 s at 10 Hz.
pub const PLAN_STRIDE: usize = 5;

/// A point `[x, y]` [m].
pub type XY = [f32; 2];

/// One run of one scenario for viewers (format [`Replay::FORMAT`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Replay {
    /// `gapsim-replay/1`.
    pub format: String,
    /// The scenario's name.
    pub scenario: String,
    /// Its nuPlan scenario type.
    pub scenario_type: String,
    /// What drove it: planner, tracker, vehicle model, agents (as given to `simulate`).
    pub labels: ReplayLabels,
    /// Step [s].
    pub dt_s: f64,
    /// The scenario's CLS score.
    pub score: f64,
    /// The eight CLS metrics with their per-sample series (NaN written as null).
    pub metrics: Vec<ReplayMetric>,
    /// The map.
    pub map: ReplayMap,
    /// Ego box length and width [m].
    pub ego_size: [f32; 2],
    /// Simulated ego per iteration (N + 1).
    pub ego: Track,
    /// Simulated ego speed per iteration [m/s].
    pub ego_speed: Vec<f32>,
    /// The logged expert over the same frames.
    pub expert: Track,
    /// Each iteration's plan (N): box centres every [`PLAN_STRIDE`] poses and the last.
    pub plans: Vec<Vec<XY>>,
    /// Distance from the ego after step `k` to where plan `k` put it for that time [m]
    /// (N values; null where the plan does not reach it).
    pub tracking_error: Vec<Option<f32>>,
    /// The agents as simulated.
    pub agents: Vec<ReplayAgent>,
    /// Traffic lights: the connectors each controls and its state per iteration.
    pub lights: Vec<ReplayLight>,
}

/// The run's configuration, as labels.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct ReplayLabels {
    /// Planner spec.
    pub planner: String,
    /// Tracker spec.
    pub tracker: String,
    /// Vehicle model.
    pub vehicle_model: String,
    /// Agents (log or idm).
    pub agents: String,
}

/// One CLS metric of the run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReplayMetric {
    /// nuPlan's metric name.
    pub name: String,
    /// Score in [0, 1].
    pub score: f64,
    /// Per-sample series (None where the metric leaves a sample undefined).
    pub series: Vec<Option<f64>>,
}

/// Poses over the iterations.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Track {
    /// Box-centre x [m].
    pub x: Vec<f32>,
    /// Box-centre y [m].
    pub y: Vec<f32>,
    /// Heading [rad].
    pub heading: Vec<f32>,
}

impl Track {
    fn push(&mut self, x: f64, y: f64, heading: f64) {
        self.x.push(x as f32);
        self.y.push(y as f32);
        self.heading.push(heading as f32);
    }
}

/// An agent over the iterations.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReplayAgent {
    /// vehicle, pedestrian, bicycle or static_object.
    pub kind: String,
    /// Box length and width [m].
    pub size: [f32; 2],
    /// Box centre and heading per iteration.
    pub track: Track,
    /// Whether it is present at each iteration.
    pub valid: Vec<bool>,
}

/// A traffic light over the iterations.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReplayLight {
    /// Indices into [`ReplayMap::lanes`] of the connectors it controls.
    pub lanes: Vec<u32>,
    /// green, yellow, red or unknown per iteration.
    pub states: Vec<String>,
}

/// The map's geometry.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct ReplayMap {
    /// Lanes and connectors, by id.
    pub lanes: Vec<ReplayLane>,
    /// Drivable-area polygons.
    pub drivable: Vec<Vec<XY>>,
    /// Crosswalk polygons.
    pub crosswalks: Vec<Vec<XY>>,
}

/// One lane or connector.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReplayLane {
    /// lane or connector.
    pub kind: String,
    /// On the expert's route.
    pub on_route: bool,
    /// Centre line.
    pub baseline: Vec<XY>,
    /// Left and right boundaries.
    pub left: Vec<XY>,
    /// The right boundary.
    pub right: Vec<XY>,
}

fn xy(points: &[[f64; 2]]) -> Vec<XY> {
    points.iter().map(|p| [p[0] as f32, p[1] as f32]).collect()
}

fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

impl Replay {
    /// The format tag.
    pub const FORMAT: &'static str = "gapsim-replay/1";

    /// The replay of `history`, a closed-loop run of `scenario` scored `score`.
    pub fn new(
        scenario: &Scenario,
        history: &SimulationHistory,
        score: &ClosedLoopScore,
        labels: ReplayLabels,
    ) -> Self {
        let d = VehicleParameters::pacifica().rear_axle_to_center;
        let n = history.ego.len();
        let mut ego = Track::default();
        let mut expert = Track::default();
        for (k, state) in history.ego.iter().enumerate() {
            let c = state.center(d);
            ego.push(c.x, c.y, c.heading);
            let logged = scenario.ego[(history.first_frame + k).min(scenario.ego.len() - 1)];
            let c = logged.center(d);
            expert.push(c.x, c.y, c.heading);
        }
        let plans = history
            .plans
            .iter()
            .map(|plan| {
                let states = plan.states();
                let mut points: Vec<XY> = states
                    .iter()
                    .step_by(PLAN_STRIDE)
                    .map(|s| {
                        let c = s.center(d);
                        [c.x as f32, c.y as f32]
                    })
                    .collect();
                if let Some(last) = states.last() {
                    if (states.len() - 1) % PLAN_STRIDE != 0 {
                        let c = last.center(d);
                        points.push([c.x as f32, c.y as f32]);
                    }
                }
                points
            })
            .collect();
        let tracking_error = history
            .plans
            .iter()
            .zip(history.ego.iter().skip(1))
            .map(|(plan, next)| {
                plan.pose_at(next.time_us)
                    .ok()
                    .map(|p| ((p.x - next.x).powi(2) + (p.y - next.y).powi(2)).sqrt() as f32)
            })
            .collect();
        let agents = history
            .agent_info
            .iter()
            .enumerate()
            .map(|(i, info)| {
                let mut track = Track::default();
                let mut valid = Vec::with_capacity(n);
                for row in &history.agents {
                    let a = row[i];
                    track.push(a.x, a.y, a.heading);
                    valid.push(a.valid);
                }
                ReplayAgent {
                    kind: match info.kind {
                        AgentKind::Vehicle => "vehicle",
                        AgentKind::Pedestrian => "pedestrian",
                        AgentKind::Bicycle => "bicycle",
                        AgentKind::StaticObject => "static_object",
                    }
                    .into(),
                    size: [info.length as f32, info.width as f32],
                    track,
                    valid,
                }
            })
            .collect();
        let lights = scenario
            .traffic_lights
            .iter()
            .filter_map(|t| {
                let light = scenario.map.traffic_lights.get(t.light as usize)?;
                let states = (0..n)
                    .map(|k| {
                        let frame = (history.first_frame + k).min(t.states.len().saturating_sub(1));
                        match t.states.get(frame) {
                            Some(LightState::Green) => "green",
                            Some(LightState::Yellow) => "yellow",
                            Some(LightState::Red) => "red",
                            _ => "unknown",
                        }
                        .to_owned()
                    })
                    .collect();
                Some(ReplayLight {
                    lanes: light.connectors.clone(),
                    states,
                })
            })
            .collect();
        let map = &scenario.map;
        Self {
            format: Self::FORMAT.into(),
            scenario: scenario.name.clone(),
            scenario_type: scenario
                .scenario_type
                .map_or("unknown", |t| t.name())
                .into(),
            labels,
            dt_s: history.dt_us as f64 * 1e-6,
            score: score.score,
            metrics: score
                .metrics()
                .iter()
                .map(|m| ReplayMetric {
                    name: m.name.into(),
                    score: m.score,
                    series: m.series.iter().map(|&x| finite(x)).collect(),
                })
                .collect(),
            map: ReplayMap {
                lanes: map
                    .lanes
                    .iter()
                    .map(|l| ReplayLane {
                        kind: match l.kind {
                            LaneKind::Lane => "lane",
                            LaneKind::Connector => "connector",
                        }
                        .into(),
                        on_route: scenario.route.contains(&l.roadblock),
                        baseline: xy(l.baseline.points()),
                        left: xy(l.left.points()),
                        right: xy(l.right.points()),
                    })
                    .collect(),
                drivable: map
                    .drivable
                    .iter()
                    .map(|a| xy(&a.polygon.vertices))
                    .collect(),
                crosswalks: map.crosswalks.iter().map(|c| xy(&c.vertices)).collect(),
            },
            ego_size: [scenario.ego_size[0] as f32, scenario.ego_size[1] as f32],
            ego,
            ego_speed: history
                .ego
                .iter()
                .map(|s| s.vx.hypot(s.vy) as f32)
                .collect(),
            expert,
            plans,
            tracking_error,
            agents,
            lights,
        }
    }
}
