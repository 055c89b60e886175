//! One recipe per scenario type: a road layout, traffic, signals and an expert set-up that
//! produce that type's event about 3 s into the simulated part (log time 4-6.5 s). Every
//! number is drawn from a range, so each seed gives a different scenario; the type's
//! criteria are then checked on the generated log (see [`super::tag`]).

use super::layout::{intersection, road, IntersectionParams, Layout, RoadParams, Turn};
use super::world::{
    Driver, EgoSpec, LaneChange, Pedestrian, SignalPlan, StaticObject, Vehicle, World,
};
use crate::geometry::{Point, Polygon, Pose};
use crate::map::Path;
use crate::map::{AreaKind, DrivableArea, Map, MapData, MapError};
use crate::scenario::ScenarioType;
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use std::cell::RefCell;

/// A recipe's output: the world to simulate.
pub struct Recipe {
    /// The world to simulate.
    pub world: World,
}

/// The recipe's random source, shared by reference so that draws can nest in expressions.
pub struct Dice(RefCell<ChaCha8Rng>);

impl Dice {
    /// Wraps a seeded generator.
    pub fn new(rng: ChaCha8Rng) -> Self {
        Self(RefCell::new(rng))
    }

    /// The generator back.
    pub fn into_inner(self) -> ChaCha8Rng {
        self.0.into_inner()
    }

    fn r(&self, lo: f64, hi: f64) -> f64 {
        self.0.borrow_mut().random_range(lo..hi)
    }

    fn int(&self, range: std::ops::Range<usize>) -> usize {
        self.0.borrow_mut().random_range(range)
    }

    fn coin(&self, p: f64) -> bool {
        self.0.borrow_mut().random_bool(p)
    }

    fn driver(&self, speed: f64) -> Driver {
        Driver::sample(&mut self.0.borrow_mut(), speed)
    }
}

/// Forward lane paths of a road layout, left to right.
fn forward_paths(layout: &Layout) -> Vec<usize> {
    let map = &layout.map;
    let mut idx: Vec<usize> = (0..layout.paths.len())
        .filter(|&i| {
            let l = map.lane(layout.paths[i].lanes[0]);
            let h = l.baseline.heading_at(0.0);
            let h0 = map.lane(layout.paths[0].lanes[0]).baseline.heading_at(0.0);
            crate::geometry::wrap_angle(h - h0).abs() < 1.0
        })
        .collect();
    // order left to right: leftmost lane has no left neighbour in the direction of travel
    idx.sort_by(|&a, &b| {
        let pa = map.lane(layout.paths[a].lanes[0]).baseline.point_at(0.0);
        let pb = map.lane(layout.paths[b].lanes[0]).baseline.point_at(0.0);
        let h = map.lane(layout.paths[a].lanes[0]).baseline.heading_at(0.0);
        // lateral coordinate: positive to the left
        let la = -pa[0] * h.sin() + pa[1] * h.cos();
        let lb = -pb[0] * h.sin() + pb[1] * h.cos();
        lb.total_cmp(&la)
    });
    idx
}

struct Builder {
    next_id: u64,
    vehicles: Vec<Vehicle>,
}

impl Builder {
    fn new() -> Self {
        Self {
            next_id: 1,
            vehicles: Vec::new(),
        }
    }

    fn id(&mut self) -> u64 {
        self.next_id += 1;
        self.next_id
    }

    fn car(&mut self, rng: &Dice, path: usize, s: f64, v: f64, speed: f64) -> &mut Vehicle {
        let id = self.id();
        let length = rng.r(4.2, 5.2);
        let width = rng.r(1.8, 2.1);
        self.vehicles.push(Vehicle {
            id,
            path,
            s,
            v,
            length,
            width,
            driver: rng.driver(speed),
            parked: false,
            offset: 0.0,
            lane_change: None,
            stop: None,
        });
        self.vehicles.last_mut().expect("just pushed")
    }
}

