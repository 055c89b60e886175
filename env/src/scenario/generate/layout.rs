//! Parametric road layouts for generated scenarios: straight or curved multi-lane roads and
//! signalised three- and four-arm intersections, built as validated [`Map`]s together with the
//! routes, signal groups and crosswalk crossings a scenario generator needs.
//!
//! Conventions (right-hand traffic): every lane's `baseline`, `left` and `right` run in the
//! direction of travel, the boundaries half a lane width either side of the baseline. Arcs are
//! sampled about every metre, straight lines at least every 5 m. Roadblocks list their lanes
//! left to right; same-direction neighbours are linked, opposite-direction lanes never are.
//!
//! A road's reference line starts at the origin heading +x and has constant curvature; it is the
//! dividing line between the forward lanes (to its right) and the backward lanes (to its left).
//!
//! An intersection is centred at the origin, its square box spanning `inner_half_size` either
//! way. Arm 0 lies to the west (its incoming traffic heads east), arm 1 to the east, arm 2 to the
//! south and arm 3 to the north. Incoming lanes end on the box edge, outgoing lanes start there,
//! and connectors (cubic Bezier curves tangent to both lanes) join them across the box.

use crate::geometry::{Point, Polygon, Polyline};
use crate::map::{
    AreaKind, DrivableArea, Lane, LaneKind, Map, MapData, MapError, Roadblock, RoadblockKind,
    StopLine, TrafficLight,
};

/// Direction of a connector through an intersection, seen from the approach.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Turn {
    /// Across the intersection to the opposite arm.
    Straight,
    /// To the arm on the left.
    Left,
    /// To the arm on the right.
    Right,
}

impl Turn {
    /// The turn that starts a scenario of type `t`, for the three intersection types.
    pub fn of_scenario_type(t: crate::scenario::ScenarioType) -> Option<Self> {
        use crate::scenario::ScenarioType as T;
        match t {
            T::StartingLeftTurn => Some(Self::Left),
            T::StartingRightTurn => Some(Self::Right),
            T::StartingStraightTrafficLightIntersectionTraversal => Some(Self::Straight),
            _ => None,
        }
    }
}

/// A drivable sequence of lanes (lane ids into `map.lanes`), e.g. approach lane -> connector ->
/// exit lane.
#[derive(Debug, Clone, PartialEq)]
pub struct LanePath {
    /// Lane ids in driving order; each lane's successors contain the next.
    pub lanes: Vec<u32>,
    /// The turn taken through an intersection; `None` along a road.
    pub turn: Option<Turn>,
}

/// A built layout.
#[derive(Debug, Clone)]
pub struct Layout {
    /// The validated map.
    pub map: Map,
    /// Useful routes through the layout: for a road, each lane from start to end; for an
    /// intersection, every (approach lane, connector, exit lane) combination.
    pub paths: Vec<LanePath>,
    /// For intersections: the connectors' traffic light ids grouped per approach arm
    /// (index = arm); empty for roads.
    pub signal_groups: Vec<Vec<u32>>,
    /// Crosswalk ids (into `map.crosswalks`) with the lane ids they cross.
    pub crosswalk_lanes: Vec<(u32, Vec<u32>)>,
}

/// Parameters of a straight or curved road.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RoadParams {
    /// Length along the reference line [m], e.g. 300.
    pub length: f64,
    /// Lanes in the direction of travel (at least 1), right of the reference line.
    pub lanes_forward: usize,
    /// Lanes of the opposite direction (0 or more), left of the forward lanes.
    pub lanes_backward: usize,
    /// Lane width [m], e.g. 3.5.
    pub lane_width: f64,
    /// Constant curvature of the reference line [1/m]: 0 straight, positive turning left.
    pub curvature: f64,
    /// Speed limit of every lane [m/s].
    pub speed_limit: f64,
    /// Lanes are split into consecutive lanes (roadblocks in series) of about this length
    /// along the reference line [m], e.g. 50.
    pub segment_length: f64,
    /// Adds a 30 m x 6 m pick-up / drop-off area beside the rightmost forward lane, centred on
    /// the middle of the road (shortened to the middle third on roads under 90 m).
    pub pickup_area: bool,
    /// Adds a 4 m wide crosswalk across all lanes centred at this arc length [m]
    /// (it must lie wholly on the road: `2 <= s <= length - 2`).
    pub crosswalk_at: Option<f64>,
}

/// Parameters of a signalised intersection.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IntersectionParams {
    /// Number of arms: 4 (a cross) or 3 (a T: arms 0 = west, 1 = east, 2 = south).
    pub arms: usize,
    /// Length of each arm's approach and exit lanes [m], e.g. 80.
    pub arm_length: f64,
    /// Incoming lanes per arm (at least 1).
    pub lanes_in: usize,
    /// Outgoing lanes per arm (at least 1).
    pub lanes_out: usize,
    /// Lane width [m].
    pub lane_width: f64,
    /// Speed limit of every lane and connector [m/s].
    pub speed_limit: f64,
    /// Half size of the square intersection box [m], e.g. `max(lanes_in, lanes_out) *
    /// lane_width + 2`.
    pub inner_half_size: f64,
    /// Adds a crosswalk across every arm, 4 m wide, 1 m outside the box.
    pub crosswalks: bool,
}

