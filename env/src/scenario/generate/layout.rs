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

// ---------------------------------------------------------------------------------------------
// Roads

/// A constant-curvature reference line from the origin, heading +x.
#[derive(Debug, Clone, Copy)]
struct Reference {
    curvature: f64,
}

impl Reference {
    /// The point at arc length `s`, offset `d` to the left (negative: right).
    fn at(self, s: f64, d: f64) -> Point {
        let k = self.curvature;
        let h = k * s;
        let (sin, cos) = h.sin_cos();
        let (x, y) = if k == 0.0 {
            (s, 0.0)
        } else {
            // (1 - cos h) / k written so that it stays accurate for small h.
            (sin / k, 2.0 * (0.5 * h).sin().powi(2) / k)
        };
        [x - d * sin, y + d * cos]
    }
}

/// A road's reference line with its lane width and sampling step.
#[derive(Debug, Clone, Copy)]
struct RoadFrame {
    reference: Reference,
    width: f64,
    step: f64,
}

impl RoadFrame {
    /// A lane centred at offset `d` between stations `s0 < s1`, driven towards increasing arc
    /// length when `forward`, else towards decreasing.
    fn strip(self, s0: f64, s1: f64, d: f64, forward: bool) -> Strip {
        let mut ss = stations(s0, s1, self.step);
        if !forward {
            ss.reverse();
        }
        let half = if forward { 0.5 } else { -0.5 } * self.width;
        let at = |off: f64| -> Vec<Point> {
            ss.iter()
                .map(|&s| self.reference.at(s, off))
                .collect::<Vec<_>>()
        };
        Strip {
            baseline: at(d),
            left: at(d + half),
            right: at(d - half),
        }
    }

    /// The area between stations `s0 < s1` and offsets `d_lo < d_hi`.
    fn band(self, s0: f64, s1: f64, d_lo: f64, d_hi: f64) -> Polygon {
        let ss = stations(s0, s1, self.step);
        let mut v: Vec<Point> = ss.iter().map(|&s| self.reference.at(s, d_hi)).collect();
        v.extend(ss.iter().rev().map(|&s| self.reference.at(s, d_lo)));
        Polygon::new(v)
    }
}

fn validate_road(p: &RoadParams) -> Result<(), MapError> {
    positive("road length", p.length)?;
    positive("lane width", p.lane_width)?;
    positive("segment length", p.segment_length)?;
    if p.lanes_forward == 0 {
        return Err(invalid(
            "layout: a road needs at least one forward lane".into(),
        ));
    }
    if !p.speed_limit.is_finite() || p.speed_limit < 0.0 {
        return Err(invalid(format!(
            "layout: speed limit must be finite and non-negative, got {}",
            p.speed_limit
        )));
    }
    if !p.curvature.is_finite() {
        return Err(invalid(format!(
            "layout: curvature must be finite, got {}",
            p.curvature
        )));
    }
    let right =
        p.lanes_forward as f64 * p.lane_width + if p.pickup_area { PICKUP_WIDTH } else { 0.0 };
    let left = p.lanes_backward as f64 * p.lane_width;
    let reach = if p.curvature > 0.0 { right } else { left };
    if p.curvature.abs() * reach >= 1.0 {
        return Err(invalid(format!(
            "layout: curvature {} is too tight for a road reaching {reach} m to the inside of the bend",
            p.curvature
        )));
    }
    if let Some(s) = p.crosswalk_at {
        let half = 0.5 * CROSSWALK_WIDTH;
        if !s.is_finite() || s < half || s > p.length - half {
            return Err(invalid(format!(
                "layout: crosswalk at {s} m does not lie wholly on a road of {} m",
                p.length
            )));
        }
    }
    Ok(())
}

/// Builds a straight or curved road: `lanes_forward` lanes right of the reference line and
/// `lanes_backward` opposite lanes left of it, each split into consecutive lanes (one roadblock
/// per direction and segment) of about `segment_length`. `paths` holds one route per lane from
/// start to end (forward lanes first, each group left to right).
///
/// # Errors
/// [`MapError::BadLane`] with lane `u32::MAX` when the parameters describe no valid road
/// (non-positive or non-finite sizes, no forward lane, a bend tighter than the road is wide,
/// a crosswalk off the road), or any error of [`Map::new`].
pub fn road(p: &RoadParams) -> Result<Layout, MapError> {
    validate_road(p)?;
    let frame = RoadFrame {
        reference: Reference {
            curvature: p.curvature,
        },
        width: p.lane_width,
        step: if p.curvature == 0.0 {
            STRAIGHT_STEP
        } else {
            ARC_STEP
        },
    };
    let len = p.length;
    let n_seg = ((len / p.segment_length).round() as usize).max(1);
    let station = |k: usize| {
        if k == n_seg {
            len
        } else {
            len * k as f64 / n_seg as f64
        }
    };
    let w = p.lane_width;
    let mut b = Builder::default();

    // forward[k][i]: forward lane i (left to right) of segment k; backward likewise.
    let mut forward: Vec<Vec<u32>> = Vec::with_capacity(n_seg);
    let mut backward: Vec<Vec<u32>> = Vec::with_capacity(n_seg);
    for k in 0..n_seg {
        let (s0, s1) = (station(k), station(k + 1));
        let rb = b.roadblock(RoadblockKind::Road);
        let ids: Vec<u32> = (0..p.lanes_forward)
            .map(|i| {
                let d = -(i as f64 + 0.5) * w;
                b.lane(
                    rb,
                    LaneKind::Lane,
                    frame.strip(s0, s1, d, true),
                    w,
                    p.speed_limit,
                )
            })
            .collect();
        b.set_neighbours(rb);
        forward.push(ids);
        if p.lanes_backward > 0 {
            let rb = b.roadblock(RoadblockKind::Road);
            let ids: Vec<u32> = (0..p.lanes_backward)
                .map(|j| {
                    let d = (j as f64 + 0.5) * w;
                    b.lane(
                        rb,
                        LaneKind::Lane,
                        frame.strip(s0, s1, d, false),
                        w,
                        p.speed_limit,
                    )
                })
                .collect();
            b.set_neighbours(rb);
            backward.push(ids);
        }
    }
    for pair in forward.windows(2) {
        for (&a, &z) in pair[0].iter().zip(&pair[1]) {
            b.link(a, z);
        }
    }
    for pair in backward.windows(2) {
        for (&z, &a) in pair[0].iter().zip(&pair[1]) {
            b.link(a, z);
        }
    }

    let mut paths: Vec<LanePath> = (0..p.lanes_forward)
        .map(|i| LanePath {
            lanes: forward.iter().map(|seg| seg[i]).collect(),
            turn: None,
        })
        .collect();
    paths.extend((0..p.lanes_backward).map(|j| LanePath {
        lanes: backward.iter().rev().map(|seg| seg[j]).collect(),
        turn: None,
    }));

    let mut crosswalk_lanes = Vec::new();
    if let Some(sc) = p.crosswalk_at {
        let half = 0.5 * CROSSWALK_WIDTH;
        let (c0, c1) = (sc - half, sc + half);
        b.data.crosswalks.push(frame.band(
            c0,
            c1,
            -(p.lanes_forward as f64) * w,
            p.lanes_backward as f64 * w,
        ));
        let mut crossed = Vec::new();
        for (k, seg) in forward.iter().enumerate() {
            if station(k) < c1 && station(k + 1) > c0 {
                crossed.extend(seg);
                if let Some(seg) = backward.get(k) {
                    crossed.extend(seg);
                }
            }
        }
        crosswalk_lanes.push((0, crossed));
    }

    if p.pickup_area {
        let half = 0.5 * PICKUP_LENGTH.min(len / 3.0);
        let edge = -(p.lanes_forward as f64) * w;
        b.data.drivable.push(DrivableArea {
            kind: AreaKind::PickupDropoff,
            polygon: frame.band(
                0.5 * len - half,
                0.5 * len + half,
                edge - PICKUP_WIDTH,
                edge,
            ),
        });
    }

    Ok(Layout {
        map: b.finish()?,
        paths,
        signal_groups: Vec::new(),
        crosswalk_lanes,
    })
}

