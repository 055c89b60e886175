//! `ego_progress_along_expert_route` and `ego_is_making_progress`: progress of the ego's and
//! the expert's box centres along the scenario's route, roadblock by roadblock, as nuPlan's
//! `PerFrameProgressAlongRouteComputer` measures it.

use super::{Context, MetricResult};
use crate::geometry::{Point, Polyline};
use crate::map::Map;

/// Progress below and up to which the ratio saturates; ego progress below its negative
/// makes the ratio 0 [m].
const PROGRESS_THRESHOLD: f64 = 2.0;
/// Ratio from which the ego is making progress.
const MIN_PROGRESS_RATIO: f64 = 0.2;

/// A roadblock of the route with its reference baseline (the expert's lane in it).
struct Block<'m> {
    roadblock: u32,
    baseline: &'m Polyline,
}

fn roadblock_contains(map: &Map, roadblock: u32, p: Point) -> bool {
    map.roadblocks[roadblock as usize]
        .lanes
        .iter()
        .any(|&l| map.lane_polygon(l).contains(p))
}

/// Both metrics: (progress along the expert route, making progress).
pub(super) fn progress_along_route(ctx: &Context) -> (MetricResult, MetricResult) {
    let map = ctx.map;
    let ego: Vec<Point> = ctx.centers.iter().map(|c| [c.x, c.y]).collect();
    let expert: Vec<Point> = ctx
        .scenario
        .ego
        .iter()
        .skip(ctx.history.first_frame)
        .take(ctx.len())
        .map(|s| {
            let c = s.center(ctx.rear_to_center);
            [c.x, c.y]
        })
        .collect();
    let (ratio, series) = match route_blocks(map, &ctx.scenario.route, &expert) {
        // No route the expert drives on: nuPlan gives the planner the full score.
        None => (1.0, vec![f64::NAN; ego.len()]),
        Some(blocks) => {
            let ego_progress = per_frame_progress(&blocks, map, &ego);
            let ego_total: f64 = ego_progress.iter().sum();
            let expert_total: f64 = per_frame_progress(&blocks, map, &expert).iter().sum();
            let ratio = if ego_total < -PROGRESS_THRESHOLD {
                0.0
            } else {
                (ego_total.max(PROGRESS_THRESHOLD) / expert_total.max(PROGRESS_THRESHOLD)).min(1.0)
            };
            let series = ego_progress
                .iter()
                .scan(0.0, |acc, p| {
                    *acc += p;
                    Some(*acc)
                })
                .collect();
            (ratio, series)
        }
    };
    let making = if ratio >= MIN_PROGRESS_RATIO {
        1.0
    } else {
        0.0
    };
    (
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
    )
}

/// The route from the first roadblock the expert is in, each with the baseline of the lane
/// the expert first occupies in it (its first lane if the expert never enters it).
fn route_blocks<'m>(map: &'m Map, route: &[u32], expert: &[Point]) -> Option<Vec<Block<'m>>> {
    let route: Vec<u32> = route
        .iter()
        .copied()
        .filter(|&r| {
            (r as usize) < map.roadblocks.len() && !map.roadblocks[r as usize].lanes.is_empty()
        })
        .collect();
    let start = expert
        .iter()
        .find_map(|&p| route.iter().position(|&r| roadblock_contains(map, r, p)))?;
    let blocks = route[start..]
        .iter()
        .map(|&roadblock| {
            let lanes = &map.roadblocks[roadblock as usize].lanes;
            let lane = expert
                .iter()
                .find_map(|&p| {
                    lanes
                        .iter()
                        .copied()
                        .filter(|&l| map.lane_polygon(l).contains(p))
                        .min_by(|&a, &b| {
                            let da = map.lane(a).baseline.project(p).distance;
                            let db = map.lane(b).baseline.project(p).distance;
                            da.total_cmp(&db)
                        })
                })
                .unwrap_or(lanes[0]);
            Block {
                roadblock,
                baseline: &map.lane(lane).baseline,
            }
        })
        .collect();
    Some(blocks)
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
