//! Hand-built scenarios for the metrics.
//!
//! The map: lane 0 from (0, 0) to (256, 0) and lane 2 beside it at y = 4 (roadblock 0), lane 1
//! continuing lane 0 from (256, 0) to (512, 0) (roadblock 1); all 4 m wide with a 10 m/s limit.
//! Lengths are powers of two so that projections onto the baselines are exact. The ego is
//! the Pacifica (5.176 x 2.297 m, centre 1.461 m ahead of the rear axle: front bumper
//! 4.049 m ahead of it, rear bumper 1.127 m behind); iterations are 0.1 s apart.

use super::*;
use crate::geometry::{OrientedBox, Polygon, Polyline, Pose};
use crate::map::{AreaKind, DrivableArea, Lane, LaneKind, MapData, Roadblock, RoadblockKind};
use crate::scenario::{AgentKind, AgentTrack, Metadata, SCENARIO_FORMAT};
use crate::trajectory::Trajectory;

const DT_US: i64 = 100_000;
const DT: f64 = 0.1;
const LIMIT: f64 = 10.0;

fn straight_lane(roadblock: u32, x0: f64, x1: f64, y: f64) -> Lane {
    Lane::unconnected(
        LaneKind::Lane,
        roadblock,
        Polyline::new(vec![[x0, y], [x1, y]]),
        (
            Polyline::new(vec![[x0, y + 2.0], [x1, y + 2.0]]),
            Polyline::new(vec![[x0, y - 2.0], [x1, y - 2.0]]),
        ),
        4.0,
        Some(LIMIT),
    )
}

fn test_map() -> Map {
    let mut l0 = straight_lane(0, 0.0, 256.0, 0.0);
    let mut l1 = straight_lane(1, 256.0, 512.0, 0.0);
    let mut l2 = straight_lane(0, 0.0, 256.0, 4.0);
    l0.successors.push(1);
    l1.predecessors.push(0);
    l0.left_neighbor = Some(2);
    l2.right_neighbor = Some(0);
    let lanes = vec![l0, l1, l2];
    let drivable = lanes
        .iter()
        .map(|l| DrivableArea {
            kind: AreaKind::Lane,
            polygon: l.polygon(),
        })
        .collect();
    Map::new(MapData {
        lanes,
        roadblocks: vec![
            Roadblock {
                kind: RoadblockKind::Road,
                lanes: vec![2, 0],
                successors: vec![1],
                predecessors: vec![],
            },
            Roadblock {
                kind: RoadblockKind::Road,
                lanes: vec![1],
                successors: vec![],
                predecessors: vec![0],
            },
        ],
        drivable,
        ..MapData::default()
    })
    .expect("test map is valid")
}

/// Ego state at iteration `k` (rear axle, heading +x unless given).
fn ego(k: usize, x: f64, y: f64, v: f64, a: f64) -> EgoState {
    EgoState {
        time_us: k as i64 * DT_US,
        x,
        y,
        vx: v,
        ax: a,
        ..Default::default()
    }
}

/// Straight drive along +x at y = 0: rear axle at `x0 + v t + a t^2 / 2`.
fn drive(frames: usize, x0: f64, v0: f64, a: f64) -> Vec<EgoState> {
    (0..frames)
        .map(|k| {
            let t = k as f64 * DT;
            ego(k, x0 + v0 * t + 0.5 * a * t * t, 0.0, v0 + a * t, a)
        })
        .collect()
}

/// Rear-axle positions along +x at y = 0 with the given speed at every frame.
fn at_positions(xs: &[f64], v: f64) -> Vec<EgoState> {
    xs.iter()
        .enumerate()
        .map(|(k, &x)| ego(k, x, 0.0, v, 0.0))
        .collect()
}

/// A vehicle of 4.5 x 2.0 m heading +x at y = 0 with its centre at `x0 + v t`.
fn vehicle(frames: usize, x0: f64, v: f64) -> (AgentInfo, Vec<AgentState>) {
    let states = (0..frames)
        .map(|k| AgentState {
            x: x0 + v * k as f64 * DT,
            y: 0.0,
            heading: 0.0,
            vx: v,
            vy: 0.0,
            valid: true,
        })
        .collect();
    (
        AgentInfo {
            id: 7,
            kind: AgentKind::Vehicle,
            length: 4.5,
            width: 2.0,
        },
        states,
    )
}

/// A scenario whose expert log is `expert` (iteration k = frame k) with no logged agents.
fn scenario(expert: Vec<EgoState>, iterations: usize) -> Scenario {
    Scenario {
        format: SCENARIO_FORMAT.to_string(),
        name: "metrics-test".to_string(),
        scenario_type: None,
        dt_us: DT_US,
        history_frames: 0,
        iterations,
        map: test_map(),
        ego: expert,
        ego_size: [5.176, 2.297],
        agents: Vec::<AgentTrack>::new(),
        traffic_lights: Vec::new(),
        route: vec![0, 1],
        metadata: Metadata::default(),
    }
}

fn history(ego: Vec<EgoState>, agents: Vec<(AgentInfo, Vec<AgentState>)>) -> SimulationHistory {
    let n = ego.len();
    SimulationHistory {
        dt_us: DT_US,
        first_frame: 0,
        agents: (0..n)
            .map(|k| agents.iter().map(|(_, s)| s[k]).collect())
            .collect(),
        agent_info: agents.iter().map(|(info, _)| *info).collect(),
        ego,
        plans: Vec::new(),
    }
}

