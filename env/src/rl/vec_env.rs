//! [`VecEnv`]: N closed-loop episodes stepped together over reused struct-of-arrays buffers,
//! in parallel with rayon (each env's work depends only on its own state and seeded
//! generator, so results do not depend on the thread count).

use super::env_planner::EnvPlanner;
use super::observation::plan_offsets_us;
use super::slot::{EnvOutput, Shared, Slot};
use super::{
    observation_layout, observation_size, AutoresetMode, EnvConfig, EpisodeStats, RlError,
    StepView, VectorEnv, REWARD_TERMS,
};
use crate::dynamics::{Command, VehicleModel};
use crate::planner::{BatchPlanner, PlannerInput};
use crate::scenario::Scenario;
use crate::sim::{Episode, SharedLog};
use crate::trajectory::Trajectory;
use crate::vehicle::VehicleParameters;
use rayon::prelude::*;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// Below this many envs the step runs on the calling thread.
const PARALLEL_MIN_ENVS: usize = 16;
/// Envs per rayon task.
const ENVS_PER_TASK: usize = 8;

/// Most environments one [`VecEnv`] holds (each keeps its episode's state, observation and
/// buffers; checked before any is allocated).
pub const MAX_NUM_ENVS: usize = 65_536;

/// The vectorized tracking environment (see the module docs of [`crate::rl`]).
pub struct VecEnv {
    scenarios: Arc<[Scenario]>,
    shared_logs: Vec<Arc<SharedLog>>,
    config: EnvConfig,
    model: VehicleModel,
    planner: EnvPlanner,
    slots: Vec<Slot>,
    obs_size: usize,
    plan_offsets_us: Vec<i64>,
    commands: Vec<(Command, [f64; 2])>,
    obs: Vec<f32>,
    final_obs: Vec<f32>,
    reward: Vec<f32>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
    terms: Vec<f32>,
    finished: Vec<EpisodeStats>,
    was_reset: bool,
}

impl VecEnv {
    /// `num_envs` envs over `scenarios` with `planner`, configured by `config`.
    pub fn new(
        scenarios: Arc<[Scenario]>,
        planner: EnvPlanner,
        num_envs: usize,
        config: EnvConfig,
    ) -> Result<Self, RlError> {
        config.validate()?;
        if !(1..=MAX_NUM_ENVS).contains(&num_envs) {
            return Err(RlError::Config {
                field: "num_envs",
                problem: format!("is {num_envs}, expected 1 to {MAX_NUM_ENVS}"),
            });
        }
        if scenarios.is_empty() {
            return Err(RlError::Config {
                field: "scenarios",
                problem: "the scenario list is empty".into(),
            });
        }
        let model = config.vehicle()?;
        let obs_size = observation_size(&config.observation);
        let slots = (0..num_envs)
            .map(|_| Slot::new(&config, &scenarios))
            .collect::<Result<Vec<_>, _>>()?;
        // log agents read their states in place (IDM agents are simulated)
        let shared_logs = scenarios
            .iter()
            .map(|s| Arc::new(SharedLog::new(s, !config.reactive_agents)))
            .collect();
        Ok(Self {
            scenarios,
            shared_logs,
            model,
            planner,
            slots,
            obs_size,
            plan_offsets_us: plan_offsets_us(&config.observation).collect(),
            commands: vec![(Command::default(), [0.0; 2]); num_envs],
            obs: vec![0.0; num_envs * obs_size],
            final_obs: vec![0.0; num_envs * obs_size],
            reward: vec![0.0; num_envs],
            terminated: vec![false; num_envs],
            truncated: vec![false; num_envs],
            terms: vec![0.0; num_envs * REWARD_TERMS],
            finished: Vec::with_capacity(num_envs),
            config,
            was_reset: false,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &EnvConfig {
        &self.config
    }

    /// The exact observation layout (see [`observation_layout`]).
    pub fn observation_layout(&self) -> String {
        observation_layout(&self.config.observation)
    }

    /// The scenarios episodes are drawn from.
    pub fn scenarios(&self) -> &[Scenario] {
        &self.scenarios
    }

    /// The episode of env `env` (its ego, agents, current plan). Stepping samples a
    /// log-replay plan from the log in place; the first call after a step builds it as the
    /// episode's trajectory (an allocation).
    pub fn episode(&self, env: usize) -> &Episode {
        let slot = &self.slots[env];
        slot.episode
            .materialize_plan(&self.scenarios[slot.scenario]);
        &slot.episode
    }

    /// The index of the scenario env `env` is running.
    pub fn scenario_index(&self, env: usize) -> usize {
        self.slots[env].scenario
    }

    /// Resets the envs selected by `mask` (all when `None`). With a seed, env `i`'s generator
    /// restarts from (`seed`, `i`); without one, it goes on (seed 0 before the first reset).
    pub fn reset_envs(
        &mut self,
        seed: Option<u64>,
        mask: Option<&[bool]>,
    ) -> Result<StepView<'_>, RlError> {
        let n = self.slots.len();
        if let Some(m) = mask {
            if m.len() != n {
                return Err(RlError::Config {
                    field: "reset_mask",
                    problem: format!("expected {n} values, got {}", m.len()),
                });
            }
        }
        let seed = seed.or((!self.was_reset).then_some(0));
        for (i, slot) in self.slots.iter_mut().enumerate() {
            if mask.is_none_or(|m| m[i]) {
                if let Some(seed) = seed {
                    slot.reseed(seed, i);
                }
                slot.force_reset = true;
            }
        }
        self.was_reset = true;
        self.run_step(true)?;
        Ok(self.view())
    }

    /// One step with physical commands (acceleration [m/s^2], steering rate [rad/s]), one per
    /// env, applied unscaled and unclipped; the reward's action terms see them normalised by
    /// the action scales. For driving the env with a classical tracker.
    pub fn step_commands(&mut self, commands: &[Command]) -> Result<StepView<'_>, RlError> {
        let n = self.slots.len();
        if commands.len() != n {
            return Err(RlError::ActionShape {
                expected: n,
                num_envs: n,
                action_size: 1,
                got: commands.len(),
            });
        }
        let a = self.config.action;
        for (env, (slot, c)) in self.commands.iter_mut().zip(commands).enumerate() {
            for (component, v) in [c.accel, c.steering_rate].into_iter().enumerate() {
                if !v.is_finite() {
                    return Err(RlError::NonFiniteAction {
                        env,
                        component,
                        name: ACTION_NAMES[component],
                        value: v as f32,
                    });
                }
            }
            *slot = (
                *c,
                [
                    c.accel / a.accel_scale,
                    c.steering_rate / a.steering_rate_scale,
                ],
            );
        }
        self.checked_step()
    }

    fn checked_step(&mut self) -> Result<StepView<'_>, RlError> {
        if !self.was_reset {
            return Err(RlError::NotReset);
        }
        self.run_step(false)?;
        Ok(self.view())
    }

