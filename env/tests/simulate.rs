//! The simulation loop: open loop follows the log, log replay + perfect tracking reproduces
//! the expert, LQR deviates a little, and bad planner output becomes an error for that
//! scenario while the rest of the batch runs.

use gapsim_env::dynamics::{ActuatorConfig, VehicleModel};
use gapsim_env::planner::{LogReplay, PlanError, Planner, PlannerInput, HISTORY_ENTRIES};
use gapsim_env::scenario::generate::generate;
use gapsim_env::scenario::{Scenario, ScenarioType};
use gapsim_env::sim::{run_batch, simulate, SimError, SimMode};
use gapsim_env::state::EgoState;
use gapsim_env::tracker::{Controller, ControllerKind};
use gapsim_env::trajectory::Trajectory;

fn scenario(t: ScenarioType) -> Scenario {
    generate(t, 5).unwrap()
}

fn controller(kind: ControllerKind) -> Box<dyn Controller> {
    kind.build(VehicleModel::default(), ActuatorConfig::default())
        .unwrap()
}

#[test]
fn open_loop_follows_the_log() {
    let s = scenario(ScenarioType::FollowingLaneWithLead);
    let h = simulate(
        &s,
        &mut LogReplay,
        controller(ControllerKind::Lqr).as_mut(),
        SimMode::OpenLoop,
    )
    .unwrap();
    assert_eq!(h.ego.len(), s.iterations + 1);
    assert_eq!(h.plans.len(), s.iterations);
    assert_eq!(h.agents.len(), s.iterations + 1);
    for (k, e) in h.ego.iter().enumerate() {
        assert_eq!(*e, s.ego[s.history_frames + k]);
    }
}

#[test]
fn log_replay_with_perfect_tracking_reproduces_the_expert() {
    let s = scenario(ScenarioType::StartingLeftTurn);
    let h = simulate(
        &s,
        &mut LogReplay,
        controller(ControllerKind::Perfect).as_mut(),
        SimMode::ClosedLoopNonReactive,
    )
    .unwrap();
    for (k, e) in h.ego.iter().enumerate() {
        let logged = s.ego[s.history_frames + k];
        assert!(
            (e.x - logged.x).abs() < 1e-9 && (e.y - logged.y).abs() < 1e-9,
            "iteration {k}"
        );
    }
}

#[test]
fn lqr_tracks_the_log_with_a_small_gap() {
    let s = scenario(ScenarioType::StartingRightTurn);
    let h = simulate(
        &s,
        &mut LogReplay,
        controller(ControllerKind::Lqr).as_mut(),
        SimMode::ClosedLoopNonReactive,
    )
    .unwrap();
    let max_dev = h
        .ego
        .iter()
        .enumerate()
        .map(|(k, e)| {
            let l = s.ego[s.history_frames + k];
            (e.x - l.x).hypot(e.y - l.y)
        })
        .fold(0.0, f64::max);
    // nuPlan's LQR lags and cuts turns by decimetres to about a metre, never by lanes
    assert!(max_dev > 0.01 && max_dev < 3.0, "{max_dev}");
}

#[test]
fn planner_sees_a_full_history_buffer() {
    struct Probe(Vec<usize>);
    impl Planner for Probe {
        fn name(&self) -> &str {
            "probe"
        }
        fn plan(&mut self, input: &PlannerInput, out: &mut Trajectory) -> Result<(), PlanError> {
            self.0.push(input.ego_history.len());
            assert_eq!(input.agent_history.len(), input.ego_history.len());
            assert_eq!(input.ego_history.last().unwrap().time_us, input.time_us);
            LogReplay.plan(input, out)
        }
    }
    let s = scenario(ScenarioType::HighMagnitudeSpeed);
    let mut p = Probe(vec![]);
    simulate(
        &s,
        &mut p,
        controller(ControllerKind::Lqr).as_mut(),
        SimMode::ClosedLoopNonReactive,
    )
    .unwrap();
    assert!(p.0.iter().all(|&n| n == HISTORY_ENTRIES), "{:?}", &p.0[..5]);
}

/// Returns the log cut to `keep_us` ahead, or with a NaN.
struct Broken {
    keep_us: i64,
    nan: bool,
}

impl Planner for Broken {
    fn name(&self) -> &str {
        "broken"
    }
    fn plan(&mut self, input: &PlannerInput, out: &mut Trajectory) -> Result<(), PlanError> {
        let log = &input.scenario.ego;
        let lo = input.frame;
        let hi = log.partition_point(|s| s.time_us <= input.time_us + self.keep_us);
        let mut states: Vec<EgoState> = log[lo..hi].to_vec();
        if self.nan {
            states[1].x = f64::NAN;
        }
        out.assign(&states).map_err(|source| PlanError::Trajectory {
            planner: "broken".into(),
            source,
        })
    }
}