/// Closed-loop score of `ego` (every state a history sample) against an expert log equal
/// to it (so no longer than the history).
fn cls(ego: Vec<EgoState>, agents: Vec<(AgentInfo, Vec<AgentState>)>) -> ClosedLoopScore {
    let s = scenario(ego.clone(), ego.len() - 1);
    score_samples(&s, &history(ego, agents)).expect("nuPlan's engine scores it")
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

// ---------------------------------------------------------------------------------------
// Collisions

#[test]
fn rear_ending_a_slower_vehicle_is_at_fault() {
    // Ego at 10 m/s from rear x = 20: front bumper at 24.049 + 10 t. Lead (4.5 m long) at
    // 2 m/s with its centre at 35: rear at 32.75 + 2 t. Contact when 8 t >= 8.701, first at
    // t = 1.1 s (k = 11), the ego's front edge inside the lead's box: ACTIVE_FRONT.
    let n = 21;
    let r = cls(drive(n, 20.0, 10.0, 0.0), vec![vehicle(n, 35.0, 2.0)]);
    let c = &r.no_ego_at_fault_collisions;
    assert_eq!(c.score, 0.0, "one vehicle: max(0, 1 - 1/(0 + 1)) = 0");
    assert_eq!(c.series[11], 1.0);
    assert_eq!(c.series.iter().sum::<f64>(), 1.0, "the track counts once");
    // TTC is 0 at the collision, so the TTC metric fails too; the multiplier zeroes CLS.
    assert_eq!(r.time_to_collision_within_bound.series[11], 0.0);
    assert_eq!(r.score, 0.0);
}

#[test]
fn being_rear_ended_is_not_at_fault() {
    // Ego at 2 m/s from rear x = 20: rear bumper at 18.873 + 2 t. Follower at 10 m/s with
    // its centre at 5: front at 7.25 + 10 t. Contact when 8 t >= 11.623, at k = 15; the
    // follower's centre (20) is straight behind the rear axle (23): ACTIVE_REAR.
    let n = 21;
    let r = cls(drive(n, 20.0, 2.0, 0.0), vec![vehicle(n, 5.0, 10.0)]);
    assert_eq!(r.no_ego_at_fault_collisions.score, 1.0);
    assert!(r
        .no_ego_at_fault_collisions
        .series
        .iter()
        .all(|&v| v == 0.0));
    // The follower is behind the ego (> 30 deg off its heading): no TTC either.
    assert!(r
        .time_to_collision_within_bound
        .series
        .iter()
        .all(|t| t.is_infinite()));
    assert_eq!(r.time_to_collision_within_bound.score, 1.0);
}

/// A vehicle beside the ego's centre (same x, 10 m/s) drifting right at 1 m/s from centre
/// y = `y0`.
fn drifting_vehicle(frames: usize, y0: f64) -> (AgentInfo, Vec<AgentState>) {
    let (info, states) = vehicle(frames, 21.461, 10.0);
    let states = states
        .into_iter()
        .enumerate()
        .map(|(k, s)| AgentState {
            y: y0 - 0.1 * k as f64,
            vy: -1.0,
            ..s
        })
        .collect();
    (info, states)
}

#[test]
fn lateral_contact_is_at_fault_only_when_straddling_lanes() {
    // Ego at 10 m/s, centre line y = 0 (inside lane 0). The vehicle's right side (y0 - 1 -
    // 0.1 k) meets the ego's left side (1.1485) at k = 7, beside the ego (its centre 1.461 m
    // ahead of the rear axle, 37 deg off the heading; the ego's front edge 0.338 m ahead of
    // the vehicle's): ACTIVE_LATERAL, not at fault within one lane.
    let n = 21;
    let r = cls(drive(n, 20.0, 10.0, 0.0), vec![drifting_vehicle(n, 2.8)]);
    assert_eq!(r.no_ego_at_fault_collisions.score, 1.0);
    // The same with the ego's centre line on the lane boundary y = 2: its left corners are
    // in lane 2, its right corners in lane 0, lanes that do not connect: at fault.
    let states: Vec<EgoState> = drive(n, 20.0, 10.0, 0.0)
        .into_iter()
        .map(|s| EgoState { y: 2.0, ..s })
        .collect();
    let r = cls(states, vec![drifting_vehicle(n, 4.8)]);
    assert_eq!(r.no_ego_at_fault_collisions.score, 0.0);
    assert_eq!(r.no_ego_at_fault_collisions.series[7], 1.0);
}

#[test]
fn corners_in_one_lane_or_connected_lanes() {
    let map = test_map();
    let at = |x: f64, y: f64| OrientedBox::new(Pose::new(x, y, 0.0), 5.176, 2.297);
    let found = lanes::corners_in_one_lane(
        &map,
        &[
            at(100.0, 0.0),  // all corners in lane 0
            at(256.0, 0.0),  // rear corners in lane 0, front corners in its successor lane 1
            at(100.0, 2.0),  // left corners in lane 2, right corners in lane 0: not connected
            at(100.0, -3.0), // right corners off the map
        ],
    );
    assert_eq!(found, vec![true, true, false, false]);
}

/// Lane 0 (10 m/s) from x = 0 to 64, an intersection connector without a limit from 64 to
/// 128, lane 2 (15 m/s) from 128 to 192.
fn connector_map() -> Map {
    let mut l0 = straight_lane(0, 0.0, 64.0, 0.0);
    let mut c1 = straight_lane(1, 64.0, 128.0, 0.0);
    let mut l2 = straight_lane(2, 128.0, 192.0, 0.0);
    c1.kind = LaneKind::Connector;
    c1.speed_limit = None;
    l2.speed_limit = Some(15.0);
    l0.successors.push(1);
    c1.predecessors.push(0);
    c1.successors.push(2);
    l2.predecessors.push(1);
    let road = |lanes: Vec<u32>, kind| Roadblock {
        kind,
        lanes,
        successors: vec![],
        predecessors: vec![],
    };
    let lanes = vec![l0, c1, l2];
    let drivable = lanes
        .iter()
        .map(|l| DrivableArea {
            kind: AreaKind::Lane,
            polygon: l.polygon(),
        })
        .collect();
    Map::new(MapData {
        lanes,
        roadblocks: vec![
            road(vec![0], RoadblockKind::Road),
            road(vec![1], RoadblockKind::Intersection),
            road(vec![2], RoadblockKind::Road),
        ],
        drivable,
        ..MapData::default()
    })
    .expect("connector map is valid")
}

#[test]
fn connectors_take_the_largest_adjacent_speed_limit() {
    // Standing (rear x = 90) inside the connector with speed fields of 12 and 16 m/s: the
    // connector's limit is max(10, 15) = 15, so only 16 m/s is 1 m/s over it.
    let overspeed = |v: f64| {
        let states = at_positions(&[90.0; 11], v);
        let mut s = scenario(states.clone(), 10);
        s.map = connector_map();
        s.route = vec![0, 1, 2];
        closed_loop_score(&s, &history(states, vec![]))
            .speed_limit_compliance
            .series
    };
    assert!(overspeed(12.0).iter().all(|&v| v == 0.0));
    assert!(overspeed(16.0).iter().all(|&v| close(v, 1.0, 1e-12)));
}

/// Overspeed series and strict result of a standing-speed ego at rear x = 90 (in the
/// connector of `connector_map`) after `edit` changes the map's lanes.
fn connector_overspeed(v: f64, edit: impl Fn(&mut MapData)) -> Vec<f64> {
    let states = at_positions(&[90.0; 11], v);
    let mut s = scenario(states.clone(), 10);
    let mut data = connector_map().data().clone();
    edit(&mut data);
    s.map = Map::new(data).expect("valid map");
    score_samples(&s, &history(states, vec![]))
        .expect("scored")
        .speed_limit_compliance
        .series
}

#[test]
fn connector_speed_limit_ignores_its_own_limit() {
    // The connector's own 20 m/s is never read: its limit stays max(10, 15) = 15, so
    // 16 m/s is 1 m/s over (gapsim used to take max(10, 15, 20) = 20: no violation).
    let series = connector_overspeed(16.0, |d| d.lanes[1].speed_limit = Some(20.0));
    assert!(series.iter().all(|&v| close(v, 1.0, 1e-12)), "{series:?}");
    // And a connector limit below its neighbours' does not lower it either.
    let series = connector_overspeed(14.0, |d| d.lanes[1].speed_limit = Some(5.0));
    assert!(series.iter().all(|&v| v == 0.0), "{series:?}");
}

#[test]
fn connector_speed_limit_is_unknown_when_any_neighbour_limit_is() {
    // Lane 2's limit unknown: nuPlan's `all(speed_limits)` fails, so no violation even at
    // 30 m/s, 20 m/s over lane 0's 10 m/s (gapsim used to skip only the unknown one).
    let series = connector_overspeed(30.0, |d| d.lanes[2].speed_limit = None);
    assert!(series.iter().all(|&v| v == 0.0), "{series:?}");
    // A limit of 0 counts as unknown too.
    let series = connector_overspeed(30.0, |d| d.lanes[2].speed_limit = Some(0.0));
    assert!(series.iter().all(|&v| v == 0.0), "{series:?}");
}

/// `connector_map` with a second successor of lane 0: lane 3 on the connector's place
/// (x 64..128), a lane of roadblock 1 with a 5 m/s limit; lane 0's successors in the order
/// given.
fn lane_and_connector_successors(successors: Vec<u32>) -> Map {
    let mut data = connector_map().data().clone();
    let mut l3 = straight_lane(1, 64.0, 128.0, 0.0);
    l3.speed_limit = Some(5.0);
    l3.predecessors.push(0);
    data.lanes[0].successors = successors;
    data.roadblocks[1].lanes.push(3);
    data.lanes.push(l3);
    Map::new(data).expect("valid map")
}

#[test]
fn a_lane_entry_of_several_objects_fails_like_nuplans_assert() {
    // At 8 m/s from rear x 50 the centre leaves lane 0 into x > 64, where both successors of
    // lane 0 (connector 1, lane 3) contain it: the route entry is lane 0's successors in
    // order. Connector first: its edges' limits (10, 15) and lane 3's (10): max 15, no
    // violation.
    let states = drive(31, 50.0, 8.0, 0.0);
    let h = history(states.clone(), vec![]);
    let mut s = scenario(states, 30);
    s.map = lane_and_connector_successors(vec![1, 3]);
    let r = score_samples(&s, &h).expect("scored");
    assert!(r.speed_limit_compliance.series.iter().all(|&v| v == 0.0));
    // Lane first: nuPlan's `assert len(...) == 1` stops its metric engine.
    s.map = lane_and_connector_successors(vec![3, 1]);
    let failure = score_samples(&s, &h).expect_err("nuPlan's engine fails");
    assert!(
        matches!(
            failure,
            MetricFailure::SeveralObjectsWithLane {
                lane: 3,
                others: 1,
                ..
            }
        ),
        "{failure:?}"
    );
    // The lenient score of a run goes on with the lane's 5 m/s limit: 3 m/s over.
    let r = closed_loop_score(&s, &h);
    let over = r
        .speed_limit_compliance
        .series
        .iter()
        .copied()
        .fold(0.0, f64::max);
    assert!(close(over, 3.0, 1e-12), "{over}");
}

// ---------------------------------------------------------------------------------------
// Drivable area

#[test]
fn corner_tolerance_is_0_3_m() {
    // Lane 0 spans y in [-2, 2] and nothing is drivable below it. The ego's right corners lie
    // 1.1485 m (half its width) right of its centre line.
    let standing = |y: f64| (0..11).map(|k| ego(k, 20.0, y, 0.0, 0.0)).collect();
    // right corners at y = -2.2: 0.2 m out
    let r = cls(standing(-2.2 + 1.1485), vec![]);
    assert_eq!(r.drivable_area_compliance.score, 1.0);
    assert!(close(r.drivable_area_compliance.series[0], 0.2, 1e-9));
    // right corners at y = -2.4: 0.4 m out
    let r = cls(standing(-2.4 + 1.1485), vec![]);
    assert_eq!(r.drivable_area_compliance.score, 0.0);
    assert!(close(r.drivable_area_compliance.series[0], 0.4, 1e-9));
    assert_eq!(r.score, 0.0);
}

// ---------------------------------------------------------------------------------------
// Driving direction

/// Stands 5 iterations at rear x = 100, reverses `step` m per iteration for 10 iterations
/// (1 s), then stands 5 more.
fn reversing(step: f64) -> Vec<EgoState> {
    let mut xs = vec![100.0; 6];
    for i in 1..=10 {
        xs.push(100.0 - step * i as f64);
    }
    xs.extend([100.0 - 10.0 * step; 5]);
    at_positions(&xs, 0.0)
}

#[test]
fn driving_backwards_3_m_in_1_s_halves_and_7_m_zeroes() {
    // Window sums are the progress of the last 11 samples (1.1 s), which contain the whole
    // 1 s of reversing: the worst window sum is -3 m (in [2, 6): 0.5) or -7 m (>= 6: 0).
    let r = cls(reversing(0.3), vec![]);
    let worst = r
        .driving_direction_compliance
        .series
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min);
    assert!(close(worst, -3.0, 1e-9), "{worst}");
    assert_eq!(r.driving_direction_compliance.score, 0.5);
    let r = cls(reversing(0.7), vec![]);
    assert_eq!(r.driving_direction_compliance.score, 0.0);
    // Forward driving never counts against the direction.
    let r = cls(drive(21, 20.0, 10.0, 0.0), vec![]);
    assert_eq!(r.driving_direction_compliance.score, 1.0);
    assert!(close(r.driving_direction_compliance.series[20], 11.0, 1e-9));
}

