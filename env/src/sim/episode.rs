//! One scenario in closed loop, stepped iteration by iteration: the state that
//! [`simulate`](super::simulate) loops over and the RL environment steps.
//!
//! An iteration is [`Episode::plan`] (the planner sees the history buffer, map, route and
//! lights and writes its trajectory) followed by [`Episode::advance`] with the next ego
//! state (from a controller, the log, or an RL action through a motion model), which moves
//! the agents and appends to the history. The history buffer the planner sees is a window of
//! the last [`HISTORY_ENTRIES`] entries kept in reused storage, so stepping allocates
//! nothing once warm (with log-replay agents); the full run is recorded only when asked.
//!
//! The RL environment steps many episodes at once, where copying logs would dominate a
//! step. It gives each episode the scenario's [`SharedLog`]
//! (`Episode::reset_with_shared_log`): log agents then read their states and history from
//! it in place, and `Episode::plan_windowed` keeps a log-replay plan as its window of the
//! ego log ([`LogWindow`]), sampled in place, instead of a copy.

use super::{AgentInfo, SharedLog, SimError, SimMode, SimulationHistory};
use crate::agents::{IdmAgents, IdmParams};
use crate::planner::{log_replay_range, Planner, PlannerInput, HISTORY_ENTRIES};
use crate::scenario::{AgentState, LightState, Scenario};
use crate::state::{us_to_s, EgoState};
use crate::tracker::Controller;
use crate::trajectory::{LogWindow, PlanView, Trajectory};
use std::sync::{Arc, OnceLock};

/// Rows the history window holds before it slides back (twice the planner's window).
const WINDOW_CAPACITY: usize = 2 * HISTORY_ENTRIES;

/// The full record of a run, kept when [`Episode::reset`] is asked to record.
#[derive(Debug, Clone, Default)]
struct Recording {
    ego: Vec<EgoState>,
    agents: Vec<Vec<AgentState>>,
    plans: Vec<Trajectory>,
}

/// The closed-loop state of one scenario run.
#[derive(Debug, Clone, Default)]
pub struct Episode {
    first: usize,
    iterations: usize,
    start: usize,
    k: usize,
    ego: EgoState,
    ego_window: Vec<EgoState>,
    /// Rows `..rows` are the window, oldest first; rows beyond keep their capacity (unused
    /// where the agents are read in place, see `in_place_agents`).
    agent_window: Vec<Vec<AgentState>>,
    rows: usize,
    /// The scenario's logs for reading in place (see `reset_with_shared_log`).
    shared: Option<Arc<SharedLog>>,
    idm: Option<IdmAgents>,
    lights: Vec<(u32, LightState)>,
    trajectory: Trajectory,
    /// The plan is `window` of the ego log, not `trajectory` (see `plan_windowed`).
    windowed: bool,
    window: LogWindow,
    /// `window` as a trajectory, built on demand (see `materialize_plan`).
    materialized: OnceLock<Trajectory>,
    planned: bool,
    recording: Option<Recording>,
}

impl Episode {
    /// An episode that has not started (call [`Episode::reset`]).
    pub fn new() -> Self {
        Self::default()
    }

    /// An episode with room for scenarios of up to `agents` agents and `lights` traffic
    /// lights and plans of up to `plan_states` states: stepping and resetting such scenarios
    /// allocates nothing (with log-replay agents and without recording).
    pub fn with_capacity(agents: usize, lights: usize, plan_states: usize) -> Self {
        let mut e = Self::new();
        e.ego_window.reserve(WINDOW_CAPACITY);
        e.agent_window = (0..WINDOW_CAPACITY)
            .map(|_| Vec::with_capacity(agents))
            .collect();
        e.lights.reserve(lights);
        e.trajectory.reserve(plan_states);
        e
    }

    /// Starts `scenario` at iteration `start` (0 for a full run) in `mode`. The ego starts at
    /// its logged state, or at `ego` when given (a perturbed start); the history buffer holds
    /// the logged frames before it. With `record`, the whole run is kept for
    /// [`Episode::history`].
    pub fn reset(
        &mut self,
        scenario: &Scenario,
        mode: SimMode,
        start: usize,
        ego: Option<EgoState>,
        record: bool,
    ) -> Result<(), SimError> {
        self.shared = None;
        self.start_over(scenario, mode, start, ego, record)
    }

