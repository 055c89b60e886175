//! The env's termination tests: an at-fault collision in nuPlan's classes, and the ego
//! leaving the drivable area.

use crate::geometry::{wrap_angle, OrientedBox, Pose};
use crate::scenario::{AgentKind, Scenario};
use crate::sim::Episode;
use crate::state::EgoState;
use crate::vehicle::VehicleParameters;

/// Ego or track speed at or below which it counts as stopped (nuPlan's collision classes).
const STOPPED_SPEED: f64 = 0.05;
/// A track whose centre is more than this far off the ego heading hits it from behind.
const BEHIND_ANGLE: f64 = 150.0 * std::f64::consts::PI / 180.0;
/// Relative slack on the collision pre-check's bound, so that its rounding cannot put it
/// below the exact reach.
const SLACK: f64 = 1.0 + 1e-6;

/// Whether the ego (at `state`) touches an agent of `episode` in one of nuPlan's at-fault
/// classes (the ego moving and: a stopped track, or a contact that is not from behind).
pub(super) fn at_fault_collision(
    state: &EgoState,
    episode: &Episode,
    scenario: &Scenario,
    vehicle: &VehicleParameters,
    ego_radius: f64,
) -> bool {
    if state.speed() <= STOPPED_SPEED {
        return false;
    }
    let center = state.center(vehicle.rear_axle_to_center);
    let ego = OrientedBox::new(center, vehicle.length(), vehicle.width);
    let agents = episode.agents();
    // the agents' positions, compactly where the episode has them (absent agents far away)
    let positions = episode.agent_positions();
    let position = |i: usize| match positions {
        Some(p) => p[i],
        None if agents[i].valid => [agents[i].x, agents[i].y],
        None => [f64::INFINITY; 2],
    };
    for (i, track) in scenario.agents.iter().enumerate().take(agents.len()) {
        let [x, y] = position(i);
        let (dx, dy) = (x - center.x, y - center.y);
        let d2 = dx * dx + dy * dy;
        // |l| + |w| bounds the diagonal: beyond that bound, beyond reach (no hypot)
        let bound = ego_radius + 0.5 * (track.length.abs() + track.width.abs()) * SLACK;
        if d2 > bound * bound {
            continue;
        }
        let a = &agents[i];
        let reach = ego_radius + 0.5 * track.length.hypot(track.width);
        if !a.valid || d2 > reach * reach {
            continue;
        }
        let other = OrientedBox::new(Pose::new(a.x, a.y, a.heading), track.length, track.width);
        if !ego.intersects(&other) {
            continue;
        }
        let stopped = track.kind == AgentKind::StaticObject || a.vx.hypot(a.vy) <= STOPPED_SPEED;
        let bearing = wrap_angle((a.y - state.y).atan2(a.x - state.x) - state.heading).abs();
        if stopped || bearing <= BEHIND_ANGLE {
            return true;
        }
    }
    false
}

/// Whether a corner of the ego lies more than `margin` outside the drivable area.
pub(super) fn off_road(
    state: &EgoState,
    scenario: &Scenario,
    vehicle: &VehicleParameters,
    margin: f64,
) -> bool {
    let ego = OrientedBox::new(
        state.center(vehicle.rear_axle_to_center),
        vehicle.length(),
        vehicle.width,
    );
    ego.corners()
        .iter()
        .any(|&c| scenario.map.distance_outside_drivable(c, margin + 1.0) > margin)
}