fn road_layout(
    rng: &Dice,
    lanes: usize,
    length: f64,
    curvature: f64,
    speed: f64,
    crosswalk_at: Option<f64>,
) -> Result<Layout, MapError> {
    road(&RoadParams {
        length,
        lanes_forward: lanes,
        lanes_backward: usize::from(rng.coin(0.6)),
        lane_width: rng.r(3.3, 3.8),
        curvature,
        speed_limit: speed,
        segment_length: 50.0,
        pickup_area: false,
        crosswalk_at,
    })
}

fn paths_of(layout: &Layout) -> Vec<Path> {
    layout
        .paths
        .iter()
        .map(|p| Path::new(&layout.map, &p.lanes))
        .collect()
}

fn ego(rng: &Dice, path: usize, s: f64, v: f64, speed: f64) -> EgoSpec {
    EgoSpec {
        path,
        s,
        v,
        driver: rng.driver(speed),
        lane_change: None,
    }
}

fn world(layout: Layout, b: Builder, ego: EgoSpec) -> World {
    World {
        paths: paths_of(&layout),
        map: layout.map,
        vehicles: b.vehicles,
        pedestrians: Vec::new(),
        statics: Vec::new(),
        signals: Vec::new(),
        ego,
    }
}

/// Sparse traffic: `count` cars in each lane of `lanes` but `skip`, spread around `s0`,
/// starting at `v` and wanting `speed` (`flow = (v, speed)`).
fn side_traffic(
    rng: &Dice,
    b: &mut Builder,
    lanes: &[usize],
    skip: usize,
    s0: f64,
    flow: (f64, f64),
    count: usize,
) {
    for &p in lanes.iter().filter(|&&p| p != skip) {
        let mut s = s0 + rng.r(-40.0, 10.0);
        for _ in 0..count {
            b.car(rng, p, s, flow.0, flow.1);
            s += rng.r(25.0, 45.0);
        }
    }
}

