//! One env of the pool: its episode, planner, plan memory and the bookkeeping of the episode
//! in progress ([`Slot`]), and the environment-wide state every env reads ([`Shared`]).

use super::env_planner::PlannerFactory;
use super::observation::{write_observation, ObservationInput};
use super::plan_noise::{clipped_normal, PlanErrors};
use super::termination::{at_fault_collision, off_road};
use super::{
    AutoresetMode, BaseTracker, DoneReason, EnvConfig, EpisodeOrder, EpisodeStats, RewardInput,
    RewardTerms, RlError, TrackingTarget, MAX_TRACKING_HORIZON, REWARD_TERMS,
};
use crate::dynamics::{Actuator, Command, MotionModel, VehicleModel};
use crate::geometry::{wrap_angle, Pose};
use crate::metrics::closed_loop_score;
use crate::planner::Planner;
use crate::scenario::Scenario;
use crate::sim::{Episode, SharedLog, SimError, SimMode};
use crate::state::{us_to_s, EgoState};
use crate::tracker::{ClassicTracker, TrackError, Tracker};
use crate::trajectory::{PlanView, Trajectory};
use crate::vehicle::VehicleParameters;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// Plan length reserved per env: 8 s at 10 Hz and the current state (log replay, PDM).
pub(super) const PLAN_STATES: usize = 81;
/// Scenarios tried when an episode cannot start on the one drawn.
pub(super) const START_ATTEMPTS: usize = 16;
/// The environment-wide state every env reads.
pub(super) struct Shared<'a> {
    pub(super) scenarios: &'a [Scenario],
    /// The scenarios' logs for reading in place.
    pub(super) shared_logs: &'a [Arc<SharedLog>],
    pub(super) config: &'a EnvConfig,
    pub(super) model: &'a VehicleModel,
    pub(super) factory: Option<&'a PlannerFactory>,
    pub(super) num_envs: usize,
    pub(super) vehicle: VehicleParameters,
    /// Half the ego box's diagonal [m].
    pub(super) ego_radius: f64,
    /// `config.observation.plan_times_s` as offsets [us].
    pub(super) plan_offsets_us: &'a [i64],
    /// This pass is a reset: only envs marked `force_reset` start over, the others idle.
    pub(super) resetting: bool,
    /// Set when an env's step fails (its `error`).
    pub(super) failed: AtomicBool,
}

/// The positions that the last plans predicted for the steps after they were made (the
/// targets of a tracking horizon longer than one plan), in a fixed ring: no allocation.
pub(super) struct PlanMemory {
    /// `predictions[p][k]`: plan `p`'s position for `k + 1` steps after its time (NaN where
    /// the plan ended before).
    pub(super) predictions: [[[f64; 2]; MAX_TRACKING_HORIZON]; MAX_TRACKING_HORIZON],
    /// The ring slot of the newest plan.
    pub(super) newest: usize,
    /// Plans held (at most the horizon).
    pub(super) len: usize,
}

impl PlanMemory {
    pub(super) fn new() -> Self {
        Self {
            predictions: [[[f64::NAN; 2]; MAX_TRACKING_HORIZON]; MAX_TRACKING_HORIZON],
            newest: 0,
            len: 0,
        }
    }

    pub(super) fn clear(&mut self) {
        self.len = 0;
    }

    /// Records a plan made at `now` (`predict`: its position for a time, `None` past its
    /// end) for `horizon` steps of `step_us` each, as the newest of at most `horizon` plans.
    pub(super) fn record(
        &mut self,
        now: i64,
        step_us: i64,
        horizon: usize,
        predict: impl Fn(i64) -> Option<[f64; 2]>,
    ) {
        self.newest = (self.newest + 1) % MAX_TRACKING_HORIZON;
        self.len = (self.len + 1).min(horizon);
        for (k, p) in self.predictions[self.newest][..horizon]
            .iter_mut()
            .enumerate()
        {
            *p = predict(now + (k as i64 + 1) * step_us).unwrap_or([f64::NAN; 2]);
        }
    }

