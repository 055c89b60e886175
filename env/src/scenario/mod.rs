//! Scenarios: a map, the logged expert ego, logged agents and traffic lights, a route and a
//! scenario-type tag, at 10 Hz; their versioned file formats (JSON for one scenario, compact
//! binary for suites) and importers of real logged driving.

mod format;
pub mod generate;
mod import;
pub mod scenarionet;
pub mod tag;
pub mod womd;

pub use format::{
    load_scenario, load_suite, save_scenario_json, save_suite, write_atomic_bytes, FormatError,
    Suite,
};

use crate::geometry::Point;
use crate::map::Map;
use crate::state::EgoState;
use serde::{Deserialize, Serialize};

/// Format tag of scenario files.
pub const SCENARIO_FORMAT: &str = "gapsim-scenario/1";

/// The 14 scenario types of the nuPlan challenge (Test14 / Val14).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ScenarioType {
    /// Starting straight through a signalised intersection.
    StartingStraightTrafficLightIntersectionTraversal,
    /// Lateral acceleration 1.5-3 m/s^2 with high yaw rate, not turning.
    HighLateralAcceleration,
    /// A lane change.
    ChangingLane,
    /// Speed above 9 m/s with low acceleration.
    HighMagnitudeSpeed,
    /// Speed 0.3-1.2 m/s.
    LowMagnitudeSpeed,
    /// Starting a left turn.
    StartingLeftTurn,
    /// Starting a right turn.
    StartingRightTurn,
    /// Decelerating with a lead within 6 m.
    StoppingWithLead,
    /// Ego and lead above 3.5 m/s, lead within 7.5 m.
    FollowingLaneWithLead,
    /// More than 6 moving vehicles within 8 m, ego above 6 m/s.
    NearMultipleVehicles,
    /// Traversing a pick-up / drop-off area.
    TraversingPickupDropoff,
    /// 3-10 m behind a vehicle longer than 8 m.
    BehindLongVehicle,
    /// A pedestrian within 8 m about to cross a crosswalk.
    WaitingForPedestrianToCross,
    /// Ego stopped with more than 6 vehicles within 8 m.
    StationaryInTraffic,
}

impl ScenarioType {
    /// All 14 types in nuPlan's listing order.
    pub const ALL: [ScenarioType; 14] = [
        Self::StartingStraightTrafficLightIntersectionTraversal,
        Self::HighLateralAcceleration,
        Self::ChangingLane,
        Self::HighMagnitudeSpeed,
        Self::LowMagnitudeSpeed,
        Self::StartingLeftTurn,
        Self::StartingRightTurn,
        Self::StoppingWithLead,
        Self::FollowingLaneWithLead,
        Self::NearMultipleVehicles,
        Self::TraversingPickupDropoff,
        Self::BehindLongVehicle,
        Self::WaitingForPedestrianToCross,
        Self::StationaryInTraffic,
    ];

    /// nuPlan's name of the type.
    pub fn name(&self) -> &'static str {
        match self {
            Self::StartingStraightTrafficLightIntersectionTraversal => {
                "starting_straight_traffic_light_intersection_traversal"
            }
            Self::HighLateralAcceleration => "high_lateral_acceleration",
            Self::ChangingLane => "changing_lane",
            Self::HighMagnitudeSpeed => "high_magnitude_speed",
            Self::LowMagnitudeSpeed => "low_magnitude_speed",
            Self::StartingLeftTurn => "starting_left_turn",
            Self::StartingRightTurn => "starting_right_turn",
            Self::StoppingWithLead => "stopping_with_lead",
            Self::FollowingLaneWithLead => "following_lane_with_lead",
            Self::NearMultipleVehicles => "near_multiple_vehicles",
            Self::TraversingPickupDropoff => "traversing_pickup_dropoff",
            Self::BehindLongVehicle => "behind_long_vehicle",
            Self::WaitingForPedestrianToCross => "waiting_for_pedestrian_to_cross",
            Self::StationaryInTraffic => "stationary_in_traffic",
        }
    }

    /// The type of that nuPlan name.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|t| t.name() == name)
    }
}

/// Kinds of traffic participant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AgentKind {
    /// Cars, trucks, buses.
    Vehicle,
    /// Pedestrians.
    Pedestrian,
    /// Bicycles and their riders.
    Bicycle,
    /// Static objects (cones, barriers, parked obstacles).
    StaticObject,
}

/// One frame of an agent's log: box-centre pose and global-frame velocity.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct AgentState {
    /// Box-centre x [m].
    pub x: f64,
    /// Box-centre y [m].
    pub y: f64,
    /// Heading [rad].
    pub heading: f64,
    /// Global-frame velocity x [m/s].
    pub vx: f64,
    /// Global-frame velocity y [m/s].
    pub vy: f64,
    /// Whether the agent is observed in this frame.
    pub valid: bool,
}

/// An agent's log over the scenario's frames.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AgentTrack {
    /// Track id, unique in the scenario.
    pub id: u64,
    /// What it is.
    pub kind: AgentKind,
    /// Box length [m].
    pub length: f64,
    /// Box width [m].
    pub width: f64,
    /// Box height [m].
    pub height: f64,
    /// One state per frame.
    pub states: Vec<AgentState>,
}