/// Builds the world of one scenario of type `t`.
pub fn build(t: ScenarioType, rng: &Dice) -> Result<Recipe, MapError> {
    use ScenarioType as T;
    let mut b = Builder::new();
    let w = match t {
        T::HighMagnitudeSpeed => {
            let speed = rng.r(13.0, 22.0);
            let lanes = rng.int(2..4);
            let layout = road_layout(
                rng,
                lanes,
                80.0 + speed * 32.0,
                rng.r(-0.0015, 0.0015),
                speed,
                None,
            )?;
            let fw = forward_paths(&layout);
            let ep = fw[rng.int(0..fw.len())];
            side_traffic(rng, &mut b, &fw, ep, 60.0, (speed * 0.9, speed), 3);
            b.car(rng, ep, 60.0 + rng.r(60.0, 90.0), speed * 0.95, speed);
            let e = ego(rng, ep, 60.0, speed * 0.95, speed);
            world(layout, b, e)
        }
        T::LowMagnitudeSpeed => {
            let lanes = rng.int(1..3);
            let layout = road_layout(rng, lanes, 300.0, rng.r(-0.002, 0.002), 12.0, None)?;
            let fw = forward_paths(&layout);
            let ep = fw[0];
            let crawl = rng.r(0.6, 1.0);
            let lead_s = 80.0 + rng.r(7.0, 9.0);
            let lead = b.car(rng, ep, lead_s, crawl, crawl);
            lead.driver.desired_speed = crawl;
            for (k, s) in [lead_s + 8.0, lead_s + 16.0].into_iter().enumerate() {
                let c = b.car(rng, ep, s + k as f64, crawl, crawl);
                c.driver.desired_speed = crawl;
            }
            let mut e = ego(rng, ep, 80.0, crawl, 10.0);
            e.driver.min_gap = rng.r(2.0, 3.0);
            side_traffic(rng, &mut b, &fw, ep, 80.0, (1.5, 2.0), 3);
            world(layout, b, e)
        }
        T::HighLateralAcceleration => {
            let speed = rng.r(14.0, 18.0);
            let a_lat = rng.r(2.0, 2.6);
            let kappa = a_lat / (speed * speed) * if rng.coin(0.5) { 1.0 } else { -1.0 };
            let length = (1.4 * std::f64::consts::PI / kappa.abs()).min(speed * 30.0 + 100.0);
            let layout = road_layout(rng, rng.int(1..3), length, kappa, speed + 2.0, None)?;
            let fw = forward_paths(&layout);
            let ep = fw[0];
            let mut e = ego(rng, ep, 40.0, speed, speed + 2.0);
            e.driver.max_lateral_accel = a_lat;
            side_traffic(rng, &mut b, &fw, ep, 40.0, (speed, speed), 2);
            world(layout, b, e)
        }
        T::ChangingLane => {
            let speed = rng.r(8.0, 14.0);
            let lanes = rng.int(2..4);
            let layout = road_layout(
                rng,
                lanes,
                100.0 + speed * 30.0,
                rng.r(-0.002, 0.002),
                speed,
                None,
            )?;
            let fw = forward_paths(&layout);
            let i = rng.int(0..fw.len() - 1);
            let (from, to) = if rng.coin(0.5) {
                (fw[i], fw[i + 1])
            } else {
                (fw[i + 1], fw[i])
            };
            let mut e = ego(rng, from, 50.0, speed * 0.9, speed);
            e.lane_change = Some(LaneChange {
                to_path: to,
                // the ego's pursuit lags the blend by about 1.5 s: the lane boundary is
                // crossed 5-6.5 s into the log, in the event window
                start: rng.r(1.5, 2.5),
                duration: rng.r(3.5, 4.5),
            });
            // a slower car ahead motivates the change; the target lane has a gap
            let lead = b.car(
                rng,
                from,
                50.0 + rng.r(35.0, 50.0),
                speed * 0.6,
                speed * 0.6,
            );
            lead.driver.desired_speed = speed * 0.6;
            b.car(rng, to, 50.0 + rng.r(70.0, 100.0), speed, speed);
            b.car(rng, to, 50.0 - rng.r(45.0, 60.0), speed * 0.9, speed * 0.9);
            world(layout, b, e)
        }
        T::FollowingLaneWithLead => {
            let lead_v = rng.r(4.2, 5.5);
            let layout = road_layout(rng, rng.int(1..3), 350.0, rng.r(-0.002, 0.002), 12.0, None)?;
            let fw = forward_paths(&layout);
            let ep = fw[0];
            let mut e = ego(rng, ep, 60.0, lead_v, 12.0);
            e.driver.headway = rng.r(0.9, 1.05);
            e.driver.min_gap = rng.r(1.8, 2.2);
            e.driver.desired_speed = 12.0;
            let gap = e.driver.min_gap + lead_v * e.driver.headway;
            let lead = b.car(rng, ep, 60.0 + 2.6 + gap + 2.4, lead_v, lead_v);
            lead.driver.desired_speed = lead_v;
            side_traffic(rng, &mut b, &fw, ep, 60.0, (6.0, 8.0), 3);
            world(layout, b, e)
        }
        T::StoppingWithLead => {
            let v = rng.r(6.0, 9.0);
            let layout = road_layout(rng, rng.int(1..3), 300.0, rng.r(-0.002, 0.002), 14.0, None)?;
            let fw = forward_paths(&layout);
            let ep = fw[0];
            let e = ego(rng, ep, 50.0, v, v + 2.0);
            let gap = e.driver.min_gap + v * e.driver.headway + 1.0;
            let lead = b.car(rng, ep, 50.0 + 2.6 + gap + 2.4, v, v);
            lead.stop = Some((rng.r(2.0, 3.0), 1e9));
            side_traffic(rng, &mut b, &fw, ep, 50.0, (3.0, 6.0), 2);
            world(layout, b, e)
        }
        T::BehindLongVehicle => {
            let v = rng.r(5.0, 7.0);
            let layout = road_layout(rng, rng.int(1..3), 350.0, rng.r(-0.002, 0.002), 14.0, None)?;
            let fw = forward_paths(&layout);
            let ep = fw[0];
            let mut e = ego(rng, ep, 60.0, v, 14.0);
            e.driver.headway = rng.r(0.8, 1.0);
            let gap = e.driver.min_gap + v * e.driver.headway;
            let truck_len = rng.r(10.0, 14.0);
            let truck = b.car(rng, ep, 60.0 + 2.6 + gap + truck_len / 2.0, v, v);
            truck.length = truck_len;
            truck.width = rng.r(2.4, 2.6);
            truck.driver.desired_speed = v;
            side_traffic(rng, &mut b, &fw, ep, 60.0, (6.0, 9.0), 3);
            world(layout, b, e)
        }
        T::NearMultipleVehicles => {
            let v = rng.r(7.0, 9.0);
            let layout = road_layout(rng, 4, 120.0 + v * 30.0, rng.r(-0.001, 0.001), v, None)?;
            let fw = forward_paths(&layout);
            let ep = fw[1 + rng.int(0..2)];
            for &p in &fw {
                let mut s = 20.0 + rng.r(0.0, 6.0);
                while s < 140.0 {
                    if p != ep || (s - 70.0).abs() > 8.0 {
                        let c = b.car(rng, p, s, v, v);
                        c.driver.desired_speed = v;
                        c.driver.headway = rng.r(0.6, 0.8);
                        c.driver.min_gap = rng.r(1.5, 2.2);
                    }
                    s += rng.r(10.0, 12.0);
                }
            }
            let mut e = ego(rng, ep, 70.0, v, v);
            e.driver.headway = 0.7;
            world(layout, b, e)
        }
        T::StationaryInTraffic => {
            let layout = road_layout(rng, 3, 300.0, rng.r(-0.001, 0.001), 12.0, None)?;
            let fw = forward_paths(&layout);
            let ep = fw[1];
            let release = rng.r(9.0, 14.0);
            for &p in &fw {
                let spacing = rng.r(6.8, 7.6);
                let slots: Vec<f64> = (0..13)
                    .map(|k| 40.0 + rng.r(0.0, 2.0) + k as f64 * spacing)
                    .filter(|&s| p != ep || (s - 80.0).abs() > 5.0)
                    .collect();
                for (k, &s) in slots.iter().enumerate() {
                    let c = b.car(rng, p, s, 0.0, 10.0);
                    if k + 1 == slots.len() {
                        // the head of the queue holds until the release time
                        c.stop = Some((-100.0, release));
                    }
                }
            }
            let e = ego(rng, ep, 80.0, 0.0, 10.0);
            world(layout, b, e)
        }
        T::TraversingPickupDropoff => {
            let v = rng.r(4.0, 7.0);
            let layout = road_layout(rng, rng.int(1..3), 320.0, 0.0, 10.0, None)?;
            let fw = forward_paths(&layout);
            let ep = *fw.last().expect("a road has a forward lane");
            let path = Path::new(&layout.map, &layout.paths[ep].lanes);
            let width = layout.map.lane(layout.paths[ep].lanes[0]).width;
            let (a, z) = (90.0, 90.0 + rng.r(30.0, 45.0));
            let area = curb_strip(&path, a, z, -width / 2.0 + 1.2, -width / 2.0 - 3.5);
            let map = with_area(&layout.map, area, AreaKind::PickupDropoff)?;
            let layout = Layout { map, ..layout };
            let e = ego(rng, ep, 40.0, v, v + 1.0);
            for k in 0..rng.int(1..3) {
                let c = b.car(rng, ep, a + 8.0 + 12.0 * k as f64, 0.0, 0.0);
                c.parked = true;
                c.offset = -width / 2.0 - 1.3;
            }
            side_traffic(rng, &mut b, &fw, ep, 40.0, (6.0, 9.0), 3);
            world(layout, b, e)
        }
        T::WaitingForPedestrianToCross => {
            let cw_s = rng.r(100.0, 130.0);
            let layout = road_layout(rng, rng.int(1..3), 260.0, 0.0, 11.0, Some(cw_s))?;
            let fw = forward_paths(&layout);
            let ep = *fw.last().expect("a road has a forward lane");
            let v = rng.r(6.0, 9.0);
            // 3 s of warm-up run before the log starts
            let start_s = cw_s - rng.r(40.0, 50.0) - 3.0 * v;
            let e = ego(rng, ep, start_s, v, v + 1.0);
            let path = Path::new(&layout.map, &layout.paths[ep].lanes);
            let width = layout.map.lane(layout.paths[ep].lanes[0]).width;
            let right_curb = path.offset_pose(cw_s, -width / 2.0 - 1.5);
            let far = path.offset_pose(cw_s, width * (layout.paths.len() as f64 - 0.5) + 1.5);
            let mut w = world(layout, b, e);
            w.pedestrians.push(Pedestrian {
                id: 900,
                from: [right_curb.x, right_curb.y],
                to: [far.x, far.y],
                speed: rng.r(1.1, 1.5),
                start: rng.r(6.5, 8.0),
                crosswalk: w.map.crosswalks.first().map(|_| 0),
            });
            w
        }
        T::StartingLeftTurn
        | T::StartingRightTurn
        | T::StartingStraightTrafficLightIntersectionTraversal => {
            let want = Turn::of_scenario_type(t).unwrap_or(Turn::Straight);
            let lanes = rng.int(1..3);
            let width = rng.r(3.3, 3.7);
            let layout = intersection(&IntersectionParams {
                arms: if want == Turn::Right && rng.coin(0.4) {
                    3
                } else {
                    4
                },
                arm_length: 180.0,
                lanes_in: lanes,
                lanes_out: lanes,
                lane_width: width,
                speed_limit: rng.r(10.0, 14.0),
                inner_half_size: lanes as f64 * width + 4.0,
                crosswalks: rng.coin(0.7),
            })?;
            intersection_world(
                rng,
                layout,
                want,
                t == T::StartingStraightTrafficLightIntersectionTraversal,
            )?
        }
    };
    Ok(Recipe { world: w })
}