// ---------------------------------------------------------------------------------------------
// Intersections

/// Unit vector from the centre out along each arm: west, east, south, north.
const ARM_DIRS: [Point; 4] = [[-1.0, 0.0], [1.0, 0.0], [0.0, -1.0], [0.0, 1.0]];
/// The arm reached by turning left, going straight or turning right from each arm.
const LEFT_OF: [usize; 4] = [3, 2, 0, 1];
const OPPOSITE: [usize; 4] = [1, 0, 3, 2];
const RIGHT_OF: [usize; 4] = [2, 3, 1, 0];

/// The point `r` out along `arm` and `lat` to the left of its incoming traffic (which is to
/// the right of its outgoing traffic). All coefficients are 0 or +-1, so the result is exact.
fn arm_point(arm: usize, r: f64, lat: f64) -> Point {
    let u = ARM_DIRS[arm];
    [r * u[0] + lat * u[1], r * u[1] - lat * u[0]]
}

/// The rectangle `r0..r1` out along `arm`, `lat0..lat1` across it.
fn arm_rect(arm: usize, r0: f64, r1: f64, lat0: f64, lat1: f64) -> Polygon {
    Polygon::new(vec![
        arm_point(arm, r0, lat0),
        arm_point(arm, r1, lat0),
        arm_point(arm, r1, lat1),
        arm_point(arm, r0, lat1),
    ])
}

/// A lane end on the box edge: centre, boundary points and direction of travel.
#[derive(Debug, Clone, Copy)]
struct End {
    point: Point,
    left: Point,
    right: Point,
    tangent: Point,
}

/// A cubic Bezier curve.
struct Bezier {
    p: [Point; 4],
}

impl Bezier {
    /// The curve tangent to `from` and `to`, its inner control points a third of the gap
    /// along each tangent.
    fn joining(from: &End, to: &End) -> Self {
        let (a, d) = (from.point, to.point);
        let g = (d[0] - a[0]).hypot(d[1] - a[1]) / 3.0;
        let (t0, t1) = (from.tangent, to.tangent);
        Self {
            p: [
                a,
                [a[0] + g * t0[0], a[1] + g * t0[1]],
                [d[0] - g * t1[0], d[1] - g * t1[1]],
                d,
            ],
        }
    }

    fn point(&self, t: f64) -> Point {
        let u = 1.0 - t;
        let c = [u * u * u, 3.0 * u * u * t, 3.0 * u * t * t, t * t * t];
        let p = &self.p;
        let x = c[0] * p[0][0] + c[1] * p[1][0] + c[2] * p[2][0] + c[3] * p[3][0];
        let y = c[0] * p[0][1] + c[1] * p[1][1] + c[2] * p[2][1] + c[3] * p[3][1];
        [x, y]
    }

    fn derivative(&self, t: f64) -> Point {
        let u = 1.0 - t;
        let p = &self.p;
        let c = [3.0 * u * u, 6.0 * u * t, 3.0 * t * t];
        let d = |k: usize| {
            c[0] * (p[1][k] - p[0][k]) + c[1] * (p[2][k] - p[1][k]) + c[2] * (p[3][k] - p[2][k])
        };
        [d(0), d(1)]
    }

    fn second_derivative(&self, t: f64) -> Point {
        let p = &self.p;
        let d = |k: usize| {
            6.0 * (1.0 - t) * (p[2][k] - 2.0 * p[1][k] + p[0][k])
                + 6.0 * t * (p[3][k] - 2.0 * p[2][k] + p[1][k])
        };
        [d(0), d(1)]
    }

    fn curvature(&self, t: f64) -> f64 {
        let (a, b) = (self.derivative(t), self.second_derivative(t));
        (a[0] * b[1] - a[1] * b[0]) / a[0].hypot(a[1]).powi(3)
    }
}

