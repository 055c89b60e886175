//! The PlanTF feature builder on a hand-built scenario whose ego-frame values are known in
//! closed form, plus a generated scenario for counts.
//!
//! The scene is designed in a "design" frame and placed in the global frame by a rotation of
//! PHI = 0.3 rad and a UTM-like offset (4000, -3000): ego-frame features do not depend on
//! that placement, so the expected values below are read off the design frame, where the
//! ego's rear axle at frame 40 is (150, 0) with heading 0.
//!
//! Design frame, at frame f (10 Hz, 130 frames):
//! - ego rear axle (110 + f, 0), heading 0.02 (f - 40), body velocity (10, 0), a = 0.5,
//!   yaw rate 0.2 (Pacifica: 5.176 x 2.297 m, centre 1.461 m ahead of the rear axle);
//! - agent 0, vehicle 4.5 x 2.0: (170, 4) + 0.8 (f - 40) (cos 0.1, sin 0.1), heading 0.1,
//!   8 m/s; seen up to frame 100;
//! - agent 1, pedestrian 0.6 x 0.6: (155, -8 + 0.12 (f - 40)), heading pi/2, 1.2 m/s; not seen
//!   at frames 25..=30;
//! - agent 2, bicycle 1.8 x 0.7: (130 + 0.5 (f - 40), 1), heading 0, 5 m/s; seen from frame 35;
//! - agent 3, static object at (152, 3) (a kind the network does not see);
//! - agent 4, vehicle parked at (500, 0) (350 m away: agents have no radius, only the limit);
//! - agent 5, vehicle at (160, -4), gone from frame 38.
//!
//! At frame 40 the distances from the ego's box centre (151.461, 0) are: pedestrian 8.75 m,
//! vehicle 18.97 m, bicycle 21.46 m, parked vehicle 348.5 m.
//!
//! Map (half widths 2 m unless said): lane 0 (0, 0) -> (200, 0), roadblock 0, 15 m/s; lane 1
//! (0, 4) -> (200, 4), roadblock 1, no limit; connector 2 (200, 0) -> (220, 0), roadblock 2,
//! 10 m/s, traffic light 0 (red before frame 45, green after); lane 3 (1000, 0) -> (1100, 0)
//! (far); lane 4 (140, 101) -> (160, 101): its area reaches y = 99 (within 100 m of the ego)
//! but its centre line is outside the +-100 m box (dropped); lane 5 (240, 70) -> (180, 130),
//! half width 1.5: its bounding box comes within 100 m but the lane itself stays 111 m away.
//! Crosswalk: corners c0 (226, -6), c1 (226, 6), c2 (222, 6), c3 (222, -6). Route: [0, 2].

use std::f64::consts::FRAC_PI_2;

use gapsim_env::geometry::{Point, Polygon, Polyline};
use gapsim_env::map::{Lane, LaneKind, Map, MapData, Roadblock, RoadblockKind, TrafficLight};
use gapsim_env::planner::LogReplay;
use gapsim_env::scenario::generate::generate;
use gapsim_env::scenario::{
    AgentKind, AgentState, AgentTrack, LightState, Metadata, Scenario, ScenarioType,
    TrafficLightTrack, SCENARIO_FORMAT,
};
use gapsim_env::sim::{Episode, SimMode};
use gapsim_env::state::EgoState;
use gapsim_planner::features::{
    collate, steering_and_yaw_rate, training_frames, AugmentConfig, Augmenter, FeatureBuilder,
    FeatureConfig, Perturbation, PerturbationMode, SceneFeatures,
};
use gapsim_planner::PlannerError;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

const PHI: f64 = 0.3;
const OFFSET: Point = [4000.0, -3000.0];
const FRAMES: usize = 130;
const WHEEL_BASE: f64 = 3.089;

/// Design frame -> global frame.
fn g(p: Point) -> Point {
    let (s, c) = PHI.sin_cos();
    [
        OFFSET[0] + c * p[0] - s * p[1],
        OFFSET[1] + s * p[0] + c * p[1],
    ]
}

/// Design-frame vector -> global frame.
fn gv(v: Point) -> Point {
    let (s, c) = PHI.sin_cos();
    [c * v[0] - s * v[1], s * v[0] + c * v[1]]
}

fn line(pts: &[Point]) -> Polyline {
    Polyline::new(pts.iter().map(|&p| g(p)).collect())
}

fn lane(
    kind: LaneKind,
    roadblock: u32,
    a: Point,
    b: Point,
    half: f64,
    speed_limit: Option<f64>,
    light: Option<u32>,
) -> Lane {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let len = dx.hypot(dy);
    let n = [-dy / len * half, dx / len * half];
    let off = |p: Point, k: f64| [p[0] + k * n[0], p[1] + k * n[1]];
    Lane {
        traffic_light: light,
        ..Lane::unconnected(
            kind,
            roadblock,
            line(&[a, b]),
            (
                line(&[off(a, 1.0), off(b, 1.0)]),
                line(&[off(a, -1.0), off(b, -1.0)]),
            ),
            2.0 * half,
            speed_limit,
        )
    }
}

fn test_map() -> Map {
    let lanes = vec![
        lane(
            LaneKind::Lane,
            0,
            [0.0, 0.0],
            [200.0, 0.0],
            2.0,
            Some(15.0),
            None,
        ),
        lane(LaneKind::Lane, 1, [0.0, 4.0], [200.0, 4.0], 2.0, None, None),
        lane(
            LaneKind::Connector,
            2,
            [200.0, 0.0],
            [220.0, 0.0],
            2.0,
            Some(10.0),
            Some(0),
        ),
        lane(
            LaneKind::Lane,
            3,
            [1000.0, 0.0],
            [1100.0, 0.0],
            2.0,
            None,
            None,
        ),
        lane(
            LaneKind::Lane,
            4,
            [140.0, 101.0],
            [160.0, 101.0],
            2.0,
            None,
            None,
        ),
        lane(
            LaneKind::Lane,
            5,
            [240.0, 70.0],
            [180.0, 130.0],
            1.5,
            None,
            None,
        ),
    ];
    let roadblocks = (0..lanes.len() as u32)
        .map(|i| Roadblock {
            kind: if i == 2 {
                RoadblockKind::Intersection
            } else {
                RoadblockKind::Road
            },
            lanes: vec![i],
            successors: Vec::new(),
            predecessors: Vec::new(),
        })
        .collect();
    Map::new(MapData {
        lanes,
        roadblocks,
        crosswalks: vec![Polygon::new(vec![
            g([226.0, -6.0]),
            g([226.0, 6.0]),
            g([222.0, 6.0]),
            g([222.0, -6.0]),
        ])],
        traffic_lights: vec![TrafficLight {
            connectors: vec![2],
            position: g([200.0, -3.0]),
        }],
        ..MapData::default()
    })
    .expect("test map is valid")
}