    /// [`Episode::reset`] with `shared`, the shared logs of `scenario`: log agents (given
    /// the agents' log) read their states from it in place, and [`Episode::plan_windowed`]
    /// samples log-replay plans from it; stepping then copies neither.
    pub(crate) fn reset_with_shared_log(
        &mut self,
        scenario: &Scenario,
        shared: &Arc<SharedLog>,
        mode: SimMode,
        start: usize,
        ego: Option<EgoState>,
        record: bool,
    ) -> Result<(), SimError> {
        debug_assert!(shared.fits(scenario), "the shared log of another scenario");
        match &self.shared {
            // the same scenario's: keep it (no reference count traffic)
            Some(held) if Arc::ptr_eq(held, shared) => {}
            _ => self.shared = Some(shared.clone()),
        }
        self.start_over(scenario, mode, start, ego, record)
    }

    fn start_over(
        &mut self,
        scenario: &Scenario,
        mode: SimMode,
        start: usize,
        ego: Option<EgoState>,
        record: bool,
    ) -> Result<(), SimError> {
        self.windowed = false;
        let first = scenario.history_frames;
        let n = scenario.iterations;
        if first + n >= scenario.frames() {
            return Err(SimError::TooShort {
                frames: scenario.frames(),
                needed: first + n + 1,
                iterations: n,
            });
        }
        let start = start.min(n.saturating_sub(1));
        self.first = first;
        self.iterations = n;
        self.start = start;
        self.k = start;
        self.planned = false;
        let frame = first + start;
        self.ego = ego.unwrap_or(scenario.ego[frame]);
        let h0 = (frame + 1).saturating_sub(HISTORY_ENTRIES);
        self.ego_window.clear();
        self.ego_window.extend_from_slice(&scenario.ego[h0..=frame]);
        if let Some(last) = self.ego_window.last_mut() {
            *last = self.ego;
        }
        self.idm = (mode == SimMode::ClosedLoopReactive)
            .then(|| IdmAgents::new(scenario, frame, &self.ego, IdmParams::default()));
        self.rows = 0;
        if self.in_place_agents().is_none() {
            for f in h0..=frame {
                self.push_log_row(scenario, f);
            }
        }
        if let Some(idm) = &self.idm {
            // the first iteration sees the snapped IDM vehicles
            idm.row(scenario, frame, &mut self.agent_window[self.rows - 1]);
        }
        self.lights.clear();
        self.lights.extend(
            scenario
                .traffic_lights
                .iter()
                .map(|t| (t.light, t.states[frame])),
        );
        self.recording = record.then(|| Recording {
            ego: vec![self.ego],
            agents: vec![self.agents().to_vec()],
            plans: Vec::new(),
        });
        Ok(())
    }

    /// The current iteration (from `start` to [`Episode::iterations`]).
    pub fn iteration(&self) -> usize {
        self.k
    }

    /// The iteration the run started at.
    pub fn start_iteration(&self) -> usize {
        self.start
    }

    /// The scenario's number of iterations.
    pub fn iterations(&self) -> usize {
        self.iterations
    }

    /// Whether the last iteration has been reached.
    pub fn is_over(&self) -> bool {
        self.k >= self.iterations
    }

    /// The scenario frame of the current iteration.
    pub fn frame(&self) -> usize {
        self.first + self.k
    }

    /// The current ego state.
    pub fn ego(&self) -> &EgoState {
        &self.ego
    }

    /// The agents' current states (one per scenario agent, `valid = false` where absent).
    pub fn agents(&self) -> &[AgentState] {
        match self.in_place_agents() {
            Some(log) => log.agents(self.frame()),
            None => &self.agent_window[self.rows - 1],
        }
    }

    /// The agents' current positions (`[x, y]`, infinite for absent agents) where they are
    /// read in place (see [`Episode::reset_with_shared_log`]): the same values as
    /// [`Episode::agents`]', compactly.
    pub(crate) fn agent_positions(&self) -> Option<&[[f64; 2]]> {
        self.in_place_agents()
            .map(|log| log.agent_positions(self.frame()))
    }