/// The connector strip from `from` to `to` with its largest absolute curvature. Its ends are
/// exactly the given lane ends; it is sampled about every metre of arc, plus one point
/// [`END_STEP`] from each end.
fn connector_strip(from: &End, to: &End, width: f64) -> (Strip, f64) {
    let curve = Bezier::joining(from, to);
    // Dense table of (parameter, arc length) to place samples evenly by arc length.
    let mut table = Vec::with_capacity(BEZIER_TABLE + 1);
    let mut acc = 0.0;
    let mut prev = curve.point(0.0);
    let mut max_curvature = 0.0f64;
    for i in 0..=BEZIER_TABLE {
        let t = i as f64 / BEZIER_TABLE as f64;
        let q = curve.point(t);
        acc += (q[0] - prev[0]).hypot(q[1] - prev[1]);
        prev = q;
        table.push((t, acc));
        max_curvature = max_curvature.max(curve.curvature(t).abs());
    }
    let length = acc;
    let param_at = |s: f64| -> f64 {
        let i = table
            .partition_point(|&(_, v)| v < s)
            .clamp(1, table.len() - 1);
        let ((t0, s0), (t1, s1)) = (table[i - 1], table[i]);
        if s1 > s0 {
            t0 + (t1 - t0) * (s - s0) / (s1 - s0)
        } else {
            t0
        }
    };
    // |B'(0)| = |B'(1)| = 3 * gap / 3 = gap.
    let gap = 3.0 * (curve.p[1][0] - curve.p[0][0]).hypot(curve.p[1][1] - curve.p[0][1]);
    let te = (END_STEP / gap).min(0.25);
    let m = (length / ARC_STEP).ceil().max(1.0) as usize;
    let mut ts = vec![te];
    ts.extend((1..m).map(|q| param_at(length * q as f64 / m as f64)));
    ts.push(1.0 - te);
    let mut last = 0.0;
    ts.retain(|&t| {
        let keep = t > last && t < 1.0;
        if keep {
            last = t;
        }
        keep
    });

    let half = 0.5 * width;
    let mut strip = Strip {
        baseline: vec![from.point],
        left: vec![from.left],
        right: vec![from.right],
    };
    for &t in &ts {
        let q = curve.point(t);
        let d = curve.derivative(t);
        let n = d[0].hypot(d[1]);
        let normal = [-d[1] / n, d[0] / n];
        strip.baseline.push(q);
        strip
            .left
            .push([q[0] + half * normal[0], q[1] + half * normal[1]]);
        strip
            .right
            .push([q[0] - half * normal[0], q[1] - half * normal[1]]);
    }
    strip.baseline.push(to.point);
    strip.left.push(to.left);
    strip.right.push(to.right);
    (strip, max_curvature)
}

fn validate_intersection(p: &IntersectionParams) -> Result<(), MapError> {
    if p.arms != 3 && p.arms != 4 {
        return Err(invalid(format!(
            "layout: an intersection has 3 or 4 arms, not {}",
            p.arms
        )));
    }
    positive("arm length", p.arm_length)?;
    positive("lane width", p.lane_width)?;
    positive("intersection half size", p.inner_half_size)?;
    if p.lanes_in == 0 || p.lanes_out == 0 {
        return Err(invalid(
            "layout: every arm needs at least one incoming and one outgoing lane".into(),
        ));
    }
    if !p.speed_limit.is_finite() || p.speed_limit < 0.0 {
        return Err(invalid(format!(
            "layout: speed limit must be finite and non-negative, got {}",
            p.speed_limit
        )));
    }
    let need = p.lanes_in.max(p.lanes_out) as f64 * p.lane_width;
    if p.inner_half_size < need {
        return Err(invalid(format!(
            "layout: intersection half size {} m is narrower than the arms' lanes ({need} m)",
            p.inner_half_size
        )));
    }
    if p.crosswalks && p.arm_length <= CROSSWALK_GAP + CROSSWALK_WIDTH {
        return Err(invalid(format!(
            "layout: arms of {} m are too short for crosswalks {} m outside the box",
            p.arm_length,
            CROSSWALK_GAP + CROSSWALK_WIDTH
        )));
    }
    Ok(())
}

