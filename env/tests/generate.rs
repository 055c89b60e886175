//! The scenario generator: every type's criteria hold on its generated log, the expert is
//! clean, route lane graphs are connected, and generation is deterministic.

use gapsim_env::geometry::{OrientedBox, Polygon, Pose};
use gapsim_env::map::{Map, MapData};
use gapsim_env::scenario::generate::{
    ego_box, generate, generate_suite, rejection, suite_size, MAX_PER_TYPE,
};
use gapsim_env::scenario::tag;
use gapsim_env::scenario::{Scenario, ScenarioType};
use proptest::prelude::*;

#[test]
fn every_type_generates_and_meets_its_criteria() {
    for (i, t) in ScenarioType::ALL.into_iter().enumerate() {
        let s = generate(t, 1000 + i as u64).unwrap_or_else(|e| panic!("{}: {e}", t.name()));
        assert_eq!(s.scenario_type, Some(t));
        assert!(tag::matches(&s, t), "{}: criteria not met", t.name());
        assert_eq!(rejection(&s, t), None);
        assert_eq!(s.frames(), 21 + 150 + 1 + 80);
        s.validate().unwrap();
    }
}

/// The tagger measures what each type's criteria name (so that the generator's acceptance,
/// which calls it, means something): every generated type is tagged as its type, and the
/// same log with its event taken out (the lead removed, the speed or turn flattened, the
/// area re-kinded, the light removed) is not.
#[test]
fn the_tagger_rejects_each_log_with_its_event_taken_out() {
    use gapsim_env::map::AreaKind;
    use gapsim_env::scenario::AgentKind;
    type Edit = fn(&mut Scenario);
    let cases: [(ScenarioType, Edit); 14] = [
        (ScenarioType::HighMagnitudeSpeed, |s| {
            s.ego.iter_mut().for_each(|e| e.vx = e.vx.min(8.5))
        }),
        (ScenarioType::LowMagnitudeSpeed, |s| {
            s.ego.iter_mut().for_each(|e| e.vx = 2.0)
        }),
        (ScenarioType::HighLateralAcceleration, |s| {
            s.ego.iter_mut().for_each(|e| e.yaw_rate = 0.0)
        }),
        (ScenarioType::ChangingLane, |s| {
            edit_map(s, |d| {
                d.lanes.iter_mut().for_each(|l| {
                    l.left_neighbor = None;
                    l.right_neighbor = None;
                })
            })
        }),
        (ScenarioType::StartingLeftTurn, |s| {
            let h = s.ego[0].heading;
            s.ego.iter_mut().for_each(|e| e.heading = h)
        }),
        (ScenarioType::StartingRightTurn, |s| {
            let h = s.ego[0].heading;
            s.ego.iter_mut().for_each(|e| e.heading = h)
        }),
        (
            ScenarioType::StartingStraightTrafficLightIntersectionTraversal,
            |s| s.traffic_lights.clear(),
        ),
        (ScenarioType::StoppingWithLead, |s| s.agents.clear()),
        (ScenarioType::FollowingLaneWithLead, |s| s.agents.clear()),
        // seven moving vehicles are needed within 8 m: six are left
        (ScenarioType::NearMultipleVehicles, |s| s.agents.truncate(6)),
        (ScenarioType::TraversingPickupDropoff, |s| {
            edit_map(s, |d| {
                d.drivable
                    .iter_mut()
                    .filter(|a| a.kind == AreaKind::PickupDropoff)
                    .for_each(|a| a.kind = AreaKind::CarPark)
            })
        }),
        (ScenarioType::BehindLongVehicle, |s| {
            s.agents
                .iter_mut()
                .for_each(|a| a.length = a.length.min(7.5))
        }),
        (ScenarioType::WaitingForPedestrianToCross, |s| {
            s.agents.retain(|a| a.kind != AgentKind::Pedestrian)
        }),
        (ScenarioType::StationaryInTraffic, |s| {
            s.ego.iter_mut().for_each(|e| e.vx = 0.2)
        }),
    ];
    for t in ScenarioType::ALL {
        assert!(cases.iter().any(|c| c.0 == t), "no case for {}", t.name());
    }
    for (i, (t, edit)) in cases.into_iter().enumerate() {
        let mut s = generate(t, 2000 + i as u64).unwrap();
        assert!(tag::matches(&s, t), "{}: the generated log", t.name());
        edit(&mut s);
        assert!(
            !tag::matches(&s, t),
            "{}: tagged without its event",
            t.name()
        );
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(28))]

    /// Over random (type, seed): routes are connected roadblock chains, lane boundaries keep
    /// their distance from the baselines, the expert never touches an agent and keeps every
    /// corner within 0.3 m of the drivable area.
    #[test]
    fn generated_scenarios_are_consistent_and_clean(ti in 0usize..14, seed in 0u64..1_000_000) {
        let t = ScenarioType::ALL[ti];
        let s = generate(t, seed).unwrap();
        prop_assert!(!s.route.is_empty());
        for w in s.route.windows(2) {
            let linked = s.map.roadblocks[w[0] as usize].successors.contains(&w[1])
                || s.map.roadblocks[w[1] as usize].successors.contains(&w[0]);
            prop_assert!(linked, "{}: route {:?} breaks between {} and {}", t.name(), s.route, w[0], w[1]);
        }
        for (li, l) in s.map.lanes.iter().enumerate() {
            for p in l.left.points().iter().chain(l.right.points()) {
                let d = l.baseline.project(*p).distance;
                prop_assert!(d > 0.25 * l.width, "{}: lane {li} boundary within {d} m of its baseline", t.name());
            }
        }
        for (f, e) in s.ego.iter().enumerate() {
            let eb = ego_box(e);
            for c in eb.corners() {
                let out = s.map.distance_outside_drivable(c, 2.0);
                prop_assert!(out < 0.3, "{}: ego corner {out} m off the drivable area at frame {f}", t.name());
            }
            for a in &s.agents {
                let st = a.states[f];
                if st.valid {
                    let ab = OrientedBox::new(Pose::new(st.x, st.y, st.heading), a.length, a.width);
                    prop_assert!(!eb.intersects(&ab), "{}: contact with {} at frame {f}", t.name(), a.id);
                }
            }
        }
    }
}

