//! Which lanes and lane connectors the ego occupies, as nuPlan's `route_extractor` finds them:
//! the route objects of the box centre per iteration (`get_route`) and whether the four
//! corners lie in one lane or in lanes connected to each other
//! (`get_common_or_connected_route_objs_of_corners`).

use crate::geometry::{OrientedBox, Point};
use crate::map::{LaneKind, Map};

/// Distance from a lane or connector to the previous ones within which nuPlan keeps the
/// previous connectors instead of a freshly found one [m].
const CONNECTOR_PROXIMITY: f64 = 5.0;

fn contains(map: &Map, id: u32, p: Point) -> bool {
    map.lane_polygon(id).contains(p)
}

fn is_connector(map: &Map, id: u32) -> bool {
    map.lane(id).kind == LaneKind::Connector
}

/// Distance from `p` to a lane's area (0 inside).
pub(super) fn lane_distance(map: &Map, id: u32, p: Point) -> f64 {
    let poly = map.lane_polygon(id);
    if poly.contains(p) {
        0.0
    } else {
        poly.boundary_distance(p)
    }
}

/// True when `p` lies in one of the map's intersection polygons: nuPlan's
/// `is_in_layer(p, INTERSECTION)` (`time_to_collision_within_bound.py:94`, `get_route`).
/// Lane connectors do not count, so maps without intersection polygons (imported ones)
/// never widen the TTC candidates.
pub(super) fn in_intersection(map: &Map, p: Point) -> bool {
    map.intersections.iter().any(|poly| {
        let b = poly.bounds();
        p[0] >= b[0] && p[0] <= b[2] && p[1] >= b[1] && p[1] <= b[3] && poly.contains(p)
    })
}

/// nuPlan's `get_current_route_objects`: the one lane containing `p` (the one whose baseline
/// is nearest, where lanes overlap), else every connector containing it (nearest baseline
/// first), else nothing.
fn objects_at(map: &Map, p: Point) -> Vec<u32> {
    let mut lanes = Vec::new();
    let mut connectors = Vec::new();
    for id in map.lanes_containing(p) {
        let distance = map.lane(id).baseline.project(p).distance;
        if is_connector(map, id) {
            connectors.push((distance, id));
        } else {
            lanes.push((distance, id));
        }
    }
    let order = |a: &(f64, u32), b: &(f64, u32)| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1));
    lanes.sort_by(order);
    if let Some(&(_, id)) = lanes.first() {
        return vec![id];
    }
    connectors.sort_by(order);
    connectors.into_iter().map(|(_, id)| id).collect()
}

/// nuPlan's `get_route_obj_with_candidates`: the candidates containing `p`; if none and there
/// is a single candidate, its successors containing `p`.
fn with_candidates(map: &Map, p: Point, candidates: &[u32]) -> Vec<u32> {
    let found: Vec<u32> = candidates
        .iter()
        .copied()
        .filter(|&id| contains(map, id, p))
        .collect();
    match candidates {
        [single] if found.is_empty() => map
            .lane(*single)
            .successors
            .iter()
            .copied()
            .filter(|&id| contains(map, id, p))
            .collect(),
        _ => found,
    }
}

/// The lanes / connectors the points lie in, one list per point (nuPlan's `get_route`):
/// the previous point's objects are kept while they contain the point (or, for a single one,
/// its successors do); otherwise the map is searched again. A point that leaves a connector
/// for another connector (or for an intersection outside any connector) keeps the previous
/// connectors within 5 m. Finally runs of several connectors are narrowed down to the one
/// the ego ends up in (`remove_extra_lane_connectors`).
pub(super) fn driven_route(map: &Map, points: &[Point]) -> Vec<Vec<u32>> {
    let mut route: Vec<Vec<u32>> = Vec::with_capacity(points.len());
    let mut current: Vec<u32> = Vec::new();
    for (ind, &p) in points.iter().enumerate() {
        if !current.is_empty() {
            current = with_candidates(map, p, &current);
        }
        if current.is_empty() {
            current = objects_at(map, p);
            if let Some(prev) = route.last().filter(|_| ind > 1) {
                let prev_in_connector = prev.first().is_some_and(|&id| is_connector(map, id));
                let now_in_connector = current.first().is_some_and(|&id| is_connector(map, id));
                if prev_in_connector
                    && (now_in_connector || (current.is_empty() && in_intersection(map, p)))
                {
                    let near: Vec<u32> = prev
                        .iter()
                        .copied()
                        .filter(|&id| lane_distance(map, id, p) < CONNECTOR_PROXIMITY)
                        .collect();
                    if !near.is_empty() {
                        current = near;
                    }
                }
            }
        }
        route.push(current.clone());
    }
    remove_extra_connectors(map, route)
}

