//! Criterion benchmarks of one planner call on a generated scenario with dense traffic:
//! PDM-Closed (15 proposals, each forecast 4 s with LQR + kinematic bicycle) and IDM.

use criterion::{criterion_group, criterion_main, Criterion};
use gapsim_env::planner::{IdmPlanner, PdmClosed, Planner, PlannerInput};
use gapsim_env::scenario::generate::generate;
use gapsim_env::scenario::{AgentState, ScenarioType};
use gapsim_env::trajectory::Trajectory;

fn benches(c: &mut Criterion) {
    let s = generate(ScenarioType::NearMultipleVehicles, 11).expect("scenario");
    let f = s.history_frames + 30;
    let rows: Vec<Vec<AgentState>> = (f + 1 - 22..=f)
        .map(|k| s.agents.iter().map(|a| a.states[k]).collect())
        .collect();
    let input = PlannerInput {
        iteration: 30,
        episode_step: 30,
        time_us: s.ego[f].time_us,
        scenario: &s,
        frame: f,
        ego_history: &s.ego[f + 1 - 22..=f],
        agent_history: &rows,
        traffic_lights: &[],
    };
    let mut out = Trajectory::default();
    let mut pdm = PdmClosed::default();
    c.bench_function("pdm_closed_call_42_agents", |b| {
        b.iter(|| pdm.plan(&input, &mut out).unwrap())
    });
    let mut idm = IdmPlanner::default();
    c.bench_function("idm_planner_call_42_agents", |b| {
        b.iter(|| idm.plan(&input, &mut out).unwrap())
    });
}

criterion_group!(planners, benches);
criterion_main!(planners);
