//! `no_ego_at_fault_collisions`: each track counts once, at its first contact with the ego,
//! classified as nuPlan's `_get_collision_type` does.

use super::{agent_box, relative_angle, Context, MetricResult};
use crate::geometry::{OrientedBox, Pose};
use crate::scenario::AgentKind;
use std::f64::consts::FRAC_PI_2;

/// Ego or track speed at or below which it counts as stopped [m/s].
const STOPPED_SPEED: f64 = 0.05;
/// A track whose centre is more than this far from the ego heading is behind it [deg].
pub(super) const BEHIND_ANGLE_DEG: f64 = 150.0;

/// nuPlan's collision classes, in the order they are tested.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum CollisionType {
    StoppedEgo,
    StoppedTrack,
    ActiveRear,
    ActiveFront,
    ActiveLateral,
}

/// The collision metric and what TTC needs from it.
pub(super) struct Collisions {
    /// The metric.
    pub(super) result: MetricResult,
    /// Whether an at-fault collision happened at each iteration.
    pub(super) at_fault: Vec<bool>,
    /// The iteration of each agent's first contact with the ego, if any.
    pub(super) first_contact: Vec<Option<usize>>,
}

/// Finds and classifies the collisions.
pub(super) fn at_fault_collisions(ctx: &Context) -> Collisions {
    let n = ctx.len();
    let mut first_contact = vec![None; ctx.agent_info.len()];
    // at-fault counts: VRUs (pedestrians, bicycles), vehicles, static objects
    let mut counts = [0usize; 3];
    let at_fault: Vec<bool> = (0..n)
        .map(|k| {
            let ego = &ctx.ego()[k];
            let ego_box = &ctx.boxes[k];
            let mut fault_here = false;
            for (i, info, s) in ctx.agents_at(k) {
                if first_contact[i].is_some() {
                    continue;
                }
                let track = agent_box(info, s);
                if !ego_box.intersects(&track) {
                    continue;
                }
                first_contact[i] = Some(k);
                let kind = if ego.speed() <= STOPPED_SPEED {
                    CollisionType::StoppedEgo
                } else if info.kind == AgentKind::StaticObject || s.vx.hypot(s.vy) <= STOPPED_SPEED
                {
                    CollisionType::StoppedTrack
                } else if relative_angle(&ego.rear_axle(), [s.x, s.y])
                    > BEHIND_ANGLE_DEG.to_radians()
                {
                    CollisionType::ActiveRear
                } else if front_edge(ego_box).intersects(&track) {
                    CollisionType::ActiveFront
                } else {
                    CollisionType::ActiveLateral
                };
                let fault = match kind {
                    CollisionType::ActiveFront | CollisionType::StoppedTrack => true,
                    CollisionType::ActiveLateral => !ctx.in_one_lane[k],
                    CollisionType::StoppedEgo | CollisionType::ActiveRear => false,
                };
                if fault {
                    fault_here = true;
                    counts[match info.kind {
                        AgentKind::Pedestrian | AgentKind::Bicycle => 0,
                        AgentKind::Vehicle => 1,
                        AgentKind::StaticObject => 2,
                    }] += 1;
                }
            }
            fault_here
        })
        .collect();
    let score = if counts.iter().all(|&c| c == 0) {
        1.0
    } else {
        // allowed collisions: 0 with VRUs, 0 with vehicles, 1 with objects
        counts
            .iter()
            .zip([0.0, 0.0, 1.0])
            .map(|(&c, threshold)| (1.0 - c as f64 / (threshold + 1.0)).max(0.0))
            .product()
    };
    Collisions {
        result: MetricResult {
            name: "no_ego_at_fault_collisions",
            score,
            series: at_fault.iter().map(|&f| f64::from(u8::from(f))).collect(),
        },
        at_fault,
        first_contact,
    }
}

/// The ego box's front edge (front-left to front-right corner) as a box of zero width.
fn front_edge(ego: &OrientedBox) -> OrientedBox {
    let [fl, _, _, fr] = ego.corners();
    OrientedBox::new(
        Pose::new(
            (fl[0] + fr[0]) / 2.0,
            (fl[1] + fr[1]) / 2.0,
            ego.center.heading + FRAC_PI_2,
        ),
        ego.width,
        0.0,
    )
}