    fn run_step(&mut self, resetting: bool) -> Result<(), RlError> {
        let Self {
            scenarios,
            shared_logs,
            config,
            model,
            planner,
            slots,
            obs_size,
            plan_offsets_us,
            commands,
            obs,
            final_obs,
            reward,
            terminated,
            truncated,
            terms,
            finished,
            ..
        } = self;
        let (factory, batch) = match planner {
            EnvPlanner::PerEpisode(f) => (Some(&*f), None),
            EnvPlanner::Batched(b) => (None, Some(b)),
        };
        let vehicle = VehicleParameters::pacifica();
        let sh = Shared {
            scenarios,
            shared_logs,
            config,
            model,
            factory,
            num_envs: slots.len(),
            ego_radius: 0.5 * vehicle.length().hypot(vehicle.width),
            vehicle,
            plan_offsets_us,
            resetting,
            failed: AtomicBool::new(false),
        };
        let d = *obs_size;
        let work = |(i, (((slot, &c), (o, f)), ((r, t), (te, tr)))): WorkItem| {
            let out = EnvOutput {
                obs: o,
                final_obs: f,
                reward: r,
                terms: t,
                terminated: te,
                truncated: tr,
            };
            slot.step(i, &sh, c, out);
        };
        if slots.len() < PARALLEL_MIN_ENVS {
            slots
                .iter_mut()
                .zip(commands.iter())
                .zip(obs.chunks_mut(d).zip(final_obs.chunks_mut(d)))
                .zip(
                    reward
                        .iter_mut()
                        .zip(terms.chunks_mut(REWARD_TERMS))
                        .zip(terminated.iter_mut().zip(truncated.iter_mut())),
                )
                .enumerate()
                .for_each(work);
        } else {
            slots
                .par_iter_mut()
                .zip(commands.par_iter())
                .zip(obs.par_chunks_mut(d).zip(final_obs.par_chunks_mut(d)))
                .zip(
                    reward
                        .par_iter_mut()
                        .zip(terms.par_chunks_mut(REWARD_TERMS))
                        .zip(terminated.par_iter_mut().zip(truncated.par_iter_mut())),
                )
                .enumerate()
                .with_min_len(ENVS_PER_TASK)
                .for_each(work);
        }
        if sh.failed.load(Ordering::Relaxed) {
            if let Some(e) = slots.iter_mut().find_map(|s| s.error.take()) {
                return Err(e);
            }
        }
        if let Some(batch) = batch {
            plan_batch(batch.as_mut(), slots, &sh, obs, d)?;
        }
        // the episodes that ended, in env order
        finished.clear();
        for (i, slot) in slots.iter_mut().enumerate() {
            if terminated[i] || truncated[i] {
                finished.extend(slot.finished.take());
            }
        }
        Ok(())
    }

