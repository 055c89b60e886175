//! A batch of PlanTF inputs as tensors, laid out and named exactly as the original
//! pipeline hands them to `forward` (`NuplanFeature.collate`: zero / false padding).
//!
//! Shapes: B scenes, A agents (row 0 the ego), T history frames (21), M polygons, P points
//! per polygon side (20), F future steps (80).

use std::collections::HashMap;

use tch::{Device, Kind, Tensor};

use crate::error::PlannerError;

/// Agent categories of `agent.category` (ego, vehicle, pedestrian, bicycle): the rows of
/// the network's agent type embedding.
pub const AGENT_CATEGORIES: i64 = 4;

/// Polygon types of `map.polygon_type` (lane, lane connector, crosswalk): the rows of the
/// network's polygon type embedding.
pub const POLYGON_TYPES: i64 = 3;

/// Traffic-light statuses of `map.polygon_tl_status` (green, yellow, red, unknown): the rows
/// of the network's traffic-light embedding.
pub const TRAFFIC_LIGHT_STATUSES: i64 = 4;

/// Network inputs (and, for training, targets), one tensor per field.
#[derive(Debug)]
pub struct Batch {
    /// `agent.position` (B, A, T, 2) f32, ego frame; row 0 is the ego's rear axle.
    pub agent_position: Tensor,
    /// `agent.heading` (B, A, T) f32 [rad], relative to the ego heading, not wrapped.
    pub agent_heading: Tensor,
    /// `agent.velocity` (B, A, T, 2) f32 [m/s], ego frame.
    pub agent_velocity: Tensor,
    /// `agent.shape` (B, A, T, 2) f32: (width, length) [m].
    pub agent_shape: Tensor,
    /// `agent.category` (B, A) f32: 0 ego, 1 vehicle, 2 pedestrian, 3 bicycle.
    pub agent_category: Tensor,
    /// `agent.valid_mask` (B, A, T) bool.
    pub agent_valid_mask: Tensor,
    /// `map.point_position` (B, M, 3, P, 2) f32: [centre, left, right] points.
    pub map_point_position: Tensor,
    /// `map.point_vector` (B, M, 3, P, 2) f32: next point minus point.
    pub map_point_vector: Tensor,
    /// `map.point_orientation` (B, M, 3, P) f32 [rad].
    pub map_point_orientation: Tensor,
    /// `map.polygon_center` (B, M, 3) f32: (x, y, heading).
    pub map_polygon_center: Tensor,
    /// `map.polygon_type` (B, M) f32: 0 lane, 1 lane connector, 2 crosswalk.
    pub map_polygon_type: Tensor,
    /// `map.polygon_on_route` (B, M) bool.
    pub map_polygon_on_route: Tensor,
    /// `map.polygon_tl_status` (B, M) f32: 0 green, 1 yellow, 2 red, 3 unknown.
    pub map_polygon_tl_status: Tensor,
    /// `map.polygon_has_speed_limit` (B, M) bool.
    pub map_polygon_has_speed_limit: Tensor,
    /// `map.polygon_speed_limit` (B, M) f32 [m/s], 0 where unknown.
    pub map_polygon_speed_limit: Tensor,
    /// `map.valid_mask` (B, M, P) bool: centre-line point inside the +-100 m box.
    pub map_valid_mask: Tensor,
    /// `current_state` (B, 7) f32: x, y, yaw (0 after normalisation), v, a, steering, yaw rate.
    pub current_state: Tensor,
    /// Training targets, when the batch comes from logs.
    pub target: Option<Targets>,
}

/// Future of every agent relative to its current pose (the original `agent.target` and the
/// future part of `agent.valid_mask`).
#[derive(Debug)]
pub struct Targets {
    /// (B, A, F, 3) f32: x, y displacement from the agent's current position (ego frame)
    /// and heading change; row 0 is the ego's (expert) future.
    pub target: Tensor,
    /// (B, A, F) bool: the agent is seen at that future step (and at the current one).
    pub valid: Tensor,
}

/// The input fields as (name, rank, kind), in the documented order of the TorchScript
/// contract.
pub const FIELDS: [(&str, usize, Kind); 17] = [
    ("agent.position", 4, Kind::Float),
    ("agent.heading", 3, Kind::Float),
    ("agent.velocity", 4, Kind::Float),
    ("agent.shape", 4, Kind::Float),
    ("agent.category", 2, Kind::Float),
    ("agent.valid_mask", 3, Kind::Bool),
    ("map.point_position", 5, Kind::Float),
    ("map.point_vector", 5, Kind::Float),
    ("map.point_orientation", 4, Kind::Float),
    ("map.polygon_center", 3, Kind::Float),
    ("map.polygon_type", 2, Kind::Float),
    ("map.polygon_on_route", 2, Kind::Bool),
    ("map.polygon_tl_status", 2, Kind::Float),
    ("map.polygon_has_speed_limit", 2, Kind::Bool),
    ("map.polygon_speed_limit", 2, Kind::Float),
    ("map.valid_mask", 3, Kind::Bool),
    ("current_state", 2, Kind::Float),
];