#[test]
fn suites_regenerate_identically_whatever_the_thread_count() {
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let a = one
        .install(|| generate_suite("synth-test14-random", 7, 1, &|_, _| {}))
        .unwrap();
    let b = generate_suite("synth-test14-random", 7, 1, &|_, _| {}).unwrap();
    assert!(
        a == b,
        "suite differs between 1 thread and the default pool"
    );
    let c = generate_suite("synth-test14-random", 8, 1, &|_, _| {}).unwrap();
    assert!(a != c, "a different seed gave the same suite");
}

/// Suite sizes are bounded before anything is generated.
#[test]
fn suite_sizes_are_bounded() {
    assert_eq!(
        suite_size("synth-train", Some(MAX_PER_TYPE)).unwrap(),
        10_000
    );
    for n in [0, MAX_PER_TYPE + 1, usize::MAX] {
        let e = suite_size("synth-train", Some(n)).unwrap_err().to_string();
        assert_eq!(e, format!("scenarios per type: {n}, expected 1 to 10000"));
        let e = generate_suite("synth-train", 0, n, &|_, _| {}).unwrap_err();
        assert!(e.to_string().contains("expected 1 to 10000"), "{e}");
    }
}

/// Rebuilds `s`'s map with `edit` applied to its tables.
fn edit_map(s: &mut Scenario, edit: impl FnOnce(&mut MapData)) {
    let mut data = MapData::from(s.map.clone());
    edit(&mut data);
    s.map = Map::new(data).unwrap();
}

/// `Scenario::validate` rejects values the simulator would silently run on (a negative ego
/// box used to simulate and score 99.40), naming the field; a NaN in an invalid agent
/// state and a speed limit of 0 (nuPlan's "unknown") are accepted.
#[test]
fn validation_names_the_bad_field() {
    let good = generate(ScenarioType::FollowingLaneWithLead, 5).unwrap();
    good.validate().unwrap();
    assert!(!good.agents.is_empty() && good.map.lanes.len() > 2);
    type Edit = fn(&mut Scenario);
    let cases: [(Edit, &str); 13] = [
        (|s| s.ego_size = [-5.0, 2.3], "ego_size"),
        (|s| s.ego_size[1] = f64::INFINITY, "ego_size"),
        (|s| s.ego[10].vx = f64::NAN, "ego[10].vx"),
        (|s| s.agents[0].width = 0.0, "agents[0].width"),
        (|s| s.agents[0].length = f64::NAN, "agents[0].length"),
        (
            |s| {
                let st = &mut s.agents[0].states[10];
                st.valid = true;
                st.heading = f64::INFINITY;
            },
            "agents[0].states[10].heading",
        ),
        (
            |s| edit_map(s, |d| d.lanes[2].width = -3.5),
            "map.lanes[2].width",
        ),
        (
            |s| edit_map(s, |d| d.lanes[1].speed_limit = Some(-1.0)),
            "map.lanes[1].speed_limit",
        ),
        (
            |s| edit_map(s, |d| d.lanes[1].speed_limit = Some(f64::NAN)),
            "map.lanes[1].speed_limit",
        ),
        (
            |s| {
                edit_map(s, |d| {
                    d.crosswalks = vec![Polygon::new(vec![[0.0, 0.0], [1.0, 0.0]])]
                })
            },
            "map.crosswalks[0]: a polygon needs at least 3 vertices",
        ),
        (
            |s| edit_map(s, |d| d.drivable[0].polygon.vertices[1][0] = f64::NAN),
            "map.drivable[0].polygon[1]",
        ),
        (
            |s| {
                edit_map(s, |d| {
                    // first, so that connectors keep valid intersection indices
                    d.intersections.insert(
                        0,
                        Polygon::new(vec![[0.0, 0.0], [1.0, f64::INFINITY], [0.0, 1.0]]),
                    )
                })
            },
            "map.intersections[0][1]",
        ),
        (
            |s| s.ego[3].steering_rate = f64::NEG_INFINITY,
            "ego[3].steering_rate",
        ),
    ];
    for (edit, field) in cases {
        let mut s = good.clone();
        edit(&mut s);
        let e = s.validate().unwrap_err();
        assert!(e.starts_with(field), "expected {field:?}: {e}");
    }
    let mut s = good.clone();
    let st = &mut s.agents[0].states[10];
    st.valid = false;
    st.x = f64::NAN;
    edit_map(&mut s, |d| d.lanes[1].speed_limit = Some(0.0));
    s.validate().unwrap();
}
