//! Scenario-type criteria of the nuPlan challenge (spec section 9), measured on a log.
//!
//! nuPlan's scenario window starts 3 s before the tagged event, so the event is looked for
//! around iteration 30 (frames `history + 20 ..= history + 45`, 2.0-4.5 s into the
//! simulated part). Distances between ego and agents are gaps between their boxes.
//! The thresholds are the spec's; where the spec names a quality without a number, the
//! number used here is given in the doc comment of [`matches`].

use super::generate::layout::Turn;
use crate::geometry::{wrap_angle, OrientedBox, Polygon, Pose};
use crate::map::{AreaKind, LaneKind};
use crate::scenario::{AgentKind, LightState, Scenario, ScenarioType};
use crate::state::EgoState;
use crate::vehicle::VehicleParameters;

/// Gap between two boxes (0 when they touch or overlap), from their corners.
pub fn box_gap(a: &OrientedBox, b: &OrientedBox) -> f64 {
    if a.intersects(b) {
        return 0.0;
    }
    let (pa, pb) = (a.polygon(), b.polygon());
    let d1 = b
        .corners()
        .iter()
        .map(|&c| pa.boundary_distance(c))
        .fold(f64::INFINITY, f64::min);
    let d2 = a
        .corners()
        .iter()
        .map(|&c| pb.boundary_distance(c))
        .fold(f64::INFINITY, f64::min);
    d1.min(d2)
}

fn ego_box(s: &Scenario, e: &EgoState) -> OrientedBox {
    let d = VehicleParameters::pacifica().rear_axle_to_center;
    OrientedBox::new(e.center(d), s.ego_size[0], s.ego_size[1])
}

/// (box, speed, kind, length) of every valid agent at `frame`.
fn agents_at(
    s: &Scenario,
    frame: usize,
) -> impl Iterator<Item = (OrientedBox, f64, AgentKind, f64)> + '_ {
    s.agents.iter().filter_map(move |a| {
        let st = a.states[frame];
        st.valid.then(|| {
            (
                OrientedBox::new(Pose::new(st.x, st.y, st.heading), a.length, a.width),
                st.vx.hypot(st.vy),
                a.kind,
                a.length,
            )
        })
    })
}

/// The lead vehicle: the nearest vehicle ahead within 30 deg of the ego heading and 1.5 m
/// laterally; (gap, its speed, its length).
fn lead(s: &Scenario, frame: usize) -> Option<(f64, f64, f64)> {
    let e = s.ego[frame];
    let eb = ego_box(s, &e);
    agents_at(s, frame)
        .filter(|(b, _, k, _)| {
            *k == AgentKind::Vehicle && {
                let (lx, ly) = eb.center.to_local(b.center.x, b.center.y);
                lx > 0.0 && ly.abs() < 1.5 && wrap_angle(b.center.heading - e.heading).abs() < 0.52
            }
        })
        .map(|(b, v, _, len)| (box_gap(&eb, &b), v, len))
        .min_by(|a, b| a.0.total_cmp(&b.0))
}

fn vehicles_within(s: &Scenario, frame: usize, dist: f64, moving: bool) -> usize {
    let eb = ego_box(s, &s.ego[frame]);
    agents_at(s, frame)
        .filter(|(b, v, k, _)| {
            *k == AgentKind::Vehicle && (!moving || *v > 0.5) && box_gap(&eb, b) <= dist
        })
        .count()
}

/// The ego's lane at a frame (the containing lane whose heading matches best).
fn ego_lane(s: &Scenario, frame: usize) -> Option<u32> {
    let e = s.ego[frame];
    let c = e.center(VehicleParameters::pacifica().rear_axle_to_center);
    s.map.lanes_containing([c.x, c.y]).min_by(|&a, &b| {
        let ha = wrap_angle(s.map.lane(a).baseline.project([c.x, c.y]).heading - e.heading).abs();
        let hb = wrap_angle(s.map.lane(b).baseline.project([c.x, c.y]).heading - e.heading).abs();
        ha.total_cmp(&hb)
    })
}

