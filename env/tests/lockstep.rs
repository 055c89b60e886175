//! The lockstep runner (one batch planner for all scenarios) gives exactly the results of
//! the per-scenario runner, and a failing batch call fails only the scenarios it planned.

use gapsim_env::dynamics::{ActuatorConfig, VehicleModel};
use gapsim_env::metrics::closed_loop_score;
use gapsim_env::planner::{BatchPlanner, LogReplay, PlanError, Planner, PlannerInput};
use gapsim_env::scenario::generate::generate;
use gapsim_env::scenario::{Scenario, ScenarioType};
use gapsim_env::sim::{run_batch, run_batch_lockstep, SimError, SimMode, SimulationHistory};
use gapsim_env::tracker::{Controller, ControllerKind};
use gapsim_env::trajectory::Trajectory;

/// Log replay for a whole batch, counting its calls.
struct BatchedLogReplay {
    calls: usize,
    largest: usize,
    fail_at_call: Option<usize>,
}

impl BatchPlanner for BatchedLogReplay {
    fn name(&self) -> &str {
        "batched-log-replay"
    }

    fn plan_batch(
        &mut self,
        inputs: &[PlannerInput<'_>],
        outs: &mut [&mut Trajectory],
    ) -> Result<(), PlanError> {
        self.calls += 1;
        self.largest = self.largest.max(inputs.len());
        if self.fail_at_call == Some(self.calls) {
            return Err(PlanError::Failed {
                planner: "batched-log-replay".to_owned(),
                reason: "asked to fail".to_owned(),
            });
        }
        for (input, out) in inputs.iter().zip(outs.iter_mut()) {
            LogReplay.plan(input, out)?;
        }
        Ok(())
    }
}

fn suite() -> Vec<Scenario> {
    [
        (ScenarioType::StartingLeftTurn, 5),
        (ScenarioType::FollowingLaneWithLead, 5),
        (ScenarioType::StoppingWithLead, 3),
    ]
    .iter()
    .map(|&(t, seed)| generate(t, seed).unwrap())
    .collect()
}

fn lqr() -> Box<dyn Controller> {
    ControllerKind::Lqr
        .build(VehicleModel::default(), ActuatorConfig::default())
        .unwrap()
}

fn result(s: &Scenario, h: &SimulationHistory) -> (Vec<[f64; 3]>, f64) {
    let egos = h.ego.iter().map(|e| [e.x, e.y, e.heading]).collect();
    (egos, closed_loop_score(s, h).score)
}

#[test]
fn lockstep_equals_per_scenario_runner() {
    let scenarios = suite();
    let mode = SimMode::ClosedLoopNonReactive;
    let expected = run_batch(
        &scenarios,
        mode,
        &|| Box::new(LogReplay),
        &lqr,
        &result,
        &|_, _| {},
    );
    let mut planner = BatchedLogReplay {
        calls: 0,
        largest: 0,
        fail_at_call: None,
    };
    let got = run_batch_lockstep(&scenarios, mode, &mut planner, &lqr, &result, &|_, _| {});
    assert_eq!(got.len(), 3);
    for (g, e) in got.iter().zip(&expected) {
        assert_eq!(g.as_ref().unwrap(), e.as_ref().unwrap());
    }
    // one call per iteration of the longest scenario, all three planned together
    let longest = scenarios.iter().map(|s| s.iterations).max().unwrap();
    assert_eq!(planner.calls, longest);
    assert_eq!(planner.largest, 3);
}

#[test]
fn a_failing_batch_call_fails_the_scenarios_it_planned() {
    let scenarios = suite();
    let mut planner = BatchedLogReplay {
        calls: 0,
        largest: 0,
        fail_at_call: Some(5),
    };
    let got = run_batch_lockstep(
        &scenarios,
        SimMode::ClosedLoopNonReactive,
        &mut planner,
        &lqr,
        &result,
        &|_, _| {},
    );
    for r in &got {
        match r {
            Err(SimError::Plan { iteration, .. }) => assert_eq!(*iteration, 4),
            other => panic!("expected a planner error at iteration 4, got {other:?}"),
        }
    }
    assert_eq!(planner.calls, 5);
}
