//! The HD map: a lane graph in nuPlan's terms, with its drivable area and a spatial index.
//!
//! Lanes and lane connectors (the lanes inside intersections) share one table, [`Lane`],
//! told apart by [`LaneKind`]. Parallel lanes are grouped in [`Roadblock`]s; a route is a
//! chain of roadblocks. Traffic lights are bound to lane connectors. The drivable area is a
//! set of polygons (lanes, connectors, intersections, car parks, pick-up areas, driveways).
//! Identifiers are indices into the tables. Spatial queries go through an R-tree over the
//! bounding boxes of lanes and drivable polygons, built when the map is built or loaded.

mod index;
mod path;

pub use path::{Path, Span};

use crate::geometry::{Point, Polygon, Polyline, Projection};
use index::SpatialIndex;
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Left and right boundaries at `half` metres from the baseline, along the heading of the
/// chord through each point's neighbours.
fn offset_sides(baseline: &Polyline, half: f64) -> (Polyline, Polyline) {
    let pts = baseline.points();
    let n = pts.len();
    let mut left = Vec::with_capacity(n);
    let mut right = Vec::with_capacity(n);
    for i in 0..n {
        let (a, b) = (pts[i.saturating_sub(1)], pts[(i + 1).min(n - 1)]);
        let h = (b[1] - a[1]).atan2(b[0] - a[0]);
        let (s, c) = h.sin_cos();
        left.push([pts[i][0] - half * s, pts[i][1] + half * c]);
        right.push([pts[i][0] + half * s, pts[i][1] - half * c]);
    }
    (Polyline::new(left), Polyline::new(right))
}

/// Whether a lane is an ordinary lane or a connector through an intersection.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LaneKind {
    /// A lane of a road segment.
    Lane,
    /// A lane connector inside an intersection.
    Connector,
}

/// A lane or lane connector.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Lane {
    /// Lane or connector.
    pub kind: LaneKind,
    /// The roadblock this lane belongs to.
    pub roadblock: u32,
    /// Centre line in the direction of travel.
    pub baseline: Polyline,
    /// Left boundary, same direction.
    pub left: Polyline,
    /// Right boundary, same direction.
    pub right: Polyline,
    /// Nominal width [m].
    pub width: f64,
    /// Speed limit [m/s], if known.
    pub speed_limit: Option<f64>,
    /// Lanes this one leads into.
    pub successors: Vec<u32>,
    /// Lanes leading into this one.
    pub predecessors: Vec<u32>,
    /// Neighbour to the left with the same direction, if any.
    pub left_neighbor: Option<u32>,
    /// Neighbour to the right with the same direction, if any.
    pub right_neighbor: Option<u32>,
    /// The intersection a connector lies in.
    pub intersection: Option<u32>,
    /// The traffic light controlling a connector.
    pub traffic_light: Option<u32>,
    /// The stop line at the end of a lane (or start of a connector), if any.
    pub stop_line: Option<u32>,
}

impl Lane {
    /// A lane of `kind` in `roadblock` between the `sides` (left, right), `width` wide,
    /// with no links, neighbours, intersection, light or stop line (the map's builder adds
    /// those).
    pub fn unconnected(
        kind: LaneKind,
        roadblock: u32,
        baseline: Polyline,
        (left, right): (Polyline, Polyline),
        width: f64,
        speed_limit: Option<f64>,
    ) -> Self {
        Self {
            kind,
            roadblock,
            baseline,
            left,
            right,
            width,
            speed_limit,
            successors: Vec::new(),
            predecessors: Vec::new(),
            left_neighbor: None,
            right_neighbor: None,
            intersection: None,
            traffic_light: None,
            stop_line: None,
        }
    }

    /// [`Lane::unconnected`] in roadblock 0 with its sides `width / 2` either side of the
    /// baseline (offset along each point's local heading), as the importers build lanes
    /// before grouping them into roadblocks.
    pub fn offset(
        kind: LaneKind,
        baseline: Polyline,
        width: f64,
        speed_limit: Option<f64>,
    ) -> Self {
        let sides = offset_sides(&baseline, width / 2.0);
        Self::unconnected(kind, 0, baseline, sides, width, speed_limit)
    }

    /// The lane's area: left boundary then the right boundary backwards.
    pub fn polygon(&self) -> Polygon {
        let mut v: Vec<Point> = self.left.points().to_vec();
        v.extend(self.right.points().iter().rev());
        Polygon::new(v)
    }
}

/// Whether a roadblock is a road segment or an intersection crossing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RoadblockKind {
    /// Parallel lanes of a road.
    Road,
    /// Connectors through an intersection.
    Intersection,
}