// ---------------------------------------------------------------------------------------
// Time to collision

#[test]
fn stopped_behind_a_standing_vehicle_passes_ttc() {
    // 3 s standing at rear x = 20 (front bumper 24.049) with a standing vehicle whose rear is
    // 10 m ahead (centre 36.299): a stopped ego has infinite TTC.
    let n = 31;
    let r = cls(drive(n, 20.0, 0.0, 0.0), vec![vehicle(n, 36.299, 0.0)]);
    assert!(r
        .time_to_collision_within_bound
        .series
        .iter()
        .all(|t| t.is_infinite()));
    assert_eq!(r.time_to_collision_within_bound.score, 1.0);
    assert_eq!(r.no_ego_at_fault_collisions.score, 1.0);
}

#[test]
fn closing_in_at_10_m_s_from_5_m_fails_ttc() {
    // Front bumper at 24.049, standing vehicle's rear at 29.049 (centre 31.299): projected
    // at 1 m per 0.1 s, the boxes meet after 5 steps (0.5 s, or the next step where rounding
    // keeps them just apart); 2 iterations later 3 m remain (0.3 s).
    let n = 3;
    let r = cls(drive(n, 20.0, 10.0, 0.0), vec![vehicle(n, 31.299, 0.0)]);
    let ttc = &r.time_to_collision_within_bound;
    assert!(close(ttc.series[0], 0.5, 0.1 + 1e-9), "{:?}", ttc.series);
    assert!(close(ttc.series[2], 0.3, 0.1 + 1e-9), "{:?}", ttc.series);
    assert_eq!(ttc.score, 0.0);
    // No contact yet: only the TTC metric fails.
    assert_eq!(r.no_ego_at_fault_collisions.score, 1.0);
}