#[test]
fn bad_plans_are_errors_for_their_scenario_and_the_batch_goes_on() {
    let s = scenario(ScenarioType::LowMagnitudeSpeed);
    let short = simulate(
        &s,
        &mut Broken {
            keep_us: 50_000,
            nan: false,
        },
        controller(ControllerKind::Lqr).as_mut(),
        SimMode::ClosedLoopNonReactive,
    );
    // a trajectory of one state cannot be built; one of 0.05 s does not reach the next step
    assert!(
        matches!(
            short,
            Err(SimError::Plan { iteration: 0, .. }) | Err(SimError::Control { iteration: 0, .. })
        ),
        "{short:?}"
    );
    let nan = simulate(
        &s,
        &mut Broken {
            keep_us: 8_000_000,
            nan: true,
        },
        controller(ControllerKind::Lqr).as_mut(),
        SimMode::ClosedLoopNonReactive,
    )
    .unwrap_err();
    assert!(nan.to_string().contains("non-finite"), "{nan}");

    let mut too_long = s.clone();
    too_long.iterations = 10_000;
    let scenarios = vec![
        s.clone(),
        too_long,
        scenario(ScenarioType::StoppingWithLead),
    ];
    let results = run_batch(
        &scenarios,
        SimMode::ClosedLoopNonReactive,
        &|| -> Box<dyn Planner> { Box::new(LogReplay) },
        &|| controller(ControllerKind::Lqr),
        &|_, h| h.ego.len(),
        &|_, _| {},
    );
    assert_eq!(results.len(), 3);
    assert!(results[0].as_ref().is_ok_and(|&n| n == 151));
    assert!(
        matches!(results[1], Err(SimError::TooShort { .. })),
        "{:?}",
        results[1]
    );
    assert!(results[2].as_ref().is_ok_and(|&n| n == 151));
}

/// Holds the current ego pose for 8 s.
struct Stand;

impl Planner for Stand {
    fn name(&self) -> &str {
        "stand"
    }
    fn plan(&mut self, input: &PlannerInput, out: &mut Trajectory) -> Result<(), PlanError> {
        let now = *input.ego_history.last().expect("history");
        let hold = EgoState {
            vx: 0.0,
            vy: 0.0,
            ax: 0.0,
            ay: 0.0,
            ..now
        };
        let later = EgoState {
            time_us: now.time_us + 8_000_000,
            ..hold
        };
        out.assign(&[hold, later])
            .map_err(|source| PlanError::Trajectory {
                planner: "stand".into(),
                source,
            })
    }
}

#[test]
fn reactive_agents_stop_behind_a_standing_ego() {
    let s = scenario(ScenarioType::StationaryInTraffic);
    let h = simulate(
        &s,
        &mut Stand,
        controller(ControllerKind::Perfect).as_mut(),
        SimMode::ClosedLoopReactive,
    )
    .unwrap();
    let moving_at_start = h.agents[0].iter().filter(|a| a.valid).count();
    assert!(moving_at_start >= 20, "{moving_at_start} IDM vehicles");
    let v = gapsim_env::vehicle::VehicleParameters::pacifica();
    for (k, row) in h.agents.iter().enumerate() {
        let eb = gapsim_env::geometry::OrientedBox::new(
            h.ego[k].center(v.rear_axle_to_center),
            v.length(),
            v.width,
        );
        for (i, a) in row.iter().enumerate() {
            if a.valid {
                let info = &h.agent_info[i];
                let ab = gapsim_env::geometry::OrientedBox::new(
                    gapsim_env::geometry::Pose::new(a.x, a.y, a.heading),
                    info.length,
                    info.width,
                );
                assert!(
                    !eb.intersects(&ab),
                    "IDM vehicle {} hits the standing ego at iteration {k}",
                    info.id
                );
            }
        }
    }
    // the queues ahead were released in the log at 9-14 s, but IDM agents drive off at once:
    // some agent has moved more than 20 m by the end
    let moved = (0..h.agent_info.len())
        .filter(|&i| h.agents[0][i].valid && h.agents[s.iterations][i].valid)
        .map(|i| {
            (h.agents[s.iterations][i].x - h.agents[0][i].x)
                .hypot(h.agents[s.iterations][i].y - h.agents[0][i].y)
        })
        .fold(0.0, f64::max);
    assert!(moved > 20.0, "{moved}");
}

#[test]
fn batches_are_identical_whatever_the_thread_count() {
    let scenarios: Vec<Scenario> = [
        ScenarioType::NearMultipleVehicles,
        ScenarioType::StartingLeftTurn,
        ScenarioType::ChangingLane,
    ]
    .into_iter()
    .map(scenario)
    .collect();
    let run = || {
        run_batch(
            &scenarios,
            SimMode::ClosedLoopReactive,
            &|| -> Box<dyn Planner> { Box::new(LogReplay) },
            &|| controller(ControllerKind::Lqr),
            &|s, h| {
                (
                    gapsim_env::metrics::closed_loop_score(s, h).score,
                    h.ego.clone(),
                    h.agents.clone(),
                )
            },
            &|_, _| {},
        )
    };
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap()
        .install(run);
    let two = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap()
        .install(run);
    assert_eq!(one.len(), two.len());
    for (a, b) in one.iter().zip(&two) {
        assert!(a == b, "results differ between 1 and 2 threads");
    }
}

/// The command line's and Python's mode and agents names map to the three modes; a bad name
/// or open loop with IDM agents is an error that says which.
#[test]
fn mode_and_agents_names_give_the_modes() {
    use gapsim_env::sim::{ModeNameError, AGENT_NAMES, MODE_NAMES};
    assert_eq!(
        (MODE_NAMES, AGENT_NAMES),
        (["closed", "open"], ["log", "idm"])
    );
    assert_eq!(
        SimMode::from_names("closed", "log"),
        Ok(SimMode::ClosedLoopNonReactive)
    );
    assert_eq!(
        SimMode::from_names("closed", "idm"),
        Ok(SimMode::ClosedLoopReactive)
    );
    assert_eq!(SimMode::from_names("open", "log"), Ok(SimMode::OpenLoop));
    assert_eq!(
        SimMode::from_names("open", "idm"),
        Err(ModeNameError::OpenWithIdm)
    );
    let e = SimMode::from_names("closed", "ghosts")
        .unwrap_err()
        .to_string();
    assert!(e.contains("unknown agents 'ghosts'"), "{e}");
    let e = SimMode::from_names("sideways", "log")
        .unwrap_err()
        .to_string();
    assert!(e.contains("unknown mode 'sideways'"), "{e}");
}
