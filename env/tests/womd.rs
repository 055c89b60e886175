//! Importing the Waymo Open Motion fixture (`../shared/womd_dev/test.json`): the SDC becomes
//! the ego, the map is inferred, the scenario round-trips through both file formats, the
//! ego log replays through the kinematic model with perfect tracking, parallel lanes share
//! roadblocks, and bad files get errors naming the field.

use gapsim_env::dynamics::{ActuatorConfig, VehicleModel};
use gapsim_env::map::{LaneKind, RoadblockKind};
use gapsim_env::planner::LogReplay;
use gapsim_env::scenario::womd::import_womd;
use gapsim_env::scenario::{load_scenario, load_suite, save_scenario_json, save_suite, Suite};
use gapsim_env::sim::{simulate, SimMode};
use gapsim_env::tracker::{Controller, ControllerKind, PerfectTracking};
use gapsim_env::trajectory::Trajectory;
use serde_json::Value;
use std::path::PathBuf;

fn fixture() -> PathBuf {
    let p = std::env::var_os("GAPSIM_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared"))
        .join("womd_dev/test.json");
    assert!(
        p.is_file(),
        "{} not found (shared/ beside the checkout)",
        p.display()
    );
    p
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("gapsim-womd-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn fixture_imports_with_the_sdc_as_ego() {
    let s = import_womd(&fixture()).expect("fixture imports");
    // 91 frames at 10 Hz, current frame 10.
    assert_eq!(s.frames(), 91);
    assert_eq!(s.history_frames, 10);
    // 91 frames: 10 of history, 77 iterations, 0.4 s of log beyond the last one
    assert_eq!(s.iterations, 77);
    // 25 objects: the SDC is the ego, the other 24 are agents (23 vehicles, 2 pedestrians in all).
    assert_eq!(s.agents.len(), 24);
    let [veh, ped, _, _] = s.agent_counts();
    assert_eq!((veh, ped), (22, 2));
    // 39 lanes in the file, all imported, with inferred widths in range.
    assert_eq!(s.map.lanes.len(), 39);
    assert!(s.map.lanes.iter().all(|l| (2.5..=5.5).contains(&l.width)));
    assert!(
        s.map.lanes.iter().any(|l| !l.successors.is_empty()),
        "no connectivity inferred"
    );
    assert!(!s.route.is_empty());
    // tagged by the type criteria measured on the log: the SDC turns left at a T junction
    assert_eq!(
        s.scenario_type,
        Some(gapsim_env::scenario::ScenarioType::StartingLeftTurn)
    );
    // The ego box centre of frame 10 equals the SDC position moved back to the rear axle.
    let raw: Value = serde_json::from_str(&std::fs::read_to_string(fixture()).unwrap()).unwrap();
    let sdc = &raw["objects"][24];
    let (cx, cy) = (
        sdc["position"][10]["x"].as_f64().unwrap(),
        sdc["position"][10]["y"].as_f64().unwrap(),
    );
    let c = s.ego[10].center(1.461);
    assert!((c.x - cx).abs() < 1e-9 && (c.y - cy).abs() < 1e-9);
    // The ego starts on the drivable area the importer inferred.
    let e = s.ego[10];
    assert!(
        s.map.is_drivable([c.x, c.y]),
        "ego centre at ({}, {}) off the drivable area",
        e.x,
        e.y
    );
}