#[test]
fn ttc_counts_crossing_traffic_only_in_intersections() {
    // Ego at 10 m/s, rear axle at (80, 0); a vehicle centred at (88, 8), 45 deg off the ego's
    // heading (neither ahead, < 30 deg, nor behind, > 150 deg), driving at 10 m/s towards
    // -y. Projected, the vehicle's box (x in [87, 89]) meets the ego's at 0.5 s (its near
    // end at y = 5.75 - 10 t reaches the ego's side 1.1485 at t = 0.46).
    let crossing = |frames: usize| {
        let (info, states) = vehicle(frames, 88.0, 0.0);
        let states = states
            .into_iter()
            .enumerate()
            .map(|(k, s)| AgentState {
                y: 8.0 - k as f64,
                heading: -std::f64::consts::FRAC_PI_2,
                vx: 0.0,
                vy: -10.0,
                ..s
            })
            .collect();
        (info, states)
    };
    let states = drive(2, 80.0, 10.0, 0.0);
    // In lane 0 (all corners in one lane): only tracks ahead count.
    let r = cls(states.clone(), vec![crossing(2)]);
    assert!(r.time_to_collision_within_bound.series[0].is_infinite());
    // In the connector of `connector_map` (x 64..128), which has no intersection polygon:
    // nuPlan reads only the INTERSECTION layer, so crossing tracks still do not count.
    let mut s = scenario(states.clone(), 1);
    s.map = connector_map();
    s.route = vec![0, 1, 2];
    let r = score_samples(&s, &history(states.clone(), vec![crossing(2)])).expect("scored");
    assert!(r.time_to_collision_within_bound.series[0].is_infinite());
    assert_eq!(r.time_to_collision_within_bound.score, 1.0);
    // With an intersection polygon around the connector they do.
    let mut data = connector_map().data().clone();
    data.intersections = vec![Polygon::new(vec![
        [64.0, -2.0],
        [128.0, -2.0],
        [128.0, 2.0],
        [64.0, 2.0],
    ])];
    s.map = Map::new(data).expect("valid map");
    let r = score_samples(&s, &history(states, vec![crossing(2)])).expect("scored");
    let ttc = &r.time_to_collision_within_bound;
    assert!(close(ttc.series[0], 0.5, 1e-9), "{:?}", ttc.series);
    assert_eq!(ttc.score, 0.0);
}

