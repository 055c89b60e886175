//! Fuzzing every parser of outside data that the env crate holds: tracker and metric case
//! JSON, scenario JSON, the binary suite, WOMD JSON and the env configuration. Each input
//! is a real file (the corpus: ../shared's cases and the WOMD fixture, a generated scenario
//! and suite) mutated at random, byte-wise or as JSON (a leaf replaced by an extreme value,
//! a key removed, an array emptied or repeated). A parser must never panic; it accepts the
//! input or rejects it with an error that names the file. A scenario that validates must
//! then simulate and score without a panic.
//!
//! `make test` runs a few cases per parser; `make fuzz` runs many (`GAPSIM_FUZZ_CASES`,
//! default 48 here).

mod fuzzing;

use fuzzing::{cases, json_mutation, mutate_bytes, mutate_json, scratch, ByteEdit, JsonEdit};
use gapsim_env::conformance::TrackingCase;
use gapsim_env::dynamics::{ActuatorConfig, VehicleModel};
use gapsim_env::metrics::case::MetricCase;
use gapsim_env::metrics::closed_loop_score;
use gapsim_env::planner::LogReplay;
use gapsim_env::rl::EnvConfig;
use gapsim_env::scenario::generate::generate;
use gapsim_env::scenario::womd::import_womd;
use gapsim_env::scenario::{
    load_scenario, load_suite, save_scenario_json, save_suite, ScenarioType, Suite,
};
use gapsim_env::sim::{simulate, SimMode};
use gapsim_env::tracker::ControllerKind;
use proptest::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

fn shared(rel: &str) -> PathBuf {
    let p = std::env::var_os("GAPSIM_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared"))
        .join(rel);
    assert!(
        p.is_file(),
        "{} not found (shared/ beside the checkout)",
        p.display()
    );
    p
}

/// A generated scenario (short: 2 agents kept) as JSON and as a one-scenario suite.
fn scenario_corpus() -> &'static (Vec<u8>, Vec<u8>) {
    static CORPUS: OnceLock<(Vec<u8>, Vec<u8>)> = OnceLock::new();
    CORPUS.get_or_init(|| {
        let mut s = generate(ScenarioType::FollowingLaneWithLead, 3).unwrap();
        s.agents.truncate(2);
        let json = scratch().join("corpus-scenario.json");
        save_scenario_json(&json, &s).unwrap();
        let bin = scratch().join("corpus-suite.bin");
        save_suite(
            &bin,
            &Suite {
                name: "corpus".into(),
                seed: 0,
                generator_version: "corpus".into(),
                scenarios: vec![s],
            },
        )
        .unwrap();
        (std::fs::read(json).unwrap(), std::fs::read(bin).unwrap())
    })
}

fn read(p: &Path) -> Vec<u8> {
    std::fs::read(p).unwrap()
}

