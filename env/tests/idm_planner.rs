//! nuPlan's IDM planner: follows its lane, stops behind a stopped lead and at a red light.

use gapsim_env::dynamics::{ActuatorConfig, VehicleModel};
use gapsim_env::geometry::{OrientedBox, Pose};
use gapsim_env::map::LaneKind;
use gapsim_env::planner::IdmPlanner;
use gapsim_env::scenario::generate::{ego_box, generate};
use gapsim_env::scenario::{LightState, Scenario, ScenarioType};
use gapsim_env::sim::{simulate, SimMode, SimulationHistory};
use gapsim_env::tracker::ControllerKind;

fn run(
    t: ScenarioType,
    seed: u64,
    kind: ControllerKind,
) -> (
    gapsim_env::scenario::Scenario,
    gapsim_env::sim::SimulationHistory,
) {
    let s = generate(t, seed).unwrap();
    let mut c = kind
        .build(VehicleModel::default(), ActuatorConfig::default())
        .unwrap();
    let h = simulate(
        &s,
        &mut IdmPlanner::default(),
        c.as_mut(),
        SimMode::ClosedLoopNonReactive,
    )
    .unwrap();
    (s, h)
}

#[test]
fn stops_behind_a_stopping_lead_without_contact() {
    for seed in 0..3 {
        let (_, h) = run(
            ScenarioType::StoppingWithLead,
            seed,
            ControllerKind::Perfect,
        );
        for (k, e) in h.ego.iter().enumerate() {
            let eb = ego_box(e);
            for (i, a) in h.agents[k].iter().enumerate() {
                if a.valid {
                    let info = &h.agent_info[i];
                    let ab =
                        OrientedBox::new(Pose::new(a.x, a.y, a.heading), info.length, info.width);
                    assert!(!eb.intersects(&ab), "seed {seed}: contact at iteration {k}");
                }
            }
        }
        // the lead stops for good, so the ego ends at a standstill
        assert!(
            h.ego.last().unwrap().vx < 0.3,
            "seed {seed}: {}",
            h.ego.last().unwrap().vx
        );
    }
}

#[test]
fn waits_at_a_red_light() {
    let (s, h) = run(
        ScenarioType::StartingStraightTrafficLightIntersectionTraversal,
        3,
        ControllerKind::Perfect,
    );
    let d = 1.461;
    for (k, e) in h.ego.iter().enumerate() {
        let frame = h.first_frame + k;
        let c = e.center(d);
        let in_connector: Vec<u32> = s
            .map
            .lanes_containing([c.x, c.y])
            .filter(|&l| s.map.lane(l).kind == LaneKind::Connector)
            .collect();
        let red = in_connector.iter().all(|&l| {
            let tl = s.map.lane(l).traffic_light.unwrap();
            s.traffic_lights
                .iter()
                .any(|t| t.light == tl && t.states[frame] == LightState::Red)
        });
        if !in_connector.is_empty() && k > 0 {
            // it only enters a connector whose light is not red
            let entered = {
                let p = h.ego[k - 1].center(d);
                s.map
                    .lanes_containing([p.x, p.y])
                    .all(|l| s.map.lane(l).kind == LaneKind::Lane)
            };
            assert!(
                !(entered && red),
                "entered a red connector at iteration {k}"
            );
        }
    }
    // the light it crossed under was red while it waited before it: a red light was met
    assert!(
        waited_at_red(&s, &h),
        "the ego never stood before a red light"
    );
    // and it does cross once the light turns green
    let last = h.ego.last().unwrap().center(d);
    let first = h.ego[0].center(d);
    assert!((last.x - first.x).hypot(last.y - first.y) > 20.0);
}

/// Whether the ego stood (below 0.5 m/s) on a lane, before the first connector it entered,
/// while that connector's light was red.
fn waited_at_red(s: &Scenario, h: &SimulationHistory) -> bool {
    let d = 1.461;
    let connector_at = |k: usize| {
        let c = h.ego[k].center(d);
        s.map
            .lanes_containing([c.x, c.y])
            .find(|&l| s.map.lane(l).kind == LaneKind::Connector)
    };
    let Some((entered, connector)) = (0..h.ego.len()).find_map(|k| connector_at(k).map(|l| (k, l)))
    else {
        return false;
    };
    let Some(light) = s.map.lane(connector).traffic_light else {
        return false;
    };
    let Some(track) = s.traffic_lights.iter().find(|t| t.light == light) else {
        return false;
    };
    (0..entered).any(|k| h.ego[k].vx < 0.5 && track.states[h.first_frame + k] == LightState::Red)
}

#[test]
fn drives_at_the_speed_limit_on_a_free_road() {
    let (s, h) = run(ScenarioType::HighMagnitudeSpeed, 1, ControllerKind::Perfect);
    let c = h.ego[100].center(1.461);
    let lane = s.map.lanes_containing([c.x, c.y]).next().unwrap();
    let limit = s.map.lane(lane).speed_limit.unwrap();
    let v = h.ego[100].vx;
    assert!(v <= limit + 0.05 && v > 0.7 * limit, "{v} vs limit {limit}");
}