/// Builds a signalised intersection centred at the origin (see the module documentation for
/// the arms). Every arm has `lanes_in` lanes approaching the box and `lanes_out` leaving it,
/// each `arm_length` long, with a stop line at the end of every incoming lane. Connectors go
/// straight (incoming lane k to outgoing lane k of the opposite arm), left (leftmost to
/// leftmost of the arm to the left) and right (rightmost to rightmost of the arm to the right),
/// where those arms exist; connectors from one arm to another form one roadblock. Each arm has
/// one traffic light, at the centre of its stop lines, controlling all connectors leaving it.
/// `paths` lists every (approach, connector, exit) route, arm by arm.
///
/// # Errors
/// [`MapError::BadLane`] with lane `u32::MAX` when the parameters describe no valid
/// intersection: other than 3 or 4 arms, non-positive or non-finite sizes, no lanes, a box
/// narrower than the arms' lanes, arms too short for the crosswalks, or a box so small that a
/// connector bends tighter than half its width; or any error of [`Map::new`].
pub fn intersection(p: &IntersectionParams) -> Result<Layout, MapError> {
    validate_intersection(p)?;
    let (h, w, len) = (p.inner_half_size, p.lane_width, p.arm_length);
    let half = 0.5 * w;
    let lat_in = |k: usize| -(k as f64 + 0.5) * w;
    let lat_out = |k: usize| (k as f64 + 0.5) * w;
    let mut b = Builder::default();
    b.data
        .intersections
        .push(Polygon::new(vec![[-h, -h], [h, -h], [h, h], [-h, h]]));

    let rs = stations(h, h + len, STRAIGHT_STEP);
    let mut incoming: Vec<Vec<u32>> = Vec::with_capacity(p.arms);
    let mut outgoing: Vec<Vec<u32>> = Vec::with_capacity(p.arms);
    for arm in 0..p.arms {
        let rb = b.roadblock(RoadblockKind::Road);
        let ids: Vec<u32> = (0..p.lanes_in)
            .map(|k| {
                let lat = lat_in(k);
                let along = |off: f64| -> Vec<Point> {
                    rs.iter().rev().map(|&r| arm_point(arm, r, off)).collect()
                };
                let strip = Strip {
                    baseline: along(lat),
                    left: along(lat + half),
                    right: along(lat - half),
                };
                b.lane(rb, LaneKind::Lane, strip, w, p.speed_limit)
            })
            .collect();
        b.set_neighbours(rb);
        incoming.push(ids);

        let rb = b.roadblock(RoadblockKind::Road);
        let ids: Vec<u32> = (0..p.lanes_out)
            .map(|k| {
                let lat = lat_out(k);
                let along = |off: f64| -> Vec<Point> {
                    rs.iter().map(|&r| arm_point(arm, r, off)).collect()
                };
                let strip = Strip {
                    baseline: along(lat),
                    left: along(lat - half),
                    right: along(lat + half),
                };
                b.lane(rb, LaneKind::Lane, strip, w, p.speed_limit)
            })
            .collect();
        b.set_neighbours(rb);
        outgoing.push(ids);
    }

    // Stop lines and one traffic light per arm (light id = arm).
    for (arm, ids) in incoming.iter().enumerate() {
        for (k, &lane) in ids.iter().enumerate() {
            let lat = lat_in(k);
            b.data.lanes[lane as usize].stop_line = Some(b.data.stop_lines.len() as u32);
            b.data.stop_lines.push(StopLine {
                polygon: arm_rect(arm, h, h + STOP_LINE_DEPTH, lat - half, lat + half),
                lane,
            });
        }
        b.data.traffic_lights.push(TrafficLight {
            connectors: Vec::new(),
            position: arm_point(arm, h + 0.5 * STOP_LINE_DEPTH, -0.5 * p.lanes_in as f64 * w),
        });
    }

    let end_in = |arm: usize, k: usize| {
        let lat = lat_in(k);
        let u = ARM_DIRS[arm];
        End {
            point: arm_point(arm, h, lat),
            left: arm_point(arm, h, lat + half),
            right: arm_point(arm, h, lat - half),
            tangent: [-u[0], -u[1]],
        }
    };
    let start_out = |arm: usize, k: usize| {
        let lat = lat_out(k);
        End {
            point: arm_point(arm, h, lat),
            left: arm_point(arm, h, lat - half),
            right: arm_point(arm, h, lat + half),
            tangent: ARM_DIRS[arm],
        }
    };

    let mut paths = Vec::new();
    for arm in 0..p.arms {
        let turns = [
            (Turn::Left, LEFT_OF[arm], vec![(0, 0)]),
            (
                Turn::Straight,
                OPPOSITE[arm],
                (0..p.lanes_in.min(p.lanes_out)).map(|k| (k, k)).collect(),
            ),
            (
                Turn::Right,
                RIGHT_OF[arm],
                vec![(p.lanes_in - 1, p.lanes_out - 1)],
            ),
        ];
        for (turn, to, pairs) in turns {
            if to >= p.arms {
                continue;
            }
            let rb = b.roadblock(RoadblockKind::Intersection);
            for (ki, ko) in pairs {
                let (strip, kappa) = connector_strip(&end_in(arm, ki), &start_out(to, ko), w);
                if kappa * half >= 1.0 {
                    return Err(invalid(format!(
                        "layout: the {turn:?} connector from arm {arm} lane {ki} to arm {to} lane {ko} \
                         bends with radius {:.2} m, under half the lane width; enlarge the intersection",
                        1.0 / kappa
                    )));
                }
                let c = b.lane(rb, LaneKind::Connector, strip, w, p.speed_limit);
                let lane = &mut b.data.lanes[c as usize];
                lane.intersection = Some(0);
                lane.traffic_light = Some(arm as u32);
                b.data.traffic_lights[arm].connectors.push(c);
                let (a, z) = (incoming[arm][ki], outgoing[to][ko]);
                b.link(a, c);
                b.link(c, z);
                paths.push(LanePath {
                    lanes: vec![a, c, z],
                    turn: Some(turn),
                });
            }
            b.set_neighbours(rb);
        }
    }

    let mut crosswalk_lanes = Vec::new();
    if p.crosswalks {
        for arm in 0..p.arms {
            let id = b.data.crosswalks.len() as u32;
            let r0 = h + CROSSWALK_GAP;
            b.data.crosswalks.push(arm_rect(
                arm,
                r0,
                r0 + CROSSWALK_WIDTH,
                -(p.lanes_in as f64) * w,
                p.lanes_out as f64 * w,
            ));
            let lanes = incoming[arm]
                .iter()
                .chain(&outgoing[arm])
                .copied()
                .collect();
            crosswalk_lanes.push((id, lanes));
        }
    }

    b.data.drivable.push(DrivableArea {
        kind: AreaKind::Intersection,
        polygon: b.data.intersections[0].clone(),
    });

    Ok(Layout {
        map: b.finish()?,
        paths,
        signal_groups: (0..p.arms as u32).map(|arm| vec![arm]).collect(),
        crosswalk_lanes,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::unwrap_angles;
    use proptest::prelude::*;
    use std::f64::consts::FRAC_PI_2;

    fn road_params() -> RoadParams {
        RoadParams {
            length: 300.0,
            lanes_forward: 2,
            lanes_backward: 1,
            lane_width: 3.5,
            curvature: 0.0,
            speed_limit: 13.9,
            segment_length: 50.0,
            pickup_area: false,
            crosswalk_at: None,
        }
    }

    fn cross_params() -> IntersectionParams {
        IntersectionParams {
            arms: 4,
            arm_length: 80.0,
            lanes_in: 2,
            lanes_out: 2,
            lane_width: 3.5,
            speed_limit: 11.0,
            inner_half_size: 9.0,
            crosswalks: true,
        }
    }

    fn first(l: &Polyline) -> Point {
        l.points()[0]
    }

    fn last(l: &Polyline) -> Point {
        l.points()[l.len() - 1]
    }

    fn dist(a: Point, b: Point) -> f64 {
        (a[0] - b[0]).hypot(a[1] - b[1])
    }

    /// Each lane's successors contain the next, and consecutive baselines meet exactly.
    fn assert_connected(map: &Map, path: &LanePath) {
        assert!(!path.lanes.is_empty());
        for w in path.lanes.windows(2) {
            let (a, b) = (map.lane(w[0]), map.lane(w[1]));
            assert!(a.successors.contains(&w[1]), "{path:?}");
            assert!(b.predecessors.contains(&w[0]), "{path:?}");
            assert_eq!(last(&a.baseline), first(&b.baseline));
            assert_eq!(last(&a.left), first(&b.left));
            assert_eq!(last(&a.right), first(&b.right));
        }
    }

    /// Roadblock links mirror lane links, and roadblocks list exactly their lanes.
    fn assert_roadblocks_consistent(map: &Map) {
        for (i, l) in map.lanes.iter().enumerate() {
            let i = i as u32;
            assert!(map.roadblocks[l.roadblock as usize].lanes.contains(&i));
            for &s in &l.successors {
                let rs = map.lane(s).roadblock;
                assert!(map.roadblocks[l.roadblock as usize]
                    .successors
                    .contains(&rs));
                assert!(map.roadblocks[rs as usize]
                    .predecessors
                    .contains(&l.roadblock));
                assert!(map.lane(s).predecessors.contains(&i));
            }
        }
        for (r, rb) in map.roadblocks.iter().enumerate() {
            for &l in &rb.lanes {
                assert_eq!(map.lane(l).roadblock, r as u32);
            }
            for &s in &rb.successors {
                let linked = rb.lanes.iter().any(|&l| {
                    map.lane(l)
                        .successors
                        .iter()
                        .any(|&x| map.lane(x).roadblock == s)
                });
                assert!(linked, "roadblock {r} -> {s} has no lane link");
            }
        }
    }

    /// Every lane's area contains its baseline midpoint, which is drivable.
    fn assert_midpoints_drivable(map: &Map) {
        for (i, l) in map.lanes.iter().enumerate() {
            let mid = l.baseline.point_at(0.5 * l.baseline.length());
            assert!(l.polygon().contains(mid), "lane {i}");
            assert!(map.is_drivable(mid), "lane {i}");
            assert!(map.lanes_containing(mid).any(|x| x == i as u32), "lane {i}");
        }
    }

    /// Headings of the chords of the polyline through the lanes of `path`, unwrapped.
    fn chord_headings(map: &Map, lanes: &[u32]) -> (Vec<f64>, Vec<f64>) {
        let mut pts: Vec<Point> = Vec::new();
        for &l in lanes {
            let p = map.lane(l).baseline.points();
            let skip = usize::from(!pts.is_empty());
            pts.extend(&p[skip..]);
        }
        let mut h: Vec<f64> = pts
            .windows(2)
            .map(|w| (w[1][1] - w[0][1]).atan2(w[1][0] - w[0][0]))
            .collect();
        unwrap_angles(&mut h);
        let c = pts.windows(2).map(|w| dist(w[0], w[1])).collect();
        (h, c)
    }

    #[test]
    fn straight_road_has_lanes_in_series() {
        let layout = road(&road_params()).unwrap();
        let map = &layout.map;
        // 300 m in 50 m segments: 6 segments of 2 forward + 1 backward lanes.
        assert_eq!(map.lanes.len(), 18);
        assert_eq!(map.roadblocks.len(), 12);
        assert_eq!(layout.paths.len(), 3);
        assert!(layout.signal_groups.is_empty() && layout.crosswalk_lanes.is_empty());
        for path in &layout.paths {
            assert_eq!(path.lanes.len(), 6);
            assert_eq!(path.turn, None);
            assert_connected(map, path);
            let total: f64 = path
                .lanes
                .iter()
                .map(|&l| map.lane(l).baseline.length())
                .sum();
            assert!((total - 300.0).abs() < 1e-6, "{total}");
            for &l in &path.lanes {
                assert!((map.lane(l).baseline.length() - 50.0).abs() < 1e-9);
                // straight lanes are sampled at least every 5 m
                let s = map.lane(l).baseline.arc_lengths();
                assert!(s.windows(2).all(|w| w[1] - w[0] <= 5.0 + 1e-9));
            }
        }
        // the ends of the lane chains have no successor / predecessor
        for path in &layout.paths {
            assert!(map.lane(path.lanes[0]).predecessors.is_empty());
            assert!(map.lane(path.lanes[5]).successors.is_empty());
        }
        // forward lanes head +x and lie right of the reference line, backward ones the reverse
        let f0 = map.lane(layout.paths[0].lanes[0]);
        assert_eq!(first(&f0.baseline), [0.0, -1.75]);
        assert_eq!(first(&f0.left), [0.0, 0.0]);
        assert_eq!(first(&f0.right), [0.0, -3.5]);
        let b0 = map.lane(layout.paths[2].lanes[0]);
        assert_eq!(first(&b0.baseline), [300.0, 1.75]);
        assert_eq!(first(&b0.left), [300.0, 0.0]);
        assert_eq!(first(&b0.right), [300.0, 3.5]);
        assert_roadblocks_consistent(map);
        assert_midpoints_drivable(map);
    }

    #[test]
    fn neighbours_link_same_direction_lanes_only() {
        let mut p = road_params();
        p.lanes_forward = 3;
        p.lanes_backward = 2;
        let layout = road(&p).unwrap();
        let map = &layout.map;
        for rb in &map.roadblocks {
            for (i, &l) in rb.lanes.iter().enumerate() {
                let lane = map.lane(l);
                let left = i.checked_sub(1).map(|j| rb.lanes[j]);
                let right = rb.lanes.get(i + 1).copied();
                assert_eq!(lane.left_neighbor, left);
                assert_eq!(lane.right_neighbor, right);
            }
        }
        // The left neighbour lies to the left: its baseline is one lane width away on the left.
        for l in &map.lanes {
            if let Some(n) = l.left_neighbor {
                let mid = l.baseline.point_at(25.0);
                let pr = map.lane(n).baseline.project(mid);
                assert!((pr.lateral + 3.5).abs() < 1e-9, "{pr:?}");
            }
        }
        // Forward lane 0 and backward lane 0 touch at the reference line but are not neighbours.
        let f = map.lane(layout.paths[0].lanes[0]);
        let b = map.lane(*layout.paths[3].lanes.last().unwrap());
        assert_eq!(f.left_neighbor, None);
        assert_eq!(b.left_neighbor, None);
        assert_eq!(layout.paths.len(), 5);
    }

    #[test]
    fn curved_road_follows_its_curvature() {
        let mut p = road_params();
        p.curvature = 0.005; // radius 200 m: the road turns 1.5 rad to the left
        let layout = road(&p).unwrap();
        let map = &layout.map;
        for (i, path) in layout.paths.iter().enumerate() {
            assert_connected(map, path);
            // offset of the lane from the reference line, positive left
            let d = match i {
                0 => -1.75,
                1 => -5.25,
                _ => 1.75,
            };
            // a backward lane runs the other way: its curvature has the other sign
            let sign = if i < 2 { 1.0 } else { -1.0 };
            let expect = sign * p.curvature / (1.0 - p.curvature * d);
            let (h, c) = chord_headings(map, &path.lanes);
            let turned = h[h.len() - 1] - h[0];
            // chord headings are the tangents at chord midpoints
            let run: f64 = c.iter().sum::<f64>() - 0.5 * (c[0] + c[c.len() - 1]);
            let kappa = turned / run;
            assert!(
                (kappa - expect).abs() < 1e-3 * expect.abs(),
                "{kappa} {expect}"
            );
            assert!((kappa - sign * p.curvature).abs() < 0.03 * p.curvature);
            // total length is that of the offset arc
            let total: f64 = c.iter().sum();
            assert!(
                (total - 300.0 * (1.0 - p.curvature * d)).abs() < 0.01,
                "{total}"
            );
            // arcs are sampled about every metre
            assert!(c.iter().all(|&x| x > 0.9 && x < 1.1));
        }
        assert_midpoints_drivable(map);
        assert_roadblocks_consistent(map);
    }

    #[test]
    fn boundaries_stay_half_a_width_from_the_baseline() {
        for curvature in [0.0, 0.01, -0.01] {
            let mut p = road_params();
            p.curvature = curvature;
            p.lanes_backward = 2;
            let map = road(&p).unwrap().map;
            for l in &map.lanes {
                for q in l.left.points() {
                    let pr = l.baseline.project(*q);
                    // chords of a 100 m radius 1 m long sag by 1/800 m
                    assert!((pr.lateral - 1.75).abs() < 2e-3, "{pr:?}");
                }
                for q in l.right.points() {
                    let pr = l.baseline.project(*q);
                    assert!((pr.lateral + 1.75).abs() < 2e-3, "{pr:?}");
                }
                assert_eq!(l.left.len(), l.baseline.len());
                assert_eq!(l.right.len(), l.baseline.len());
                assert_eq!(l.width, 3.5);
                assert_eq!(l.speed_limit, Some(13.9));
            }
        }
    }

    #[test]
    fn pickup_area_is_beside_the_rightmost_lane() {
        let mut p = road_params();
        p.pickup_area = true;
        let map = road(&p).unwrap().map;
        let pickups: Vec<&DrivableArea> = map
            .drivable
            .iter()
            .filter(|a| a.kind == AreaKind::PickupDropoff)
            .collect();
        assert_eq!(pickups.len(), 1);
        assert!((pickups[0].polygon.area() - 180.0).abs() < 1e-9);
        // 3 m outside the right edge (-7 m) in the middle of the road: drivable, in no lane
        let centre = [150.0, -10.0];
        assert!(map.is_drivable(centre));
        assert_eq!(map.lanes_containing(centre).count(), 0);
        assert!(!map.is_drivable([150.0, -13.5]));
        // bounds: s 135..165, the middle third of 300 m
        let b = pickups[0].polygon.bounds();
        assert_eq!(b, [135.0, -13.0, 165.0, -7.0]);
        assert_eq!(map.lanes.len(), 18);
        assert_eq!(map.drivable.len(), 19);

        // on a curve the area follows the road
        p.curvature = -0.004;
        let map = road(&p).unwrap().map;
        let r = Reference { curvature: -0.004 };
        assert!(map.is_drivable(r.at(150.0, -10.0)));
        assert!(map.is_drivable(r.at(136.0, -12.5)));
        assert!(!map.is_drivable(r.at(130.0, -10.0)));
    }

    #[test]
    fn crosswalk_lists_the_lanes_it_crosses() {
        let mut p = road_params();
        p.crosswalk_at = Some(120.0);
        let layout = road(&p).unwrap();
        let map = &layout.map;
        assert_eq!(map.crosswalks.len(), 1);
        // 4 m along x 10.5 m across
        assert!((map.crosswalks[0].area() - 42.0).abs() < 1e-9);
        let (id, lanes) = &layout.crosswalk_lanes[0];
        assert_eq!(*id, 0);
        // 118..122 m lies in segment 2 (100..150) only: its 2 forward and 1 backward lanes
        assert_eq!(lanes.len(), 3);
        let cw = &map.crosswalks[0];
        for (i, l) in map.lanes.iter().enumerate() {
            let listed = lanes.contains(&(i as u32));
            let foot = l.baseline.point_at(l.baseline.project([120.0, 0.0]).s);
            assert_eq!(cw.contains(foot), listed, "lane {i}");
        }
        // at a segment boundary it crosses the lanes of both segments
        p.crosswalk_at = Some(150.0);
        assert_eq!(road(&p).unwrap().crosswalk_lanes[0].1.len(), 6);
    }

    #[test]
    fn bad_road_parameters_are_rejected() {
        let ok = road_params();
        let bad = [
            RoadParams {
                lanes_forward: 0,
                ..ok
            },
            RoadParams { length: -1.0, ..ok },
            RoadParams {
                lane_width: f64::NAN,
                ..ok
            },
            RoadParams {
                segment_length: 0.0,
                ..ok
            },
            // radius 5 m inside a 7 m wide carriageway
            RoadParams {
                curvature: 0.2,
                ..ok
            },
            RoadParams {
                crosswalk_at: Some(299.0),
                ..ok
            },
        ];
        for p in bad {
            assert!(
                matches!(road(&p), Err(MapError::BadLane { lane: u32::MAX, .. })),
                "{p:?}"
            );
        }
        // a segment longer than the road gives one segment
        let one = road(&RoadParams {
            segment_length: 1000.0,
            ..ok
        })
        .unwrap();
        assert_eq!(one.map.lanes.len(), 3);
    }

    #[test]
    fn cross_intersection_has_all_connectors() {
        let p = cross_params();
        let layout = intersection(&p).unwrap();
        let map = &layout.map;
        // 4 arms x (2 straight + 1 left + 1 right)
        let connectors: Vec<u32> = (0..map.lanes.len() as u32)
            .filter(|&l| map.lane(l).kind == LaneKind::Connector)
            .collect();
        assert_eq!(connectors.len(), 16);
        assert_eq!(map.lanes.len(), 16 + 4 * (2 + 2));
        assert_eq!(layout.paths.len(), 16);
        for turn in [Turn::Left, Turn::Right] {
            let n = layout.paths.iter().filter(|x| x.turn == Some(turn)).count();
            assert_eq!(n, 4);
        }
        for c in &connectors {
            let l = map.lane(*c);
            assert_eq!(l.intersection, Some(0));
            assert_eq!(l.speed_limit, Some(11.0));
            assert_eq!(
                map.roadblocks[l.roadblock as usize].kind,
                RoadblockKind::Intersection
            );
            assert_eq!(l.predecessors.len(), 1);
            assert_eq!(l.successors.len(), 1);
        }
        assert_eq!(map.intersections.len(), 1);
        assert_eq!(map.intersections[0].area(), 18.0 * 18.0);
        assert_roadblocks_consistent(map);
        assert_midpoints_drivable(map);
        // the box is drivable, and so are the drivable areas' kinds
        assert!(map.is_drivable([0.0, 0.0]));
        let count = |k: AreaKind| map.drivable.iter().filter(|a| a.kind == k).count();
        assert_eq!(count(AreaKind::Connector), 16);
        assert_eq!(count(AreaKind::Lane), 16);
        assert_eq!(count(AreaKind::Intersection), 1);
    }

    #[test]
    fn connectors_join_their_lanes_smoothly() {
        for params in [
            cross_params(),
            IntersectionParams {
                lanes_in: 1,
                lanes_out: 3,
                inner_half_size: 12.5,
                ..cross_params()
            },
            IntersectionParams {
                arms: 3,
                ..cross_params()
            },
        ] {
            let layout = intersection(&params).unwrap();
            let map = &layout.map;
            for path in &layout.paths {
                assert_connected(map, path);
                let (a, c, z) = (
                    map.lane(path.lanes[0]),
                    map.lane(path.lanes[1]),
                    map.lane(path.lanes[2]),
                );
                assert_eq!(a.kind, LaneKind::Lane);
                assert_eq!(c.kind, LaneKind::Connector);
                assert!(dist(last(&a.baseline), first(&c.baseline)) < 1e-6);
                assert!(dist(last(&c.baseline), first(&z.baseline)) < 1e-6);
                let ha = a.baseline.heading_at(a.baseline.length());
                let hc0 = c.baseline.heading_at(0.0);
                let hc1 = c.baseline.heading_at(c.baseline.length());
                let hz = z.baseline.heading_at(0.0);
                assert!(crate::geometry::wrap_angle(hc0 - ha).abs() < 1e-3);
                assert!(crate::geometry::wrap_angle(hz - hc1).abs() < 1e-3);
                // heading change through the connector
                let (h, ch) = chord_headings(map, &path.lanes[1..2]);
                let turned = h[h.len() - 1] - h[0];
                let expect = match path.turn {
                    Some(Turn::Left) => FRAC_PI_2,
                    Some(Turn::Right) => -FRAC_PI_2,
                    _ => 0.0,
                };
                assert!((turned - expect).abs() < 1e-3, "{path:?} {turned}");
                // it turns one way only
                assert!(h.windows(2).all(|w| (w[1] - w[0]) * expect >= -1e-12));
                // sampled about every metre, besides the short end segments
                let n = ch.len();
                assert!(ch[1..n - 1].iter().all(|&x| x < 1.05), "{ch:?}");
                // boundaries half a width either side
                for q in c.left.points() {
                    assert!((c.baseline.project(*q).lateral - 1.75).abs() < 0.05);
                }
                for q in c.right.points() {
                    assert!((c.baseline.project(*q).lateral + 1.75).abs() < 0.05);
                }
                // the connector stays in the box
                let hsz = params.inner_half_size + 1e-9;
                assert!(c
                    .baseline
                    .points()
                    .iter()
                    .all(|q| q[0].abs() <= hsz && q[1].abs() <= hsz));
            }
        }
    }

    #[test]
    fn arms_have_the_documented_directions() {
        let layout = intersection(&cross_params()).unwrap();
        let map = &layout.map;
        // arm 0 (west): incoming heads east right of the arm's centre line, i.e. at y < 0
        let in0 = map.lane(layout.paths[0].lanes[0]);
        assert_eq!(first(&in0.baseline), [-89.0, -1.75]);
        assert_eq!(last(&in0.baseline), [-9.0, -1.75]);
        // its left turn goes north (arm 3), its straight east, its right south
        for path in layout
            .paths
            .iter()
            .filter(|x| x.lanes[0] == layout.paths[0].lanes[0])
        {
            let out = map.lane(path.lanes[2]);
            let end = last(&out.baseline);
            match path.turn {
                Some(Turn::Left) => assert_eq!(end, [1.75, 89.0]),
                Some(Turn::Straight) => assert_eq!(end, [89.0, -1.75]),
                _ => unreachable!(),
            }
        }
        let right = layout
            .paths
            .iter()
            .find(|x| x.turn == Some(Turn::Right) && map.lane(x.lanes[0]).roadblock == 0)
            .unwrap();
        assert_eq!(last(&map.lane(right.lanes[2]).baseline), [-5.25, -89.0]);
        // arm 2 (south) incoming heads north at x > 0
        let in2 = layout
            .paths
            .iter()
            .map(|x| map.lane(x.lanes[0]))
            .find(|l| l.roadblock == 4)
            .unwrap();
        assert_eq!(last(&in2.baseline)[1], -9.0);
        assert!(last(&in2.baseline)[0] > 0.0);
    }

    #[test]
    fn traffic_lights_stop_lines_and_crosswalks() {
        let layout = intersection(&cross_params()).unwrap();
        let map = &layout.map;
        assert_eq!(map.traffic_lights.len(), 4);
        assert_eq!(
            layout.signal_groups,
            vec![vec![0], vec![1], vec![2], vec![3]]
        );
        for (arm, light) in map.traffic_lights.iter().enumerate() {
            assert_eq!(light.connectors.len(), 4);
            for &c in &light.connectors {
                let l = map.lane(c);
                assert_eq!(l.traffic_light, Some(arm as u32));
                // the connector leaves an incoming lane with a stop line
                let a = map.lane(l.predecessors[0]);
                let sl = &map.stop_lines[a.stop_line.unwrap() as usize];
                assert_eq!(sl.lane, l.predecessors[0]);
                assert!(sl
                    .polygon
                    .contains(a.baseline.point_at(a.baseline.length() - 0.25)));
                assert!((sl.polygon.area() - 0.5 * 3.5).abs() < 1e-9);
            }
        }
        // arm 0's light sits between its two stop lines
        assert_eq!(map.traffic_lights[0].position, [-9.25, -3.5]);
        assert_eq!(map.stop_lines.len(), 8);
        let with_stop = map.lanes.iter().filter(|l| l.stop_line.is_some()).count();
        assert_eq!(with_stop, 8);
        // crosswalks: one per arm, 4 m x 14 m, crossing the arm's 4 lanes and no connector
        assert_eq!(map.crosswalks.len(), 4);
        assert_eq!(layout.crosswalk_lanes.len(), 4);
        for (id, lanes) in &layout.crosswalk_lanes {
            let cw = &map.crosswalks[*id as usize];
            assert!((cw.area() - 4.0 * 14.0).abs() < 1e-9);
            assert_eq!(lanes.len(), 4);
            for (i, l) in map.lanes.iter().enumerate() {
                let crosses = l.baseline.points().iter().any(|q| cw.contains(*q))
                    || l.baseline.points().windows(2).any(|w| {
                        cw.contains([0.5 * (w[0][0] + w[1][0]), 0.5 * (w[0][1] + w[1][1])])
                    });
                assert_eq!(crosses, lanes.contains(&(i as u32)), "lane {i}");
            }
        }
        // arm 0's crosswalk spans x -14..-10
        assert_eq!(map.crosswalks[0].bounds(), [-14.0, -7.0, -10.0, 7.0]);
    }

    #[test]
    fn t_intersection_has_no_straight_from_the_stem() {
        let p = IntersectionParams {
            arms: 3,
            ..cross_params()
        };
        let layout = intersection(&p).unwrap();
        let map = &layout.map;
        // arm 0: 2 straight + right; arm 1: 2 straight + left; arm 2: left + right
        let connectors = map
            .lanes
            .iter()
            .filter(|l| l.kind == LaneKind::Connector)
            .count();
        assert_eq!(connectors, 8);
        assert_eq!(layout.paths.len(), 8);
        assert_eq!(map.traffic_lights.len(), 3);
        assert_eq!(layout.signal_groups.len(), 3);
        assert_eq!(map.crosswalks.len(), 3);
        let lens: Vec<usize> = map
            .traffic_lights
            .iter()
            .map(|t| t.connectors.len())
            .collect();
        assert_eq!(lens, vec![3, 3, 2]);
        // 3 arms of 2 + 2 lanes; nothing leaves for the north
        assert_eq!(map.lanes.len(), 3 * 4 + 8);
        for path in &layout.paths {
            let a = map.lane(path.lanes[0]);
            let z = map.lane(path.lanes[2]);
            assert!(last(&z.baseline)[1] < p.inner_half_size, "{path:?}");
            if a.roadblock == 4 {
                // the stem
                assert_ne!(path.turn, Some(Turn::Straight));
            }
            assert_connected(map, path);
        }
        assert_roadblocks_consistent(map);
        assert_midpoints_drivable(map);
    }

    #[test]
    fn asymmetric_lanes_give_one_straight_per_lane_pair() {
        let p = IntersectionParams {
            lanes_in: 1,
            lanes_out: 3,
            inner_half_size: 12.5,
            ..cross_params()
        };
        let layout = intersection(&p).unwrap();
        // per arm: 1 straight + 1 left + 1 right
        assert_eq!(layout.paths.len(), 12);
        assert_eq!(layout.map.lanes.len(), 12 + 4 * 4);
        for (_, lanes) in &layout.crosswalk_lanes {
            assert_eq!(lanes.len(), 4);
        }
    }

    #[test]
    fn bad_intersection_parameters_are_rejected() {
        let ok = cross_params();
        let bad = [
            IntersectionParams { arms: 5, ..ok },
            IntersectionParams { arms: 2, ..ok },
            IntersectionParams { lanes_in: 0, ..ok },
            // lanes of 7 m do not fit in a 6 m half box
            IntersectionParams {
                inner_half_size: 6.0,
                ..ok
            },
            // the right turn from (-7, -5.25) to (-5.25, -7) has a radius under 1.75 m
            IntersectionParams {
                inner_half_size: 7.0,
                ..ok
            },
            IntersectionParams {
                arm_length: 4.0,
                ..ok
            },
        ];
        for p in bad {
            assert!(
                matches!(
                    intersection(&p),
                    Err(MapError::BadLane { lane: u32::MAX, .. })
                ),
                "{p:?}"
            );
        }
        // short arms are fine without crosswalks
        let short = IntersectionParams {
            arm_length: 4.0,
            crosswalks: false,
            ..ok
        };
        assert!(intersection(&short).unwrap().crosswalk_lanes.is_empty());
    }

    proptest! {
        #[test]
        fn random_roads_are_valid_and_connected(
            nf in 1usize..=4,
            nb in 0usize..=3,
            width in 3.0f64..4.0,
            curvature in -0.01f64..0.01,
            length in 100.0f64..400.0,
            segment in 20.0f64..120.0,
            pickup in any::<bool>(),
            crosswalk in proptest::option::of(0.0f64..1.0),
        ) {
            let p = RoadParams {
                length,
                lanes_forward: nf,
                lanes_backward: nb,
                lane_width: width,
                curvature,
                speed_limit: 10.0,
                segment_length: segment,
                pickup_area: pickup,
                crosswalk_at: crosswalk.map(|f| 2.0 + f * (length - 4.0)),
            };
            let layout = road(&p);
            prop_assert!(layout.is_ok(), "{:?}", layout.err());
            let layout = layout.unwrap();
            let map = &layout.map;
            let n_seg = ((length / segment).round() as usize).max(1);
            prop_assert_eq!(map.lanes.len(), n_seg * (nf + nb));
            prop_assert_eq!(layout.paths.len(), nf + nb);
            for (i, path) in layout.paths.iter().enumerate() {
                prop_assert_eq!(path.lanes.len(), n_seg);
                assert_connected(map, path);
                let d = if i < nf { -(i as f64 + 0.5) * width } else { (i - nf) as f64 * width + 0.5 * width };
                let total: f64 = path.lanes.iter().map(|&l| map.lane(l).baseline.length()).sum();
                prop_assert!((total - length * (1.0 - curvature * d)).abs() < 0.01);
            }
            assert_roadblocks_consistent(map);
            assert_midpoints_drivable(map);
            prop_assert_eq!(layout.crosswalk_lanes.len(), usize::from(crosswalk.is_some()));
            for (_, lanes) in &layout.crosswalk_lanes {
                prop_assert!(!lanes.is_empty() && lanes.len() % (nf + nb) == 0);
            }
        }

        #[test]
        fn random_intersections_are_valid_or_rejected(
            arms in 3usize..=4,
            lanes_in in 1usize..=3,
            lanes_out in 1usize..=3,
            width in 3.0f64..4.0,
            margin in 0.0f64..6.0,
        ) {
            let p = IntersectionParams {
                arms,
                arm_length: 40.0,
                lanes_in,
                lanes_out,
                lane_width: width,
                speed_limit: 10.0,
                inner_half_size: lanes_in.max(lanes_out) as f64 * width + margin,
                crosswalks: true,
            };
            match intersection(&p) {
                Ok(layout) => {
                    let straight = lanes_in.min(lanes_out);
                    let expect = if arms == 4 { 4 * (straight + 2) } else { 2 * straight + 4 };
                    prop_assert_eq!(layout.paths.len(), expect);
                    for path in &layout.paths {
                        assert_connected(&layout.map, path);
                    }
                    assert_roadblocks_consistent(&layout.map);
                    assert_midpoints_drivable(&layout.map);
                }
                Err(e) => {
                    // only a box too small for the right turns is refused
                    prop_assert!(e.to_string().contains("bends with radius"), "{}", e);
                }
            }
        }
    }

    #[test]
    fn the_documented_box_size_is_always_accepted() {
        for lanes_in in 1..=4 {
            for lanes_out in 1..=4 {
                for arms in [3, 4] {
                    let p = IntersectionParams {
                        arms,
                        lanes_in,
                        lanes_out,
                        inner_half_size: lanes_in.max(lanes_out) as f64 * 3.5 + 2.0,
                        ..cross_params()
                    };
                    assert!(intersection(&p).is_ok(), "{p:?}");
                }
            }
        }
    }
}