    /// Distances from `(x, y)` to what the held plans predicted for the next step's time,
    /// newest first, into `out`; returns how many (plans whose prediction ended are
    /// skipped).
    pub(super) fn deviations(
        &self,
        x: f64,
        y: f64,
        out: &mut [f64; MAX_TRACKING_HORIZON],
    ) -> usize {
        let mut n = 0;
        for age in 0..self.len {
            let p = (self.newest + MAX_TRACKING_HORIZON - age) % MAX_TRACKING_HORIZON;
            let [px, py] = self.predictions[p][age];
            if px.is_finite() && py.is_finite() {
                out[n] = (x - px).hypot(y - py);
                n += 1;
            }
        }
        n
    }
}

/// One env: its episode and the bookkeeping of the episode in progress.
pub(super) struct Slot {
    pub(super) episode: Episode,
    /// The last plans' predictions (used when `reward.tracking_horizon` > 1).
    pub(super) plans: Box<PlanMemory>,
    pub(super) planner: Option<Box<dyn Planner>>,
    /// A plan's states while plan noise perturbs them.
    pub(super) scratch: Vec<EgoState>,
    /// The current plan before its noise (kept with `plan_noise.clean_targets`).
    pub(super) clean: Trajectory,
    /// The plan before the current one (kept when the observation has `previous_plan`).
    pub(super) previous: Trajectory,
    /// Whether `previous` holds this episode's previous plan.
    pub(super) has_previous: bool,
    /// The base tracker's command for the current state and plan (with
    /// `action.residual_lqr` or `observation.lqr_command`).
    pub(super) base: Option<Box<BaseCommand>>,
    pub(super) actuator: Actuator,
    pub(super) rng: ChaCha8Rng,
    pub(super) scenario: usize,
    pub(super) started: usize,
    pub(super) prev_action: [f64; 2],
    pub(super) episode_return: f64,
    pub(super) length: usize,
    pub(super) term_sums: [f64; REWARD_TERMS],
    pub(super) needs_reset: bool,
    pub(super) force_reset: bool,
    pub(super) awaiting_plan: bool,
    // outputs of the last step beside the env's rows
    pub(super) finished: Option<EpisodeStats>,
    pub(super) error: Option<RlError>,
}

/// One env's rows of the step's outputs.
pub(super) struct EnvOutput<'a> {
    pub(super) obs: &'a mut [f32],
    pub(super) final_obs: &'a mut [f32],
    pub(super) reward: &'a mut f32,
    pub(super) terms: &'a mut [f32],
    pub(super) terminated: &'a mut bool,
    pub(super) truncated: &'a mut bool,
}

impl Slot {
    pub(super) fn new(config: &EnvConfig, scenarios: &[Scenario]) -> Result<Self, RlError> {
        // rows of agents are copied only when simulated (log agents are read in place)
        let agents = if config.reactive_agents {
            scenarios.iter().map(|s| s.agents.len()).max().unwrap_or(0)
        } else {
            0
        };
        let lights = scenarios
            .iter()
            .map(|s| s.traffic_lights.len())
            .max()
            .unwrap_or(0);
        Ok(Self {
            episode: Episode::with_capacity(agents, lights, PLAN_STATES),
            plans: Box::new(PlanMemory::new()),
            planner: None,
            scratch: Vec::with_capacity(PLAN_STATES),
            previous: plan_buffer(),
            clean: plan_buffer(),
            has_previous: false,
            base: (config.action.residual_lqr || config.observation.lqr_command)
                .then(|| Box::new(BaseCommand::new(config.action.base_tracker))),
            actuator: Actuator::new(config.actuator).map_err(|e| RlError::Config {
                field: "actuator",
                problem: e.to_string(),
            })?,
            rng: ChaCha8Rng::seed_from_u64(0),
            scenario: 0,
            started: 0,
            prev_action: [0.0; 2],
            episode_return: 0.0,
            length: 0,
            term_sums: [0.0; REWARD_TERMS],
            needs_reset: true,
            force_reset: false,
            awaiting_plan: false,
            finished: None,
            error: None,
        })
    }