#[test]
fn parallel_lanes_share_a_roadblock() {
    let s = import_womd(&fixture()).unwrap();
    let m = &s.map;
    // The fixture's north-south road has three lanes each way (about 2-2.5 m apart, the
    // narrowest inferred width being 2.5 m): side by side, they share roadblocks.
    assert!(
        m.roadblocks.iter().any(|r| r.lanes.len() >= 2),
        "no roadblock groups parallel lanes"
    );
    assert!(
        m.roadblocks
            .iter()
            .any(|r| r.kind == RoadblockKind::Intersection),
        "the fixture's turns have no intersection roadblock"
    );
    for (b, r) in m.roadblocks.iter().enumerate() {
        assert!(!r.lanes.is_empty(), "roadblock {b} is empty");
        let kind = match r.kind {
            RoadblockKind::Road => LaneKind::Lane,
            RoadblockKind::Intersection => LaneKind::Connector,
        };
        for (k, &l) in r.lanes.iter().enumerate() {
            let lane = m.lane(l);
            assert_eq!(
                lane.roadblock, b as u32,
                "lane {l} is listed in roadblock {b}"
            );
            assert_eq!(lane.kind, kind, "roadblock {b} mixes lanes and connectors");
            // neighbours are the adjacent lanes of the roadblock
            assert_eq!(lane.left_neighbor, k.checked_sub(1).map(|j| r.lanes[j]));
            assert_eq!(lane.right_neighbor, r.lanes.get(k + 1).copied());
        }
        // left to right: each lane lies to the right of the one before it
        for w in r.lanes.windows(2) {
            let (left, right) = (m.lane(w[0]), m.lane(w[1]));
            let mid = right.baseline.point_at(right.baseline.length() / 2.0);
            let lateral = left.baseline.project(mid).lateral;
            assert!(
                lateral < -1.0,
                "roadblock {b}: lane {} is {lateral:.2} m beside lane {}, not to its right",
                w[1],
                w[0]
            );
        }
    }
    // every lane is in exactly one roadblock
    let mut listed: Vec<u32> = m.roadblocks.iter().flat_map(|r| r.lanes.clone()).collect();
    listed.sort_unstable();
    assert_eq!(listed, (0..m.lanes.len() as u32).collect::<Vec<_>>());
}

/// The file has no intersection polygons; the importer infers one per junction of turning
/// connectors (their convex hull), so that TTC widens there as nuPlan's INTERSECTION layer
/// makes it, and makes the junctions' straight crossings connectors.
#[test]
fn junctions_get_intersection_polygons() {
    let s = import_womd(&fixture()).unwrap();
    let m = &s.map;
    assert_eq!(m.intersections.len(), 4, "the fixture's four junctions");
    for (i, l) in m.lanes.iter().enumerate() {
        match l.kind {
            LaneKind::Connector => {
                let k = l
                    .intersection
                    .expect("every connector of the fixture turns")
                    as usize;
                let mid = l.baseline.point_at(l.baseline.length() / 2.0);
                assert!(m.intersections[k].contains(mid), "connector {i}");
            }
            LaneKind::Lane => assert_eq!(l.intersection, None, "lane {i}"),
        }
    }
    // lanes meet connectors only, never a lane and a connector at one end, as in nuPlan's
    // maps (the junctions' straight crossings are connectors)
    for (i, l) in m.lanes.iter().enumerate() {
        for (end, edges) in [
            ("successors", &l.successors),
            ("predecessors", &l.predecessors),
        ] {
            let kinds: Vec<LaneKind> = edges.iter().map(|&j| m.lane(j).kind).collect();
            assert!(
                !(kinds.contains(&LaneKind::Lane) && kinds.contains(&LaneKind::Connector)),
                "lane {i}'s {end} mix lanes and connectors"
            );
        }
    }
    assert!(
        m.lanes.iter().any(|l| l.kind == LaneKind::Connector
            && (l.baseline.heading_at(l.baseline.length()) - l.baseline.heading_at(0.0)).abs()
                < 0.1),
        "no straight crossing became a connector"
    );
    // the ego's logged right turn passes through one
    assert!(
        s.ego.iter().any(|e| {
            let c = e.center(1.461);
            m.intersections.iter().any(|p| p.contains([c.x, c.y]))
        }),
        "the ego's turn is in no intersection"
    );
}

#[test]
fn scenario_round_trips_through_json_and_binary() {
    let s = import_womd(&fixture()).unwrap();
    let d = scratch("roundtrip");
    let json = d.join("s.json");
    save_scenario_json(&json, &s).unwrap();
    let back = load_scenario(&json).unwrap();
    assert!(back == s, "the JSON round trip changed the scenario");
    let bin = d.join("suite.bin");
    let suite = Suite {
        name: "womd".into(),
        seed: 0,
        generator_version: "test".into(),
        scenarios: vec![s.clone(), s],
    };
    save_suite(&bin, &suite).unwrap();
    assert!(
        load_suite(&bin).unwrap() == suite,
        "the binary round trip changed the suite"
    );
    std::fs::write(&bin, b"GAPSUITE\x01\x00\x00\x00garbage").unwrap();
    let e = load_suite(&bin).unwrap_err().to_string();
    assert!(e.contains("corrupt suite"), "{e}");
}

