//! The batched runner: many scenarios simulated in parallel (rayon), each with its own
//! planner and controller, results in scenario order whatever the thread count.

use super::{simulate, SimError, SimMode, SimulationHistory};
use crate::planner::Planner;
use crate::scenario::Scenario;
use crate::tracker::Controller;
use rayon::prelude::*;
use std::sync::atomic::{AtomicUsize, Ordering};

/// Simulates every scenario and applies `evaluate` to each history. `make_planner` and
/// `make_controller` build a fresh planner and controller per scenario; `progress(done,
/// total)` is called as scenarios finish. A failing scenario yields its error (a panic
/// included) and the others still run.
pub fn run_batch<T: Send>(
    scenarios: &[Scenario],
    mode: SimMode,
    make_planner: &(dyn Fn() -> Box<dyn Planner> + Sync),
    make_controller: &(dyn Fn() -> Box<dyn Controller> + Sync),
    evaluate: &(dyn Fn(&Scenario, &SimulationHistory) -> T + Sync),
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Vec<Result<T, SimError>> {
    let done = AtomicUsize::new(0);
    let total = scenarios.len();
    scenarios
        .par_iter()
        .map(|s| {
            let mut planner = make_planner();
            let mut controller = make_controller();
            let r =
                simulate(s, planner.as_mut(), controller.as_mut(), mode).map(|h| evaluate(s, &h));
            progress(done.fetch_add(1, Ordering::Relaxed) + 1, total);
            r
        })
        .collect()
}