    pub(super) fn reseed(&mut self, seed: u64, env: usize) {
        self.rng = ChaCha8Rng::seed_from_u64(seed);
        self.rng.set_stream(env as u64);
        self.started = 0;
    }

    pub(super) fn scenario_of<'a>(&self, sh: &Shared<'a>) -> &'a Scenario {
        &sh.scenarios[self.scenario]
    }

    /// Starts a new episode (drawing its scenario, start iteration and perturbation) and,
    /// with a per-episode planner, plans its first iteration.
    pub(super) fn start(&mut self, env: usize, sh: &Shared) -> Result<(), RlError> {
        let mut last_error = String::new();
        for _ in 0..START_ATTEMPTS {
            self.scenario = match sh.config.order {
                EpisodeOrder::Random => self.rng.random_range(0..sh.scenarios.len()),
                EpisodeOrder::Sequential => (env + self.started * sh.num_envs) % sh.scenarios.len(),
            };
            self.started += 1;
            match self.try_start(sh) {
                Ok(()) => {
                    self.prev_action = [0.0; 2];
                    self.episode_return = 0.0;
                    self.length = 0;
                    self.term_sums = [0.0; REWARD_TERMS];
                    self.plans.clear();
                    self.has_previous = false;
                    self.needs_reset = false;
                    return Ok(());
                }
                Err(e) => last_error = e,
            }
        }
        Err(RlError::Reset {
            env,
            scenario: self.scenario,
            reason: last_error,
        })
    }

    pub(super) fn try_start(&mut self, sh: &Shared) -> Result<(), String> {
        let scenario = self.scenario_of(sh);
        let config = sh.config;
        let start = if config.random_start {
            self.rng.random_range(0..scenario.iterations.max(1))
        } else {
            0
        };
        let ego = config.perturbation.map(|p| {
            let frame = scenario.history_frames + start;
            let mut e = scenario.ego[frame.min(scenario.frames() - 1)];
            let mut draw = |bound: f64| {
                if bound > 0.0 {
                    self.rng.random_range(-bound..=bound)
                } else {
                    0.0
                }
            };
            let (lateral, dh, dv) = (draw(p.lateral_m), draw(p.heading_rad), draw(p.speed_mps));
            let (s, c) = e.heading.sin_cos();
            e.x -= s * lateral;
            e.y += c * lateral;
            e.heading = wrap_angle(e.heading + dh);
            e.vx = (e.vx + dv).max(0.0);
            e
        });
        let mode = if config.reactive_agents {
            SimMode::ClosedLoopReactive
        } else {
            SimMode::ClosedLoopNonReactive
        };
        let record = config.episode_metrics && start == 0;
        let shared = &sh.shared_logs[self.scenario];
        self.episode
            .reset_with_shared_log(scenario, shared, mode, start, ego, record)
            .map_err(|e| e.to_string())?;
        self.actuator.reset(self.episode.ego());
        match sh.factory {
            Some(factory) => {
                let planner = self.planner.insert(factory(scenario));
                self.episode
                    .plan_windowed(scenario, planner.as_mut())
                    .map_err(|e| e.to_string())?;
                self.add_plan_noise(sh).map_err(|e| e.to_string())?;
                self.refresh_base(sh).map_err(|e| e.to_string())?;
                self.awaiting_plan = false;
            }
            None => self.awaiting_plan = true,
        }
        Ok(())
    }

    /// One step of this env under `command` (normalised action `u`), writing its outputs:
    /// the new observation (per-episode planners) and the final one where the episode ends.
    pub(super) fn step(
        &mut self,
        env: usize,
        sh: &Shared,
        (command, u): (Command, [f64; 2]),
        out: EnvOutput,
    ) {
        self.finished = None;
        self.error = None;
        *out.reward = 0.0;
        out.terms.fill(0.0);
        *out.terminated = false;
        *out.truncated = false;
        if let Err(e) = self.try_step(env, sh, (command, u), out) {
            self.error = Some(e);
            sh.failed.store(true, Ordering::Relaxed);
        }
    }

    pub(super) fn try_step(
        &mut self,
        env: usize,
        sh: &Shared,
        (command, u): (Command, [f64; 2]),
        out: EnvOutput,
    ) -> Result<(), RlError> {
        if sh.resetting && !self.force_reset {
            return Ok(());
        }
        if sh.resetting || self.needs_reset {
            self.force_reset = false;
            self.start(env, sh)?;
            if !self.awaiting_plan {
                self.observe(sh, out.obs);
            }
            return Ok(());
        }
        let mut done = self.act(sh, command, u, &mut *out.reward, &mut *out.terms);
        if done.is_none() {
            if sh.config.observation.previous_plan {
                let scenario = &sh.scenarios[self.scenario];
                self.has_previous = self
                    .previous
                    .assign(self.episode.plan_states(scenario))
                    .is_ok();
            }
            if let Some(planner) = self.planner.as_mut() {
                let scenario = &sh.scenarios[self.scenario];
                let planned = self
                    .episode
                    .plan_windowed(scenario, planner.as_mut())
                    .and_then(|()| self.add_plan_noise(sh))
                    .map_err(|e| e.to_string())
                    .and_then(|()| self.refresh_base(sh).map_err(|e| e.to_string()));
                if let Err(e) = planned {
                    done = Some((DoneReason::Failure, Some(e)));
                }
            } else {
                self.awaiting_plan = true;
            }
        }
        let Some((reason, error)) = done else {
            if !self.awaiting_plan {
                self.observe(sh, out.obs);
            }
            return Ok(());
        };
        // the final observation: the new state against the last plan
        self.observe(sh, out.final_obs);
        *out.terminated = reason.is_termination();
        *out.truncated = !*out.terminated;
        let scenario = self.scenario_of(sh);
        let cls = (sh.config.episode_metrics
            && reason == DoneReason::EndOfScenario
            && self.episode.start_iteration() == 0)
            .then(|| self.episode.take_history(scenario))
            .flatten()
            .map(|h| closed_loop_score(scenario, &h).score);
        self.finished = Some(EpisodeStats {
            env,
            scenario: self.scenario,
            episode_return: self.episode_return,
            length: self.length,
            terms: self.term_sums,
            reason,
            error,
            cls,
        });
        match sh.config.autoreset {
            AutoresetMode::NextStep => {
                out.obs.copy_from_slice(out.final_obs);
                self.needs_reset = true;
            }
            AutoresetMode::SameStep => {
                self.start(env, sh)?;
                if !self.awaiting_plan {
                    self.observe(sh, out.obs);
                }
            }
        }
        Ok(())
    }

    /// Applies the command, advances the episode and scores the step; returns why the
    /// episode ended, if it did.
    pub(super) fn act(
        &mut self,
        sh: &Shared,
        command: Command,
        u: [f64; 2],
        reward: &mut f32,
        terms: &mut [f32],
    ) -> Option<(DoneReason, Option<String>)> {
        let scenario = &sh.scenarios[self.scenario];
        let config = sh.config;
        let (now, next) = self.episode.step_times(scenario);
        let horizon = config.reward.tracking_horizon;
        // the reward's plan: the one observed, or the one before its noise
        let clean = config.plan_noise.is_some_and(|n| n.clean_targets);
        let target_plan = if clean {
            PlanView::Trajectory(&self.clean)
        } else {
            self.episode.plan_view()
        };
        if horizon > 1 {
            self.plans.record(now, next - now, horizon, |t| {
                target_plan.pose_at(t).ok().map(|p| [p.x, p.y])
            });
        }
        let prev = *self.episode.ego();
        let applied = self.actuator.apply(command);
        let state = sh.model.propagate(&prev, applied, next - now);
        let target = match config.reward.tracking_target {
            TrackingTarget::Plan => target_plan.pose_at(next),
            TrackingTarget::Expert => {
                let e = scenario.ego[(self.episode.frame() + 1).min(scenario.frames() - 1)];
                Ok(Pose::new(e.x, e.y, e.heading))
            }
        };
        if let Err(e) = self.episode.advance(scenario, state) {
            return Some((DoneReason::Failure, Some(e.to_string())));
        }
        let deviation = match target {
            Ok(p) => (state.x - p.x).hypot(state.y - p.y),
            Err(e) => return Some((DoneReason::Failure, Some(e.to_string()))),
        };
        let mut deviations = [deviation; MAX_TRACKING_HORIZON];
        let held = if horizon > 1 {
            self.plans.deviations(state.x, state.y, &mut deviations)
        } else {
            1
        };
        let t = &config.termination;
        let done = if t.max_deviation_m.is_some_and(|d| deviation > d) {
            Some((DoneReason::Deviation, None))
        } else if t.collision
            && at_fault_collision(&state, &self.episode, scenario, &sh.vehicle, sh.ego_radius)
        {
            Some((DoneReason::Collision, None))
        } else if t.off_road && off_road(&state, scenario, &sh.vehicle, t.off_road_margin_m) {
            Some((DoneReason::OffRoad, None))
        } else if self.episode.is_over() {
            Some((DoneReason::EndOfScenario, None))
        } else {
            None
        };
        let step_terms = RewardTerms::compute(
            &config.reward,
            &RewardInput {
                // the current plan's own prediction is always held (its first entry)
                deviations: &deviations[..held.max(1)],
                u,
                u_prev: self.prev_action,
                state: &state,
                prev: &prev,
                dt: us_to_s(next - now),
                rear_axle_to_center: sh.vehicle.rear_axle_to_center,
                terminated: done.as_ref().is_some_and(|(r, _)| r.is_termination()),
            },
        );
        let total = step_terms.total();
        *reward = total as f32;
        self.episode_return += total;
        for ((sum, out), t) in self.term_sums.iter_mut().zip(terms).zip(step_terms.0) {
            *sum += t;
            *out = t as f32;
        }
        self.length += 1;
        self.prev_action = u;
        done
    }

    /// Computes the base tracker's command for the current state and plan (a no-op without
    /// `action.residual_lqr` and `observation.lqr_command`). A log-replay plan is copied
    /// into the command's own buffer (no allocation once warm).
    pub(super) fn refresh_base(&mut self, sh: &Shared) -> Result<(), TrackError> {
        let Some(base) = self.base.as_deref_mut() else {
            return Ok(());
        };
        let scenario = &sh.scenarios[self.scenario];
        let (now, next) = self.episode.step_times(scenario);
        let plan = match self.episode.plan_view() {
            PlanView::Trajectory(t) => t,
            PlanView::Window(_) => {
                base.plan.assign(self.episode.plan_states(scenario))?;
                &base.plan
            }
        };
        base.command = base.tracker.track(now, next, self.episode.ego(), plan)?;
        Ok(())
    }

    /// The base command as [`refresh_base`](Self::refresh_base) last computed it (zero
    /// without one).
    pub(super) fn base_command(&self) -> Command {
        self.base
            .as_ref()
            .map_or_else(Command::default, |b| b.command)
    }

    /// Perturbs the plan just accepted by the configured plan noise (a no-op without).
    pub(super) fn add_plan_noise(&mut self, sh: &Shared) -> Result<(), SimError> {
        let Some(noise) = sh.config.plan_noise else {
            return Ok(());
        };
        let scenario = &sh.scenarios[self.scenario];
        let now = self.episode.now_us(scenario);
        let rng = &mut self.rng;
        let errors = PlanErrors {
            longitudinal: clipped_normal(rng, noise.longitudinal_m),
            lateral: clipped_normal(rng, noise.lateral_m),
            rotation: clipped_normal(rng, noise.rotation_rad),
            heading: clipped_normal(rng, noise.heading_rad),
            speed: clipped_normal(rng, noise.speed_ratio),
        };
        let clean = noise.clean_targets.then_some(&mut self.clean);
        self.episode
            .perturb_plan(scenario, &mut self.scratch, clean, |states| {
                errors.apply(states, now)
            })
    }

    pub(super) fn observe(&self, sh: &Shared, out: &mut [f32]) {
        let scenario = self.scenario_of(sh);
        let input = ObservationInput {
            scenario: Some(scenario),
            ego: self.episode.ego(),
            agents: self.episode.agents(),
            plan: self.episode.plan_view(),
            previous_plan: self
                .has_previous
                .then_some(PlanView::Trajectory(&self.previous)),
            now_us: self.episode.now_us(scenario),
            prev_action: self.prev_action,
            lqr_command: {
                let c = self.base_command();
                [c.accel, c.steering_rate]
            },
        };
        let offsets = sh.plan_offsets_us.iter().copied();
        write_observation(&sh.config.observation, &input, offsets, out);
    }
}

