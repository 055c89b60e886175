//! Importing ScenarioNet datasets: the real nuScenes-mini folder of `../shared/scenarionet_dev`
//! (imports, validates, runs in closed loop behind perfect tracking, LQR and iLQR to its
//! last iteration) and the synthetic fixtures of `env/tests/fixtures/scenarionet`
//! (written by `scripts/make_scenarionet_fixtures.py`): legacy names, lists instead of
//! arrays, a Waymo-style file with traffic lights, a 2 Hz log, a hand-built map checked
//! by hand, and malformed and malicious files.

use gapsim_env::dynamics::{ActuatorConfig, VehicleModel};
use gapsim_env::planner::LogReplay;
use gapsim_env::scenario::scenarionet::{import_file, scenario_files, ImportSummary};
use gapsim_env::sim::{simulate, SimMode};
use gapsim_env::tracker::ControllerKind;
use std::path::PathBuf;

fn shared_dev() -> PathBuf {
    let p = std::env::var_os("GAPSIM_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared"))
        .join("scenarionet_dev");
    assert!(
        p.join("dataset_summary.pkl").is_file(),
        "{} not found (shared/ beside the checkout, or set GAPSIM_SHARED)",
        p.display()
    );
    p
}

#[test]
fn every_dev_file_imports_and_runs_behind_every_tracker() {
    let files = scenario_files(&shared_dev()).expect("the dataset lists its files");
    assert_eq!(files.len(), 2);
    let mut summary = ImportSummary::default();
    for f in &files {
        let i = import_file(f).unwrap_or_else(|e| panic!("{e}"));
        summary.add(&i);
        let s = &i.scenario;
        eprintln!(
            "{}: {} frames, history {}, {} iterations, {} agents, {} lanes, {} roadblocks, route {:?}, type {:?}, dropped {:?}",
            s.name,
            s.frames(),
            s.history_frames,
            s.iterations,
            s.agents.len(),
            s.map.lanes.len(),
            s.map.roadblocks.len(),
            s.route,
            s.scenario_type,
            i.dropped
        );
        s.validate().unwrap();
        assert!(!s.route.is_empty(), "{}: empty route", s.name);
        for kind in [
            ControllerKind::Perfect,
            ControllerKind::Lqr,
            ControllerKind::Ilqr,
        ] {
            let mut c = kind
                .build(VehicleModel::default(), ActuatorConfig::default())
                .unwrap();
            let h = simulate(
                s,
                &mut LogReplay,
                c.as_mut(),
                SimMode::ClosedLoopNonReactive,
            )
            .unwrap_or_else(|e| panic!("{} behind {kind:?}: {e}", s.name));
            assert_eq!(h.ego.len(), s.iterations + 1, "{} behind {kind:?}", s.name);
        }
    }
    assert_eq!(summary.scenarios, 2);
}

fn fixtures() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/scenarionet")
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() < 1e-6
}