#[test]
fn relative_angle_is_not_clamped() {
    // 10 m straight ahead of a pose heading 0.001 rad: cos * dx/|d| + sin * dy/|d| rounds to
    // 1 + 2^-52, and nuPlan's unclamped `np.arccos` gives NaN (neither ahead nor behind).
    let pose = Pose::new(1.5, 2.5, 0.001);
    let p = [1.5 + 10.0 * 0.001f64.cos(), 2.5 + 10.0 * 0.001f64.sin()];
    let (dx, dy) = (p[0] - pose.x, p[1] - pose.y);
    let norm = (dx * dx + dy * dy).sqrt();
    assert_eq!(
        0.001f64.cos() * (dx / norm) + 0.001f64.sin() * (dy / norm),
        1.0 + f64::EPSILON
    );
    assert!(relative_angle(&pose, p).is_nan());
    // Off the heading it is the plain angle.
    assert!(close(
        relative_angle(&Pose::new(0.0, 0.0, 0.0), [1.0, 1.0]),
        std::f64::consts::FRAC_PI_4,
        1e-15
    ));
}

// ---------------------------------------------------------------------------------------
// Speed limit

#[test]
fn overspeed_by_the_threshold_zeroes_and_half_of_it_halves() {
    // N = 20 iterations, 2 s. 2.23 m/s over the 10 m/s limit at all 21 samples:
    // loss = 21 * 2.23 * 0.1 / (2.23 * 2.0) = 1.05 -> score 0.
    let r = cls(drive(21, 20.0, LIMIT + 2.23, 0.0), vec![]);
    assert_eq!(r.speed_limit_compliance.score, 0.0);
    assert!(close(r.speed_limit_compliance.series[3], 2.23, 1e-9));
    // At the limit at iteration 0, 1.115 m/s over it at the 20 others:
    // loss = 20 * 1.115 * 0.1 / (2.23 * 2.0) = 0.5 -> score 0.5.
    let mut states = drive(21, 20.0, LIMIT + 1.115, 0.0);
    states[0].vx = LIMIT;
    let r = cls(states, vec![]);
    assert_eq!(r.speed_limit_compliance.series[0], 0.0);
    assert!(close(r.speed_limit_compliance.score, 0.5, 1e-9));
    // Under the limit: 1.
    let r = cls(drive(21, 20.0, LIMIT - 1.0, 0.0), vec![]);
    assert_eq!(r.speed_limit_compliance.score, 1.0);
}

// ---------------------------------------------------------------------------------------
// Progress

/// Rear-axle positions `x0, x0 + step, ..., x0 + n step`.
fn positions(x0: f64, step: f64, n: usize) -> Vec<f64> {
    (0..=n).map(|i| x0 + step * i as f64).collect()
}

/// Progress and making-progress scores of `ego` positions against `expert` positions.
fn progress_scores(ego_xs: &[f64], expert_xs: &[f64]) -> (f64, f64, f64) {
    let expert = at_positions(expert_xs, 0.0);
    let ego_states = at_positions(ego_xs, 0.0);
    let s = scenario(expert, ego_xs.len() - 1);
    let r = score_samples(&s, &history(ego_states, vec![])).expect("scored");
    let total = r.ego_progress_along_expert_route.series.iter().sum();
    (
        r.ego_progress_along_expert_route.score,
        r.ego_is_making_progress.score,
        total,
    )
}

#[test]
fn progress_ratio_examples() {
    // Ego = expert across the roadblock boundary (centre x from 247.461 to 267.461,
    // lane 0 into lane 1): ratio 1; the progress crosses the boundary continuously.
    let xs = positions(246.0, 1.0, 20);
    let (ratio, making, total) = progress_scores(&xs, &xs);
    assert_eq!((ratio, making), (1.0, 1.0));
    assert!(close(total, 20.0, 1e-9), "{total}");
    // Ego makes half of the expert's 20 m: 10 / 20.
    let (ratio, making, _) = progress_scores(&positions(20.0, 0.5, 20), &positions(20.0, 1.0, 20));
    assert!(close(ratio, 0.5, 1e-12) && making == 1.0);
    // Ego stands while the expert moves 10 m: max(0, 2) / max(10, 2) = 0.2, just enough.
    // (Centres 21.461..31.461 share one binade, so every difference and the total 10 are exact.)
    let (ratio, making, total) = progress_scores(&[20.0; 21], &positions(20.0, 0.5, 20));
    assert_eq!(total, 0.0);
    assert_eq!((ratio, making), (0.2, 1.0));
    // Ego moves 1 m while the expert moves 20 m: max(1, 2) / 20 = 0.1 < 0.2.
    let (ratio, making, _) = progress_scores(&positions(20.0, 0.05, 20), &positions(20.0, 1.0, 20));
    assert!(close(ratio, 0.1, 1e-12) && making == 0.0);
    // Driving more than 2 m backwards gives 0.
    let (ratio, making, _) = progress_scores(&positions(40.0, -0.5, 20), &positions(20.0, 1.0, 20));
    assert_eq!((ratio, making), (0.0, 0.0));
}