impl Batch {
    /// The input tensors in [`FIELDS`] order.
    pub fn inputs(&self) -> [&Tensor; 17] {
        [
            &self.agent_position,
            &self.agent_heading,
            &self.agent_velocity,
            &self.agent_shape,
            &self.agent_category,
            &self.agent_valid_mask,
            &self.map_point_position,
            &self.map_point_vector,
            &self.map_point_orientation,
            &self.map_polygon_center,
            &self.map_polygon_type,
            &self.map_polygon_on_route,
            &self.map_polygon_tl_status,
            &self.map_polygon_has_speed_limit,
            &self.map_polygon_speed_limit,
            &self.map_valid_mask,
            &self.current_state,
        ]
    }

    /// Builds a batch from tensors named as in the original pipeline (`agent.position`, ...;
    /// extra names are ignored), checking each field's rank, dtype, the shared sizes and
    /// the category values ([`Batch::check_categories`]).
    pub fn from_named(mut named: HashMap<String, Tensor>) -> Result<Self, PlannerError> {
        let mut take = |i: usize| -> Result<Tensor, PlannerError> {
            let (name, rank, kind) = FIELDS[i];
            let t = named.remove(name).ok_or_else(|| PlannerError::Batch {
                field: name.to_owned(),
                problem: "missing".to_owned(),
            })?;
            if t.dim() != rank {
                return Err(PlannerError::Batch {
                    field: name.to_owned(),
                    problem: format!("expected rank {rank}, got shape {:?}", t.size()),
                });
            }
            if t.kind() != kind {
                return Err(PlannerError::Batch {
                    field: name.to_owned(),
                    problem: format!("expected dtype {kind:?}, got {:?}", t.kind()),
                });
            }
            Ok(t)
        };
        let batch = Self {
            agent_position: take(0)?,
            agent_heading: take(1)?,
            agent_velocity: take(2)?,
            agent_shape: take(3)?,
            agent_category: take(4)?,
            agent_valid_mask: take(5)?,
            map_point_position: take(6)?,
            map_point_vector: take(7)?,
            map_point_orientation: take(8)?,
            map_polygon_center: take(9)?,
            map_polygon_type: take(10)?,
            map_polygon_on_route: take(11)?,
            map_polygon_tl_status: take(12)?,
            map_polygon_has_speed_limit: take(13)?,
            map_polygon_speed_limit: take(14)?,
            map_valid_mask: take(15)?,
            current_state: take(16)?,
            target: None,
        };
        batch.check_shapes()?;
        batch.check_categories()?;
        Ok(batch)
    }

    /// Checks that the fields agree on B, A, T, M and P.
    pub fn check_shapes(&self) -> Result<(), PlannerError> {
        let p = self.agent_position.size();
        let (b, a, t) = (p[0], p[1], p[2]);
        let m = self.map_polygon_type.size();
        let (mm, pts) = (m[1], self.map_valid_mask.size()[2]);
        let expect: [(&str, &Tensor, Vec<i64>); 17] = [
            ("agent.position", &self.agent_position, vec![b, a, t, 2]),
            ("agent.heading", &self.agent_heading, vec![b, a, t]),
            ("agent.velocity", &self.agent_velocity, vec![b, a, t, 2]),
            ("agent.shape", &self.agent_shape, vec![b, a, t, 2]),
            ("agent.category", &self.agent_category, vec![b, a]),
            ("agent.valid_mask", &self.agent_valid_mask, vec![b, a, t]),
            (
                "map.point_position",
                &self.map_point_position,
                vec![b, mm, 3, pts, 2],
            ),
            (
                "map.point_vector",
                &self.map_point_vector,
                vec![b, mm, 3, pts, 2],
            ),
            (
                "map.point_orientation",
                &self.map_point_orientation,
                vec![b, mm, 3, pts],
            ),
            (
                "map.polygon_center",
                &self.map_polygon_center,
                vec![b, mm, 3],
            ),
            ("map.polygon_type", &self.map_polygon_type, vec![b, mm]),
            (
                "map.polygon_on_route",
                &self.map_polygon_on_route,
                vec![b, mm],
            ),
            (
                "map.polygon_tl_status",
                &self.map_polygon_tl_status,
                vec![b, mm],
            ),
            (
                "map.polygon_has_speed_limit",
                &self.map_polygon_has_speed_limit,
                vec![b, mm],
            ),
            (
                "map.polygon_speed_limit",
                &self.map_polygon_speed_limit,
                vec![b, mm],
            ),
            ("map.valid_mask", &self.map_valid_mask, vec![b, mm, pts]),
            ("current_state", &self.current_state, vec![b, 7]),
        ];
        for (name, t, shape) in expect {
            if t.size() != shape {
                return Err(PlannerError::Batch {
                    field: name.to_owned(),
                    problem: format!("expected shape {shape:?}, got {:?}", t.size()),
                });
            }
        }
        if b < 1 || a < 1 || mm < 1 || pts < 2 {
            return Err(PlannerError::Batch {
                field: "agent.position / map.valid_mask".to_owned(),
                problem: format!("need B, A, M >= 1 and P >= 2, got B {b}, A {a}, M {mm}, P {pts}"),
            });
        }
        Ok(())
    }

