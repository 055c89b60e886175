//! One scene as the network sees it ([`SceneFeatures`]) and the builder that makes it from
//! the simulator's history buffer or from a scenario's logs ([`FeatureBuilder`]).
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
use super::{light_code, steering_and_yaw_rate, FeatureConfig, Frame};
use crate::error::PlannerError;

/// Training targets of one scene: the future of each agent relative to its current pose.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SceneTargets {
    /// Future steps F.
    pub future_steps: usize,
    /// (A, F, 3): x, y displacement from the agent's current position in the ego frame and
    /// the heading change (wrapped to [-pi, pi)); row 0 is the expert ego's future rear
    /// axle in the ego frame and its heading relative to the current one. 0 where invalid.
    pub target: Vec<f32>,
    /// (A, F): the agent is seen at that future frame (and at the current one).
    pub valid: Vec<bool>,
}

/// One scene in the ego frame (origin at the ego's current rear axle, x along its heading),
/// row-major arrays named and laid out as the fields of [`Batch`](crate::Batch) without the
/// batch axis. Sizes: A agents (row 0 the ego), T history steps (the current one last),
/// M polygons, P points per side.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SceneFeatures {
    /// Agents A, the ego included.
    pub agents: usize,
    /// History steps T.
    pub steps: usize,
    /// Polygons M (may be 0: [`collate`](fn@super::collate) pads to at least 1).
    pub polygons: usize,
    /// Points per polygon side P.
    pub points: usize,
    /// (A, T, 2): box centre (ego: rear axle) [m]; 0 where invalid.
    pub agent_position: Vec<f32>,
    /// (A, T): heading relative to the ego's current heading [rad], not wrapped.
    pub agent_heading: Vec<f32>,
    /// (A, T, 2): velocity in the ego frame [m/s].
    pub agent_velocity: Vec<f32>,
    /// (A, T, 2): (width, length) [m].
    pub agent_shape: Vec<f32>,
    /// (A): 0 ego, 1 vehicle, 2 pedestrian, 3 bicycle.
    pub agent_category: Vec<f32>,
    /// (A, T): the agent is seen at that step.
    pub agent_valid_mask: Vec<bool>,
    /// (M, 3, P, 2): [centre, left, right] points [m].
    pub map_point_position: Vec<f32>,
    /// (M, 3, P, 2): next point minus point [m].
    pub map_point_vector: Vec<f32>,
    /// (M, 3, P): orientation of the vectors relative to the ego heading [rad].
    pub map_point_orientation: Vec<f32>,
    /// (M, 3): (x, y, heading) of the polygon centre.
    pub map_polygon_center: Vec<f32>,
    /// (M): 0 lane, 1 lane connector, 2 crosswalk.
    pub map_polygon_type: Vec<f32>,
    /// (M): the lane's roadblock is on the route.
    pub map_polygon_on_route: Vec<bool>,
    /// (M): 0 green, 1 yellow, 2 red, 3 unknown (no light).
    pub map_polygon_tl_status: Vec<f32>,
    /// (M): the speed limit is known.
    pub map_polygon_has_speed_limit: Vec<bool>,
    /// (M): speed limit [m/s], 0 where unknown.
    pub map_polygon_speed_limit: Vec<f32>,
    /// (M, P): the centre-line point lies inside the validity box.
    pub map_valid_mask: Vec<bool>,
    /// x, y, yaw (0 in the ego frame), v, a, steering, yaw rate.
    pub current_state: [f32; 7],
    /// Global pose (x, y, heading) of the frame's origin (not read by the network).
    pub origin: [f64; 3],
    /// Training targets (log path only).
    pub target: Option<SceneTargets>,
}

impl SceneFeatures {
    /// Index of agent `a` at step `t` in the (A, T) arrays.
    #[inline]
    pub fn at(&self, a: usize, t: usize) -> usize {
        a * self.steps + t
    }

    /// The current step (T - 1).
    pub fn current_step(&self) -> usize {
        self.steps - 1
    }

    /// Position of agent `a` at step `t`.
    pub fn position(&self, a: usize, t: usize) -> [f32; 2] {
        let k = self.at(a, t);
        [self.agent_position[2 * k], self.agent_position[2 * k + 1]]
    }

    /// Heading of agent `a` at step `t`.
    pub fn heading(&self, a: usize, t: usize) -> f32 {
        self.agent_heading[self.at(a, t)]
    }

    /// Velocity of agent `a` at step `t`.
    pub fn velocity(&self, a: usize, t: usize) -> [f32; 2] {
        let k = self.at(a, t);
        [self.agent_velocity[2 * k], self.agent_velocity[2 * k + 1]]
    }