/// nuPlan's `remove_extra_lane_connectors`, walking from the last point backwards.
fn remove_extra_connectors(map: &Map, route: Vec<Vec<u32>>) -> Vec<Vec<u32>> {
    let mut rev: Vec<Vec<u32>> = route.into_iter().rev().collect();
    for ind in 1..rev.len() {
        let original = rev[ind].clone();
        if original.len() <= 1 {
            continue;
        }
        let next = rev[ind - 1].clone();
        if original.len() > next.len() && next.iter().all(|id| original.contains(id)) {
            rev[ind] = next.clone();
        }
        if let Some(&lane) = next.first().filter(|&&id| !is_connector(map, id)) {
            let incoming = &map.lane(lane).predecessors;
            let keep: Vec<u32> = original
                .iter()
                .copied()
                .filter(|id| incoming.contains(id))
                .collect();
            if !keep.is_empty() {
                rev[ind] = keep;
            }
        }
    }
    rev.reverse();
    rev
}

/// For each box: whether its corners lie in one lane / connector or in lanes connected to
/// each other (nuPlan's `extract_corners_route` followed by
/// `extract_common_or_connecting_route_objs`; false when a corner is outside every lane).
pub(super) fn corners_in_one_lane(map: &Map, boxes: &[OrientedBox]) -> Vec<bool> {
    let mut candidates: Vec<u32> = Vec::new();
    let mut out = Vec::with_capacity(boxes.len());
    for (ind, b) in boxes.iter().enumerate() {
        let mut next: Vec<u32> = Vec::new();
        let mut objects: [Vec<u32>; 4] = Default::default();
        for (slot, corner) in objects.iter_mut().zip(b.corners()) {
            let mut found = if candidates.is_empty() {
                Vec::new()
            } else {
                with_candidates(map, corner, &candidates)
            };
            if found.is_empty() {
                found = objects_at(map, corner);
                // nuPlan's quirk: only at the second pose, the candidate set grows at once.
                if ind == 1 {
                    push_unique(&mut candidates, &found);
                }
            }
            push_unique(&mut next, &found);
            *slot = found;
        }
        candidates = next;
        out.push(common_or_connected(map, &objects));
    }
    out
}

fn push_unique(to: &mut Vec<u32>, ids: &[u32]) {
    for &id in ids {
        if !to.contains(&id) {
            to.push(id);
        }
    }
}

/// Corner objects in nuPlan's order: front-left, rear-left, rear-right, front-right.
fn common_or_connected(map: &Map, objects: &[Vec<u32>; 4]) -> bool {
    if objects.iter().any(Vec::is_empty) {
        return false;
    }
    let [fl, rl, rr, fr] = objects;
    if fl
        .iter()
        .any(|id| rl.contains(id) && rr.contains(id) && fr.contains(id))
    {
        return true;
    }
    let with = |set: &[u32], successors: bool| {
        let mut all = set.to_vec();
        for &id in set {
            let lane = map.lane(id);
            push_unique(
                &mut all,
                if successors {
                    &lane.successors
                } else {
                    &lane.predecessors
                },
            );
        }
        all
    };
    let rr_out = with(rr, true);
    let rl_out = with(rl, true);
    let rear_connected =
        rl.iter().any(|id| rr_out.contains(id)) || rr.iter().any(|id| rl_out.contains(id));
    if !rear_connected {
        return false;
    }
    let fl_in = with(fl, false);
    let fr_in = with(fr, false);
    fl_in
        .iter()
        .any(|id| rr_out.contains(id) && fr_in.contains(id) && rl_out.contains(id))
}