#[test]
fn the_expert_is_one_state_longer_than_the_history() {
    // Log replay of a 20-step run (rear x 20, 21, ..., 40): nuPlan scores the 20 samples
    // before each step (19 m of progress) against the 21 logged states (20 m): 0.95.
    let log = at_positions(&positions(20.0, 1.0, 20), 0.0);
    let s = scenario(log.clone(), 20);
    let r = closed_loop_score(&s, &history(log.clone(), vec![]));
    assert_eq!(r.ego_progress_along_expert_route.series.len(), 20);
    assert!(close(r.ego_progress_along_expert_route.score, 0.95, 1e-12));
    // The same 21 states taken as samples themselves meet a log that ends with them: 1.
    let r = score_samples(&s, &history(log, vec![])).expect("scored");
    assert_eq!(r.ego_progress_along_expert_route.score, 1.0);
}

#[test]
fn the_progress_route_is_the_experts_not_the_scenarios() {
    // The ego stands while the expert moves 10 m in lane 0 (roadblock 0): 0.2, whatever the
    // scenario's route says (gapsim used to walk `scenario.route` and, finding no roadblock
    // of it the expert is in, give 1).
    let expert = at_positions(&positions(20.0, 0.5, 20), 0.0);
    let ego_states = at_positions(&[20.0; 21], 0.0);
    for route in [vec![0, 1], vec![1], vec![]] {
        let mut s = scenario(expert.clone(), 20);
        s.route = route.clone();
        let r = score_samples(&s, &history(ego_states.clone(), vec![])).expect("scored");
        assert_eq!(
            r.ego_progress_along_expert_route.score, 0.2,
            "route {route:?}"
        );
    }
    // An expert in no lane at all: nuPlan's progress computer fails.
    let mut s = scenario(at_positions(&[-100.0; 21], 0.0), 20);
    s.route = vec![0];
    assert_eq!(
        score_samples(&s, &history(ego_states.clone(), vec![])).expect_err("fails"),
        MetricFailure::NoExpertRoute
    );
    // The lenient score of a run gives full progress there.
    assert_eq!(
        closed_loop_score(&s, &history(ego_states, vec![]))
            .ego_progress_along_expert_route
            .score,
        1.0
    );
}

// ---------------------------------------------------------------------------------------
// Comfort

#[test]
fn comfort_passes_at_constant_speed_and_fails_a_hard_brake() {
    let r = cls(drive(31, 20.0, 10.0, 0.0), vec![]);
    assert_eq!(r.ego_is_comfortable.score, 1.0);
    assert!(r.ego_is_comfortable.series.iter().all(|&v| v == 1.0));
    // -5 m/s^2 < -4.05 m/s^2 at every iteration (15 m/s down to 0 over 3 s).
    let r = cls(drive(31, 20.0, 15.0, -5.0), vec![]);
    assert_eq!(r.ego_is_comfortable.score, 0.0);
    assert!(r.ego_is_comfortable.series.iter().all(|&v| v == 0.0));
    // A gentle 1 m/s^2 brake is comfortable.
    let r = cls(drive(31, 20.0, 15.0, -1.0), vec![]);
    assert_eq!(r.ego_is_comfortable.score, 1.0);
}

#[test]
fn comfort_reads_the_yaw_rate_from_the_heading() {
    // Turning at 1.2 rad/s (heading 0.12 rad per step) breaks the 0.95 rad/s bound even though
    // the states' own yaw_rate fields are 0.
    let states: Vec<EgoState> = (0..21)
        .map(|k| EgoState {
            heading: crate::geometry::wrap_angle(0.12 * k as f64),
            ..ego(k, 20.0, 0.0, 0.0, 0.0)
        })
        .collect();
    let r = cls(states, vec![]);
    assert_eq!(r.ego_is_comfortable.score, 0.0);
}

// ---------------------------------------------------------------------------------------
// Combination

#[test]
fn combine_cls_follows_the_formula() {
    assert_eq!(combine_cls([1.0; 4], 1.0, 1.0, 1.0, 1.0), 1.0);
    // (5 * 0.5 + 5 + 4 + 2) / 16 = 13.5 / 16
    assert_eq!(combine_cls([1.0; 4], 0.5, 1.0, 1.0, 1.0), 0.84375);
    // a multiplier of 0.5 halves the weighted average
    assert_eq!(combine_cls([1.0, 0.5, 1.0, 1.0], 1.0, 1.0, 1.0, 1.0), 0.5);
    // (5 + 0 + 4 * 0.5 + 2 * 0) / 16 = 7 / 16
    assert_eq!(combine_cls([1.0; 4], 1.0, 0.0, 0.5, 0.0), 0.4375);
    assert_eq!(combine_cls([1.0, 1.0, 0.0, 1.0], 1.0, 1.0, 1.0, 1.0), 0.0);
}

#[test]
fn a_clean_drive_scores_1() {
    let r = cls(drive(41, 20.0, 8.0, 0.0), vec![]);
    for m in r.metrics() {
        assert_eq!(m.score, 1.0, "{}", m.name);
        assert_eq!(m.series.len(), 41, "{}", m.name);
    }
    assert_eq!(r.score, 1.0);
}

