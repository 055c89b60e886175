//! PDM-Closed: stops behind a stopping lead and at a red light.

use gapsim::env::dynamics::{ActuatorConfig, VehicleModel};
use gapsim::env::geometry::{OrientedBox, Pose};
use gapsim::env::map::LaneKind;
use gapsim::env::planner::PdmClosed;
use gapsim::env::scenario::generate::{ego_box, generate};
use gapsim::env::scenario::{LightState, Scenario, ScenarioType};
use gapsim::env::sim::{simulate, SimMode, SimulationHistory};
use gapsim::env::tracker::ControllerKind;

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
    let (a, b) = (h.ego[0].center(d), h.ego.last().unwrap().center(d));
    assert!((a.x - b.x).hypot(a.y - b.y) > 20.0);
}