/// The base tracker's command for an episode's current state and plan, with the tracker
/// (LQR reuses its fit while the plan is the same) and the buffer a log-replay plan is
/// copied into.
#[derive(Debug)]
pub(super) struct BaseCommand {
    pub(super) tracker: ClassicTracker,
    pub(super) plan: Trajectory,
    pub(super) command: Command,
}

impl BaseCommand {
    pub(super) fn new(kind: BaseTracker) -> Self {
        Self {
            tracker: kind.build(),
            plan: plan_buffer(),
            command: Command::default(),
        }
    }
}

/// An empty trajectory with room for a plan of [`PLAN_STATES`] states.
pub(super) fn plan_buffer() -> Trajectory {
    let mut t = Trajectory::default();
    t.reserve(PLAN_STATES);
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plan_memory_reads_what_each_plan_predicted_for_the_step() {
        // two consecutive plans at 10 Hz: the one made at t = 0 drives along x at 10 m/s,
        // the one made at t = 0.1 s at 9 m/s from x = 1.1
        let step = 100_000;
        let mut m = PlanMemory::new();
        let mut out = [0.0; MAX_TRACKING_HORIZON];
        m.record(0, step, 3, |t| Some([10.0 * us_to_s(t), 0.0]));
        // the step 0 -> 0.1 s lands at x = 0.9: 0.1 m short of the only plan's 1.0
        assert_eq!(m.deviations(0.9, 0.0, &mut out), 1);
        assert!((out[0] - 0.1).abs() < 1e-12);
        m.record(step, step, 3, |t| {
            Some([1.1 + 9.0 * us_to_s(t - step), 0.0])
        });
        // the step 0.1 -> 0.2 s lands at x = 2.0: the new plan predicted 2.0, the old 2.0
        // too; at x = 1.9 both are 0.1 m away
        assert_eq!(m.deviations(1.9, 0.0, &mut out), 2);
        assert!((out[0] - 0.1).abs() < 1e-12 && (out[1] - 0.1).abs() < 1e-12);
        m.record(2 * step, step, 3, |t| {
            (t <= 2 * step + step).then(|| [2.0 + 5.0 * us_to_s(t - 2 * step), 1.0])
        });
        // for t = 0.3 s: newest 2.5 (y 1), the 0.1 s plan 2.9, the 0 s plan 3.0
        assert_eq!(m.deviations(3.0, 0.0, &mut out), 3);
        let want = [0.5f64.hypot(1.0), 0.1, 0.0];
        for (got, want) in out[..3].iter().zip(want) {
            assert!((got - want).abs() < 1e-12, "{got} vs {want}");
        }
        // a fourth plan that ends at once: the horizon holds 3 so the 0 s plan drops out,
        // and the predictions that ended (the new plan's, the 0.2 s plan's for 0.4 s) are
        // skipped: only the 0.1 s plan's 3.8 remains
        m.record(3 * step, step, 3, |_| None);
        assert_eq!(m.deviations(3.5, 0.0, &mut out), 1);
        assert!((out[0] - 0.3).abs() < 1e-12, "{}", out[0]);
        m.clear();
        assert_eq!(m.deviations(3.5, 0.0, &mut out), 0);
    }
}