#[test]
fn ego_log_replays_with_perfect_tracking() {
    let s = import_womd(&fixture()).unwrap();
    let mut traj = Trajectory::default();
    let mut state = s.ego[s.history_frames];
    let mut ctrl = PerfectTracking;
    for k in 0..s.iterations {
        let f = s.frame_of_iteration(k);
        let hi = (f + 81).min(s.frames());
        traj.assign(&s.ego[f..hi]).unwrap();
        let now = s.ego[f].time_us;
        state = ctrl.step(now, now + s.dt_us, &state, &traj).unwrap();
        let logged = s.ego[f + 1];
        assert!((state.x - logged.x).abs() < 1e-9 && (state.y - logged.y).abs() < 1e-9);
    }
}

/// The log-replay plan shortens towards the end of a WOMD log; the last one still reaches
/// the iLQR tracker's third pose, so every tracker runs the fixture to its last iteration.
#[test]
fn every_tracker_runs_the_fixture_to_its_last_iteration() {
    let s = import_womd(&fixture()).unwrap();
    for kind in [
        ControllerKind::Perfect,
        ControllerKind::Lqr,
        ControllerKind::Ilqr,
    ] {
        let mut controller = kind
            .build(VehicleModel::default(), ActuatorConfig::default())
            .unwrap();
        let h = simulate(
            &s,
            &mut LogReplay,
            controller.as_mut(),
            SimMode::ClosedLoopNonReactive,
        )
        .unwrap_or_else(|e| panic!("{kind:?}: {e}"));
        assert_eq!(h.ego.len(), s.iterations + 1, "{kind:?}");
        // it drove the logged route: within 2 m of the log at the end
        let (end, logged) = (
            h.ego.last().unwrap(),
            s.ego[s.history_frames + s.iterations],
        );
        let off = (end.x - logged.x).hypot(end.y - logged.y);
        assert!(off < 2.0, "{kind:?}: {off} m from the log at the end");
    }
}

fn import_modified(name: &str, edit: impl Fn(&mut Value)) -> String {
    let mut raw: Value =
        serde_json::from_str(&std::fs::read_to_string(fixture()).unwrap()).unwrap();
    edit(&mut raw);
    let d = scratch(name);
    let p = d.join("bad.json");
    std::fs::write(&p, raw.to_string()).unwrap();
    import_womd(&p).unwrap_err().to_string()
}

#[test]
fn bad_files_name_the_field() {
    let e = import_modified("missing", |v| {
        v["objects"][3].as_object_mut().unwrap().remove("heading");
    });
    assert!(
        e.contains("objects[3].heading") && e.contains("missing"),
        "{e}"
    );
    let e = import_modified("length", |v| {
        v["objects"][5]["velocity"].as_array_mut().unwrap().pop();
    });
    assert!(
        e.contains("objects[5].velocity") && e.contains("90 entries"),
        "{e}"
    );
    let e = import_modified("invalid-ego", |v| {
        for x in v["objects"][24]["valid"].as_array_mut().unwrap() {
            *x = Value::Bool(false);
        }
    });
    assert!(
        e.contains("objects[24].valid") && e.contains("invalid in every frame"),
        "{e}"
    );
    let e = import_modified("sdc", |v| {
        v["metadata"]["sdc_track_index"] = Value::from(99);
    });
    assert!(e.contains("metadata.sdc_track_index"), "{e}");
    let e = import_modified("roads", |v| {
        v.as_object_mut().unwrap().remove("roads");
    });
    assert!(e.contains("`roads`") && e.contains("missing"), "{e}");
    let e = import_modified("type", |v| {
        v["objects"][0]["type"] = Value::from("spaceship");
    });
    assert!(
        e.contains("objects[0].type") && e.contains("spaceship"),
        "{e}"
    );
}