    /// (width, length) of agent `a` at step `t`.
    pub fn shape(&self, a: usize, t: usize) -> [f32; 2] {
        let k = self.at(a, t);
        [self.agent_shape[2 * k], self.agent_shape[2 * k + 1]]
    }

    /// Whether agent `a` is seen at step `t`.
    pub fn valid(&self, a: usize, t: usize) -> bool {
        self.agent_valid_mask[self.at(a, t)]
    }

    /// Index of point `i` of side `side` (0 centre, 1 left, 2 right) of polygon `m` in the
    /// (M, 3, P) arrays.
    #[inline]
    pub fn point_index(&self, m: usize, side: usize, i: usize) -> usize {
        (m * 3 + side) * self.points + i
    }

    /// Point `i` of side `side` of polygon `m`.
    pub fn map_point(&self, m: usize, side: usize, i: usize) -> [f32; 2] {
        let k = self.point_index(m, side, i);
        [
            self.map_point_position[2 * k],
            self.map_point_position[2 * k + 1],
        ]
    }

    /// Whether centre-line point `i` of polygon `m` is valid.
    pub fn map_valid(&self, m: usize, i: usize) -> bool {
        self.map_valid_mask[m * self.points + i]
    }

    /// (x, y, heading) of polygon `m`'s centre.
    pub fn polygon_center(&self, m: usize) -> [f32; 3] {
        let c = &self.map_polygon_center[3 * m..3 * m + 3];
        [c[0], c[1], c[2]]
    }

    /// Target (x, y, heading change) of agent `a` at future step `f`, if there are targets.
    pub fn target_at(&self, a: usize, f: usize) -> Option<([f32; 3], bool)> {
        let t = self.target.as_ref()?;
        let k = a * t.future_steps + f;
        Some((
            [t.target[3 * k], t.target[3 * k + 1], t.target[3 * k + 2]],
            t.valid[k],
        ))
    }

    /// Checks that every array has the length its sizes give.
    pub fn check(&self) -> Result<(), PlannerError> {
        let (a, t, m, p) = (self.agents, self.steps, self.polygons, self.points);
        let expect: [(&str, usize, usize); 16] = [
            ("agent.position", self.agent_position.len(), a * t * 2),
            ("agent.heading", self.agent_heading.len(), a * t),
            ("agent.velocity", self.agent_velocity.len(), a * t * 2),
            ("agent.shape", self.agent_shape.len(), a * t * 2),
            ("agent.category", self.agent_category.len(), a),
            ("agent.valid_mask", self.agent_valid_mask.len(), a * t),
            (
                "map.point_position",
                self.map_point_position.len(),
                m * 3 * p * 2,
            ),
            (
                "map.point_vector",
                self.map_point_vector.len(),
                m * 3 * p * 2,
            ),
            (
                "map.point_orientation",
                self.map_point_orientation.len(),
                m * 3 * p,
            ),
            ("map.polygon_center", self.map_polygon_center.len(), m * 3),
            ("map.polygon_type", self.map_polygon_type.len(), m),
            ("map.polygon_on_route", self.map_polygon_on_route.len(), m),
            ("map.polygon_tl_status", self.map_polygon_tl_status.len(), m),
            (
                "map.polygon_has_speed_limit",
                self.map_polygon_has_speed_limit.len(),
                m,
            ),
            (
                "map.polygon_speed_limit",
                self.map_polygon_speed_limit.len(),
                m,
            ),
            ("map.valid_mask", self.map_valid_mask.len(), m * p),
        ];
        for (field, got, want) in expect {
            if got != want {
                return Err(PlannerError::Batch {
                    field: field.to_owned(),
                    problem: format!("{got} elements, sizes A {a} T {t} M {m} P {p} give {want}"),
                });
            }
        }
        if a < 1 || t < 1 || p < 2 {
            return Err(PlannerError::Batch {
                field: "agent.position".to_owned(),
                problem: format!("need A, T >= 1 and P >= 2, got A {a} T {t} P {p}"),
            });
        }
        if let Some(tg) = &self.target {
            let f = tg.future_steps;
            if tg.target.len() != a * f * 3 || tg.valid.len() != a * f {
                return Err(PlannerError::Batch {
                    field: "agent.target".to_owned(),
                    problem: format!("sizes do not match A {a} F {f}"),
                });
            }
        }
        Ok(())
    }

    /// Builds the features of the simulation step `input` with `builder` (see
    /// [`FeatureBuilder::build`]).
    pub fn from_history(builder: &mut FeatureBuilder, input: &PlannerInput) -> Self {
        builder.build(input)
    }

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