/// Writes `bytes` to a fresh file named after `name`, runs `parse` on it, and checks that
/// an error names the file; returns what `parse` returned.
fn check_file<T, E: std::fmt::Display>(
    name: &str,
    bytes: &[u8],
    parse: impl Fn(&Path) -> Result<T, E>,
) -> Result<Option<T>, TestCaseError> {
    let path = scratch().join(name);
    std::fs::write(&path, bytes).unwrap();
    match parse(&path) {
        Ok(v) => Ok(Some(v)),
        Err(e) => {
            let m = e.to_string();
            prop_assert!(m.contains(name), "the error does not name the file: {m}");
            Ok(None)
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(cases()))]

    #[test]
    fn tracker_cases(edits in prop::collection::vec(any::<ByteEdit>(), 1..6), json in json_mutation()) {
        let seed = read(&shared("conformance/brake_to_stop_12.json"));
        check_file("case-bytes.json", &mutate_bytes(&seed, &edits), TrackingCase::load)?;
        check_file("case-json.json", &mutate_json(&seed, &json), TrackingCase::load)?;
    }

    #[test]
    fn metric_cases(edits in prop::collection::vec(any::<ByteEdit>(), 1..6), json in json_mutation()) {
        let seed = read(&shared("metric_conformance/synth_junction__expert.json"));
        check_file("metric-bytes.json", &mutate_bytes(&seed, &edits), MetricCase::load)?;
        if let Some(case) = check_file("metric-json.json", &mutate_json(&seed, &json), MetricCase::load)? {
            // a case that loads scores without a panic
            let _ = case.score();
        }
    }

    #[test]
    fn scenarios_and_suites(edits in prop::collection::vec(any::<ByteEdit>(), 1..6), json in json_mutation()) {
        let (scenario, suite) = scenario_corpus();
        check_file("scenario-bytes.json", &mutate_bytes(scenario, &edits), load_scenario)?;
        check_file("suite-bytes.bin", &mutate_bytes(suite, &edits), load_suite)?;
        if let Some(s) = check_file("scenario-json.json", &mutate_json(scenario, &json), load_scenario)? {
            // a scenario that validates simulates and scores without a panic
            let mut lqr = ControllerKind::Lqr
                .build(VehicleModel::default(), ActuatorConfig::default())
                .unwrap();
            if let Ok(h) = simulate(&s, &mut LogReplay, lqr.as_mut(), SimMode::ClosedLoopNonReactive) {
                let _ = closed_loop_score(&s, &h);
            }
        }
    }

    #[test]
    fn womd_logs(edits in prop::collection::vec(any::<ByteEdit>(), 1..6), json in json_mutation()) {
        static SEED: OnceLock<Vec<u8>> = OnceLock::new();
        let seed = SEED.get_or_init(|| read(&shared("womd_dev/test.json")));
        check_file("womd-bytes.json", &mutate_bytes(seed, &edits), import_womd)?;
        check_file("womd-json.json", &mutate_json(seed, &json), import_womd)?;
    }

    #[test]
    fn env_configs(edits in prop::collection::vec(any::<ByteEdit>(), 1..6), json in json_mutation()) {
        let seed = br#"{"vehicle_model": "kinematic", "plan_noise": {"lateral_m": 0.025},
            "reward": {"tracking_horizon": 10, "comfort": -0.5, "tracking_target": "plan"},
            "termination": {"off_road": true, "max_deviation_m": 4.0},
            "observation": {"previous_plan": true, "lqr_command": true, "plan_times_s": [0.1, 1.0]},
            "action": {"accel_scale": 1.0, "steering_rate_scale": 0.2, "residual_lqr": true},
            "perturbation": {"lateral_m": 0.5}, "actuator": {"delay_steps": 1}}"#;
        for bytes in [mutate_bytes(seed, &edits), mutate_json(seed, &json)] {
            if let Ok(config) = serde_json::from_slice::<EnvConfig>(&bytes) {
                let _ = config.validate();
            }
        }
    }

    #[test]
    fn json_edits_apply_to_any_json(json in json_mutation()) {
        // the mutator itself: any edit list keeps valid JSON valid
        let out = mutate_json(br#"{"a": [1, 2, {"b": null}], "c": "d"}"#, &json);
        prop_assert!(serde_json::from_slice::<serde_json::Value>(&out).is_ok());
    }
}

#[test]
fn the_mutators_change_their_input() {
    let seed = br#"{"a": [1, 2, 3], "b": {"c": 4.5}}"#;
    let edited = mutate_json(
        seed,
        &[JsonEdit {
            leaf: 1,
            kind: 0,
            value: 2,
        }],
    );
    assert_ne!(edited, seed.to_vec());
    let cut = mutate_bytes(
        seed,
        &[ByteEdit {
            at: 5,
            kind: 3,
            byte: 0,
            len: 0,
        }],
    );
    assert_eq!(cut, seed[..5].to_vec());
}