    /// The shared log whose agent rows this episode's agents read in place: log agents
    /// given the agents' log.
    fn in_place_agents(&self) -> Option<&SharedLog> {
        in_place_agents(&self.shared, &self.idm)
    }

    /// The current trajectory (the plan of the current iteration once [`Episode::plan`] ran;
    /// of an episode of the RL environment, once `VecEnv::episode` lent it).
    pub fn trajectory(&self) -> &Trajectory {
        match self.materialized.get() {
            Some(t) if self.windowed => t,
            _ => {
                debug_assert!(!self.windowed, "a windowed plan is materialized first");
                &self.trajectory
            }
        }
    }

    /// The current plan, as the RL environment samples it.
    pub(crate) fn plan_view(&self) -> PlanView<'_> {
        match &self.shared {
            Some(log) if self.windowed => PlanView::Window(self.window.view(log.ego())),
            _ => PlanView::Trajectory(&self.trajectory),
        }
    }

    /// Builds the trajectory of a windowed plan (see [`Episode::plan_windowed`]) for
    /// [`Episode::trajectory`], once per plan (this allocates).
    pub(crate) fn materialize_plan(&self, scenario: &Scenario) {
        if self.windowed {
            self.materialized
                .get_or_init(|| self.plan_trajectory(scenario));
        }
    }

    /// The current plan as a trajectory of its own.
    fn plan_trajectory(&self, scenario: &Scenario) -> Trajectory {
        if self.windowed {
            Trajectory::new(scenario.ego[self.window.range()].to_vec())
                .expect("a window is set only where the log is a valid trajectory")
        } else {
            self.trajectory.clone()
        }
    }

    /// The log times of the current and the next iteration [us].
    pub fn step_times(&self, scenario: &Scenario) -> (i64, i64) {
        let frame = self.frame();
        (
            self.log_time_us(scenario, frame),
            self.log_time_us(scenario, frame + 1),
        )
    }

    /// The log time of the current iteration [us].
    pub(crate) fn now_us(&self, scenario: &Scenario) -> i64 {
        self.log_time_us(scenario, self.frame())
    }

    /// The log time of `frame` [us], read where the plan reads it.
    fn log_time_us(&self, scenario: &Scenario, frame: usize) -> i64 {
        match &self.shared {
            Some(log) => log.ego().time_us(frame),
            None => scenario.ego[frame].time_us,
        }
    }

    /// Time of the current iteration from iteration 0 [s].
    pub(super) fn time_s(&self, scenario: &Scenario) -> f64 {
        us_to_s(scenario.ego[self.frame()].time_us - scenario.ego[self.first].time_us)
    }

    /// The planner's input for the current iteration and the trajectory buffer it writes to
    /// (for planners that plan a whole batch of episodes in one call; then call
    /// [`Episode::accept_plan`]).
    pub fn planner_io<'a>(
        &'a mut self,
        scenario: &'a Scenario,
    ) -> (PlannerInput<'a>, &'a mut Trajectory) {
        self.windowed = false;
        let frame = self.first + self.k;
        let from = self.ego_window.len().saturating_sub(HISTORY_ENTRIES);
        let agent_history = match in_place_agents(&self.shared, &self.idm) {
            Some(log) => log.agent_rows((frame + 1).saturating_sub(HISTORY_ENTRIES)..=frame),
            None => &self.agent_window[self.rows.saturating_sub(HISTORY_ENTRIES)..self.rows],
        };
        let input = PlannerInput {
            iteration: self.k,
            episode_step: self.k - self.start,
            time_us: scenario.ego[frame].time_us,
            scenario,
            frame,
            ego_history: &self.ego_window[from..],
            agent_history,
            traffic_lights: &self.lights,
        };
        (input, &mut self.trajectory)
    }

    /// Plans the current iteration with `planner` and checks that the plan covers the step.
    pub fn plan(&mut self, scenario: &Scenario, planner: &mut dyn Planner) -> Result<(), SimError> {
        let (k, time_s) = (self.k, self.time_s(scenario));
        let (input, out) = self.planner_io(scenario);
        planner.plan(&input, out).map_err(|source| SimError::Plan {
            iteration: k,
            time_s,
            source,
        })?;
        self.accept_plan(scenario)
    }

    /// Plans like [`Episode::plan`], except that a log-replay plan
    /// ([`Planner::log_horizon_us`]) of an episode reset with a shared log is not copied: the
    /// episode keeps its window of the log and samples it in place ([`Episode::plan_view`]);
    /// [`Episode::trajectory`] holds it once [`Episode::materialize_plan`] built it.
    pub(crate) fn plan_windowed(
        &mut self,
        scenario: &Scenario,
        planner: &mut dyn Planner,
    ) -> Result<(), SimError> {
        if let (Some(log), Some(horizon)) = (&self.shared, planner.log_horizon_us()) {
            let (ego, frame) = (log.ego(), self.frame());
            let now = ego.time_us(frame);
            let range = log_replay_range(
                ego.samples(),
                |s| s.time_us(),
                (frame, now),
                scenario.dt_us,
                horizon,
            );
            if self.window.set(ego, range) {
                self.windowed = true;
                self.materialized.take();
                return self.accept_plan(scenario);
            }
        }
        // not a window, or not a valid trajectory: the planner plans (and reports)
        self.plan(scenario, planner)
    }

    /// The current plan's states (a windowed plan's in the log, without a copy).
    pub(crate) fn plan_states<'a>(&'a self, scenario: &'a Scenario) -> &'a [EgoState] {
        if self.windowed {
            &scenario.ego[self.window.range()]
        } else {
            self.trajectory.states()
        }
    }

    /// Replaces the accepted plan by `perturb`ed copies of its states (the same times), in
    /// the episode's own trajectory buffer (`scratch` holds the copy; no allocation once
    /// both are large enough); `clean`, when given, receives the plan as it was. For the
    /// RL environment's plan noise.
    pub(crate) fn perturb_plan(
        &mut self,
        scenario: &Scenario,
        scratch: &mut Vec<EgoState>,
        clean: Option<&mut Trajectory>,
        perturb: impl FnOnce(&mut [EgoState]),
    ) -> Result<(), SimError> {
        let (iteration, time_s) = (self.k, self.time_s(scenario));
        let fail = move |e: crate::trajectory::TrajectoryError| SimError::Control {
            iteration,
            time_s,
            source: e.into(),
        };
        scratch.clear();
        scratch.extend_from_slice(self.plan_states(scenario));
        if let Some(clean) = clean {
            clean.assign(scratch).map_err(fail)?;
        }
        perturb(scratch);
        self.windowed = false;
        self.materialized.take();
        let result = self.trajectory.assign(scratch);
        result.map_err(fail)
    }

    /// Checks the trajectory written through [`Episode::planner_io`] (it must cover the
    /// current and the next iteration's times) and records it.
    pub fn accept_plan(&mut self, scenario: &Scenario) -> Result<(), SimError> {
        let (now, next) = self.step_times(scenario);
        let plan = self.plan_view();
        plan.check_covers(now)
            .and_then(|_| plan.check_covers(next))
            .map_err(|e| SimError::Control {
                iteration: self.k,
                time_s: self.time_s(scenario),
                source: e.into(),
            })?;
        if self.recording.is_some() {
            let plan = self.plan_trajectory(scenario);
            if let Some(r) = &mut self.recording {
                r.plans.push(plan);
            }
        }
        self.planned = true;
        Ok(())
    }

    /// Drives the current iteration once its plan is accepted: the ego's next state is the
    /// log's (open loop) or the controller's, tracking the plan (closed loop); then
    /// [`Episode::advance`].
    pub fn drive(
        &mut self,
        scenario: &Scenario,
        mode: SimMode,
        controller: &mut dyn Controller,
    ) -> Result<(), SimError> {
        let (now, next) = self.step_times(scenario);
        let ego = match mode {
            SimMode::OpenLoop => scenario.ego[self.frame() + 1],
            SimMode::ClosedLoopNonReactive | SimMode::ClosedLoopReactive => controller
                .step(now, next, self.ego(), self.trajectory())
                .map_err(|source| SimError::Control {
                    iteration: self.k,
                    time_s: self.time_s(scenario),
                    source,
                })?,
        };
        self.advance(scenario, ego)
    }

    /// Ends the current iteration: the ego moves to `next` (its state at the next
    /// iteration's time), the agents step, the history grows by one entry.
    pub fn advance(&mut self, scenario: &Scenario, next: EgoState) -> Result<(), SimError> {
        debug_assert!(self.planned, "Episode::plan runs before Episode::advance");
        if !next.is_finite() {
            return Err(SimError::NonFinite {
                iteration: self.k + 1,
            });
        }
        let frame = self.frame();
        let ego_now = self.ego;
        self.ego = next;
        if self.ego_window.len() == WINDOW_CAPACITY {
            self.ego_window.copy_within(HISTORY_ENTRIES.., 0);
            self.ego_window.truncate(WINDOW_CAPACITY - HISTORY_ENTRIES);
        }
        self.ego_window.push(next);
        if let Some(idm) = self.idm.as_mut() {
            let dt = us_to_s(scenario.ego[frame + 1].time_us - scenario.ego[frame].time_us);
            idm.step(scenario, frame, &ego_now, &self.lights, dt);
            let row = self.next_row();
            if let Some(idm) = &self.idm {
                idm.row(scenario, frame + 1, &mut self.agent_window[row]);
            }
        } else if self.in_place_agents().is_none() {
            self.push_log_row(scenario, frame + 1);
        }
        self.k += 1;
        self.planned = false;
        let frame = self.frame();
        for (slot, t) in self.lights.iter_mut().zip(&scenario.traffic_lights) {
            slot.1 = t.states[frame];
        }
        if self.recording.is_some() {
            let agents = self.agents().to_vec();
            if let Some(r) = &mut self.recording {
                r.ego.push(next);
                r.agents.push(agents);
            }
        }
        Ok(())
    }

    /// Makes room for one more agent row at the end of the window and returns its index.
    fn next_row(&mut self) -> usize {
        if self.rows == WINDOW_CAPACITY {
            // slide: the newest rows move to the front; only the Vec headers move
            self.agent_window
                .rotate_left(WINDOW_CAPACITY - HISTORY_ENTRIES + 1);
            self.rows = HISTORY_ENTRIES - 1;
        }
        if self.agent_window.len() == self.rows {
            self.agent_window.push(Vec::new());
        }
        self.rows += 1;
        self.rows - 1
    }

    /// Appends the logged agent states of `frame` to the window.
    fn push_log_row(&mut self, scenario: &Scenario, frame: usize) {
        let row = self.next_row();
        let out = &mut self.agent_window[row];
        out.clear();
        out.extend(scenario.agents.iter().map(|a| a.states[frame]));
    }

    /// The recorded run from the start iteration to the current one (`None` unless
    /// [`Episode::reset`] was asked to record).
    pub fn history(&self, scenario: &Scenario) -> Option<SimulationHistory> {
        let r = self.recording.as_ref()?;
        Some(SimulationHistory {
            dt_us: scenario.dt_us,
            first_frame: self.first + self.start,
            ego: r.ego.clone(),
            agent_info: agent_info(scenario),
            agents: r.agents.clone(),
            plans: r.plans.clone(),
        })
    }

    /// Like [`Episode::history`], moving the record out instead of copying it.
    pub fn take_history(&mut self, scenario: &Scenario) -> Option<SimulationHistory> {
        let r = self.recording.take()?;
        Some(SimulationHistory {
            dt_us: scenario.dt_us,
            first_frame: self.first + self.start,
            ego: r.ego,
            agent_info: agent_info(scenario),
            agents: r.agents,
            plans: r.plans,
        })
    }
}

/// The shared log whose agent rows log agents (no `idm`) read in place, if it holds them.
fn in_place_agents<'a>(
    shared: &'a Option<Arc<SharedLog>>,
    idm: &Option<IdmAgents>,
) -> Option<&'a SharedLog> {
    shared
        .as_deref()
        .filter(|log| idm.is_none() && log.has_agents())
}

fn agent_info(scenario: &Scenario) -> Vec<AgentInfo> {
    scenario
        .agents
        .iter()
        .map(|a| AgentInfo {
            id: a.id,
            kind: a.kind,
            length: a.length,
            width: a.width,
        })
        .collect()
}