/// The first scenario type (in nuPlan's order) whose criteria the log meets, if any: how
/// imported logs get their tag.
pub fn classify(s: &Scenario) -> Option<ScenarioType> {
    ScenarioType::ALL.into_iter().find(|&t| matches(s, t))
}

/// The frames where the event is looked for.
pub fn event_window(s: &Scenario) -> std::ops::RangeInclusive<usize> {
    let last = s.frames().saturating_sub(1);
    (s.history_frames + 20).min(last)..=(s.history_frames + 45).min(last)
}

/// Whether the scenario's log meets the criteria of `t` in the event window:
/// - high_magnitude_speed: speed > 9 m/s and |accel| < 1 m/s^2 for 1 s;
/// - low_magnitude_speed: speed in [0.3, 1.2] m/s for 1 s;
/// - high_lateral_acceleration: |v yaw rate| in [1.5, 3] m/s^2 with |yaw rate| > 0.1 rad/s,
///   on an ordinary lane (not turning at an intersection);
/// - changing_lane: the ego's lane becomes a left or right neighbour of the lane it had;
/// - starting_left_turn / starting_right_turn: the ego's centre enters an intersection
///   connector from a lane, and its heading then changes by more than 45 deg that way
///   within 8 s;
/// - starting_straight_traffic_light_intersection_traversal: likewise with a heading change
///   under 22.5 deg, the connector controlled by a traffic light, and the ego below 3 m/s
///   within the 3 s before;
/// - stopping_with_lead: accel < -0.5 m/s^2 with a lead within 6 m;
/// - following_lane_with_lead: ego and lead > 3.5 m/s, lead within 7.5 m, for 1 s;
/// - near_multiple_vehicles: > 6 moving vehicles within 8 m, ego > 6 m/s;
/// - traversing_pickup_dropoff: the ego box overlaps a pick-up / drop-off area;
/// - behind_long_vehicle: a lead longer than 8 m, 3-10 m ahead, for 1 s;
/// - waiting_for_pedestrian_to_cross: a pedestrian within 8 m, not yet on a crosswalk but
///   within 3 m of one, while the ego is below 3 m/s;
/// - stationary_in_traffic: ego speed < 0.1 m/s with > 6 vehicles within 8 m.
pub fn matches(s: &Scenario, t: ScenarioType) -> bool {
    let w = event_window(s);
    let frames: Vec<usize> = w.clone().filter(|&f| f < s.frames()).collect();
    let speed = |f: usize| s.ego[f].vx;
    let hold = |pred: &dyn Fn(usize) -> bool| {
        // true for 10 consecutive frames somewhere in the window
        frames.windows(10).any(|win| win.iter().all(|&f| pred(f)))
    };
    use ScenarioType as T;
    match t {
        T::HighMagnitudeSpeed => hold(&|f| speed(f) > 9.0 && s.ego[f].ax.abs() < 1.0),
        T::LowMagnitudeSpeed => hold(&|f| (0.3..=1.2).contains(&speed(f))),
        T::HighLateralAcceleration => frames.iter().any(|&f| {
            let e = s.ego[f];
            let lat = (e.vx * e.yaw_rate).abs();
            (1.5..=3.0).contains(&lat)
                && e.yaw_rate.abs() > 0.1
                && ego_lane(s, f).is_some_and(|l| s.map.lane(l).kind == LaneKind::Lane)
        }),
        T::ChangingLane => {
            frames
                .windows(2)
                .any(|p| match (ego_lane(s, p[0]), ego_lane(s, p[1])) {
                    (Some(a), Some(b)) if a != b => {
                        let la = s.map.lane(a);
                        la.left_neighbor == Some(b) || la.right_neighbor == Some(b)
                    }
                    _ => false,
                })
        }
        T::StartingLeftTurn
        | T::StartingRightTurn
        | T::StartingStraightTrafficLightIntersectionTraversal => {
            let want = Turn::of_scenario_type(t).unwrap_or(Turn::Straight);
            frames.windows(2).any(|p| {
                // the ego's centre moves from an ordinary lane into a connector ...
                let in_connector = |f: usize| {
                    let c = s.ego[f].center(VehicleParameters::pacifica().rear_axle_to_center);
                    s.map
                        .lanes_containing([c.x, c.y])
                        .find(|&l| s.map.lane(l).kind == LaneKind::Connector)
                };
                let Some(conn) = in_connector(p[1]) else {
                    return false;
                };
                if in_connector(p[0]).is_some() {
                    return false;
                }
                // ... and turns by the connector's heading change over the next 8 s
                let last = (p[1] + 80).min(s.frames() - 1);
                let dh = wrap_angle(s.ego[last].heading - s.ego[p[1]].heading);
                let turn = if dh > std::f64::consts::FRAC_PI_4 {
                    Turn::Left
                } else if dh < -std::f64::consts::FRAC_PI_4 {
                    Turn::Right
                } else if dh.abs() < std::f64::consts::FRAC_PI_8 {
                    Turn::Straight
                } else {
                    return false;
                };
                if turn != want {
                    return false;
                }
                if want != Turn::Straight {
                    return true;
                }
                let lane = s.map.lane(conn);
                let controlled = lane.traffic_light.is_some_and(|tl| {
                    s.traffic_lights
                        .iter()
                        .any(|tr| tr.light == tl && tr.states[p[1]] != LightState::Unknown)
                });
                let started = (p[1].saturating_sub(30)..p[1]).any(|f| speed(f) < 3.0);
                controlled && started
            })
        }
        T::StoppingWithLead => frames
            .iter()
            .any(|&f| s.ego[f].ax < -0.5 && lead(s, f).is_some_and(|(g, _, _)| g <= 6.0)),
        T::FollowingLaneWithLead => {
            hold(&|f| speed(f) > 3.5 && lead(s, f).is_some_and(|(g, v, _)| g <= 7.5 && v > 3.5))
        }
        T::NearMultipleVehicles => frames
            .iter()
            .any(|&f| speed(f) > 6.0 && vehicles_within(s, f, 8.0, true) > 6),
        T::TraversingPickupDropoff => frames.iter().any(|&f| {
            let eb = ego_box(s, &s.ego[f]).polygon();
            s.map
                .drivable
                .iter()
                .any(|a| a.kind == AreaKind::PickupDropoff && overlaps(&eb, &a.polygon))
        }),
        T::BehindLongVehicle => {
            hold(&|f| lead(s, f).is_some_and(|(g, _, len)| len > 8.0 && (3.0..=10.0).contains(&g)))
        }
        T::WaitingForPedestrianToCross => frames.iter().any(|&f| {
            if speed(f) >= 3.0 {
                return false;
            }
            let eb = ego_box(s, &s.ego[f]);
            agents_at(s, f).any(|(b, _, k, _)| {
                k == AgentKind::Pedestrian && box_gap(&eb, &b) <= 8.0 && {
                    let p = [b.center.x, b.center.y];
                    let near = s
                        .map
                        .crosswalks
                        .iter()
                        .map(|c| c.signed_distance(p))
                        .fold(f64::INFINITY, f64::min);
                    near > 0.0 && near <= 3.0
                }
            })
        }),
        T::StationaryInTraffic => frames
            .iter()
            .any(|&f| speed(f).abs() < 0.1 && vehicles_within(s, f, 8.0, false) > 6),
    }
}

fn overlaps(a: &Polygon, b: &Polygon) -> bool {
    a.vertices.iter().any(|&p| b.contains(p)) || b.vertices.iter().any(|&p| a.contains(p))
}