#[test]
fn hand_built_map_has_the_lane_graph_worked_out_by_hand() {
    use gapsim_env::map::{AreaKind, LaneKind, LineKind, RoadblockKind};
    use gapsim_env::scenario::LightState;
    let i = import_file(&fixtures().join("sd_synthetic_v0_hand-built.pkl")).unwrap();
    let s = &i.scenario;
    let m = &s.map;
    // lanes in file order: a_left, a_right, c_left, c_right, b_left, b_right, o
    assert_eq!(m.lanes.len(), 7);
    let kinds: Vec<LaneKind> = m.lanes.iter().map(|l| l.kind).collect();
    use LaneKind::{Connector as C, Lane as L};
    assert_eq!(kinds, [L, L, C, C, L, L, L]);
    let succ: Vec<Vec<u32>> = m.lanes.iter().map(|l| l.successors.clone()).collect();
    assert_eq!(
        succ,
        [vec![2], vec![3], vec![4], vec![5], vec![], vec![], vec![]]
    );
    let pred: Vec<Vec<u32>> = m.lanes.iter().map(|l| l.predecessors.clone()).collect();
    assert_eq!(
        pred,
        [vec![], vec![], vec![0], vec![1], vec![2], vec![3], vec![]]
    );
    // roadblocks: {a_left, a_right}, the two connectors (same from / to roads),
    // {b_left, b_right}, {o}; lanes left to right
    let blocks: Vec<Vec<u32>> = m.roadblocks.iter().map(|r| r.lanes.clone()).collect();
    assert_eq!(blocks, [vec![0, 1], vec![2, 3], vec![4, 5], vec![6]]);
    assert_eq!(m.roadblocks[1].kind, RoadblockKind::Intersection);
    assert_eq!(m.roadblocks[0].successors, [1]);
    assert_eq!(m.roadblocks[1].predecessors, [0]);
    assert_eq!(m.roadblocks[1].successors, [2]);
    assert!(m.roadblocks[3].successors.is_empty());
    assert_eq!(m.lanes[1].left_neighbor, Some(0));
    assert_eq!(m.lanes[0].right_neighbor, Some(1));
    assert_eq!(m.lanes[0].left_neighbor, None);
    assert_eq!(m.lanes[6].left_neighbor, None);
    // 3.5 m wide polygons, 13.4 m/s, shifted by the ego's first position (-40, 0)
    assert!(m.lanes.iter().all(|l| close(l.width, 3.5)));
    assert!(m.lanes.iter().all(|l| l.speed_limit == Some(13.4)));
    let b = m.lanes[1].baseline.points();
    assert!(close(b[0][0], -10.0) && close(b[b.len() - 1][0], 40.0) && close(b[0][1], 0.0));
    // the route along the ego's lanes a_right -> c_right -> b_right
    assert_eq!(s.route, [0, 1, 2]);
    // the light on c_right at its stop point, red for 2 s then green, with a stop line
    assert_eq!(m.traffic_lights.len(), 1);
    assert_eq!(m.traffic_lights[0].connectors, [3]);
    assert!(close(m.traffic_lights[0].position[0], 40.5));
    assert_eq!(m.lanes[3].traffic_light, Some(0));
    assert!(m.lanes[3].stop_line.is_some());
    assert_eq!(s.traffic_lights[0].states[19], LightState::Red);
    assert_eq!(s.traffic_lights[0].states[20], LightState::Green);
    // areas: the road ring (its hole is not drivable) + 7 lanes; 1 crosswalk; 3 lines
    assert_eq!(m.crosswalks.len(), 1);
    let road = m
        .drivable
        .iter()
        .filter(|a| a.kind == AreaKind::Road)
        .count();
    assert_eq!((road, m.drivable.len()), (1, 8));
    assert_eq!(m.lines.len(), 3);
    assert_eq!(
        m.lines
            .iter()
            .filter(|l| l.kind == LineKind::RoadEdge)
            .count(),
        2
    );
    // ego: 81 frames, nuPlan's 21 history frames, 0.4 s kept after the last iteration
    assert_eq!((s.frames(), s.history_frames, s.iterations), (81, 21, 56));
    assert!(close(s.ego[0].x, -1.461) && close(s.ego[0].vx, 10.0));
    assert_eq!(s.ego_size, [4.08, 1.73]);
    // agents: lead and pedestrian; the cone is never valid
    assert_eq!(s.agents.len(), 2);
    assert!(s.agents[1].states[9].valid.eq(&false) && s.agents[1].states[10].valid);
    // every drop is counted
    let d = &i.dropped;
    for (what, n) in [
        ("lane connections to lanes not in the map", 1),
        ("traffic lights on lanes not in the map", 1),
        ("tracks never valid while the SDC is", 1),
        ("sidewalk polygons", 1),
        ("road-surface holes (islands; drawn, not drivable)", 1),
        (
            "SDC boxes wider than long (length and width swapped back)",
            1,
        ),
    ] {
        assert_eq!(d.get(what), Some(&n), "{what}: {d:?}");
    }
}

#[test]
fn legacy_names_lists_and_a_2hz_log() {
    let files = scenario_files(&fixtures().join("legacy")).unwrap();
    let names: Vec<String> = files
        .iter()
        .map(|f| f.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names, ["0.pkl", "1.pkl"]);
    let a = import_file(&files[0]).unwrap();
    let b = import_file(&files[1]).unwrap();
    // 8 s either way: 81 frames at 10 Hz, the 2 Hz log resampled
    assert_eq!(a.scenario.frames(), 81);
    assert_eq!(b.scenario.frames(), 81);
    assert!(b
        .dropped
        .keys()
        .any(|k| k.starts_with("logs resampled to 10 Hz")));
    for s in [&a.scenario, &b.scenario] {
        // velocities from the positions: 5 m/s
        assert!(s.ego[40].vx > 4.9 && s.ego[40].vx < 5.1, "{}", s.ego[40].vx);
        assert!(close(s.ego[41].x - s.ego[40].x, 0.5));
        // the cyclist keeps its numeric id; lanes inferred as connected
        assert_eq!(s.agents[0].id, 7);
        assert_eq!(s.map.lanes[0].successors, [1]);
        assert!(close(s.map.lanes[0].width, 4.0));
        assert_eq!(s.route.len(), 1);
    }
    // the same track at 2 Hz and at 10 Hz
    let (ea, eb) = (&a.scenario.ego, &b.scenario.ego);
    assert!(ea.iter().zip(eb).all(|(p, q)| close(p.x, q.x)));
}