    fn view(&self) -> StepView<'_> {
        StepView {
            obs: &self.obs,
            reward: &self.reward,
            terminated: &self.terminated,
            truncated: &self.truncated,
            final_obs: &self.final_obs,
            finished: &self.finished,
        }
    }
}

/// One env's share of a step: index, slot, command, observation and final-observation
/// rows, reward, reward-term row, termination and truncation flags.
type WorkItem<'a> = (
    usize,
    (
        (
            (&'a mut Slot, &'a (Command, [f64; 2])),
            (&'a mut [f32], &'a mut [f32]),
        ),
        ((&'a mut f32, &'a mut [f32]), (&'a mut bool, &'a mut bool)),
    ),
);

/// Names of the action components.
const ACTION_NAMES: [&str; 2] = ["acceleration", "steering_rate"];

/// Plans every env awaiting a plan with the batch planner, then writes their observations.
fn plan_batch(
    planner: &mut dyn BatchPlanner,
    slots: &mut [Slot],
    sh: &Shared,
    obs: &mut [f32],
    d: usize,
) -> Result<(), RlError> {
    let mut inputs: Vec<PlannerInput> = Vec::with_capacity(slots.len());
    let mut outs: Vec<&mut Trajectory> = Vec::with_capacity(slots.len());
    let mut waiting: Vec<usize> = Vec::with_capacity(slots.len());
    for (i, slot) in slots.iter_mut().enumerate() {
        if slot.awaiting_plan && !slot.needs_reset {
            let scenario = &sh.scenarios[slot.scenario];
            let (input, out) = slot.episode.planner_io(scenario);
            inputs.push(input);
            outs.push(out);
            waiting.push(i);
        }
    }
    if waiting.is_empty() {
        return Ok(());
    }
    let result = planner.plan_batch(&inputs, &mut outs);
    drop((inputs, outs));
    result.map_err(|e| RlError::Planner {
        reason: e.to_string(),
    })?;
    for &i in &waiting {
        let slot = &mut slots[i];
        let scenario = &sh.scenarios[slot.scenario];
        slot.episode
            .accept_plan(scenario)
            .and_then(|()| slot.add_plan_noise(sh))
            .map_err(|e| e.to_string())
            .and_then(|()| slot.refresh_base(sh).map_err(|e| e.to_string()))
            .map_err(|e| RlError::Planner {
                reason: format!("env {i}: {e}"),
            })?;
        slot.awaiting_plan = false;
        slot.observe(sh, &mut obs[i * d..(i + 1) * d]);
    }
    Ok(())
}

impl VectorEnv for VecEnv {
    fn num_envs(&self) -> usize {
        self.slots.len()
    }

    fn observation_size(&self) -> usize {
        self.obs_size
    }

    fn action_size(&self) -> usize {
        2
    }

    fn autoreset_mode(&self) -> AutoresetMode {
        self.config.autoreset
    }

    fn reset(&mut self, seed: u64) -> Result<StepView<'_>, RlError> {
        self.reset_envs(Some(seed), None)
    }

    fn reward_terms(&self) -> Option<&[f32]> {
        Some(&self.terms)
    }

    fn step(&mut self, actions: &[f32]) -> Result<StepView<'_>, RlError> {
        let n = self.slots.len();
        if actions.len() != 2 * n {
            return Err(RlError::ActionShape {
                expected: 2 * n,
                num_envs: n,
                action_size: 2,
                got: actions.len(),
            });
        }
        let a = self.config.action;
        for (env, (slot, row)) in self
            .commands
            .iter_mut()
            .zip(actions.chunks_exact(2))
            .enumerate()
        {
            for (component, &v) in row.iter().enumerate() {
                if !v.is_finite() {
                    return Err(RlError::NonFiniteAction {
                        env,
                        component,
                        name: ACTION_NAMES[component],
                        value: v,
                    });
                }
            }
            let u = [
                f64::from(row[0]).clamp(-1.0, 1.0),
                f64::from(row[1]).clamp(-1.0, 1.0),
            ];
            *slot = (a.command(u, self.slots[env].base_command()), u);
        }
        self.checked_step()
    }
}
