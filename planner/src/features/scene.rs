//! The builder of [`SceneFeatures`] ([`FeatureBuilder`]): from the simulator's history
//! buffer or from a scenario's logs.
//!
//! Both paths go through one function (the history part): the simulation path reads the
//! last T entries of [`PlannerInput`]'s history buffer and its current traffic lights, the
//! log path the frames `frame - T + 1 ..= frame` of the scenario's logs and the lights at
//! `frame`. Frames before the start of the buffer or log are invalid (zero-filled).

use gapsim_env::planner::PlannerInput;
use gapsim_env::scenario::{LightState, Scenario};
use gapsim_env::state::EgoState;

use super::agents::{self, AgentRows, AgentStatics};
use super::map::MapCache;
use super::sample::SceneFeatures;
use super::{light_code, steering_and_yaw_rate, FeatureConfig, Frame};
use crate::error::PlannerError;

impl SceneFeatures {
    /// Builds a training sample at `frame` of `scenario`'s logs with a one-off builder
    /// (see [`FeatureBuilder::from_log`]; keep a builder to make several samples of one
    /// scenario).
    pub fn from_log(
        scenario: &Scenario,
        frame: usize,
        config: &FeatureConfig,
    ) -> Result<Self, PlannerError> {
        FeatureBuilder::new(scenario, config.clone())?.from_log(scenario, frame)
    }
}

/// The frame step PlanTF's features assume [us] (10 Hz: its history, future and speeds).
const FRAME_US: i64 = 100_000;

/// The history the builder reads: ego states (oldest first, the last the current state)
/// and agent rows aligned with them at the end.
struct HistoryView<'a> {
    ego: &'a [EgoState],
    agents: AgentRows<'a>,
}

/// Builds [`SceneFeatures`] of one scenario: holds the scenario's map cache and its agents'
/// fixed attributes, built once, and reused buffers; per step it only selects and
/// transforms.
#[derive(Debug, Clone)]
pub struct FeatureBuilder {
    config: FeatureConfig,
    scenario: String,
    lanes: usize,
    map: MapCache,
    statics: AgentStatics,
    /// Ego (width, length).
    ego_shape: [f32; 2],
    lights: Vec<u8>,
    scratch: Vec<(f64, usize)>,
    selected: Vec<usize>,
}