#[test]
fn an_empty_history_does_not_panic() {
    let s = scenario(drive(3, 20.0, 1.0, 0.0), 2);
    let r = closed_loop_score(&s, &SimulationHistory::default());
    assert!(r.metrics().iter().all(|m| m.series.is_empty()));
    assert!(open_loop_score(&s, &SimulationHistory::default())
        .score
        .is_nan());
}

// ---------------------------------------------------------------------------------------
// Savitzky-Golay

fn assert_all_close(got: &[f64], want: &[f64], tol: f64) {
    assert_eq!(got.len(), want.len());
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        assert!(
            (g - w).abs() <= tol * w.abs().max(1.0),
            "index {i}: {g} vs {w}\n{got:?}"
        );
    }
}

#[test]
fn savgol_reproduces_a_quadratic_and_its_derivatives() {
    // q(t) = 3 t^2 - 2 t + 1 at t = 0, 0.1, ..., 0.9: a degree-2 fit is exact.
    let t: Vec<f64> = (0..10).map(|i| i as f64 * 0.1).collect();
    let q: Vec<f64> = t.iter().map(|t| 3.0 * t * t - 2.0 * t + 1.0).collect();
    let dq: Vec<f64> = t.iter().map(|t| 6.0 * t - 2.0).collect();
    assert_all_close(&savgol(&q, 5, 2, 0, 1.0), &q, 1e-12);
    assert_all_close(&savgol(&q, 5, 2, 1, 0.1), &dq, 1e-11);
    assert_all_close(&savgol(&q, 5, 3, 2, 0.1), &[6.0; 10], 1e-9);
    assert_all_close(&savgol(&q, 7, 2, 0, 1.0), &q, 1e-12);
    // Even window (scipy): exact at the 4 + 4 edge samples; the interior outputs 4 and 5
    // are the fit half a sample later, q'(0.45) = 0.7 and q'(0.55) = 1.3.
    let even = [-2.0, -1.4, -0.8, -0.2, 0.7, 1.3, 1.6, 2.2, 2.8, 3.4];
    assert_all_close(&savgol(&q, 8, 2, 1, 0.1), &even, 1e-11);
}

#[test]
fn savgol_matches_scipy() {
    // Reference values from scipy 1.17.1, scipy.signal.savgol_filter(y, ...) (mode "interp").
    let y = [0.0, 1.0, 0.0, 3.0, 2.0, 5.0, 1.0, 7.0, 3.0, 2.0, 8.0, 4.0];
    let smooth8 = [
        0.20833333333333387,
        0.5654761904761907,
        1.0535714285714284,
        1.6726190476190472,
        3.1249999999999987,
        4.031249999999998,
        3.343749999999998,
        4.124999999999997,
        4.285714285714285,
        4.571428571428569,
        4.809523809523807,
        4.9999999999999964,
    ];
    assert_all_close(&savgol(&y, 8, 2, 0, 1.0), &smooth8, 1e-12);
    let d1 = [
        6.0, 6.0, 6.0, 10.0, 4.0, 7.0, 4.0, -4.0, 9.0, -1.0, 9.0, 19.0,
    ];
    assert_all_close(&savgol(&y, 5, 2, 1, 0.1), &d1, 1e-12);
    let d2 = [
        200.0,
        100.0,
        0.0,
        57.14285714285708,
        -142.857142857143,
        100.0,
        -57.142857142857316,
        -57.14285714285734,
        42.857142857142776,
        100.0,
        -550.0,
        -1200.0,
    ];
    assert_all_close(&savgol(&y, 5, 3, 2, 0.1), &d2, 1e-11);
    // window 15 on 12 samples is clamped to 12 (what nuPlan's min(15, n) passes)
    let whole = [
        8.076923076923071,
        7.447552447552442,
        6.818181818181814,
        6.188811188811185,
        5.559440559440556,
        4.930069930069926,
        4.300699300699298,
        3.6713286713286695,
        3.0419580419580403,
        2.412587412587411,
        1.7832167832167822,
        1.1538461538461542,
    ];
    assert_all_close(&savgol(&y, 15, 2, 1, 0.1), &whole, 1e-12);
}

#[test]
fn savgol_matches_scipy_on_a_longer_signal() {
    // y_i = sin(0.3 i) + 0.1 i^1.5, i = 0..20: windows shorter than the signal, so edges and
    // interior both occur. Reference values at selected indices from scipy 1.17.1.
    let y: Vec<f64> = (0..20)
        .map(|i| (0.3 * i as f64).sin() + 0.1 * (i as f64).powf(1.5))
        .collect();
    let picks = [0, 3, 6, 7, 8, 10, 12, 13, 16, 19];
    let check = |got: Vec<f64>, want: [f64; 10]| {
        let got: Vec<f64> = picks.iter().map(|&i| got[i]).collect();
        assert_all_close(&got, &want, 1e-11);
    };
    check(
        savgol(&y, 15, 2, 1, 0.1),
        [
            4.52773073585542,
            3.8501555317507794,
            3.1725803276461377,
            2.9467219262778634,
            2.8514076897747236,
            2.947768910915368,
            3.5816252063102882,
            4.078073479866202,
            5.567418300533696,
            7.0567631212011905,
        ],
    );
    check(
        savgol(&y, 8, 2, 0, 1.0),
        [
            -0.04338935590277018,
            1.3107699884105732,
            2.580136414894313,
            2.8270765289767192,
            3.0322859768221204,
            3.3939046685757277,
            3.8511891515549728,
            4.1763351137000475,
            5.409477474911436,
            7.7333718842324775,
        ],
    );
    check(
        savgol(&y, 5, 3, 2, 0.1),
        [
            9.289701045433759,
            -2.3330030228942675,
            -5.3908468601941095,
            -4.662845921554698,
            -3.216380511020496,
            1.1499422642727026,
            6.021277295550426,
            8.07036988583745,
            10.548372449438006,
            7.776808953503422,
        ],
    );
}