    /// Checks that the fields the network looks up in embeddings hold integers below the
    /// embedding's size: `agent.category` (< [`AGENT_CATEGORIES`]), `map.polygon_type`
    /// (< [`POLYGON_TYPES`]), `map.polygon_on_route` (0 or 1), `map.polygon_tl_status`
    /// (< [`TRAFFIC_LIGHT_STATUSES`]). The error names the field, the first bad value and
    /// its index (an out-of-range index would abort the embedding lookup).
    pub fn check_categories(&self) -> Result<(), PlannerError> {
        let fields: [(&str, &Tensor, i64); 4] = [
            ("agent.category", &self.agent_category, AGENT_CATEGORIES),
            ("map.polygon_type", &self.map_polygon_type, POLYGON_TYPES),
            ("map.polygon_on_route", &self.map_polygon_on_route, 2),
            (
                "map.polygon_tl_status",
                &self.map_polygon_tl_status,
                TRAFFIC_LIGHT_STATUSES,
            ),
        ];
        // (values as f64, valid mask) per field; NaN fails every comparison
        let mut checked = Vec::with_capacity(fields.len());
        for &(_, t, n) in &fields {
            let x = t.f_to_kind(Kind::Double)?;
            let ok = x
                .f_ge(0.0)?
                .f_logical_and(&x.f_lt(n as f64)?)?
                .f_logical_and(&x.f_eq_tensor(&x.f_floor()?)?)?;
            checked.push((x, ok));
        }
        // one device synchronisation for the common case of a valid batch
        let all: Vec<Tensor> = checked
            .iter()
            .map(|(_, ok)| ok.f_reshape([-1]))
            .collect::<Result<_, _>>()?;
        if Tensor::f_cat(&all, 0)?.f_all()?.f_int64_value(&[])? != 0 {
            return Ok(());
        }
        for (&(field, _, n), (x, ok)) in fields.iter().zip(&checked) {
            let bad = ok.f_logical_not()?.f_nonzero()?.f_to_device(Device::Cpu)?;
            if bad.size()[0] > 0 {
                let index = Vec::<i64>::try_from(bad.f_get(0)?)?;
                let value = x.f_double_value(&index)?;
                return Err(PlannerError::Batch {
                    field: field.to_owned(),
                    problem: format!(
                        "value {value} at {index:?} is not an index of its {n}-entry embedding \
                         (expected an integer in 0..{n})"
                    ),
                });
            }
        }
        Ok(())
    }

    /// Scenes in the batch.
    pub fn len(&self) -> i64 {
        self.agent_position.size()[0]
    }

    /// True for a batch of no scenes (never built by this crate).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The batch on `device`.
    pub fn to_device(&self, device: Device) -> Self {
        let d = |t: &Tensor| t.to_device(device);
        Self {
            agent_position: d(&self.agent_position),
            agent_heading: d(&self.agent_heading),
            agent_velocity: d(&self.agent_velocity),
            agent_shape: d(&self.agent_shape),
            agent_category: d(&self.agent_category),
            agent_valid_mask: d(&self.agent_valid_mask),
            map_point_position: d(&self.map_point_position),
            map_point_vector: d(&self.map_point_vector),
            map_point_orientation: d(&self.map_point_orientation),
            map_polygon_center: d(&self.map_polygon_center),
            map_polygon_type: d(&self.map_polygon_type),
            map_polygon_on_route: d(&self.map_polygon_on_route),
            map_polygon_tl_status: d(&self.map_polygon_tl_status),
            map_polygon_has_speed_limit: d(&self.map_polygon_has_speed_limit),
            map_polygon_speed_limit: d(&self.map_polygon_speed_limit),
            map_valid_mask: d(&self.map_valid_mask),
            current_state: d(&self.current_state),
            target: self.target.as_ref().map(|t| Targets {
                target: d(&t.target),
                valid: d(&t.valid),
            }),
        }
    }
}