/// The ego approaches from arm 0 and takes a path with `turn`; arm 0 turns green at about
/// 3.5 s when `wait_at_red` (the ego starts from the stop line), else is green from the start.
fn intersection_world(
    rng: &Dice,
    layout: Layout,
    turn: Turn,
    wait_at_red: bool,
) -> Result<World, MapError> {
    let map = &layout.map;
    let approach_of = |p: &super::layout::LanePath| p.lanes[0];
    // arm 0 = the approach whose first lane starts west of the box (most negative x)
    let arm0_start =
        |p: &super::layout::LanePath| map.lane(approach_of(p)).baseline.point_at(0.0)[0];
    let min_x = layout
        .paths
        .iter()
        .map(arm0_start)
        .fold(f64::INFINITY, f64::min);
    let candidates: Vec<usize> = (0..layout.paths.len())
        .filter(|&i| {
            layout.paths[i].turn == Some(turn) && (arm0_start(&layout.paths[i]) - min_x).abs() < 1.0
        })
        .collect();
    let Some(&ep) = candidates.get(rng.int(0..candidates.len().max(1))) else {
        return Err(MapError::BadLane {
            lane: u32::MAX,
            problem: format!("the intersection has no {turn:?} path from arm 0"),
        });
    };
    let paths = paths_of(&layout);
    let approach_len = map.lane(layout.paths[ep].lanes[0]).baseline.length();
    let mut b = Builder::new();
    let (start_s, v0, green_at) = if wait_at_red {
        (
            approach_len - 2.6 - 1.5 - rng.r(0.5, 1.5),
            0.0,
            rng.r(3.0, 4.0),
        )
    } else {
        let v = rng.r(5.0, 7.0);
        (approach_len - (v + 0.5) * rng.r(7.8, 8.8), v, -1.0)
    };
    let speed = map
        .lane(layout.paths[ep].lanes[0])
        .speed_limit
        .unwrap_or(10.0);
    let mut e = ego(rng, ep, start_s, v0, speed);
    if !wait_at_red {
        // cruise towards the junction at about the start speed
        e.driver.desired_speed = v0 + 1.0;
    }
    // followers behind the ego on the same approach
    for k in 1..=rng.int(1..3) {
        let c = b.car(
            rng,
            ep,
            start_s - 9.0 * k as f64 - rng.r(0.0, 3.0),
            v0,
            speed,
        );
        c.driver.min_gap = c.driver.min_gap.max(2.0);
    }
    // queued cars on the other arms, waiting at their red lights
    for (i, p) in layout.paths.iter().enumerate() {
        if (arm0_start(p) - min_x).abs() < 1.0 || p.turn != Some(Turn::Straight) {
            continue;
        }
        if rng.coin(0.5) {
            let len = map.lane(p.lanes[0]).baseline.length();
            b.car(rng, i, len - rng.r(8.0, 20.0), 0.0, speed);
        }
    }
    // protected phases: arm 0 green first (after `green_at`), then the others in turn
    let arms = layout.signal_groups.len();
    let (green, yellow) = (rng.r(14.0, 18.0), 3.0);
    let slot = green + yellow;
    let cycle = slot * arms as f64;
    let mut signals = Vec::new();
    for (arm, lights) in layout.signal_groups.iter().enumerate() {
        // arm 0's green starts at green_at; arm k's at green_at + k slots
        let start = green_at + arm as f64 * slot;
        for &light in lights {
            signals.push(SignalPlan {
                light,
                durations: [green, yellow, cycle - slot],
                offset: (-start).rem_euclid(cycle),
            });
        }
    }
    let mut w = World {
        paths,
        map: layout.map.clone(),
        vehicles: b.vehicles,
        pedestrians: Vec::new(),
        statics: Vec::new(),
        signals,
        ego: e,
    };
    // a cone or two on the roadside of the exit for variety
    if rng.coin(0.3) {
        let exit = &w.paths[ep];
        let s = exit.length() - rng.r(20.0, 40.0);
        let q = exit.offset_pose(s, -3.0);
        w.statics.push(StaticObject {
            id: 950,
            pose: Pose::new(q.x, q.y, q.heading),
            size: [0.5, 0.5],
        });
    }
    Ok(w)
}

/// A strip beside a path between arc lengths `a` and `z`, between lateral offsets `inner`
/// and `outer` (negative: to the right).
fn curb_strip(path: &Path, a: f64, z: f64, inner: f64, outer: f64) -> Polygon {
    let n = 12;
    let mut v: Vec<Point> = Vec::new();
    for i in 0..=n {
        let s = a + (z - a) * i as f64 / n as f64;
        let p = path.offset_pose(s, inner);
        v.push([p.x, p.y]);
    }
    for i in (0..=n).rev() {
        let s = a + (z - a) * i as f64 / n as f64;
        let p = path.offset_pose(s, outer);
        v.push([p.x, p.y]);
    }
    Polygon::new(v)
}

fn with_area(map: &Map, polygon: Polygon, kind: AreaKind) -> Result<Map, MapError> {
    let mut data: MapData = map.data().clone();
    data.drivable.push(DrivableArea { kind, polygon });
    Map::new(data)
}