fn ego_at(f: usize) -> EgoState {
    let p = g([110.0 + f as f64, 0.0]);
    EgoState {
        time_us: f as i64 * 100_000,
        x: p[0],
        y: p[1],
        heading: PHI + 0.02 * (f as f64 - 40.0),
        vx: 10.0,
        ax: 0.5,
        yaw_rate: 0.2,
        ..Default::default()
    }
}

/// A track from a design-frame motion: `at(f)` = (position, heading, velocity, seen).
fn track(
    id: u64,
    kind: AgentKind,
    length: f64,
    width: f64,
    at: impl Fn(f64) -> (Point, f64, Point, bool),
) -> AgentTrack {
    AgentTrack {
        id,
        kind,
        length,
        width,
        height: 1.5,
        states: (0..FRAMES)
            .map(|f| {
                let (p, h, v, valid) = at(f as f64);
                let (p, v) = (g(p), gv(v));
                AgentState {
                    x: p[0],
                    y: p[1],
                    heading: h + PHI,
                    vx: v[0],
                    vy: v[1],
                    valid,
                }
            })
            .collect(),
    }
}

fn agents() -> Vec<AgentTrack> {
    let (s, c) = 0.1f64.sin_cos();
    vec![
        track(100, AgentKind::Vehicle, 4.5, 2.0, |f| {
            let d = 0.8 * (f - 40.0);
            (
                [170.0 + d * c, 4.0 + d * s],
                0.1,
                [8.0 * c, 8.0 * s],
                f <= 100.0,
            )
        }),
        track(101, AgentKind::Pedestrian, 0.6, 0.6, |f| {
            (
                [155.0, -8.0 + 0.12 * (f - 40.0)],
                FRAC_PI_2,
                [0.0, 1.2],
                !(25.0..=30.0).contains(&f),
            )
        }),
        track(102, AgentKind::Bicycle, 1.8, 0.7, |f| {
            ([130.0 + 0.5 * (f - 40.0), 1.0], 0.0, [5.0, 0.0], f >= 35.0)
        }),
        track(103, AgentKind::StaticObject, 1.0, 1.0, |_| {
            ([152.0, 3.0], 0.0, [0.0, 0.0], true)
        }),
        track(104, AgentKind::Vehicle, 4.5, 2.0, |_| {
            ([500.0, 0.0], 0.0, [0.0, 0.0], true)
        }),
        track(105, AgentKind::Vehicle, 4.5, 2.0, |f| {
            ([160.0, -4.0], 0.0, [0.0, 0.0], f < 38.0)
        }),
    ]
}

fn scenario_with(agents: Vec<AgentTrack>) -> Scenario {
    let s = Scenario {
        format: SCENARIO_FORMAT.to_owned(),
        name: "features-hand-built".to_owned(),
        scenario_type: None,
        dt_us: 100_000,
        history_frames: 5,
        iterations: 60,
        map: test_map(),
        ego: (0..FRAMES).map(ego_at).collect(),
        ego_size: [5.176, 2.297],
        agents,
        traffic_lights: vec![TrafficLightTrack {
            light: 0,
            states: (0..FRAMES)
                .map(|f| {
                    if f < 45 {
                        LightState::Red
                    } else {
                        LightState::Green
                    }
                })
                .collect(),
        }],
        route: vec![0, 2],
        metadata: Metadata::default(),
    };
    s.validate().expect("hand-built scenario is valid");
    s
}

fn scenario() -> Scenario {
    scenario_with(agents())
}

fn sample(frame: usize) -> SceneFeatures {
    let s = scenario();
    let mut b = FeatureBuilder::new(&s, FeatureConfig::default()).unwrap();
    b.from_log(&s, frame).unwrap()
}

/// The index of the (only) connector among a scene's polygons.
fn connector(x: &SceneFeatures) -> usize {
    x.map_polygon_type
        .iter()
        .position(|&t| t == 1.0)
        .expect("the connector is near")
}

#[track_caller]
fn close(got: f32, want: f64, tol: f64) {
    assert!(
        (got as f64 - want).abs() <= tol,
        "got {got}, want {want} (tolerance {tol})"
    );
}

#[track_caller]
fn close2(got: [f32; 2], want: [f64; 2], tol: f64) {
    assert!(
        (got[0] as f64 - want[0]).abs() <= tol && (got[1] as f64 - want[1]).abs() <= tol,
        "got {got:?}, want {want:?} (tolerance {tol})"
    );
}

