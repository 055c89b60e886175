//! Importing ScenarioNet datasets: the real nuScenes-mini folder of `../shared/scenarionet_dev`
//! (imports, validates, runs in closed loop behind perfect tracking, LQR and iLQR to its
//! last iteration) and the synthetic fixtures of `env/tests/fixtures/scenarionet`
//! (written by `scripts/make_scenarionet_fixtures.py`): legacy names, lists instead of
//! arrays, a Waymo-style file with traffic lights, a 2 Hz log, a hand-built map checked
//! by hand, and malformed and malicious files.

use gapsim::env::dynamics::{ActuatorConfig, VehicleModel};
use gapsim::env::planner::LogReplay;
use gapsim::env::scenario::scenarionet::{import_file, scenario_files, ImportSummary};
use gapsim::env::sim::{simulate, SimMode};
use gapsim::env::tracker::ControllerKind;
use std::path::PathBuf;

fn shared_dev() -> PathBuf {
    let p = std::env::var_os("GAPSIM_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared"))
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
