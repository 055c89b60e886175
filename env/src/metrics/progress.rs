//! `ego_progress_along_expert_route` and `ego_is_making_progress`: progress of the ego's and
//! the expert's box centres along the expert's own route, roadblock by roadblock, as nuPlan's
//! `PerFrameProgressAlongRouteComputer` measures it.
//!
//! As in nuPlan, the scenario's route is not read: the route is the lanes / connectors the
//! expert's centre occupies (`get_route`, simplified), each roadblock it enters paired with
//! the baseline of the first object of that visit (`route_extractor.py:199-239`), and the
//! expert is the log from the first sample on, one state longer than the history
//! (`abstract_scenario.py:277`).

use super::lanes::driven_route;
use super::{Context, MetricFailure, MetricResult};
use crate::geometry::{Point, Polyline};
use crate::map::Map;

/// Progress below and up to which the ratio saturates; ego progress below its negative
/// makes the ratio 0 [m].
const PROGRESS_THRESHOLD: f64 = 2.0;
/// Ratio from which the ego is making progress.
const MIN_PROGRESS_RATIO: f64 = 0.2;

/// A roadblock of the route with its reference baseline (the expert's lane in it).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Block<'m> {
    roadblock: u32,
    baseline: &'m Polyline,
}

/// nuPlan's roadblock `contains_point`: gapsim roadblocks have no polygon, so a point is in
/// one when it is in one of its lanes' polygons.
fn roadblock_contains(map: &Map, roadblock: u32, p: Point) -> bool {
    map.roadblocks[roadblock as usize]
        .lanes
        .iter()
        .any(|&l| map.lane_polygon(l).contains(p))
}

/// The expert's box centres: the scenario's log from the first sample's frame on, one state
/// more than the history where the log has it.
fn expert_centers(ctx: &Context) -> Vec<Point> {
    ctx.scenario
        .ego
        .iter()
        .skip(ctx.first_frame)
        .take(ctx.len() + 1)
        .map(|s| {
            let c = s.center(ctx.rear_to_center);
            [c.x, c.y]
        })
        .collect()
}

/// Both metrics: (progress along the expert route, making progress). With `strict`, an
/// expert that is never in a lane or connector fails as nuPlan does; otherwise the ratio is
/// then 1 (NaN series).
pub(super) fn progress_along_route(
    ctx: &Context,
    strict: bool,
) -> Result<(MetricResult, MetricResult), MetricFailure> {
    let map = ctx.map;
    let ego: Vec<Point> = ctx.centers.iter().map(|c| [c.x, c.y]).collect();
    let expert = expert_centers(ctx);
    let blocks = expert_route_blocks(map, &expert);
    let (ratio, series) = if blocks.is_empty() {
        if strict {
            return Err(MetricFailure::NoExpertRoute);
        }
        (1.0, vec![f64::NAN; ego.len()])
    } else {
        let ego_progress = per_frame_progress(&blocks, map, &ego);
        let ego_total: f64 = ego_progress.iter().sum();
        let expert_total: f64 = per_frame_progress(&blocks, map, &expert).iter().sum();
        let ratio = if ego_total < -PROGRESS_THRESHOLD {
            0.0
        } else {
            (ego_total.max(PROGRESS_THRESHOLD) / expert_total.max(PROGRESS_THRESHOLD)).min(1.0)
        };
        (ratio, ego_progress)
    };
    let making = if ratio >= MIN_PROGRESS_RATIO {
        1.0
    } else {
        0.0
    };
    Ok((
        MetricResult {
            name: "ego_progress_along_expert_route",
            score: ratio,
            series: series.clone(),
        },
        MetricResult {
            name: "ego_is_making_progress",
            score: making,
            series,
        },
    ))
}

/// nuPlan's expert route as roadblock / baseline pairs: `get_route` over the expert's
/// centres, `get_route_simplified` (consecutive entries sharing an object and empty entries
/// dropped), then one pair per change of the first object's roadblock
/// (`get_route_baseline_roadblock_linkedlist`). Empty when the expert is never on a lane.
fn expert_route_blocks<'m>(map: &'m Map, expert: &[Point]) -> Vec<Block<'m>> {
    let route = driven_route(map, expert);
    let mut simplified: Vec<&[u32]> = Vec::new();
    for entry in route.iter().filter(|e| !e.is_empty()) {
        let repeated = simplified
            .last()
            .is_some_and(|prev| prev.iter().any(|id| entry.contains(id)));
        if !repeated {
            simplified.push(entry);
        }
    }
    let mut blocks: Vec<Block<'m>> = Vec::new();
    for entry in simplified {
        let lane = map.lane(entry[0]);
        if blocks.last().is_none_or(|b| b.roadblock != lane.roadblock) {
            blocks.push(Block {
                roadblock: lane.roadblock,
                baseline: &lane.baseline,
            });
        }
    }
    blocks
}

/// Progress per pose (the first 0): along the current roadblock's baseline while the pose
/// stays in it; on entering a later roadblock of the route, the rest of the previous
/// baseline plus the progress into the new one plus the length of skipped roadblocks; 0 for
/// a pose in no roadblock ahead.
fn per_frame_progress(blocks: &[Block], map: &Map, poses: &[Point]) -> Vec<f64> {
    let (Some(&first), Some(head)) = (poses.first(), blocks.first()) else {
        return vec![0.0; poses.len()];
    };
    let s_on = |b: &Block, p: Point| b.baseline.project(p).s;
    let first_point = |b: &Block| b.baseline.points()[0];
    let last_point = |b: &Block| b.baseline.points()[b.baseline.len() - 1];
    let mut progress = Vec::with_capacity(poses.len());
    progress.push(0.0);
    let mut curr = 0;
    let mut prev_s = s_on(head, first);
    for &p in &poses[1..] {
        if roadblock_contains(map, blocks[curr].roadblock, p) {
            let s = s_on(&blocks[curr], p);
            progress.push(s - prev_s);
            prev_s = s;
            continue;
        }
        let mut step = 0.0;
        let mut skipped_progress = 0.0;
        let mut skipped: Option<usize> = None;
        let mut next = curr + 1;
        while next < blocks.len() {
            if roadblock_contains(map, blocks[next].roadblock, p) {
                let rest_of_prev = blocks[curr].baseline.length() - prev_s;
                let prev_end = last_point(&blocks[curr]);
                curr = next;
                let s = s_on(&blocks[curr], p);
                let prev_end_s = s_on(&blocks[curr], prev_end);
                step = rest_of_prev + (s - prev_end_s) + skipped_progress;
                prev_s = s;
                break;
            }
            if next + 1 >= blocks.len() {
                break;
            }
            let before_end = last_point(&blocks[skipped.unwrap_or(curr)]);
            skipped = Some(next);
            let entry_s = s_on(&blocks[next], before_end);
            next += 1;
            let exit_s = s_on(&blocks[next - 1], first_point(&blocks[next]));
            skipped_progress += exit_s - entry_s;
        }
        progress.push(step);
    }
    progress
}
