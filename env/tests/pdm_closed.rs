//! PDM-Closed: stops behind a stopping lead and at a red light, steers around a partially
//! blocking static object, and keeps to the drivable area.

use gapsim_env::dynamics::{ActuatorConfig, VehicleModel};
use gapsim_env::geometry::{OrientedBox, Pose};
use gapsim_env::map::LaneKind;
use gapsim_env::planner::PdmClosed;
use gapsim_env::scenario::generate::{ego_box, generate};
use gapsim_env::scenario::{LightState, Scenario, ScenarioType};
use gapsim_env::sim::{simulate, SimMode, SimulationHistory};
use gapsim_env::tracker::ControllerKind;

fn run(s: &Scenario) -> SimulationHistory {
    let mut c = ControllerKind::Lqr
        .build(VehicleModel::default(), ActuatorConfig::default())
        .unwrap();
    simulate(
        s,
        &mut PdmClosed::default(),
        c.as_mut(),
        SimMode::ClosedLoopNonReactive,
    )
    .unwrap()
}

fn contacts(h: &SimulationHistory) -> usize {
    let mut n = 0;
    for (k, e) in h.ego.iter().enumerate() {
        let eb = ego_box(e);
        for (i, a) in h.agents[k].iter().enumerate() {
            let info = &h.agent_info[i];
            if a.valid
                && eb.intersects(&OrientedBox::new(
                    Pose::new(a.x, a.y, a.heading),
                    info.length,
                    info.width,
                ))
            {
                n += 1;
            }
        }
    }
    n
}

#[test]
fn stops_behind_a_stopping_lead() {
    let s = generate(ScenarioType::StoppingWithLead, 4).unwrap();
    let h = run(&s);
    assert_eq!(contacts(&h), 0);
    assert!(h.ego.last().unwrap().vx < 0.3);
}

#[test]
fn waits_at_a_red_light_and_then_crosses() {
    let s = generate(
        ScenarioType::StartingStraightTrafficLightIntersectionTraversal,
        2,
    )
    .unwrap();
    let h = run(&s);
    let d = 1.461;
    for k in 1..h.ego.len() {
        let (p0, p1) = (h.ego[k - 1].center(d), h.ego[k].center(d));
        let was_on_lane = s
            .map
            .lanes_containing([p0.x, p0.y])
            .all(|l| s.map.lane(l).kind == LaneKind::Lane);
        let connectors: Vec<u32> = s
            .map
            .lanes_containing([p1.x, p1.y])
            .filter(|&l| s.map.lane(l).kind == LaneKind::Connector)
            .collect();
        let all_red = !connectors.is_empty()
            && connectors.iter().all(|&l| {
                let tl = s.map.lane(l).traffic_light.unwrap();
                s.traffic_lights
                    .iter()
                    .any(|t| t.light == tl && t.states[h.first_frame + k] == LightState::Red)
            });
        assert!(!(was_on_lane && all_red), "entered on red at iteration {k}");
    }
    // a red light was met: the ego stood before the connector it later entered while that
    // connector's light was red
    let entered = (0..h.ego.len()).find_map(|k| {
        let c = h.ego[k].center(d);
        s.map
            .lanes_containing([c.x, c.y])
            .find(|&l| s.map.lane(l).kind == LaneKind::Connector)
            .map(|l| (k, l))
    });
    let (k_in, connector) = entered.expect("the ego enters the intersection");
    let light = s
        .map
        .lane(connector)
        .traffic_light
        .expect("a signalled connector");
    let track = s.traffic_lights.iter().find(|t| t.light == light).unwrap();
    assert!(
        (0..k_in).any(|k| h.ego[k].vx < 0.5 && track.states[h.first_frame + k] == LightState::Red),
        "the ego never stood before a red light"
    );
    let (a, b) = (h.ego[0].center(d), h.ego.last().unwrap().center(d));
    assert!((a.x - b.x).hypot(a.y - b.y) > 20.0);
}

