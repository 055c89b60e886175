//! One test per scenario type: a generated scenario meets its type's criteria (spec section
//! 9), checked with the tagger and with an independent look at the raw log numbers.

use gapsim_env::geometry::{OrientedBox, Pose};
use gapsim_env::map::LaneKind;
use gapsim_env::scenario::generate::{ego_box, generate};
use gapsim_env::scenario::tag;
use gapsim_env::scenario::{AgentKind, Scenario, ScenarioType};

fn scenario(t: ScenarioType) -> Scenario {
    let s = generate(t, 42).unwrap_or_else(|e| panic!("{e}"));
    assert!(tag::matches(&s, t), "{}: tagger disagrees", t.name());
    s
}

fn window(s: &Scenario) -> Vec<usize> {
    tag::event_window(s).collect()
}

fn agent_box(s: &Scenario, i: usize, f: usize) -> OrientedBox {
    let a = &s.agents[i];
    let st = a.states[f];
    OrientedBox::new(Pose::new(st.x, st.y, st.heading), a.length, a.width)
}

fn vehicles_near(s: &Scenario, f: usize, gap: f64) -> usize {
    let eb = ego_box(&s.ego[f]);
    (0..s.agents.len())
        .filter(|&i| {
            s.agents[i].kind == AgentKind::Vehicle && tag::box_gap(&eb, &agent_box(s, i, f)) <= gap
        })
        .count()
}

#[test]
fn high_magnitude_speed() {
    let s = scenario(ScenarioType::HighMagnitudeSpeed);
    let w = window(&s);
    let mean = w.iter().map(|&f| s.ego[f].vx).sum::<f64>() / w.len() as f64;
    assert!(mean > 9.0, "{mean}");
}

#[test]
fn low_magnitude_speed() {
    let s = scenario(ScenarioType::LowMagnitudeSpeed);
    let slow = window(&s)
        .iter()
        .filter(|&&f| (0.3..=1.2).contains(&s.ego[f].vx))
        .count();
    assert!(slow >= 10, "{slow} frames in [0.3, 1.2] m/s");
}

#[test]
fn high_lateral_acceleration() {
    let s = scenario(ScenarioType::HighLateralAcceleration);
    let peak = window(&s)
        .iter()
        .map(|&f| (s.ego[f].vx * s.ego[f].yaw_rate).abs())
        .fold(0.0, f64::max);
    assert!((1.5..=3.0).contains(&peak), "{peak}");
    // not turning at an intersection: the map has no connectors at all
    assert!(s.map.lanes.iter().all(|l| l.kind == LaneKind::Lane));
}

#[test]
fn changing_lane() {
    let s = scenario(ScenarioType::ChangingLane);
    // At the start the ego is on lane L0; 10 s later it is more than 2.5 m from the chain of
    // L0 and its successors: it left its lane.
    let f0 = s.history_frames;
    let at = |f: usize| {
        let c = s.ego[f].center(1.461);
        [c.x, c.y]
    };
    let l0 = s
        .map
        .lanes_containing(at(f0))
        .next()
        .expect("ego on a lane");
    let mut chain = vec![l0];
    while let Some(&next) = s.map.lane(*chain.last().unwrap()).successors.first() {
        chain.push(next);
    }
    let p = at(f0 + 100);
    let d = chain
        .iter()
        .map(|&l| s.map.lane(l).baseline.project(p).distance)
        .fold(f64::INFINITY, f64::min);
    assert!(d > 2.5, "{d} m from the start lane's chain");
}

fn heading_change(s: &Scenario) -> f64 {
    let f0 = s.history_frames;
    gapsim_env::geometry::wrap_angle(s.ego[f0 + 100].heading - s.ego[f0].heading)
}

#[test]
fn starting_left_turn() {
    let s = scenario(ScenarioType::StartingLeftTurn);
    assert!(heading_change(&s) > 1.0, "{}", heading_change(&s));
}

#[test]
fn starting_right_turn() {
    let s = scenario(ScenarioType::StartingRightTurn);
    assert!(heading_change(&s) < -1.0, "{}", heading_change(&s));
}

#[test]
fn starting_straight_traffic_light_intersection_traversal() {
    let s = scenario(ScenarioType::StartingStraightTrafficLightIntersectionTraversal);
    assert!(heading_change(&s).abs() < 0.3);
    assert!(!s.traffic_lights.is_empty());
    // starts from (near) standstill and then drives off
    let f0 = s.history_frames;
    assert!(s.ego[f0].vx < 3.0 && s.ego[f0 + 100].vx > 3.0);
}

#[test]
fn stopping_with_lead() {
    let s = scenario(ScenarioType::StoppingWithLead);
    let ok = window(&s)
        .iter()
        .any(|&f| s.ego[f].ax < -0.5 && vehicles_near(&s, f, 6.0) >= 1);
    assert!(ok);
}

#[test]
fn following_lane_with_lead() {
    let s = scenario(ScenarioType::FollowingLaneWithLead);
    let ok = window(&s)
        .iter()
        .filter(|&&f| s.ego[f].vx > 3.5 && vehicles_near(&s, f, 7.5) >= 1)
        .count();
    assert!(ok >= 10, "{ok}");
}

#[test]
fn near_multiple_vehicles() {
    let s = scenario(ScenarioType::NearMultipleVehicles);
    let best = window(&s)
        .iter()
        .filter(|&&f| s.ego[f].vx > 6.0)
        .map(|&f| vehicles_near(&s, f, 8.0))
        .max()
        .unwrap_or(0);
    assert!(best > 6, "{best}");
}

#[test]
fn traversing_pickup_dropoff() {
    let s = scenario(ScenarioType::TraversingPickupDropoff);
    let areas: Vec<_> = s
        .map
        .drivable
        .iter()
        .filter(|a| a.kind == gapsim_env::map::AreaKind::PickupDropoff)
        .collect();
    assert!(!areas.is_empty());
    let inside = window(&s).iter().any(|&f| {
        ego_box(&s.ego[f])
            .corners()
            .iter()
            .any(|&c| areas.iter().any(|a| a.polygon.contains(c)))
    });
    assert!(inside);
}

#[test]
fn behind_long_vehicle() {
    let s = scenario(ScenarioType::BehindLongVehicle);
    assert!(s.agents.iter().any(|a| a.length > 8.0));
}

#[test]
fn waiting_for_pedestrian_to_cross() {
    let s = scenario(ScenarioType::WaitingForPedestrianToCross);
    assert!(!s.map.crosswalks.is_empty());
    let ped = s
        .agents
        .iter()
        .position(|a| a.kind == AgentKind::Pedestrian)
        .expect("a pedestrian");
    let close = window(&s).iter().any(|&f| {
        s.ego[f].vx < 3.0 && tag::box_gap(&ego_box(&s.ego[f]), &agent_box(&s, ped, f)) <= 8.0
    });
    assert!(close);
}

#[test]
fn stationary_in_traffic() {
    let s = scenario(ScenarioType::StationaryInTraffic);
    let ok = window(&s)
        .iter()
        .any(|&f| s.ego[f].vx.abs() < 0.1 && vehicles_near(&s, f, 8.0) > 6);
    assert!(ok);
}