/// A group of parallel lanes (or connectors) travelled in the same direction.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Roadblock {
    /// Road or intersection.
    pub kind: RoadblockKind,
    /// Its lanes, left to right.
    pub lanes: Vec<u32>,
    /// Roadblocks reachable from this one.
    pub successors: Vec<u32>,
    /// Roadblocks leading into this one.
    pub predecessors: Vec<u32>,
}

/// A stop line: a thin polygon across a lane end.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StopLine {
    /// The area of the line.
    pub polygon: Polygon,
    /// The lane it stops.
    pub lane: u32,
}

/// A traffic light controlling one or more connectors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrafficLight {
    /// Controlled connectors.
    pub connectors: Vec<u32>,
    /// Position of the signal head (for drawing).
    pub position: Point,
}

/// Kinds of drivable-area polygon.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AreaKind {
    /// A lane's area.
    Lane,
    /// A connector's area.
    Connector,
    /// An intersection.
    Intersection,
    /// A car park.
    CarPark,
    /// A pick-up / drop-off area.
    PickupDropoff,
    /// A driveway.
    Driveway,
    /// A road-surface outline given by an imported dataset (ScenarioNet's drivable-area
    /// boundaries).
    Road,
}

/// A polygon of the drivable area.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DrivableArea {
    /// What it is.
    pub kind: AreaKind,
    /// Its outline.
    pub polygon: Polygon,
}

/// Kinds of painted or physical lines drawn on the map (imported maps carry them).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LineKind {
    /// A lane marking.
    RoadLine,
    /// A curb or road edge.
    RoadEdge,
    /// A speed bump.
    SpeedBump,
}

/// A line feature drawn on the map.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapLine {
    /// What it is.
    pub kind: LineKind,
    /// Its geometry.
    pub line: Polyline,
}

/// What is wrong with a map.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum MapError {
    /// A reference to a missing element.
    #[error("map: {what} {from} refers to {target_kind} {target}, which does not exist")]
    DanglingReference {
        /// Referring element kind.
        what: &'static str,
        /// Its id.
        from: u32,
        /// Referred element kind.
        target_kind: &'static str,
        /// Referred id.
        target: u32,
    },
    /// A lane has too few points or a non-finite coordinate.
    #[error("map: lane {lane}: {problem}")]
    BadLane {
        /// Lane id.
        lane: u32,
        /// What is wrong.
        problem: String,
    },
}

/// The serialised form of a [`Map`] (everything but the spatial index).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct MapData {
    /// Lanes and connectors.
    pub lanes: Vec<Lane>,
    /// Roadblocks.
    pub roadblocks: Vec<Roadblock>,
    /// Crosswalk polygons.
    pub crosswalks: Vec<Polygon>,
    /// Stop lines.
    pub stop_lines: Vec<StopLine>,
    /// Intersection polygons.
    pub intersections: Vec<Polygon>,
    /// Traffic lights.
    pub traffic_lights: Vec<TrafficLight>,
    /// Drivable-area polygons (lane and connector areas included).
    pub drivable: Vec<DrivableArea>,
    /// Extra line features (road edges, markings) for drawing.
    pub lines: Vec<MapLine>,
}

/// A map with its spatial index. Built from [`MapData`] (validated).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(try_from = "MapData", into = "MapData")]
pub struct Map {
    data: MapData,
    lane_polygons: Vec<Polygon>,
    index: SpatialIndex,
}

impl PartialEq for Map {
    fn eq(&self, other: &Self) -> bool {
        self.data == other.data
    }
}

impl TryFrom<MapData> for Map {
    type Error = MapError;
    fn try_from(data: MapData) -> Result<Self, MapError> {
        Map::new(data)
    }
}

impl From<Map> for MapData {
    fn from(m: Map) -> Self {
        m.data
    }
}

impl std::ops::Deref for Map {
    type Target = MapData;
    fn deref(&self) -> &MapData {
        &self.data
    }
}

impl Map {
    /// Validates `data` and builds the spatial index.
    pub fn new(data: MapData) -> Result<Self, MapError> {
        validate(&data)?;
        let index = SpatialIndex::build(&data);
        let lane_polygons = data.lanes.iter().map(Lane::polygon).collect();
        Ok(Self {
            data,
            lane_polygons,
            index,
        })
    }

    /// The map's tables.
    pub fn data(&self) -> &MapData {
        &self.data
    }

    /// A lane by id.
    pub fn lane(&self, id: u32) -> &Lane {
        &self.data.lanes[id as usize]
    }

    /// The area of a lane (cached).
    pub fn lane_polygon(&self, id: u32) -> &Polygon {
        &self.lane_polygons[id as usize]
    }