#[test]
fn savgol_degenerate_inputs() {
    assert!(savgol(&[], 5, 2, 0, 1.0).is_empty());
    // a single sample: window 1, degree 0
    assert_eq!(savgol(&[3.0], 5, 2, 0, 1.0), vec![3.0]);
    assert_eq!(savgol(&[3.0], 5, 2, 1, 0.1), vec![0.0]);
    // two samples: a line through both
    assert_all_close(&savgol(&[1.0, 3.0], 8, 2, 1, 0.5), &[4.0, 4.0], 1e-12);
}

// ---------------------------------------------------------------------------------------
// Open loop

/// 2 s of simulation (N = 20) of an expert at 10 m/s, with 8 s of log after it; the planner
/// returns the logged future shifted by `offset` to the left (log replay when 0).
fn open_loop(offset: f64) -> OpenLoopScore {
    let n = 20;
    let expert = drive(n + 81, 20.0, 10.0, 0.0);
    let plans = (0..n)
        .map(|k| {
            let states = expert[k..=k + 80]
                .iter()
                .map(|s| EgoState {
                    y: s.y + offset,
                    ..*s
                })
                .collect();
            Trajectory::new(states).expect("valid plan")
        })
        .collect();
    let s = scenario(expert.clone(), n);
    let h = SimulationHistory {
        plans,
        ..history(expert[..=n].to_vec(), vec![])
    };
    open_loop_score(&s, &h)
}

#[test]
fn open_loop_scores() {
    // The log itself: no error.
    let r = open_loop(0.0);
    assert_eq!(
        (r.ade, r.fde, r.ahe, r.fhe, r.miss),
        (0.0, 0.0, 0.0, 0.0, false)
    );
    assert_eq!(r.score, 1.0);
    // 4 m to the side everywhere: ADE = FDE = 4 (scores 1 - 4/8 = 0.5), headings exact:
    // (0.5 + 0.5 + 2 + 2) / 6 = 5/6; 4 m stays below every miss threshold (6, 8, 16 m).
    let r = open_loop(4.0);
    assert!(close(r.ade, 4.0, 1e-12) && close(r.fde, 4.0, 1e-12));
    assert_eq!((r.ahe, r.fhe, r.miss), (0.0, 0.0, false));
    assert!(close(r.score, 5.0 / 6.0, 1e-12));
    // 7 m misses at the 3 s horizon (7 > 6 m in every frame): score 0.
    let r = open_loop(7.0);
    assert!(r.miss);
    assert_eq!(r.score, 0.0);
}

// ---------------------------------------------------------------------------------------
// Metric conformance cases

/// Writes a `gapsim-metric-case/1` file of the 21-state drive at 8 m/s in lane 0 (the
/// scenario inline, the log one state longer than the 20 ego states) with `edit` applied.
fn write_case(dir: &std::path::Path, edit: impl Fn(&mut serde_json::Value)) -> std::path::PathBuf {
    let log = drive(21, 20.0, 8.0, 0.0);
    let s = scenario(log.clone(), 20);
    let mut v = serde_json::json!({
        "format": case::METRIC_CASE_FORMAT,
        "name": "drive",
        "scenario": s,
        "mode": case::CASE_MODE,
        "first_frame": 0,
        "ego_states": log[..20],
    });
    edit(&mut v);
    let path = dir.join("drive.json");
    std::fs::write(&path, v.to_string()).expect("writable");
    path
}

#[test]
fn a_case_with_an_inline_scenario_scores_against_an_expert_one_state_longer() {
    let dir = tempfile::tempdir().expect("temp dir");
    let c = case::MetricCase::load(&write_case(dir.path(), |_| {})).expect("valid case");
    let r = c.score();
    assert_eq!((r.inputs.ego_states, r.inputs.expert_states), (20, 21));
    // Log replay: 19 of the expert's 20 steps of 0.8 m; everything else passes.
    let progress = r.metrics["ego_progress_along_expert_route"].score;
    assert!(close(progress, 0.95, 1e-12), "{progress}");
    let want = (5.0 * 0.95 + 5.0 + 4.0 + 2.0) / 16.0;
    assert!(close(r.score.expect("scored"), want, 1e-12));
    // The TTC series is written with "inf" for no collision ahead.
    assert!(r.to_json().contains("\"inf\""));
}

#[test]
fn case_errors_name_the_file_and_the_field() {
    let dir = tempfile::tempdir().expect("temp dir");
    let load_err = |edit: &dyn Fn(&mut serde_json::Value)| {
        let path = write_case(dir.path(), edit);
        let e = case::MetricCase::load(&path)
            .expect_err("invalid case")
            .to_string();
        assert!(e.contains("drive.json"), "{e}");
        e
    };
    let e = load_err(&|v| v["extra"] = serde_json::json!(1));
    assert!(e.contains("unknown field `extra`"), "{e}");
    let e = load_err(&|v| v["ego_states"][3]["time_us"] = serde_json::json!(1));
    assert!(e.contains("ego_states[3].time_us"), "{e}");
    let e = load_err(&|v| v["mode"] = serde_json::json!("open_loop"));
    assert!(e.contains("field `mode`"), "{e}");
    let e = load_err(&|v| v["scenario"] = serde_json::json!("missing.json"));
    assert!(
        e.contains("field `scenario`") && e.contains("missing.json"),
        "{e}"
    );
    let e = load_err(&|v| v["first_frame"] = serde_json::json!(5));
    assert!(e.contains("field `ego_states`"), "{e}");
}
