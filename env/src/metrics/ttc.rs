//! `time_to_collision_within_bound`: ego and tracks projected at constant speed along their
//! headings, as nuPlan's `compute_time_to_collision` does.

use super::collisions::{Collisions, BEHIND_ANGLE_DEG};
use super::lanes::in_intersection;
use super::{agent_box, relative_angle, Context, MetricResult};
use crate::geometry::{OrientedBox, Pose};
use crate::scenario::AgentKind;

/// Projection step [s].
const STEP_S: f64 = 0.1;
/// Projections at 0.1, 0.2, ..., 2.9 s (numpy's `arange(0.1, 3.0, 0.1)`).
const STEPS: usize = 29;
/// Ego speed at or below which no TTC is computed [m/s].
const STOPPED_SPEED: f64 = 0.005;
/// A track within this angle of the ego heading is ahead [deg].
const AHEAD_ANGLE_DEG: f64 = 30.0;
/// TTC must exceed this at every iteration [s].
const LEAST_MIN_TTC: f64 = 0.95;

/// A box moving by `step` each projection step.
struct Moving {
    shape: OrientedBox,
    step: [f64; 2],
}

impl Moving {
    fn advance(&mut self) {
        self.shape.center.x += self.step[0];
        self.shape.center.y += self.step[1];
    }
}

/// Computes the TTC series and its score.
pub(super) fn time_to_collision(ctx: &Context, collisions: &Collisions) -> MetricResult {
    let series: Vec<f64> = (0..ctx.len()).map(|k| ttc_at(ctx, collisions, k)).collect();
    let score = if series.iter().all(|&t| t > LEAST_MIN_TTC) {
        1.0
    } else {
        0.0
    };
    MetricResult {
        name: "time_to_collision_within_bound",
        score,
        series,
    }
}

fn ttc_at(ctx: &Context, collisions: &Collisions, k: usize) -> f64 {
    if collisions.at_fault[k] {
        return 0.0;
    }
    let ego = &ctx.ego()[k];
    let speed = ego.speed();
    if speed <= STOPPED_SPEED {
        return f64::INFINITY;
    }
    let rear = ego.rear_axle();
    // Lateral tracks count too where the ego straddles lanes, is off-lane or in an
    // intersection.
    let widen = !ctx.in_one_lane[k] || in_intersection(ctx.map, [rear.x, rear.y]);
    let mut tracks: Vec<Moving> = ctx
        .agents_at(k)
        .filter(|(i, _, _)| collisions.first_contact[*i].is_none_or(|c| c > k))
        .filter(|(_, _, s)| {
            let angle = relative_angle(&rear, [s.x, s.y]);
            // (NaN, a track at the rear axle itself, is neither ahead nor behind.)
            let ahead = angle < AHEAD_ANGLE_DEG.to_radians();
            let behind = angle > BEHIND_ANGLE_DEG.to_radians();
            ahead || (widen && !behind)
        })
        .map(|(_, info, s)| {
            let v = if info.kind == AgentKind::StaticObject {
                0.0
            } else {
                s.vx.hypot(s.vy)
            };
            Moving {
                shape: agent_box(info, s),
                step: along(s.heading, v),
            }
        })
        .collect();
    if tracks.is_empty() {
        return f64::INFINITY;
    }
    let center: Pose = ctx.centers[k];
    let mut ego_box = Moving {
        shape: ctx.boxes[k],
        step: along(center.heading, speed),
    };
    for i in 0..STEPS {
        ego_box.advance();
        for t in &mut tracks {
            t.advance();
        }
        if tracks.iter().any(|t| ego_box.shape.intersects(&t.shape)) {
            return STEP_S + i as f64 * STEP_S;
        }
    }
    f64::INFINITY
}

/// Displacement over one projection step at `speed` along `heading`.
fn along(heading: f64, speed: f64) -> [f64; 2] {
    let (s, c) = heading.sin_cos();
    [c * speed * STEP_S, s * speed * STEP_S]
}
