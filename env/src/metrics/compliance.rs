//! `drivable_area_compliance`, `driving_direction_compliance` and `speed_limit_compliance`.

use super::lanes::lane_distance;
use super::{Context, MetricFailure, MetricResult};
use crate::map::LaneKind;

/// A corner this far or farther outside the drivable area is a violation [m].
const DRIVABLE_VIOLATION: f64 = 0.3;
/// Search radius for the drivable area around a corner; the series is capped at it [m].
const DRIVABLE_SEARCH: f64 = 1.0;
/// Backward progress in the window below which driving direction is compliant [m].
const DIRECTION_COMPLIANT: f64 = 2.0;
/// Backward progress in the window from which driving direction scores 0 [m].
const DIRECTION_VIOLATION: f64 = 6.0;
/// Window of the driving direction metric [us].
const DIRECTION_HORIZON_US: f64 = 1e6;
/// Overspeed that, held for the whole scenario, brings the speed score to 0 [m/s].
const MAX_OVERSPEED: f64 = 2.23;

/// Corners outside the drivable area (lanes, connectors and drivable polygons).
pub(super) fn drivable_area(ctx: &Context) -> MetricResult {
    let map = ctx.map;
    let series: Vec<f64> = ctx
        .boxes
        .iter()
        .map(|b| {
            b.corners()
                .iter()
                .map(|&c| {
                    let lanes = map
                        .lanes_near(c, DRIVABLE_SEARCH)
                        .map(|id| lane_distance(map, id, c))
                        .fold(DRIVABLE_SEARCH, f64::min);
                    lanes.min(map.distance_outside_drivable(c, DRIVABLE_SEARCH))
                })
                .fold(0.0, f64::max)
        })
        .collect();
    let score = if series.iter().any(|&d| d >= DRIVABLE_VIOLATION) {
        0.0
    } else {
        1.0
    };
    MetricResult {
        name: "drivable_area_compliance",
        score,
        series,
    }
}

/// Progress of the box centre along the baseline of the lane it is in, summed over the last
/// second, as nuPlan's `DrivingDirectionComplianceStatistics` does (a change of lane restarts
/// the measurement; off-lane iterations contribute 0).
pub(super) fn driving_direction(ctx: &Context) -> MetricResult {
    let n = ctx.len();
    let mut progress = Vec::with_capacity(n);
    let mut prev_lane = ctx.route.first().and_then(|r| r.first().copied());
    let mut prev_s: Option<f64> = None;
    for (objects, center) in ctx.route.iter().zip(&ctx.centers) {
        let Some(&lane) = objects.first() else {
            progress.push(0.0);
            continue;
        };
        if prev_lane == Some(lane) {
            let s = ctx.map.lane(lane).baseline.project([center.x, center.y]).s;
            // nuPlan skips the difference when the new distance is exactly 0.
            progress.push(match prev_s {
                Some(p) if s != 0.0 => s - p,
                _ => 0.0,
            });
            prev_s = Some(s);
        } else {
            prev_s = None;
            progress.push(0.0);
            prev_lane = Some(lane);
        }
    }
    // nuPlan: n = int(horizon / mean step); window = the n + 1 latest per-step progresses.
    let horizon = (DIRECTION_HORIZON_US / ctx.dt_us) as usize;
    let series: Vec<f64> = (0..progress.len())
        .map(|i| progress[i.saturating_sub(horizon)..=i].iter().sum())
        .collect();
    let worst = series.iter().copied().fold(f64::INFINITY, f64::min);
    let backwards = if worst.is_finite() { worst.abs() } else { 0.0 };
    let score = if backwards < DIRECTION_COMPLIANT {
        1.0
    } else if backwards < DIRECTION_VIOLATION {
        0.5
    } else {
        0.0
    };
    MetricResult {
        name: "driving_direction_compliance",
        score,
        series,
    }
}

/// Speed above the limit at each sample, as nuPlan's `SpeedLimitViolationExtractor`
/// (`speed_limit_compliance.py:124-137`): on a lane, that lane's limit; on connectors, the
/// largest limit of their incoming and outgoing lanes (a connector's own limit is never
/// read); no violation when any of these limits is unknown (or 0), or off-lane.
///
/// nuPlan's engine fails on a lane entry of several objects (its assert) and on connectors
/// without any edge (`max` of nothing); with `strict` so does this, otherwise the first
/// lane's limit is used and edgeless connectors have no violation.
pub(super) fn speed_limit(ctx: &Context, strict: bool) -> Result<MetricResult, MetricFailure> {
    let map = ctx.map;
    let mut series = Vec::with_capacity(ctx.len());
    for (sample, (objects, ego)) in ctx.route.iter().zip(ctx.ego()).enumerate() {
        let limits: Vec<Option<f64>> = match objects.as_slice() {
            [] => Vec::new(),
            [first, rest @ ..] if map.lane(*first).kind == LaneKind::Lane => {
                if strict && !rest.is_empty() {
                    return Err(MetricFailure::SeveralObjectsWithLane {
                        sample,
                        lane: *first,
                        others: rest.len(),
                    });
                }
                vec![map.lane(*first).speed_limit]
            }
            _ => {
                let limits: Vec<Option<f64>> = objects
                    .iter()
                    .flat_map(|&id| {
                        let l = map.lane(id);
                        l.successors.iter().chain(&l.predecessors)
                    })
                    .map(|&e| map.lane(e).speed_limit)
                    .collect();
                if strict && limits.is_empty() {
                    return Err(MetricFailure::ConnectorWithoutEdges { sample });
                }
                limits
            }
        };
        let known: Option<Vec<f64>> = limits
            .into_iter()
            .map(|l| l.filter(|&v| v != 0.0))
            .collect();
        let overspeed = match known.and_then(|v| v.into_iter().reduce(f64::max)) {
            Some(limit) => (ego.speed() - limit).max(0.0),
            None => 0.0,
        };
        series.push(overspeed);
    }
    let duration_s = match (ctx.ego().first(), ctx.ego().last()) {
        (Some(a), Some(b)) => (b.time_us - a.time_us) as f64 * 1e-6,
        _ => 0.0,
    };
    let score = if series.iter().all(|&v| v == 0.0) || duration_s <= 0.0 {
        1.0
    } else {
        let loss = series.iter().sum::<f64>() * ctx.dt_s / (MAX_OVERSPEED * duration_s);
        (1.0 - loss).max(0.0)
    };
    Ok(MetricResult {
        name: "speed_limit_compliance",
        score,
        series,
    })
}
