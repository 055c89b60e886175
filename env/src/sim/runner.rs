//! The batched runner: many scenarios simulated in parallel (rayon), each with its own
//! planner and controller, results in scenario order whatever the thread count.

use super::{simulate, Episode, SimError, SimMode, SimulationHistory};
use crate::planner::{BatchPlanner, Planner};
use crate::scenario::Scenario;
use crate::tracker::Controller;
use rayon::prelude::*;
use std::panic::{catch_unwind, AssertUnwindSafe};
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

/// A scenario of [`run_batch_lockstep`]: running, or finished with its result.
enum Slot<T> {
    Running(Box<Episode>, Box<dyn Controller>),
    Done(Result<T, SimError>),
}

/// Like [`run_batch`], with one planner that plans all running scenarios in one call per
/// iteration (a neural network's batched forward pass): the scenarios advance in lockstep,
/// the controllers step in parallel. Each scenario's result equals [`simulate`]'s with a
/// per-scenario planner that plans as the batch planner does. A planner error fails the
/// scenarios of that call; the others go on.
pub fn run_batch_lockstep<T: Send>(
    scenarios: &[Scenario],
    mode: SimMode,
    planner: &mut dyn BatchPlanner,
    make_controller: &(dyn Fn() -> Box<dyn Controller> + Sync),
    evaluate: &(dyn Fn(&Scenario, &SimulationHistory) -> T + Sync),
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Vec<Result<T, SimError>> {
    let total = scenarios.len();
    let done = AtomicUsize::new(0);
    let finish = |r: Result<T, SimError>| {
        progress(done.fetch_add(1, Ordering::Relaxed) + 1, total);
        Slot::Done(r)
    };
    let mut slots: Vec<Slot<T>> = scenarios
        .iter()
        .map(|s| {
            let mut episode = Box::new(Episode::new());
            match episode.reset(s, mode, 0, None, true) {
                Ok(()) => {
                    let mut controller = make_controller();
                    controller.reset(episode.ego());
                    Slot::Running(episode, controller)
                }
                Err(e) => finish(Err(e)),
            }
        })
        .collect();
    loop {
        // plan every running scenario in one call
        let mut inputs = Vec::new();
        let mut outs = Vec::new();
        let mut meta = Vec::new();
        for (i, slot) in slots.iter_mut().enumerate() {
            if let Slot::Running(episode, _) = slot {
                let s = &scenarios[i];
                let (k, time_s) = (episode.iteration(), episode.time_s(s));
                let (input, out) = episode.planner_io(s);
                inputs.push(input);
                outs.push(out);
                meta.push((i, k, time_s));
            }
        }
        if inputs.is_empty() {
            break;
        }
        let planned = planner.plan_batch(&inputs, &mut outs);
        drop((inputs, outs));
        if let Err(source) = planned {
            for &(i, iteration, time_s) in &meta {
                slots[i] = finish(Err(SimError::Plan {
                    iteration,
                    time_s,
                    source: source.clone(),
                }));
            }
            continue;
        }
        // control and advance in parallel
        slots.par_iter_mut().enumerate().for_each(|(i, slot)| {
            let Slot::Running(episode, controller) = slot else {
                return;
            };
            let s = &scenarios[i];
            let stepped = catch_unwind(AssertUnwindSafe(|| {
                episode.accept_plan(s)?;
                episode.drive(s, mode, controller.as_mut())
            }))
            .unwrap_or_else(|p| Err(SimError::Panic(panic_message(&p))));
            match stepped {
                Ok(()) if !episode.is_over() => {}
                Ok(()) => {
                    let history = episode
                        .take_history(s)
                        .expect("the episode was reset to record");
                    *slot = finish(Ok(evaluate(s, &history)));
                }
                Err(e) => *slot = finish(Err(e)),
            }
        });
    }
    slots
        .into_iter()
        .map(|slot| match slot {
            Slot::Done(r) => r,
            Slot::Running(..) => unreachable!("the loop ends when no scenario runs"),
        })
        .collect()
}

fn panic_message(p: &Box<dyn std::any::Any + Send>) -> String {
    p.downcast_ref::<&str>()
        .map(|s| (*s).to_owned())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "panic".to_owned())
}