#[test]
fn steers_around_a_partially_blocking_object_within_the_drivable_area() {
    use gapsim_env::geometry::{OrientedBox as Box2, Pose as P};
    use gapsim_env::map::Path;
    use gapsim_env::scenario::{AgentKind, AgentState, AgentTrack};
    // A multi-lane road without vehicles; a 2 m x 1 m box 90 m ahead along the ego's lane
    // chain, reaching 0.9 m into the ego's lane from its right edge.
    let mut s = generate(ScenarioType::HighMagnitudeSpeed, 7).unwrap();
    s.agents.retain(|a| a.kind != AgentKind::Vehicle);
    let e = s.ego[s.history_frames];
    let c = e.center(1.461);
    let lane = s.map.lanes_containing([c.x, c.y]).next().unwrap();
    let width = s.map.lane(lane).width;
    let mut chain = vec![lane];
    while let Some(&next) = s.map.lane(*chain.last().unwrap()).successors.first() {
        chain.push(next);
    }
    let path = Path::new(&s.map, &chain);
    let s_obj = path.line.project([c.x, c.y]).s + 90.0;
    let obj = path.offset_pose(s_obj, -(width / 2.0 - 0.9 + 0.5));
    let frames = s.frames();
    s.agents.push(AgentTrack {
        id: 4242,
        kind: AgentKind::StaticObject,
        length: 2.0,
        width: 1.0,
        height: 1.0,
        states: vec![
            AgentState {
                x: obj.x,
                y: obj.y,
                heading: obj.heading,
                vx: 0.0,
                vy: 0.0,
                valid: true
            };
            frames
        ],
    });
    let h = run(&s);
    let object = Box2::new(P::new(obj.x, obj.y, obj.heading), 2.0, 1.0);
    assert!(
        h.ego.iter().all(|e| !ego_box(e).intersects(&object)),
        "touched the object"
    );
    // it went past the object without stopping
    let last = h.ego.last().unwrap().center(1.461);
    assert!(path.line.project([last.x, last.y]).s > s_obj + 20.0);
    assert!(h.ego.iter().all(|e| e.vx > 5.0));
    for e in &h.ego {
        for corner in ego_box(e).corners() {
            assert!(
                s.map.distance_outside_drivable(corner, 1.0) < 0.3,
                "left the drivable area"
            );
        }
    }
}

#[test]
fn never_picks_an_off_road_proposal_when_the_centre_line_is_safe() {
    use gapsim_env::planner::{Planner, PlannerInput};
    use gapsim_env::scenario::AgentState;
    use gapsim_env::trajectory::Trajectory;
    for (t, seed) in [
        (ScenarioType::StartingRightTurn, 1),
        (ScenarioType::HighLateralAcceleration, 2),
        (ScenarioType::TraversingPickupDropoff, 3),
    ] {
        let s = generate(t, seed).unwrap();
        let rows: Vec<Vec<AgentState>> = (0..s.frames())
            .map(|f| s.agents.iter().map(|a| a.states[f]).collect())
            .collect();
        let mut pdm = PdmClosed::default();
        let mut out = Trajectory::default();
        for k in (0..s.iterations).step_by(5) {
            let f = s.history_frames + k;
            let input = PlannerInput {
                iteration: k,
                episode_step: k,
                time_us: s.ego[f].time_us,
                scenario: &s,
                frame: f,
                ego_history: &s.ego[f + 1 - 22..=f],
                agent_history: &rows[f + 1 - 22..=f],
                traffic_lights: &[],
            };
            pdm.plan(&input, &mut out).unwrap();
            let centre_safe = pdm
                .last_proposals
                .iter()
                .any(|p| p.offset == 0.0 && !p.off_road && !p.collides);
            let chosen = pdm
                .last_proposals
                .iter()
                .max_by(|a, b| a.score.total_cmp(&b.score))
                .unwrap();
            if centre_safe {
                assert!(
                    !chosen.off_road,
                    "{}: off-road proposal chosen at iteration {k}",
                    t.name()
                );
            }
        }
    }
}