/// State of a traffic light.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LightState {
    /// Go.
    Green,
    /// Prepare to stop.
    Yellow,
    /// Stop.
    Red,
    /// Not observed.
    Unknown,
}

/// A traffic light's states over the scenario's frames.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrafficLightTrack {
    /// Index into the map's traffic lights.
    pub light: u32,
    /// One state per frame.
    pub states: Vec<LightState>,
}

/// Where a scenario comes from.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Metadata {
    /// `generator` or `womd` (imported), or another importer's name.
    pub source: String,
    /// Generator or importer version.
    pub version: String,
    /// Seed the scenario was generated from.
    pub seed: Option<u64>,
    /// Original file / scenario id for imported data.
    pub origin: Option<String>,
}

/// A driving scenario at 10 Hz.
///
/// Frames are indexed from the start of the history: frame `history_frames` is iteration 0
/// of the simulation, which then runs `iterations` steps; the logs may continue beyond the
/// last iteration (nuPlan keeps 8 s of future for the planner and OLS).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Scenario {
    /// `gapsim-scenario/1`.
    pub format: String,
    /// Unique name.
    pub name: String,
    /// Tag by the type criteria (measured on the log), if it meets one.
    pub scenario_type: Option<ScenarioType>,
    /// Time between frames [us] (100000).
    pub dt_us: i64,
    /// Frames before iteration 0.
    pub history_frames: usize,
    /// Simulation iterations from iteration 0.
    pub iterations: usize,
    /// The HD map.
    pub map: Map,
    /// The expert ego's log, one state per frame (rear axle; times from the log start).
    pub ego: Vec<EgoState>,
    /// Ego box size (length, width) [m].
    pub ego_size: [f64; 2],
    /// The logged agents.
    pub agents: Vec<AgentTrack>,
    /// Traffic light states.
    pub traffic_lights: Vec<TrafficLightTrack>,
    /// The expert's route: a chain of roadblock ids.
    pub route: Vec<u32>,
    /// Provenance.
    pub metadata: Metadata,
}

impl Scenario {
    /// Number of frames in the logs.
    pub fn frames(&self) -> usize {
        self.ego.len()
    }

    /// Duration of the simulated part [s].
    pub fn duration_s(&self) -> f64 {
        self.iterations as f64 * self.dt_us as f64 * 1e-6
    }

    /// The frame index of simulation iteration `k`.
    pub fn frame_of_iteration(&self, k: usize) -> usize {
        self.history_frames + k
    }

    /// Counts of agents per kind: (vehicles, pedestrians, bicycles, static objects).
    pub fn agent_counts(&self) -> [usize; 4] {
        let mut c = [0; 4];
        for a in &self.agents {
            c[match a.kind {
                AgentKind::Vehicle => 0,
                AgentKind::Pedestrian => 1,
                AgentKind::Bicycle => 2,
                AgentKind::StaticObject => 3,
            }] += 1;
        }
        c
    }

    /// Checks internal consistency: log lengths, time stamps, references into the map, and
    /// the values the simulator and the metrics rely on: a positive finite `ego_size`,
    /// finite ego states, finite agent states where valid, positive finite agent boxes,
    /// positive finite lane widths, finite non-negative speed limits, and map polygons of at
    /// least 3 finite vertices. The error names the first bad field (`ego_size`,
    /// `agents[3].states[10].x`, `map.lanes[2].width`, ...).
    pub fn validate(&self) -> Result<(), String> {
        let n = self.ego.len();
        if self.format != SCENARIO_FORMAT {
            return Err(format!(
                "format: expected \"{SCENARIO_FORMAT}\", found \"{}\"",
                self.format
            ));
        }
        if self.dt_us <= 0 {
            return Err(format!("dt_us: must be positive, got {}", self.dt_us));
        }
        if self.history_frames + self.iterations >= n.max(1) {
            return Err(format!(
                "iterations: {} history frames + {} iterations need more than {n} ego frames",
                self.history_frames, self.iterations
            ));
        }
        if !self.ego_size.iter().all(|&v| v.is_finite() && v > 0.0) {
            return Err(format!(
                "ego_size: expected a positive finite (length, width) [m], got [{}, {}]",
                self.ego_size[0], self.ego_size[1]
            ));
        }
        for (k, s) in self.ego.iter().enumerate() {
            if let Some((field, v)) = ego_fields(s).into_iter().find(|(_, v)| !v.is_finite()) {
                return Err(format!("ego[{k}].{field}: must be finite, got {v}"));
            }
            if k > 0 && s.time_us != self.ego[k - 1].time_us + self.dt_us {
                return Err(format!(
                    "ego[{k}].time_us: expected {} (frames every dt_us), found {}",
                    self.ego[k - 1].time_us + self.dt_us,
                    s.time_us
                ));
            }
        }
        for (i, a) in self.agents.iter().enumerate() {
            if a.states.len() != n {
                return Err(format!(
                    "agents[{i}].states: {} frames, the ego log has {n}",
                    a.states.len()
                ));
            }
            for (field, v) in [("length", a.length), ("width", a.width)] {
                if !(v.is_finite() && v > 0.0) {
                    return Err(format!(
                        "agents[{i}].{field}: must be positive and finite, got {v}"
                    ));
                }
            }
            // The height is only carried along (nothing reads it): finite is enough.
            if !a.height.is_finite() {
                return Err(format!(
                    "agents[{i}].height: must be finite, got {}",
                    a.height
                ));
            }
            for (k, st) in a.states.iter().enumerate().filter(|(_, st)| st.valid) {
                let fields = [
                    ("x", st.x),
                    ("y", st.y),
                    ("heading", st.heading),
                    ("vx", st.vx),
                    ("vy", st.vy),
                ];
                if let Some((field, v)) = fields.into_iter().find(|(_, v)| !v.is_finite()) {
                    return Err(format!(
                        "agents[{i}].states[{k}].{field}: must be finite where valid, got {v}"
                    ));
                }
            }
        }
        for (i, t) in self.traffic_lights.iter().enumerate() {
            if t.states.len() != n {
                return Err(format!(
                    "traffic_lights[{i}].states: {} frames, the ego log has {n}",
                    t.states.len()
                ));
            }
            if t.light as usize >= self.map.traffic_lights.len() {
                return Err(format!(
                    "traffic_lights[{i}].light: {} is not a traffic light of the map",
                    t.light
                ));
            }
        }
        for (i, &r) in self.route.iter().enumerate() {
            if r as usize >= self.map.roadblocks.len() {
                return Err(format!("route[{i}]: roadblock {r} is not in the map"));
            }
        }
        validate_map_values(&self.map)
    }
}