/// Wraps to [-pi, pi).
fn wrap(a: f64) -> f64 {
    (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
}

// ---------------------------------------------------------------------------------------
// Agents

#[test]
fn agents_are_the_nearest_seen_ones_sorted_with_known_ego_frame_values() {
    let s = scenario();
    let mut b = FeatureBuilder::new(&s, FeatureConfig::default()).unwrap();
    let x = b.from_log(&s, 40).unwrap();
    x.check().unwrap();
    // ego, pedestrian, vehicle, bicycle, parked vehicle; the static object and the vehicle
    // gone at frame 38 are left out
    assert_eq!((x.agents, x.steps), (5, 21));
    assert_eq!(b.selected_agents(), &[1, 0, 2, 4]);
    assert_eq!(x.agent_category, vec![0.0, 2.0, 1.0, 3.0, 1.0]);
    let cur = 20;

    // ego: rear axle at the origin now; frame 20 + t is t - 20 m behind, heading 0.02 (t - 20)
    close2(x.position(0, cur), [0.0, 0.0], 1e-4);
    close(x.heading(0, cur), 0.0, 1e-6);
    close2(x.position(0, 0), [-20.0, 0.0], 1e-4);
    close(x.heading(0, 0), -0.4, 1e-6);
    // body velocity (10, 0) of frame 30 turned by its relative heading -0.2
    close2(x.velocity(0, 10), [9.800_665_8, -1.986_693_3], 1e-4);
    close2(x.shape(0, 5), [2.297, 5.176], 1e-6);
    assert!((0..21).all(|t| x.valid(0, t)));

    // pedestrian (row 1): (5, -8), heading pi/2, velocity (0, 1.2); frame 20 + t at
    // y = -8 + 0.12 (t - 20); unseen at frames 25..=30 (steps 5..=10): zero-filled
    close2(x.position(1, cur), [5.0, -8.0], 1e-4);
    close(x.heading(1, cur), FRAC_PI_2, 1e-6);
    close2(x.velocity(1, cur), [0.0, 1.2], 1e-5);
    close2(x.shape(1, cur), [0.6, 0.6], 1e-6);
    close2(x.position(1, 0), [5.0, -8.0 - 2.4], 1e-4);
    let seen: Vec<bool> = (0..21).map(|t| x.valid(1, t)).collect();
    let want: Vec<bool> = (0..21).map(|t| !(5..=10).contains(&t)).collect();
    assert_eq!(seen, want);
    for t in 5..=10 {
        assert_eq!(x.position(1, t), [0.0, 0.0]);
        assert_eq!(x.velocity(1, t), [0.0, 0.0]);
        assert_eq!(x.shape(1, t), [0.0, 0.0]);
        assert_eq!(x.heading(1, t), 0.0);
    }

    // vehicle (row 2): (20, 4), heading 0.1, velocity 8 (cos 0.1, sin 0.1) = (7.960, 0.799)
    close2(x.position(2, cur), [20.0, 4.0], 1e-4);
    close(x.heading(2, cur), 0.1, 1e-6);
    close2(x.velocity(2, cur), [7.960_033_3, 0.798_667_3], 1e-5);
    close2(x.shape(2, 3), [2.0, 4.5], 1e-6);

    // bicycle (row 3): (-20, 1), seen from frame 35 (step 15)
    close2(x.position(3, cur), [-20.0, 1.0], 1e-4);
    assert_eq!(
        (0..21).filter(|&t| x.valid(3, t)).collect::<Vec<_>>(),
        (15..21).collect::<Vec<_>>()
    );
    // parked vehicle (row 4): 350 m ahead
    close2(x.position(4, cur), [350.0, 0.0], 1e-3);
}

#[test]
fn current_state_holds_speed_acceleration_and_the_steering_formula() {
    let x = sample(40);
    // the heading grows 0.02 rad per 0.1 s frame: yaw rate 0.2 rad/s from the headings
    let steer = (0.2f64 * WHEEL_BASE / 10.0).atan(); // 0.061 701 6
    assert!((steer - 0.061_701_58).abs() < 1e-7);
    let want = [0.0, 0.0, 0.0, 10.0, 0.5, steer, 0.2];
    for (g, w) in x.current_state.iter().zip(want) {
        close(*g, w, 1e-5);
    }
    let at = |v: f64, heading: f64| EgoState {
        vx: v,
        heading,
        yaw_rate: 7.0, // never read: planTF derives the turn from the headings
        ..Default::default()
    };
    let (prev, cur) = (at(3.0, 1.0), at(3.0, 1.05));
    // 0.05 rad in 0.1 s = 0.5 rad/s; steering atan(0.5 L / 3)
    let (s, r) = steering_and_yaw_rate(&cur, Some(&prev), WHEEL_BASE);
    assert!((r - 0.5).abs() < 1e-12, "{r}");
    assert!(
        (s - (0.5f64 * WHEEL_BASE / 3.0).atan()).abs() < 1e-12,
        "{s}"
    );
    // symmetric in the sign of v; 0 below 0.2 m/s and without a previous state
    assert_eq!(
        steering_and_yaw_rate(&at(-3.0, 1.05), Some(&at(-3.0, 1.0)), WHEEL_BASE).0,
        s
    );
    assert_eq!(
        steering_and_yaw_rate(&at(0.19, 1.05), Some(&at(0.19, 1.0)), WHEEL_BASE),
        (0.0, 0.0)
    );
    assert_eq!(
        steering_and_yaw_rate(&at(-0.19, 1.05), Some(&at(-0.19, 1.0)), WHEEL_BASE),
        (0.0, 0.0)
    );
    assert_eq!(steering_and_yaw_rate(&cur, None, WHEEL_BASE), (0.0, 0.0));
    // across the +-pi seam the heading change is wrapped: +0.04 rad -> 0.4 rad/s
    let (_, r) = steering_and_yaw_rate(
        &at(3.0, -std::f64::consts::PI + 0.01),
        Some(&at(3.0, std::f64::consts::PI - 0.03)),
        WHEEL_BASE,
    );
    assert!((r - 0.4).abs() < 1e-9, "{r}");
    // the yaw rate is clipped to +-0.95, the steering comes from the unclipped 2 rad/s
    let (s, r) = steering_and_yaw_rate(&at(1.0, 0.2), Some(&at(1.0, 0.0)), WHEEL_BASE);
    assert_eq!(r, 0.95);
    assert!((s - (2.0f64 * WHEEL_BASE).atan()).abs() < 1e-12, "{s}");
}

#[test]
fn the_limit_keeps_the_nearest_agents_by_distance_from_the_ego_centre() {
    // Two vehicles on the ego's axis: one 4.3 m ahead of the rear axle (2.839 m from the box
    // centre), one 3.5 m behind it (4.961 m from the centre); then 40 vehicles 10, 11, ...
    // 49 m to the side of the centre.
    let still = |id: u64, p: Point| {
        track(id, AgentKind::Vehicle, 4.0, 1.8, move |_| {
            (p, 0.0, [0.0, 0.0], true)
        })
    };
    let mut tracks = vec![still(0, [146.5, 0.0]), still(1, [154.3, 0.0])];
    tracks.extend((0..40).map(|k| still(10 + k, [151.461, 10.0 + k as f64])));
    let s = scenario_with(tracks);
    let mut b = FeatureBuilder::new(&s, FeatureConfig::default()).unwrap();
    let x = b.from_log(&s, 40).unwrap();
    assert_eq!(x.agents, 33);
    let mut want = vec![1, 0];
    want.extend(2..32);
    assert_eq!(b.selected_agents(), &want[..]);
    close2(x.position(1, 20), [4.3, 0.0], 1e-4);
    close2(x.position(2, 20), [-3.5, 0.0], 1e-4);
    close2(x.position(32, 20), [1.461, 39.0], 1e-4);

    // a smaller limit on the main scene: the pedestrian and the vehicle only
    let s = scenario();
    let config = FeatureConfig {
        max_agents: 2,
        ..FeatureConfig::default()
    };
    let mut b = FeatureBuilder::new(&s, config).unwrap();
    let x = b.from_log(&s, 40).unwrap();
    assert_eq!(x.agents, 3);
    assert_eq!(b.selected_agents(), &[1, 0]);
}

#[test]
fn history_before_the_log_start_is_invalid() {
    let x = sample(5);
    // frames 0..=5 are steps 15..=20
    let ego: Vec<usize> = (0..21).filter(|&t| x.valid(0, t)).collect();
    assert_eq!(ego, (15..21).collect::<Vec<_>>());
    assert_eq!(x.position(0, 3), [0.0, 0.0]);
    // frame 0 is 5 m behind along the design x axis; the ego's heading at frame 5 is -0.7
    // (design), so that is (-5 cos 0.7, -5 sin 0.7) in its frame
    close2(x.position(0, 15), [-3.824_211, -3.221_088], 1e-4);
    close(x.heading(0, 15), -0.1, 1e-6);
    // the pedestrian is seen from frame 0 to 5 as well
    assert_eq!(
        (0..21).filter(|&t| x.valid(1, t)).count(),
        6,
        "pedestrian steps"
    );
}

// ---------------------------------------------------------------------------------------
// Map

#[test]
fn map_polygons_are_selected_ordered_and_transformed() {
    let s = scenario();
    let mut b = FeatureBuilder::new(&s, FeatureConfig::default()).unwrap();
    assert_eq!(b.map_cache().polygons().len(), 7, "6 lanes and a crosswalk");
    let x = b.from_log(&s, 40).unwrap();
    x.check().unwrap();
    // lanes 0, 1, connector 2, crosswalk 0; lane 3 (far), lane 4 (no valid centre point) and
    // lane 5 (only its bounding box is near) are out
    assert_eq!((x.polygons, x.points), (4, 20));
    assert_eq!(x.map_polygon_type, vec![0.0, 0.0, 1.0, 2.0]);
    assert_eq!(x.map_polygon_on_route, vec![true, false, true, false]);
    // connector 2's light is red at frame 40; the others have none (unknown)
    assert_eq!(x.map_polygon_tl_status, vec![3.0, 3.0, 2.0, 3.0]);
    assert_eq!(
        x.map_polygon_has_speed_limit,
        vec![true, false, true, false]
    );
    assert_eq!(x.map_polygon_speed_limit, vec![15.0, 0.0, 10.0, 0.0]);

    // lane 0: 21 points 10 m apart from design x = 0, i.e. ego x = -150 + 10 i; valid where
    // -100 < x < 100: i >= 6
    for i in 0..20 {
        let xi = -150.0 + 10.0 * i as f64;
        close2(x.map_point(0, 0, i), [xi, 0.0], 2e-3);
        close2(x.map_point(0, 1, i), [xi, 2.0], 2e-3);
        close2(x.map_point(0, 2, i), [xi, -2.0], 2e-3);
        assert_eq!(x.map_valid(0, i), i >= 6, "lane 0 point {i}");
        let k = x.point_index(0, 0, i);
        close2(
            [x.map_point_vector[2 * k], x.map_point_vector[2 * k + 1]],
            [10.0, 0.0],
            1e-4,
        );
        close(x.map_point_orientation[k], 0.0, 1e-6);
    }
    let c = x.polygon_center(0);
    close2([c[0], c[1]], [-50.0, 0.0], 2e-3);
    close(c[2], 0.0, 1e-6);
    // lane 1 at y = 4
    close2(x.map_point(1, 0, 7), [-80.0, 4.0], 2e-3);
    // connector: 1 m spacing from ego x = 50, all valid, centre (60, 0)
    close2(x.map_point(2, 0, 19), [69.0, 0.0], 2e-3);
    assert!((0..20).all(|i| x.map_valid(2, i)));
    let c = x.polygon_center(2);
    close2([c[0], c[1]], [60.0, 0.0], 2e-3);
    // crosswalk: right side c3 -> c0 at y = -6, left c2 -> c1 at y = 6, centre their mean;
    // 21 points 0.2 m apart from ego x = 72; centre point 10 at (74, 0), heading 0
    for i in 0..20 {
        let xi = 72.0 + 0.2 * i as f64;
        close2(x.map_point(3, 0, i), [xi, 0.0], 2e-3);
        close2(x.map_point(3, 1, i), [xi, 6.0], 2e-3);
        close2(x.map_point(3, 2, i), [xi, -6.0], 2e-3);
    }
    let c = x.polygon_center(3);
    close2([c[0], c[1]], [74.0, 0.0], 2e-3);
    close(c[2], 0.0, 1e-5);

    // the light turns green at frame 45
    let y = b.from_log(&s, 46).unwrap();
    assert_eq!(y.map_polygon_tl_status[connector(&y)], 0.0);

    // without dropping, lane 4 is kept (after lane 1, by id) with no valid point
    let config = FeatureConfig {
        drop_invalid_polygons: false,
        ..FeatureConfig::default()
    };
    let mut b = FeatureBuilder::new(&s, config).unwrap();
    let z = b.from_log(&s, 40).unwrap();
    assert_eq!(z.polygons, 5);
    assert_eq!(z.map_polygon_type, vec![0.0, 0.0, 0.0, 1.0, 2.0]);
    assert!((0..20).all(|i| !z.map_valid(2, i)));
    close2(z.map_point(2, 0, 0), [-10.0, 101.0], 2e-3);
}

#[test]
fn a_scene_far_from_the_map_has_no_polygon_and_still_collates() {
    let s = scenario();
    let config = FeatureConfig {
        map_radius: 0.0,
        ..FeatureConfig::default()
    };
    let mut b = FeatureBuilder::new(&s, config).unwrap();
    // radius 0: only the lane whose area contains the rear axle, lane 0
    let x = b.from_log(&s, 40).unwrap();
    assert_eq!(x.polygons, 1);
    let mut empty = x.clone();
    empty.polygons = 0;
    for v in [
        &mut empty.map_point_position,
        &mut empty.map_point_vector,
        &mut empty.map_point_orientation,
        &mut empty.map_polygon_center,
        &mut empty.map_polygon_type,
        &mut empty.map_polygon_tl_status,
        &mut empty.map_polygon_speed_limit,
    ] {
        v.clear();
    }
    empty.map_polygon_on_route.clear();
    empty.map_polygon_has_speed_limit.clear();
    empty.map_valid_mask.clear();
    empty.check().unwrap();
    let batch = collate(&[&empty]);
    batch.check_shapes().unwrap();
    assert_eq!(batch.map_polygon_type.size(), vec![1, 1]);
    assert_eq!(batch.map_valid_mask.size(), vec![1, 1, 20]);
    assert!(!bool::try_from(batch.map_valid_mask.any()).unwrap());
}

// ---------------------------------------------------------------------------------------
// Training samples

#[test]
fn log_targets_are_the_logged_future_in_the_ego_frame() {
    let x = sample(40);
    let t = x.target.as_ref().unwrap();
    assert_eq!(t.future_steps, 80);
    assert_eq!((t.target.len(), t.valid.len()), (5 * 80 * 3, 5 * 80));
    for f in 0..80 {
        let k = (f + 1) as f64;
        // ego: rear axle k m ahead, heading 0.02 k
        let (v, ok) = x.target_at(0, f).unwrap();
        assert!(ok);
        close2([v[0], v[1]], [k, 0.0], 1e-4);
        close(v[2], wrap(0.02 * k), 1e-5);
        // pedestrian: 0.12 k m to the left
        let (v, ok) = x.target_at(1, f).unwrap();
        assert!(ok);
        close2([v[0], v[1]], [0.0, 0.12 * k], 1e-4);
        close(v[2], 0.0, 1e-6);
        // vehicle: 0.8 k m along heading 0.1, seen up to frame 100 (future step 60)
        let (v, ok) = x.target_at(2, f).unwrap();
        assert_eq!(ok, f < 60, "vehicle future step {f}");
        if ok {
            let (s, c) = 0.1f64.sin_cos();
            close2([v[0], v[1]], [0.8 * k * c, 0.8 * k * s], 1e-4);
        } else {
            assert_eq!(v, [0.0; 3]);
        }
    }
}

#[test]
fn log_samples_need_a_full_ego_future() {
    let s = scenario();
    let mut b = FeatureBuilder::new(&s, FeatureConfig::default()).unwrap();
    assert_eq!(training_frames(&s, b.config()), 0..50);
    assert!(b.from_log(&s, 49).is_ok());
    for frame in [50, 129, 130, 500] {
        match b.from_log(&s, frame) {
            Err(PlannerError::Scenario { scenario, problem }) => {
                assert_eq!(scenario, "features-hand-built");
                assert!(problem.contains(&format!("frame {frame}")), "{problem}");
            }
            other => panic!("frame {frame}: expected a scenario error, got {other:?}"),
        }
    }
    // a builder of another scenario refuses
    let mut other = scenario();
    other.name = "another".to_owned();
    assert!(matches!(
        b.from_log(&other, 40),
        Err(PlannerError::Scenario { .. })
    ));
}

// ---------------------------------------------------------------------------------------
// Simulation path

#[test]
fn simulation_and_log_paths_give_the_same_features() {
    // Open-loop log replay: the history buffer holds exactly the logged states. Iteration 0
    // is frame 5 (a 6-entry buffer), then the buffer fills up to 22 entries; the light turns
    // green at frame 45.
    let s = scenario();
    let mut b = FeatureBuilder::new(&s, FeatureConfig::default()).unwrap();
    let mut ep = Episode::new();
    ep.reset(&s, SimMode::OpenLoop, 0, None, false).unwrap();
    let mut sim = SceneFeatures::default();
    let mut checked = 0;
    while ep.frame() <= 50 {
        let frame = ep.frame();
        {
            let (input, _) = ep.planner_io(&s);
            assert_eq!(input.frame, frame);
            b.build_into(&input, &mut sim);
        }
        let log = b.log_history(&s, frame);
        assert_eq!(sim, log, "frame {frame}");
        // and the training sample's inputs are the same
        if training_frames(&s, b.config()).contains(&frame) {
            let mut train = b.from_log(&s, frame).unwrap();
            assert!(train.target.take().is_some());
            assert_eq!(sim, train, "frame {frame}");
        }
        checked += 1;
        ep.plan(&s, &mut LogReplay).unwrap();
        ep.advance(&s, s.ego[frame + 1]).unwrap();
    }
    assert_eq!(checked, 46);
    assert!(sim.valid(0, 0) && sim.map_polygon_tl_status[connector(&sim)] == 0.0);
}

// ---------------------------------------------------------------------------------------
// Augmentation

fn augmenter(mode: PerturbationMode, probability: f64) -> Augmenter {
    Augmenter::new(
        AugmentConfig {
            mode,
            probability,
            ..AugmentConfig::default()
        },
        &FeatureConfig::default(),
    )
}

const P: Perturbation = Perturbation {
    dx: 0.8,
    dy: -0.5,
    dyaw: 0.3,
    dv: -0.4,
    da: 0.2,
    dsteering: 0.1,
};

/// A point of the perturbed frame back in the original frame.
fn back(p: [f32; 2], q: &Perturbation) -> [f64; 2] {
    let (s, c) = q.dyaw.sin_cos();
    let (x, y) = (p[0] as f64, p[1] as f64);
    [c * x - s * y + q.dx, s * x + c * y + q.dy]
}

fn back_vector(v: [f32; 2], q: &Perturbation) -> [f64; 2] {
    let (s, c) = q.dyaw.sin_cos();
    let (x, y) = (v[0] as f64, v[1] as f64);
    [c * x - s * y, s * x + c * y]
}

#[test]
fn renormalised_perturbation_leads_back_to_the_expert_future() {
    let orig = sample(40);
    let mut x = orig.clone();
    assert!(augmenter(PerturbationMode::Renormalize, 1.0).apply(&mut x, &P));
    x.check().unwrap();
    let cur = 20;

    // the ego's target seen from the perturbed pose, mapped back by that pose, is the
    // expert's future; its heading + 0.3 is the expert's heading change
    let (t0, t1) = (orig.target.as_ref().unwrap(), x.target.as_ref().unwrap());
    assert_eq!(t0.valid, t1.valid);
    for f in 0..80 {
        let (a, _) = orig.target_at(0, f).unwrap();
        let (b, _) = x.target_at(0, f).unwrap();
        let p = back([b[0], b[1]], &P);
        assert!(
            (p[0] - a[0] as f64).abs() < 1e-4 && (p[1] - a[1] as f64).abs() < 1e-4,
            "future step {f}: {p:?} vs {a:?}"
        );
        assert!(wrap(b[2] as f64 + P.dyaw - a[2] as f64).abs() < 1e-5);
    }
    // first step by hand: R(-0.3) ((1, 0) - (0.8, -0.5)) = (0.338 83, 0.418 56)
    let (b, _) = x.target_at(0, 0).unwrap();
    close2([b[0], b[1]], [0.338_827_4, 0.418_564_2], 1e-5);
    // agent targets (displacements) are rotated only
    for a in 1..x.agents {
        for f in 0..80 {
            let (u, ok) = orig.target_at(a, f).unwrap();
            let (v, _) = x.target_at(a, f).unwrap();
            if ok {
                close2([u[0], u[1]], back_vector([v[0], v[1]], &P), 1e-4);
                close(v[2], u[2] as f64, 1e-6);
            } else {
                assert_eq!(v, [0.0; 3]);
            }
        }
    }

    // agents: every valid step maps back, but the ego's current pose is the perturbed one
    assert_eq!(x.agent_valid_mask, orig.agent_valid_mask);
    for a in 0..x.agents {
        for t in 0..21 {
            if !orig.valid(a, t) {
                assert_eq!(x.position(a, t), [0.0, 0.0]);
                continue;
            }
            if a == 0 && t == cur {
                continue;
            }
            let p = back(x.position(a, t), &P);
            close2(orig.position(a, t), p, 1e-4);
            close2(orig.velocity(a, t), back_vector(x.velocity(a, t), &P), 1e-4);
            close(x.heading(a, t), orig.heading(a, t) as f64 - P.dyaw, 1e-6);
            assert_eq!(x.shape(a, t), orig.shape(a, t));
        }
    }
    assert_eq!(x.position(0, cur), [0.0, 0.0]);
    assert_eq!(x.heading(0, cur), 0.0);
    close2(x.velocity(0, cur), [9.6, 0.0], 1e-5);
    // the pedestrian: (5, -8) seen from (0.8, -0.5, 0.3)
    let (s, c) = 0.3f64.sin_cos();
    close2(
        x.position(1, cur),
        [c * 4.2 + s * -7.5, -s * 4.2 + c * -7.5],
        1e-4,
    );

    // current state: pose 0, v 10 - 0.4, a 0.5 + 0.2, steering + 0.1, yaw rate unchanged
    let steer = (0.2f64 * WHEEL_BASE / 10.0).atan();
    for (g, w) in x
        .current_state
        .iter()
        .zip([0.0, 0.0, 0.0, 9.6, 0.7, steer + 0.1, 0.2])
    {
        close(*g, w, 1e-6);
    }

    // map: points, vectors, orientations, centres map back; validity is recomputed
    assert_eq!(x.polygons, orig.polygons);
    for m in 0..x.polygons {
        for side in 0..3 {
            for i in 0..20 {
                let k = x.point_index(m, side, i);
                close2(
                    orig.map_point(m, side, i),
                    back(x.map_point(m, side, i), &P),
                    2e-3,
                );
                let v = [x.map_point_vector[2 * k], x.map_point_vector[2 * k + 1]];
                let u = [
                    orig.map_point_vector[2 * k],
                    orig.map_point_vector[2 * k + 1],
                ];
                close2(u, back_vector(v, &P), 1e-4);
                close(
                    x.map_point_orientation[k],
                    orig.map_point_orientation[k] as f64 - P.dyaw,
                    1e-6,
                );
            }
        }
        for i in 0..20 {
            let [px, py] = x.map_point(m, 0, i);
            assert_eq!(x.map_valid(m, i), px.abs() < 100.0 && py.abs() < 100.0);
        }
        let (a, b) = (orig.polygon_center(m), x.polygon_center(m));
        close2([a[0], a[1]], back([b[0], b[1]], &P), 2e-3);
        close(b[2], a[2] as f64 - P.dyaw, 1e-6);
    }
    // lane 0 point 5, (-100, 0) before: outside the box; after: (-96.150, 30.266), inside
    assert!(!orig.map_valid(0, 5) && x.map_valid(0, 5));
    close2(x.map_point(0, 0, 5), [-96.150_158, 30.266_105], 2e-3);
    // attributes are untouched
    assert_eq!(x.map_polygon_type, orig.map_polygon_type);
    assert_eq!(x.map_polygon_tl_status, orig.map_polygon_tl_status);
    assert_eq!(x.agent_category, orig.agent_category);

    // the global origin moved to the perturbed pose
    let o = g([150.8, -0.5]);
    assert!((x.origin[0] - o[0]).abs() < 1e-9 && (x.origin[1] - o[1]).abs() < 1e-9);
    assert!((x.origin[2] - (PHI + 0.3)).abs() < 1e-12);
}

#[test]
fn a_perturbed_box_that_collides_is_skipped() {
    let orig = sample(40);
    let aug = augmenter(PerturbationMode::Renormalize, 1.0);
    // moved 7.5 m right and 2 m forward, the ego box (centre (3.461, -7.5), 5.176 x 2.297)
    // covers the pedestrian at (5, -8)
    let hit = Perturbation {
        dx: 2.0,
        dy: -7.5,
        ..Perturbation::default()
    };
    assert!(aug.collides(&orig, &hit));
    let mut x = orig.clone();
    assert!(!aug.apply(&mut x, &hit));
    assert_eq!(x, orig, "a skipped sample is unchanged");
    // 5 m right: the box reaches y = -6.15, the pedestrian's starts at -7.7
    let miss = Perturbation {
        dx: 2.0,
        dy: -5.0,
        ..Perturbation::default()
    };
    assert!(!aug.collides(&orig, &miss));
    assert!(aug.apply(&mut x, &miss));
    assert_ne!(x, orig);
}

#[test]
fn refined_targets_start_at_the_perturbed_state_and_join_the_expert_at_step_n() {
    let orig = sample(40);
    let mut plain = orig.clone();
    assert!(augmenter(PerturbationMode::Renormalize, 1.0).apply(&mut plain, &P));
    let refined_aug = Augmenter::new(
        AugmentConfig {
            probability: 1.0,
            refine_steps: 20,
            ..AugmentConfig::default()
        },
        &FeatureConfig::default(),
    );
    let mut x = orig.clone();
    assert!(refined_aug.apply(&mut x, &P));
    x.check().unwrap();
    let target = |s: &SceneFeatures, f: usize| s.target_at(0, f).unwrap().0;
    // from step 19 (2 s) on, the expert's future as plain re-normalisation gives it
    for f in 19..80 {
        assert_eq!(target(&x, f), target(&plain, f), "future step {f}");
    }
    // the first pose: 0.1 s from the origin at the perturbed speed and acceleration, close
    // to (v 0.1 + a 0.005, 0); plain re-normalisation's is the snap back to the expert
    let v = f64::from(x.current_state[3]);
    let a = f64::from(x.current_state[4]);
    let first = target(&x, 0);
    assert!(
        (f64::from(first[0]) - (0.1 * v + 0.005 * a)).abs() < 0.02,
        "{first:?} at v {v}, a {a}"
    );
    assert!(
        f64::from(first[1]).abs() < 0.02 && f64::from(first[2]).abs() < 0.05,
        "{first:?}"
    );
    let snap = target(&plain, 0);
    assert!(
        f64::from(snap[1]).abs() > 0.3,
        "plain target snaps back: {snap:?}"
    );
    // steps between move on smoothly: no pose-to-pose jump larger than the end's spacing
    let step = |s: &SceneFeatures, f: usize| {
        let (p, q) = (target(s, f), target(s, f + 1));
        f64::from(q[0] - p[0]).hypot(f64::from(q[1] - p[1]))
    };
    let largest = (0..19).map(|f| step(&x, f)).fold(0.0, f64::max);
    assert!(
        largest < 2.0 * step(&x, 19).max(0.1 * v),
        "largest step {largest}"
    );
    // no refinement when the sample was not perturbed
    let mut y = orig.clone();
    assert!(!Augmenter::new(
        AugmentConfig {
            mode: PerturbationMode::Off,
            refine_steps: 20,
            ..AugmentConfig::default()
        },
        &FeatureConfig::default()
    )
    .apply(&mut y, &P));
    assert_eq!(y.target, orig.target);
}

#[test]
fn augmentation_is_drawn_with_its_probability_and_is_deterministic() {
    let orig = sample(40);
    // probability 0 or mode off: never
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for aug in [
        augmenter(PerturbationMode::Renormalize, 0.0),
        augmenter(PerturbationMode::Off, 1.0),
    ] {
        let mut x = orig.clone();
        assert!(aug.augment(&mut x, &mut rng).is_none());
        assert_eq!(x, orig);
    }
    // probability 1: a perturbation within the noise bounds (the scene is roomy: no
    // collision is possible within them), the same for the same seed
    let aug = augmenter(PerturbationMode::Renormalize, 1.0);
    let run = |seed: u64| {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut x = orig.clone();
        let p = aug.augment(&mut x, &mut rng).expect("applied");
        (p, x)
    };
    let (p1, x1) = run(11);
    let (p2, x2) = run(11);
    assert_eq!((p1, &x1), (p2, &x2));
    assert!(p1.dx.abs() <= 1.0 && p1.dy.abs() <= 0.75 && p1.dyaw.abs() <= 0.35);
    assert!(p1.dv.abs() <= 1.0 && p1.da.abs() <= 0.5 && p1.dsteering.abs() <= 0.2);
    assert_ne!(x1, orig);
    // about half of the samples at the default probability
    let aug = augmenter(PerturbationMode::Renormalize, 0.5);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let applied = (0..400)
        .filter(|_| aug.augment(&mut orig.clone(), &mut rng).is_some())
        .count();
    assert!((160..=240).contains(&applied), "{applied} of 400");
}

#[test]
fn perturbation_without_renormalisation_changes_only_the_current_ego_state() {
    let orig = sample(40);
    let mut x = orig.clone();
    assert!(augmenter(PerturbationMode::NoRenormalize, 1.0).apply(&mut x, &P));
    let steer = (0.2f64 * WHEEL_BASE / 10.0).atan();
    for (g, w) in x
        .current_state
        .iter()
        .zip([0.0, 0.0, 0.0, 9.6, 0.7, steer + 0.1, 0.2])
    {
        close(*g, w, 1e-6);
    }
    assert_eq!(x.position(0, 20), [0.8, -0.5]);
    assert_eq!(x.heading(0, 20), 0.3);
    // everything else, targets included, is as before
    let mut y = x.clone();
    y.current_state = orig.current_state;
    let k = y.at(0, 20);
    y.agent_position[2 * k] = 0.0;
    y.agent_position[2 * k + 1] = 0.0;
    y.agent_heading[k] = orig.agent_heading[k];
    assert_eq!(y, orig);
}

// ---------------------------------------------------------------------------------------
// Collation

#[test]
fn collate_pads_agents_and_polygons_with_zeros() {
    let s = scenario();
    let mut b = FeatureBuilder::new(&s, FeatureConfig::default()).unwrap();
    let big = b.from_log(&s, 40).unwrap(); // A 5, M 4
    let mut b2 = FeatureBuilder::new(
        &s,
        FeatureConfig {
            max_agents: 1,
            map_radius: 0.0,
            ..FeatureConfig::default()
        },
    )
    .unwrap();
    let small = b2.from_log(&s, 40).unwrap(); // A 2 (the pedestrian), M 1 (lane 0)
    assert_eq!((small.agents, small.polygons), (2, 1));
    let batch = collate(&[&small, &big]);
    batch.check_shapes().unwrap();
    assert_eq!(batch.agent_position.size(), vec![2, 5, 21, 2]);
    assert_eq!(batch.map_point_position.size(), vec![2, 4, 3, 20, 2]);
    assert_eq!(batch.current_state.size(), vec![2, 7]);
    let targets = batch.target.as_ref().expect("both scenes have targets");
    assert_eq!(targets.target.size(), vec![2, 5, 80, 3]);
    assert_eq!(targets.valid.size(), vec![2, 5, 80]);

    let to_f32 = |t: &tch::Tensor| -> Vec<f32> { Vec::<f32>::try_from(t.flatten(0, -1)).unwrap() };
    let to_bool =
        |t: &tch::Tensor| -> Vec<bool> { Vec::<bool>::try_from(t.flatten(0, -1)).unwrap() };
    // scene 0: its 2 agents then 3 zero rows; scene 1 as built
    let pos = to_f32(&batch.agent_position);
    let per = 5 * 21 * 2;
    assert_eq!(
        &pos[..small.agent_position.len()],
        &small.agent_position[..]
    );
    assert!(pos[small.agent_position.len()..per]
        .iter()
        .all(|&v| v == 0.0));
    assert_eq!(&pos[per..], &big.agent_position[..]);
    let cat = to_f32(&batch.agent_category);
    assert_eq!(cat, vec![0.0, 2.0, 0.0, 0.0, 0.0, 0.0, 2.0, 1.0, 3.0, 1.0]);
    let valid = to_bool(&batch.agent_valid_mask);
    assert!(valid[2 * 21..5 * 21].iter().all(|&v| !v));
    assert_eq!(&valid[5 * 21..], &big.agent_valid_mask[..]);
    // polygons: scene 0 has lane 0 then 3 padding rows (type 0, tl 0, no limit, no point)
    assert_eq!(
        to_f32(&batch.map_polygon_type),
        vec![0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 2.0]
    );
    assert_eq!(
        to_f32(&batch.map_polygon_tl_status),
        vec![3.0, 0.0, 0.0, 0.0, 3.0, 3.0, 2.0, 3.0]
    );
    assert_eq!(
        to_bool(&batch.map_polygon_on_route),
        vec![true, false, false, false, true, false, true, false]
    );
    let mask = to_bool(&batch.map_valid_mask);
    assert_eq!(&mask[..20], &small.map_valid_mask[..]);
    assert!(mask[20..80].iter().all(|&v| !v));
    assert_eq!(&mask[80..], &big.map_valid_mask[..]);
    let pts = to_f32(&batch.map_point_position);
    let per = 4 * 3 * 20 * 2;
    assert!(pts[120..per].iter().all(|&v| v == 0.0));
    assert_eq!(&pts[per..], &big.map_point_position[..]);
    let cs = to_f32(&batch.current_state);
    assert_eq!(&cs[7..], &big.current_state[..]);
    // targets: padded agents' futures are zero and invalid
    let tv = to_bool(&targets.valid);
    assert!(tv[2 * 80..5 * 80].iter().all(|&v| !v));
    assert_eq!(
        &to_f32(&targets.target)[5 * 80 * 3..],
        &big.target.as_ref().unwrap().target[..]
    );

    // no targets when a scene has none
    let mut no_target = big.clone();
    no_target.target = None;
    assert!(collate(&[&big, &no_target]).target.is_none());
}

// ---------------------------------------------------------------------------------------
// Configuration

#[test]
fn feature_config_defaults_serde_and_validation() {
    let c = FeatureConfig::default();
    assert_eq!(
        (
            c.max_agents,
            c.history_steps,
            c.future_steps,
            c.points_per_side
        ),
        (32, 21, 80, 20)
    );
    assert_eq!((c.map_radius, c.valid_box), (100.0, 100.0));
    let json = serde_json::to_string(&c).unwrap();
    assert_eq!(serde_json::from_str::<FeatureConfig>(&json).unwrap(), c);
    let partial: FeatureConfig = serde_json::from_str(r#"{"max_agents": 8}"#).unwrap();
    assert_eq!(partial.max_agents, 8);
    assert_eq!(partial.history_steps, 21);
    assert!(serde_json::from_str::<FeatureConfig>(r#"{"max_agent": 8}"#).is_err());
    let bad = FeatureConfig {
        points_per_side: 1,
        ..FeatureConfig::default()
    };
    assert!(matches!(
        FeatureBuilder::new(&scenario(), bad),
        Err(PlannerError::Config {
            field: "points_per_side",
            ..
        })
    ));
    let a = AugmentConfig::default();
    assert_eq!(a.mode, PerturbationMode::Renormalize);
    assert_eq!(a.probability, 0.5);
    let json = serde_json::to_string(&a).unwrap();
    assert!(json.contains("\"renormalize\""), "{json}");
    assert_eq!(serde_json::from_str::<AugmentConfig>(&json).unwrap(), a);
}

// ---------------------------------------------------------------------------------------
// A generated scenario

#[test]
fn generated_scenario_features_stay_within_their_bounds() {
    let s = generate(ScenarioType::StartingLeftTurn, 7).expect("generated scenario");
    let config = FeatureConfig::default();
    let mut b = FeatureBuilder::new(&s, config.clone()).unwrap();
    let mut ep = Episode::new();
    ep.reset(&s, SimMode::OpenLoop, 0, None, false).unwrap();
    let mut x = SceneFeatures::default();
    let mut steps = 0;
    let mut max_polygons = 0;
    let aug = augmenter(PerturbationMode::Renormalize, 1.0);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    while !ep.is_over() {
        let frame = ep.frame();
        {
            let (input, _) = ep.planner_io(&s);
            b.build_into(&input, &mut x);
        }
        x.check().unwrap();
        assert!(x.agents >= 1 && x.agents <= 33);
        assert!(x.polygons >= 1, "frame {frame}: no polygon near the ego");
        max_polygons = max_polygons.max(x.polygons);
        for m in 0..x.polygons {
            assert!(
                (0..20).any(|i| x.map_valid(m, i)),
                "polygon {m} has no valid point"
            );
            for i in 0..20 {
                let [px, py] = x.map_point(m, 0, i);
                assert_eq!(x.map_valid(m, i), px.abs() < 100.0 && py.abs() < 100.0);
            }
        }
        // the ego is always present and at the origin now
        assert!((0..21).all(|t| x.valid(0, t)));
        assert_eq!(x.position(0, 20), [0.0, 0.0]);
        // a training sample at a usable frame augments consistently
        if training_frames(&s, &config).contains(&frame) && frame.is_multiple_of(10) {
            let mut y = b.from_log(&s, frame).unwrap();
            let before = y.clone();
            if let Some(p) = aug.augment(&mut y, &mut rng) {
                for f in 0..80 {
                    let (a, _) = before.target_at(0, f).unwrap();
                    let (c, _) = y.target_at(0, f).unwrap();
                    close2([a[0], a[1]], back([c[0], c[1]], &p), 1e-3);
                }
            }
        }
        ep.plan(&s, &mut LogReplay).unwrap();
        ep.advance(&s, s.ego[frame + 1]).unwrap();
        steps += 1;
    }
    assert_eq!(steps, s.iterations);
    assert!(
        max_polygons >= 4,
        "a junction scenario has several polygons near the ego"
    );
}

/// PlanTF's features are 10 Hz: a scenario at another rate is refused when its builder is
/// made, with a message that says so, not featurised with the wrong time scale.
#[test]
fn a_scenario_that_is_not_10_hz_is_refused() {
    let mut s = generate(ScenarioType::FollowingLaneWithLead, 3).unwrap();
    s.dt_us = 50_000;
    for (k, e) in s.ego.iter_mut().enumerate() {
        e.time_us = k as i64 * 50_000;
    }
    let e = FeatureBuilder::new(&s, FeatureConfig::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("20.00 Hz") && e.contains("10 Hz"), "{e}");
    assert!(matches!(
        FeatureBuilder::new(&s, FeatureConfig::default()),
        Err(PlannerError::Scenario { .. })
    ));
}