    /// Lanes and connectors whose area contains `p`.
    pub fn lanes_containing(&self, p: Point) -> impl Iterator<Item = u32> + '_ {
        self.index
            .lanes_near(p, 0.0)
            .filter(move |&id| self.lane_polygons[id as usize].contains(p))
    }

    /// Lanes and connectors whose bounding box comes within `radius` of `p`.
    pub fn lanes_near(&self, p: Point, radius: f64) -> impl Iterator<Item = u32> + '_ {
        self.index.lanes_near(p, radius)
    }

    /// The lane whose baseline is nearest to `p` within `radius` (metres), with the projection.
    pub fn nearest_lane(&self, p: Point, radius: f64) -> Option<(u32, Projection)> {
        self.index
            .lanes_near(p, radius)
            .map(|id| (id, self.data.lanes[id as usize].baseline.project(p)))
            .filter(|(_, pr)| pr.distance <= radius)
            .min_by(|a, b| a.1.distance.total_cmp(&b.1.distance))
    }

    /// Drivable-area polygons whose bounding box comes within `radius` of `p`.
    pub fn areas_near(&self, p: Point, radius: f64) -> impl Iterator<Item = u32> + '_ {
        self.index.areas_near(p, radius)
    }

    /// True when `p` lies in some drivable polygon.
    pub fn is_drivable(&self, p: Point) -> bool {
        self.areas_near(p, 0.0)
            .any(|i| self.data.drivable[i as usize].polygon.contains(p))
    }

    /// How far `p` lies outside the drivable area (0 inside), searched within `radius`;
    /// `radius` if no drivable polygon is that close.
    pub fn distance_outside_drivable(&self, p: Point, radius: f64) -> f64 {
        // Containment first (cheap); boundary distances only when outside every polygon.
        if self
            .areas_near(p, 0.0)
            .any(|i| self.data.drivable[i as usize].polygon.contains(p))
        {
            return 0.0;
        }
        self.areas_near(p, radius)
            .map(|i| self.data.drivable[i as usize].polygon.boundary_distance(p))
            .fold(radius, f64::min)
    }

    /// Crosswalks within `radius` of `p` (by bounding box).
    pub fn crosswalks_near(&self, p: Point, radius: f64) -> impl Iterator<Item = u32> + '_ {
        self.index.crosswalks_near(p, radius)
    }

    /// Bounds of the whole map (min x, min y, max x, max y).
    pub fn bounds(&self) -> [f64; 4] {
        self.index.bounds()
    }
}

fn validate(d: &MapData) -> Result<(), MapError> {
    let nl = d.lanes.len() as u32;
    let nr = d.roadblocks.len() as u32;
    let check = |what, from, target_kind, target: u32, n: u32| {
        if target < n {
            Ok(())
        } else {
            Err(MapError::DanglingReference {
                what,
                from,
                target_kind,
                target,
            })
        }
    };
    for (i, l) in d.lanes.iter().enumerate() {
        let i = i as u32;
        if l.baseline.len() < 2 {
            return Err(MapError::BadLane {
                lane: i,
                problem: format!("baseline has {} points, needs at least 2", l.baseline.len()),
            });
        }
        let finite = [&l.baseline, &l.left, &l.right].iter().all(|p| {
            p.points()
                .iter()
                .all(|q| q[0].is_finite() && q[1].is_finite())
        });
        if !finite {
            return Err(MapError::BadLane {
                lane: i,
                problem: "non-finite coordinate".into(),
            });
        }
        check("lane", i, "roadblock", l.roadblock, nr)?;
        for &s in l.successors.iter().chain(&l.predecessors) {
            check("lane", i, "lane", s, nl)?;
        }
        for s in [l.left_neighbor, l.right_neighbor].into_iter().flatten() {
            check("lane", i, "lane", s, nl)?;
        }
        if let Some(t) = l.traffic_light {
            check("lane", i, "traffic light", t, d.traffic_lights.len() as u32)?;
        }
        if let Some(t) = l.stop_line {
            check("lane", i, "stop line", t, d.stop_lines.len() as u32)?;
        }
        if let Some(t) = l.intersection {
            check("lane", i, "intersection", t, d.intersections.len() as u32)?;
        }
    }
    for (i, r) in d.roadblocks.iter().enumerate() {
        for &l in &r.lanes {
            check("roadblock", i as u32, "lane", l, nl)?;
        }
        for &s in r.successors.iter().chain(&r.predecessors) {
            check("roadblock", i as u32, "roadblock", s, nr)?;
        }
    }
    for (i, t) in d.traffic_lights.iter().enumerate() {
        for &c in &t.connectors {
            check("traffic light", i as u32, "lane", c, nl)?;
        }
    }
    Ok(())
}