impl FeatureBuilder {
    /// A builder for `scenario`: resamples its map polygons (once) and notes its agents'
    /// categories and sizes.
    pub fn new(scenario: &Scenario, config: FeatureConfig) -> Result<Self, PlannerError> {
        config.validate()?;
        if scenario.dt_us != FRAME_US {
            return Err(PlannerError::Scenario {
                scenario: scenario.name.clone(),
                problem: format!(
                    "dt_us {} ({:.2} Hz): PlanTF's features are 10 Hz (dt_us {FRAME_US}); resample the log",
                    scenario.dt_us,
                    1e6 / scenario.dt_us as f64
                ),
            });
        }
        let map = MapCache::new(&scenario.map, &scenario.route, config.points_per_side);
        let [length, width] = scenario.ego_size;
        Ok(Self {
            scenario: scenario.name.clone(),
            lanes: scenario.map.lanes.len(),
            map,
            statics: AgentStatics::new(scenario),
            ego_shape: [width as f32, length as f32],
            lights: vec![3; scenario.map.traffic_lights.len()],
            scratch: Vec::new(),
            selected: Vec::new(),
            config,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &FeatureConfig {
        &self.config
    }

    /// The map cache.
    pub fn map_cache(&self) -> &MapCache {
        &self.map
    }

    /// Whether this builder was made for `scenario` (same name, lanes and agents).
    pub fn is_for(&self, scenario: &Scenario) -> bool {
        self.scenario == scenario.name
            && self.lanes == scenario.map.lanes.len()
            && self.statics.category.len() == scenario.agents.len()
    }

    /// Scenario agent indices of agent rows 1.. of the last build.
    pub fn selected_agents(&self) -> &[usize] {
        &self.selected
    }

    /// The features of one simulation step: the last T entries of the history buffer
    /// (`ego_history`, `agent_history` rows indexed by scenario agent), the current traffic
    /// lights, the map and route of the builder's scenario (`input.scenario` must be the
    /// scenario the builder was made for).
    pub fn build(&mut self, input: &PlannerInput) -> SceneFeatures {
        let mut out = SceneFeatures::default();
        self.build_into(input, &mut out);
        out
    }

    /// [`FeatureBuilder::build`] into `out`, reusing its buffers (no allocation once warm).
    ///
    /// # Panics
    /// When `input.ego_history` is empty (the simulator always gives the current state).
    pub fn build_into(&mut self, input: &PlannerInput, out: &mut SceneFeatures) {
        debug_assert!(
            self.is_for(input.scenario),
            "feature builder of {} used on {}",
            self.scenario,
            input.scenario.name
        );
        let history = HistoryView {
            ego: input.ego_history,
            agents: AgentRows::Buffer(input.agent_history),
        };
        self.build_history(&history, input.traffic_lights.iter().copied(), out);
        out.target = None;
    }

    /// A training sample at `frame` of `scenario`'s logs: the features of the same path as
    /// [`FeatureBuilder::build`] from the logged history `frame - T + 1 ..= frame` and the
    /// lights at `frame`, and the targets of the next F frames. Errors when the frame is out
    /// of range or has fewer than F ego frames after it (see
    /// [`training_frames`](super::training_frames)), or when `scenario` is not the
    /// builder's.
    pub fn from_log(
        &mut self,
        scenario: &Scenario,
        frame: usize,
    ) -> Result<SceneFeatures, PlannerError> {
        let mut out = SceneFeatures::default();
        self.from_log_into(scenario, frame, &mut out)?;
        Ok(out)
    }

    /// [`FeatureBuilder::from_log`] into `out`, reusing its buffers.
    pub fn from_log_into(
        &mut self,
        scenario: &Scenario,
        frame: usize,
        out: &mut SceneFeatures,
    ) -> Result<(), PlannerError> {
        let err = |problem: String| PlannerError::Scenario {
            scenario: scenario.name.clone(),
            problem,
        };
        if !self.is_for(scenario) {
            return Err(err(format!(
                "the feature builder was made for scenario {}",
                self.scenario
            )));
        }
        let frames = scenario.frames();
        if frame >= frames {
            return Err(err(format!(
                "frame {frame} is out of range ({frames} frames)"
            )));
        }
        let f = self.config.future_steps;
        if frame + f >= frames {
            return Err(err(format!(
                "frame {frame} has {} future ego frames, a training sample needs {f}",
                frames - 1 - frame
            )));
        }
        let mut targets = out.target.take().unwrap_or_default();
        self.log_history_into(scenario, frame, out);
        let origin = Frame::new(out.origin[0], out.origin[1], out.origin[2]);
        agents::write_targets(&mut targets, &origin, scenario, frame, &self.selected, f);
        out.target = Some(targets);
        Ok(())
    }

    /// The history features at `frame` of the logs (no targets; any frame in range).
    pub fn log_history(&mut self, scenario: &Scenario, frame: usize) -> SceneFeatures {
        let mut out = SceneFeatures::default();
        self.log_history_into(scenario, frame, &mut out);
        out
    }

    fn log_history_into(&mut self, scenario: &Scenario, frame: usize, out: &mut SceneFeatures) {
        let t = self.config.history_steps;
        let first = (frame + 1).saturating_sub(t);
        let history = HistoryView {
            ego: &scenario.ego[first..=frame],
            agents: AgentRows::Log {
                tracks: &scenario.agents,
                frame,
            },
        };
        let lights = scenario
            .traffic_lights
            .iter()
            .map(|tl| (tl.light, tl.states[frame]));
        self.build_history(&history, lights, out);
        out.target = None;
    }

    /// The one path of both: agents, ego state and map from a history view.
    fn build_history(
        &mut self,
        history: &HistoryView,
        lights: impl Iterator<Item = (u32, LightState)>,
        out: &mut SceneFeatures,
    ) {
        let cfg = &self.config;
        let ego_now = *history
            .ego
            .last()
            .expect("the history holds the current ego state");
        let frame = Frame::new(ego_now.x, ego_now.y, ego_now.heading);
        out.steps = cfg.history_steps;
        out.origin = [ego_now.x, ego_now.y, ego_now.heading];
        let center = ego_now.center(cfg.vehicle.rear_axle_to_center);
        agents::select(
            &history.agents,
            &self.statics,
            [center.x, center.y],
            cfg.max_agents,
            &mut self.scratch,
            &mut self.selected,
        );
        agents::write_agents(
            out,
            &frame,
            history.ego,
            self.ego_shape,
            &history.agents,
            &self.statics,
            &self.selected,
        );
        let previous = history.ego.len().checked_sub(2).map(|i| &history.ego[i]);
        let (steering, yaw_rate) =
            steering_and_yaw_rate(&ego_now, previous, cfg.vehicle.wheel_base);
        out.current_state = [
            0.0,
            0.0,
            0.0,
            ego_now.vx as f32,
            ego_now.ax as f32,
            steering as f32,
            yaw_rate as f32,
        ];
        self.lights.fill(3);
        for (id, state) in lights {
            if let Some(slot) = self.lights.get_mut(id as usize) {
                *slot = light_code(state);
            }
        }
        self.map.write(out, &frame, &self.lights, cfg);
    }
}