/// Sampling step along arcs [m].
const ARC_STEP: f64 = 1.0;
/// Sampling step along straight lines [m].
const STRAIGHT_STEP: f64 = 5.0;
/// Pick-up area size along and across the road [m].
const PICKUP_LENGTH: f64 = 30.0;
const PICKUP_WIDTH: f64 = 6.0;
/// Crosswalk width along the road [m] and its distance from an intersection box [m].
const CROSSWALK_WIDTH: f64 = 4.0;
const CROSSWALK_GAP: f64 = 1.0;
/// Depth of a stop line along its lane [m].
const STOP_LINE_DEPTH: f64 = 0.5;
/// Length of a connector's first and last segment [m]: short, so that the polyline's end
/// headings match the lanes it joins (the curve bends by about curvature x length / 2 there).
const END_STEP: f64 = 1e-3;
/// Intervals of the dense table used to measure a connector curve.
const BEZIER_TABLE: usize = 256;

/// The error for parameters that describe no valid layout.
fn invalid(problem: String) -> MapError {
    MapError::BadLane {
        lane: u32::MAX,
        problem,
    }
}

fn positive(name: &str, v: f64) -> Result<(), MapError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(invalid(format!(
            "layout: {name} must be positive and finite, got {v}"
        )))
    }
}

/// Evenly spaced stations from `a` to `b` at most `step` apart; the ends are exactly `a` and `b`.
fn stations(a: f64, b: f64, step: f64) -> Vec<f64> {
    let m = ((b - a).abs() / step).ceil().max(1.0) as usize;
    (0..=m)
        .map(|i| match i {
            0 => a,
            i if i == m => b,
            i => a + (b - a) * i as f64 / m as f64,
        })
        .collect()
}

/// Sampled geometry of one lane.
struct Strip {
    baseline: Vec<Point>,
    left: Vec<Point>,
    right: Vec<Point>,
}

/// Collects the map's tables while a layout is built.
#[derive(Default)]
struct Builder {
    data: MapData,
}

impl Builder {
    fn roadblock(&mut self, kind: RoadblockKind) -> u32 {
        self.data.roadblocks.push(Roadblock {
            kind,
            lanes: Vec::new(),
            successors: Vec::new(),
            predecessors: Vec::new(),
        });
        self.data.roadblocks.len() as u32 - 1
    }

    /// Adds a lane to `roadblock` (to the right of the lanes already there).
    fn lane(
        &mut self,
        roadblock: u32,
        kind: LaneKind,
        strip: Strip,
        width: f64,
        speed_limit: f64,
    ) -> u32 {
        let id = self.data.lanes.len() as u32;
        self.data.lanes.push(Lane::unconnected(
            kind,
            roadblock,
            Polyline::new(strip.baseline),
            (Polyline::new(strip.left), Polyline::new(strip.right)),
            width,
            Some(speed_limit),
        ));
        self.data.roadblocks[roadblock as usize].lanes.push(id);
        id
    }

    /// Lane `a` leads into lane `b`; their roadblocks are linked too.
    fn link(&mut self, a: u32, b: u32) {
        let lanes = &mut self.data.lanes;
        lanes[a as usize].successors.push(b);
        lanes[b as usize].predecessors.push(a);
        let (ra, rb) = (lanes[a as usize].roadblock, lanes[b as usize].roadblock);
        let blocks = &mut self.data.roadblocks;
        if !blocks[ra as usize].successors.contains(&rb) {
            blocks[ra as usize].successors.push(rb);
        }
        if !blocks[rb as usize].predecessors.contains(&ra) {
            blocks[rb as usize].predecessors.push(ra);
        }
    }

    /// Links each lane of a roadblock to its left and right neighbour.
    fn set_neighbours(&mut self, roadblock: u32) {
        let ids = self.data.roadblocks[roadblock as usize].lanes.clone();
        for w in ids.windows(2) {
            self.data.lanes[w[0] as usize].right_neighbor = Some(w[1]);
            self.data.lanes[w[1] as usize].left_neighbor = Some(w[0]);
        }
    }

    /// Adds every lane's area to the drivable area and validates the map.
    fn finish(mut self) -> Result<Map, MapError> {
        let areas: Vec<DrivableArea> = self
            .data
            .lanes
            .iter()
            .map(|l| DrivableArea {
                kind: match l.kind {
                    LaneKind::Lane => AreaKind::Lane,
                    LaneKind::Connector => AreaKind::Connector,
                },
                polygon: l.polygon(),
            })
            .collect();
        self.data.drivable.extend(areas);
        Map::new(self.data)
    }
}

mod intersection;
mod road;

pub use intersection::intersection;
pub use road::road;

#[cfg(test)]
mod tests;
