//! One scene as the network sees it ([`SceneFeatures`]: ego, agents and map polygons in
//! the ego's frame) and its training targets ([`SceneTargets`]), with their accessors and
//! consistency check. Built by [`FeatureBuilder`](super::FeatureBuilder).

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
}