/// The float fields of an ego state, by name.
fn ego_fields(s: &EgoState) -> [(&'static str, f64); 11] {
    [
        ("x", s.x),
        ("y", s.y),
        ("heading", s.heading),
        ("vx", s.vx),
        ("vy", s.vy),
        ("ax", s.ax),
        ("ay", s.ay),
        ("steering_angle", s.steering_angle),
        ("steering_rate", s.steering_rate),
        ("yaw_rate", s.yaw_rate),
        ("yaw_accel", s.yaw_accel),
    ]
}

/// The map's values beyond what [`Map::new`] checks (references, lane polylines): lane
/// widths and speed limits, polygons, traffic-light positions and drawn lines.
fn validate_map_values(map: &Map) -> Result<(), String> {
    for (i, l) in map.lanes.iter().enumerate() {
        if !(l.width.is_finite() && l.width > 0.0) {
            return Err(format!(
                "map.lanes[{i}].width: must be positive and finite, got {}",
                l.width
            ));
        }
        // 0 is allowed: nuPlan's speed-limit metric reads a limit of 0 as unknown (as
        // `None`), and the generator's layouts accept a limit of 0. The importers give
        // `None` (WOMD) or positive limits only (ScenarioNet).
        if let Some(v) = l.speed_limit.filter(|v| !(v.is_finite() && *v >= 0.0)) {
            return Err(format!(
                "map.lanes[{i}].speed_limit: must be finite and non-negative, got {v}"
            ));
        }
    }
    let polygons = map
        .crosswalks
        .iter()
        .enumerate()
        .map(|(i, p)| (format!("map.crosswalks[{i}]"), p))
        .chain(
            map.intersections
                .iter()
                .enumerate()
                .map(|(i, p)| (format!("map.intersections[{i}]"), p)),
        )
        .chain(
            map.stop_lines
                .iter()
                .enumerate()
                .map(|(i, s)| (format!("map.stop_lines[{i}].polygon"), &s.polygon)),
        )
        .chain(
            map.drivable
                .iter()
                .enumerate()
                .map(|(i, a)| (format!("map.drivable[{i}].polygon"), &a.polygon)),
        );
    for (field, p) in polygons {
        if p.vertices.len() < 3 {
            return Err(format!(
                "{field}: a polygon needs at least 3 vertices, got {}",
                p.vertices.len()
            ));
        }
        if let Some(k) = p.vertices.iter().position(|v| !finite_point(*v)) {
            return Err(format!(
                "{field}[{k}]: vertex coordinates must be finite, got {:?}",
                p.vertices[k]
            ));
        }
    }
    for (i, t) in map.traffic_lights.iter().enumerate() {
        if !finite_point(t.position) {
            return Err(format!(
                "map.traffic_lights[{i}].position: must be finite, got {:?}",
                t.position
            ));
        }
    }
    for (i, l) in map.lines.iter().enumerate() {
        if let Some(k) = l.line.points().iter().position(|v| !finite_point(*v)) {
            return Err(format!(
                "map.lines[{i}].line[{k}]: point coordinates must be finite, got {:?}",
                l.line.points()[k]
            ));
        }
    }
    Ok(())
}

fn finite_point(p: Point) -> bool {
    p[0].is_finite() && p[1].is_finite()
}