#[test]
fn waymo_style_dataset_with_summary_mapping_and_lights() {
    use gapsim_env::scenario::LightState;
    let files = scenario_files(&fixtures().join("dataset")).unwrap();
    assert_eq!(files.len(), 1);
    assert!(files[0].ends_with("part0/sd_waymo_v1.2_abc123.pkl"));
    // the summary file itself points at its folder
    assert_eq!(
        scenario_files(&fixtures().join("dataset/dataset_summary.pkl")).unwrap(),
        files
    );
    let i = import_file(&files[0]).unwrap();
    let s = &i.scenario;
    // SDC "51" valid from step 3, current_time_index 10
    assert_eq!((s.frames(), s.history_frames, s.iterations), (88, 7, 77));
    assert_eq!(s.agents.len(), 1);
    assert_eq!(s.agents[0].id, 7);
    // int lane ids, neighbour dicts: 101 + 102 one roadblock, 102 on the left
    let m = &s.map;
    assert_eq!(m.lanes[0].successors, [2]);
    assert_eq!(m.lanes[1].successors, [3]);
    assert_eq!(m.roadblocks[0].lanes, [1, 0]);
    assert!(close(m.lanes[0].width, 3.6));
    assert!((m.lanes[0].speed_limit.unwrap() - 40.2 / 3.6).abs() < 1e-9);
    // light on 103 with a stop point: red, unobserved (None), green arrow
    assert_eq!(m.lanes[2].traffic_light, Some(0));
    let st = &s.traffic_lights[0].states;
    assert_eq!(st.len(), 88);
    assert_eq!(st[26], LightState::Red); // step 29
    assert_eq!(st[27], LightState::Unknown); // step 30
    assert_eq!(st[32], LightState::Green); // step 35
                                           // stop sign: a stop line at the end of lane 101; the speed bump is a line
    assert!(m.lanes[0].stop_line.is_some() && m.lanes[2].stop_line.is_some());
    assert_eq!(s.route, [0, 1]);
    for kind in [
        ControllerKind::Perfect,
        ControllerKind::Lqr,
        ControllerKind::Ilqr,
    ] {
        let mut c = kind
            .build(VehicleModel::default(), ActuatorConfig::default())
            .unwrap();
        let h = simulate(
            s,
            &mut LogReplay,
            c.as_mut(),
            SimMode::ClosedLoopNonReactive,
        )
        .unwrap();
        assert_eq!(h.ego.len(), s.iterations + 1);
    }
}

#[test]
fn malformed_and_malicious_files_name_the_file_and_the_field() {
    let bad = fixtures().join("bad");
    for (file, needles) in [
        (
            "sd_missing_heading.pkl",
            &["`tracks.lead.state.heading`", "missing"][..],
        ),
        (
            "sd_wrong_shape.pkl",
            &[
                "`tracks.lead.state.position`",
                "expected shape (81, 2)",
                "found (80, 3)",
            ],
        ),
        (
            "sd_nan.pkl",
            &["`tracks.lead.state.position[5]`", "non-finite"],
        ),
        ("sd_unknown_type.pkl", &["`tracks.lead.type`", "SPACESHIP"]),
        ("sd_os_system.pkl", &["`posix.system`", "refused"]),
        ("sd_truncated.pkl", &["truncated"]),
    ] {
        let e = import_file(&bad.join(file)).unwrap_err().to_string();
        assert!(e.contains(file), "{file}: {e}");
        for n in needles {
            assert!(e.contains(n), "{file}: expected {n:?} in {e}");
        }
    }
    let e = scenario_files(&bad.join("nothing-here"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("nothing-here"), "{e}");
}
