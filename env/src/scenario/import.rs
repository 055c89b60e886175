//! Building blocks shared by the importers of real logged driving ([`super::womd`],
//! [`super::scenarionet`]): the ego log at the rear axle from a box-centre track, lane
//! geometry inferred from road lines, lane successors and neighbours inferred from the
//! geometry, lanes grouped into roadblocks, stop lines at stop signs, and the route along
//! the ego's logged lanes.

use crate::geometry::{wrap_angle, Point, Polygon, Polyline};
use crate::map::{
    AreaKind, DrivableArea, Lane, LaneKind, Map, MapData, Roadblock, RoadblockKind, StopLine,
};
use crate::state::EgoState;
use crate::vehicle::VehicleParameters;
use std::collections::{BTreeMap, HashMap};

/// Frames of log an imported scenario keeps beyond its last iteration: the last plan of a
/// log-replay planner must still reach the iLQR tracker's third reference pose (2 x 0.2 s
/// ahead; nuPlan's fit needs two displacements and raises on fewer), so that perfect
/// tracking, LQR, iLQR and the adapter all run an imported scenario to its last iteration.
pub(crate) fn future_frames() -> usize {
    (2.0 * crate::tracker::IlqrParams::default().discretization_time / 0.1).round() as usize
}

/// Whether a lane that the data does not classify is an intersection connector: a short
/// (under 50 m) lane that turns by more than 30 degrees.
pub(crate) fn is_turning_connector(baseline: &Polyline) -> bool {
    baseline.length() < 50.0 && turn_of(baseline).abs() > 30f64.to_radians()
}

/// Heading change from a polyline's start to its end [rad], in (-pi, pi].
fn turn_of(baseline: &Polyline) -> f64 {
    wrap_angle(baseline.heading_at(baseline.length()) - baseline.heading_at(0.0))
}

/// Makes the straight crossings of junctions connectors, as nuPlan's maps have them: an
/// ordinary lane shorter than 50 m that leaves a lane beside a connector (or enters one
/// beside a connector) crosses the junction. Without this a lane ends in both a lane and a
/// connector, which nuPlan's speed-limit metric cannot score (its assert) and its maps
/// never have. Lanes that follow each other along a road stay joined directly.
pub(crate) fn mark_straight_crossings(d: &mut MapData) {
    let mut crossing = vec![false; d.lanes.len()];
    for l in d.lanes.iter().filter(|l| l.kind == LaneKind::Lane) {
        for edges in [&l.successors, &l.predecessors] {
            let beside_connector = edges
                .iter()
                .any(|&j| d.lanes[j as usize].kind == LaneKind::Connector);
            if !beside_connector {
                continue;
            }
            for &j in edges {
                let other = &d.lanes[j as usize];
                if other.kind == LaneKind::Lane && other.baseline.length() < 50.0 {
                    crossing[j as usize] = true;
                }
            }
        }
    }
    for (l, c) in d.lanes.iter_mut().zip(crossing) {
        if c {
            l.kind = LaneKind::Connector;
        }
    }
}

/// Adds every lane's and connector's polygon to the drivable area.
pub(crate) fn add_lane_areas(d: &mut MapData) {
    for l in &d.lanes {
        d.drivable.push(DrivableArea {
            kind: match l.kind {
                LaneKind::Lane => AreaKind::Lane,
                LaneKind::Connector => AreaKind::Connector,
            },
            polygon: l.polygon(),
        });
    }
}

/// One logged track at 10 Hz: box-centre positions, global-frame velocities, headings and
/// validity, one entry per frame.
pub(crate) struct LoggedTrack<'a> {
    /// Box-centre positions [m].
    pub pos: &'a [Point],
    /// Global-frame velocities [m/s].
    pub vel: &'a [Point],
    /// Headings [rad].
    pub heading: &'a [f64],
    /// Whether each frame is observed.
    pub valid: &'a [bool],
}

/// The ego log at the rear axle over `range` of a 10 Hz track, interior invalid frames
/// interpolated; times count from the start of `range`.
pub(crate) fn ego_log(t: &LoggedTrack, range: std::ops::Range<usize>) -> Vec<EgoState> {
    let d = VehicleParameters::pacifica().rear_axle_to_center;
    let wheel_base = VehicleParameters::pacifica().wheel_base;
    // Fill interior gaps by linear interpolation between valid neighbours.
    let mut pos = t.pos.to_vec();
    let mut vel = t.vel.to_vec();
    let mut heading = t.heading.to_vec();
    let mut last_valid = range.start;
    for k in range.clone() {
        if t.valid[k] {
            let gap = k - last_valid;
            if gap > 1 {
                for j in last_valid + 1..k {
                    let u = (j - last_valid) as f64 / gap as f64;
                    for c in 0..2 {
                        pos[j][c] = pos[last_valid][c] + u * (pos[k][c] - pos[last_valid][c]);
                        vel[j][c] = vel[last_valid][c] + u * (vel[k][c] - vel[last_valid][c]);
                    }
                    heading[j] =
                        heading[last_valid] + u * wrap_angle(heading[k] - heading[last_valid]);
                }
            }
            last_valid = k;
        }
    }
    let idx: Vec<usize> = range.collect();
    let n = idx.len();
    let dt = 0.1;
    let yaw_rate: Vec<f64> = (0..n)
        .map(|i| {
            let (a, b) = (idx[i.saturating_sub(1)], idx[(i + 1).min(n - 1)]);
            let span = (b - a) as f64 * dt;
            if span > 0.0 {
                wrap_angle(heading[b] - heading[a]) / span
            } else {
                0.0
            }
        })
        .collect();
    let mut states: Vec<EgoState> = (0..n)
        .map(|i| {
            let k = idx[i];
            let h = wrap_angle(heading[k]);
            let (s, c) = h.sin_cos();
            let (gvx, gvy) = (vel[k][0], vel[k][1]);
            let vx = c * gvx + s * gvy;
            let vy_center = -s * gvx + c * gvy;
            let w = yaw_rate[i];
            let steering = if vx.abs() > 0.2 {
                (wheel_base * w / vx)
                    .atan()
                    .clamp(-std::f64::consts::FRAC_PI_3, std::f64::consts::FRAC_PI_3)
            } else {
                0.0
            };
            EgoState {
                time_us: i as i64 * 100_000,
                x: pos[k][0] - d * c,
                y: pos[k][1] - d * s,
                heading: h,
                vx,
                vy: vy_center - d * w,
                steering_angle: steering,
                yaw_rate: w,
                ..Default::default()
            }
        })
        .collect();
    for i in 0..n {
        let (a, b) = (i.saturating_sub(1), (i + 1).min(n - 1));
        let span = (b - a) as f64 * dt;
        if span > 0.0 {
            states[i].ax = (states[b].vx - states[a].vx) / span;
            states[i].yaw_accel = (states[b].yaw_rate - states[a].yaw_rate) / span;
        }
    }
    states
}

/// `points` without consecutive duplicates (closer than 1 mm).
pub(crate) fn dedup(points: &[Point]) -> Vec<Point> {
    let mut out: Vec<Point> = Vec::with_capacity(points.len());
    for &p in points {
        if out
            .last()
            .is_none_or(|q| (p[0] - q[0]).hypot(p[1] - q[1]) > 1e-3)
        {
            out.push(p);
        }
    }
    out
}

/// Lane width from the nearest road lines / edges on each side, sampled along the lane.
pub(crate) fn infer_width(baseline: &Polyline, boundaries: &[Polyline]) -> f64 {
    let mut halves = Vec::new();
    let len = baseline.length();
    let samples = ((len / 5.0).ceil() as usize).clamp(2, 20);
    for i in 0..samples {
        let s = len * (i as f64 + 0.5) / samples as f64;
        let p = baseline.point_at(s);
        let h = baseline.heading_at(s);
        let (mut left, mut right) = (f64::INFINITY, f64::INFINITY);
        for b in boundaries {
            let bb = b.bounds();
            if p[0] < bb[0] - 4.0 || p[0] > bb[2] + 4.0 || p[1] < bb[1] - 4.0 || p[1] > bb[3] + 4.0
            {
                continue;
            }
            let pr = b.project(p);
            if pr.distance > 4.0
                || wrap_angle(pr.heading - h)
                    .abs()
                    .min(std::f64::consts::PI - wrap_angle(pr.heading - h).abs())
                    > 0.5
            {
                continue;
            }
            // side of the boundary point relative to the lane direction
            let q = b.point_at(pr.s);
            let side = -(q[0] - p[0]) * h.sin() + (q[1] - p[1]) * h.cos();
            if side >= 0.0 {
                left = left.min(pr.distance);
            } else {
                right = right.min(pr.distance);
            }
        }
        for d in [left, right] {
            if d.is_finite() && d > 0.8 {
                halves.push(d);
            }
        }
    }
    if halves.is_empty() {
        return 3.7;
    }
    halves.sort_by(f64::total_cmp);
    (2.0 * halves[halves.len() / 2]).clamp(2.5, 5.5)
}

/// Adds a stop line across the end of the lane whose end is nearest to `p` (within 10 m).
pub(crate) fn add_stop_line(d: &mut MapData, p: Point) {
    // Nearest lane end within 10 m.
    let best = d
        .lanes
        .iter()
        .enumerate()
        .map(|(i, l)| {
            let e = l.baseline.point_at(l.baseline.length());
            (i, (e[0] - p[0]).hypot(e[1] - p[1]))
        })
        .filter(|&(_, dist)| dist < 10.0)
        .min_by(|a, b| a.1.total_cmp(&b.1));
    if let Some((i, _)) = best {
        let s = d.lanes[i].baseline.length();
        stop_line_across(d, i as u32, s);
    }
}

/// Adds a stop line 0.3 m deep across `lane` ending at arc length `s`, and binds it to the lane.
pub(crate) fn stop_line_across(d: &mut MapData, lane: u32, s: f64) {
    let l = &d.lanes[lane as usize];
    let s = s.clamp(0.3, l.baseline.length().max(0.3));
    let e = l.baseline.point_at(s);
    let h = l.baseline.heading_at(s);
    let (sn, cs) = h.sin_cos();
    let half = l.width / 2.0;
    let depth = 0.3;
    let corner = |a: f64, b: f64| [e[0] + a * cs - b * sn, e[1] + a * sn + b * cs];
    let polygon = Polygon::new(vec![
        corner(0.0, half),
        corner(-depth, half),
        corner(-depth, -half),
        corner(0.0, -half),
    ]);
    let id = d.stop_lines.len() as u32;
    d.stop_lines.push(StopLine { polygon, lane });
    d.lanes[lane as usize].stop_line = Some(id);
}

/// The chain of roadblocks the ego log passes through. Per frame the ego keeps its lane
/// while it stays within 3 m of it with a matching heading, else moves to a successor of it,
/// else to the nearest lane with a matching heading; consecutive repeats are merged.
pub(crate) fn route_of(map: &Map, ego: &[EgoState]) -> Vec<u32> {
    let matches = |lane: u32, s: &EgoState| {
        let pr = map.lane(lane).baseline.project([s.x, s.y]);
        pr.distance <= 3.0 && wrap_angle(pr.heading - s.heading).abs() < std::f64::consts::FRAC_PI_4
    };
    let mut lanes: Vec<u32> = Vec::new();
    let mut current: Option<u32> = None;
    for s in ego {
        if current.is_some_and(|l| matches(l, s)) {
            continue;
        }
        let next = current
            .and_then(|l| {
                map.lane(l)
                    .successors
                    .iter()
                    .copied()
                    .find(|&n| matches(n, s))
            })
            .or_else(|| {
                map.lanes_near([s.x, s.y], 3.0)
                    .filter(|&l| matches(l, s))
                    .min_by(|&a, &b| {
                        let da = map.lane(a).baseline.project([s.x, s.y]).distance;
                        let db = map.lane(b).baseline.project([s.x, s.y]).distance;
                        da.total_cmp(&db)
                    })
            });
        if let Some(l) = next {
            current = Some(l);
            lanes.push(l);
        }
    }
    let mut route: Vec<u32> = Vec::new();
    for l in lanes {
        let rb = map.lane(l).roadblock;
        if route.last() != Some(&rb) {
            route.push(rb);
        }
    }
    route
}

/// Start and end of a lane baseline.
struct Ends {
    start: Point,
    start_heading: f64,
    end: Point,
    end_heading: f64,
}

/// Nearest candidate so far: (lane, distance).
type Nearest = Option<(u32, f64)>;

/// Successors inferred from the geometry: a lane's end within 1.5 m of another's start with
/// headings within 45 deg (appended to the lanes' successors and predecessors).
pub(crate) fn infer_successors(d: &mut MapData) {
    let ends: Vec<Ends> = d
        .lanes
        .iter()
        .map(|l| {
            let b = &l.baseline;
            Ends {
                start: b.point_at(0.0),
                start_heading: b.heading_at(0.0),
                end: b.point_at(b.length()),
                end_heading: b.heading_at(b.length()),
            }
        })
        .collect();
    for (i, a) in ends.iter().enumerate() {
        for (j, b) in ends.iter().enumerate() {
            let gap = (a.end[0] - b.start[0]).hypot(a.end[1] - b.start[1]);
            if i != j
                && gap < 1.5
                && wrap_angle(a.end_heading - b.start_heading).abs() < std::f64::consts::FRAC_PI_4
            {
                d.lanes[i].successors.push(j as u32);
                d.lanes[j].predecessors.push(i as u32);
            }
        }
    }
}

/// Neighbours inferred from the geometry: per lane, the nearest lane on each side whose
/// baseline runs 2.5-5 m from the lane's midpoint with a heading within 20 deg.
pub(crate) fn infer_neighbors(d: &mut MapData) {
    let n = d.lanes.len();
    for i in 0..n {
        let b = &d.lanes[i].baseline;
        let mid = b.point_at(b.length() / 2.0);
        let h = b.heading_at(b.length() / 2.0);
        let (mut best_l, mut best_r): (Nearest, Nearest) = (None, None);
        for j in 0..n {
            if i == j {
                continue;
            }
            let pr = d.lanes[j].baseline.project(mid);
            if !(2.5..=5.0).contains(&pr.distance)
                || wrap_angle(pr.heading - h).abs() > 20f64.to_radians()
            {
                continue;
            }
            // pr.lateral is the offset of `mid` from lane j; j is to the left when mid is to its right.
            let slot = if pr.lateral < 0.0 {
                &mut best_l
            } else {
                &mut best_r
            };
            if slot.is_none_or(|(_, dist)| pr.distance < dist) {
                *slot = Some((j as u32, pr.distance));
            }
        }
        d.lanes[i].left_neighbor = best_l.map(|x| x.0);
        d.lanes[i].right_neighbor = best_r.map(|x| x.0);
    }
}

/// Sample spacing along the shorter lane of a pair in [`neighbor_pairs`] [m].
const SIDE_SAMPLE_STEP: f64 = 2.0;
/// Largest heading difference of side-by-side lanes at matched points.
const SIDE_MAX_HEADING: f64 = 15.0 * std::f64::consts::PI / 180.0;
/// Smallest and largest centre-line separation of side-by-side lanes [m].
const SIDE_SEPARATION: (f64, f64) = (1.5, 5.0);
/// Separation of side-by-side lanes relative to the narrower and the wider lane's width.
const SIDE_WIDTH_FACTORS: (f64, f64) = (0.7, 1.3);
/// Share of the shorter lane's samples that must lie beside the other lane.
const SIDE_SHARE: f64 = 0.6;

/// Pairs of ordinary lanes (connectors excluded) that run side by side, for
/// [`group_roadblocks`] where a map gives no neighbours. The shorter lane of a pair is
/// sampled every 2 m and each sample projected onto the other lane's baseline; a sample
/// lies beside it where the foot falls inside the other lane (not at one of its ends), the
/// headings differ by less than 15 deg and the separation is about a lane width: 0.7 times
/// the narrower lane's width to 1.3 times the wider's, within 1.5-5 m. A pair needs 60% of
/// the samples beside the other lane and all samples with a foot inside it on one side.
/// Pairs are taken longest shared stretch first, and one is left out where it would join
/// lanes that do not overlap along the road (one after the other beside a longer lane)
/// into one group.
pub(crate) fn neighbor_pairs(d: &MapData) -> Vec<(u32, u32)> {
    let lanes: Vec<usize> = (0..d.lanes.len())
        .filter(|&i| d.lanes[i].kind == LaneKind::Lane)
        .collect();
    let bounds: Vec<[f64; 4]> = d.lanes.iter().map(|l| l.baseline.bounds()).collect();
    let m = SIDE_SEPARATION.1;
    // (samples beside, a, b)
    let mut candidates: Vec<(usize, usize, usize)> = Vec::new();
    for (k, &a) in lanes.iter().enumerate() {
        for &b in &lanes[k + 1..] {
            let (p, q) = (bounds[a], bounds[b]);
            let apart = p[0] > q[2] + m || q[0] > p[2] + m || p[1] > q[3] + m || q[1] > p[3] + m;
            if apart {
                continue;
            }
            if let Some(beside) = side_by_side(&d.lanes[a], &d.lanes[b]) {
                candidates.push((beside, a, b));
            }
        }
    }
    candidates.sort_by(|x, y| y.0.cmp(&x.0).then((x.1, x.2).cmp(&(y.1, y.2))));
    // as pairs are taken: the group of each lane, and the lanes of each group
    let mut group: Vec<usize> = (0..d.lanes.len()).collect();
    let mut members: Vec<Vec<usize>> = (0..d.lanes.len()).map(|i| vec![i]).collect();
    let mut pairs = Vec::new();
    for (_, a, b) in candidates {
        let (ga, gb) = (group[a], group[b]);
        if ga != gb {
            let overlap = members[ga].iter().all(|&x| {
                members[gb]
                    .iter()
                    .all(|&y| overlaps(&d.lanes[x], &d.lanes[y]))
            });
            if !overlap {
                continue;
            }
            let moved = std::mem::take(&mut members[gb]);
            for &x in &moved {
                group[x] = ga;
            }
            members[ga].extend(moved);
        }
        pairs.push((a as u32, b as u32));
    }
    pairs.sort_unstable();
    pairs
}

/// Whether the midpoint of the shorter of lanes `a` and `b` projects inside the longer one
/// (not onto one of its ends): the lanes overlap along the road.
fn overlaps(a: &Lane, b: &Lane) -> bool {
    let (short, long) = if a.baseline.length() <= b.baseline.length() {
        (a, b)
    } else {
        (b, a)
    };
    let pr = long
        .baseline
        .project(short.baseline.point_at(short.baseline.length() / 2.0));
    inside(pr.s, long.baseline.length())
}

/// Whether a foot at arc length `s` lies inside a lane of length `len`, not at an end.
fn inside(s: f64, len: f64) -> bool {
    s > 1e-6 && s < len - 1e-6
}

/// The number of samples of the shorter of lanes `a` and `b` beside the other where they
/// run side by side (the test of [`neighbor_pairs`]), else `None`.
fn side_by_side(a: &Lane, b: &Lane) -> Option<usize> {
    let (short, long) = if a.baseline.length() <= b.baseline.length() {
        (a, b)
    } else {
        (b, a)
    };
    let lo = (SIDE_WIDTH_FACTORS.0 * a.width.min(b.width)).max(SIDE_SEPARATION.0);
    let hi = (SIDE_WIDTH_FACTORS.1 * a.width.max(b.width)).min(SIDE_SEPARATION.1);
    let len = short.baseline.length();
    let long_len = long.baseline.length();
    let samples = ((len / SIDE_SAMPLE_STEP).ceil() as usize + 1).max(2);
    let needed = (SIDE_SHARE * samples as f64).ceil() as usize;
    let mut beside = 0;
    let mut left_side: Option<bool> = None;
    for i in 0..samples {
        if beside + (samples - i) < needed {
            return None;
        }
        let s = len * i as f64 / (samples - 1) as f64;
        let pr = long.baseline.project(short.baseline.point_at(s));
        // a foot at an end of the other lane: this point is before or after it
        if !inside(pr.s, long_len) {
            continue;
        }
        let left = pr.lateral > 0.0;
        if left_side.is_some_and(|x| x != left) {
            return None;
        }
        left_side = Some(left);
        if (lo..=hi).contains(&pr.distance)
            && wrap_angle(pr.heading - short.baseline.heading_at(s)).abs() < SIDE_MAX_HEADING
        {
            beside += 1;
        }
    }
    (beside >= needed).then_some(beside)
}

/// The root of `i` in the union-find forest `uf`, halving the path on the way.
fn set_root(uf: &mut [usize], mut i: usize) -> usize {
    while uf[i] != i {
        uf[i] = uf[uf[i]];
        i = uf[i];
    }
    i
}

/// Joins the sets of `a` and `b` in `uf`; the lower root becomes the root of both.
fn join_sets(uf: &mut [usize], a: usize, b: usize) {
    let (ra, rb) = (set_root(uf, a), set_root(uf, b));
    if ra != rb {
        uf[ra.max(rb)] = ra.min(rb);
    }
}

/// Rebuilds the roadblocks: lanes of one kind joined by `pairs` (directly or through other
/// lanes) share a roadblock, and connectors that lead from the same road roadblocks into the
/// same road roadblocks share one; pairs of a lane and a connector are ignored. Roadblocks
/// are numbered in the order of their lowest lane, road lanes make road roadblocks and
/// connectors intersection roadblocks; then [`order_roadblocks`].
pub(crate) fn group_roadblocks(d: &mut MapData, pairs: &[(u32, u32)]) {
    let n = d.lanes.len();
    let mut uf: Vec<usize> = (0..n).collect();
    for &(a, b) in pairs {
        let (a, b) = (a as usize, b as usize);
        if a < n && b < n && d.lanes[a].kind == d.lanes[b].kind {
            join_sets(&mut uf, a, b);
        }
    }
    let lane_root: Vec<usize> = (0..n).map(|i| set_root(&mut uf, i)).collect();
    // connectors with the same (from, to) road groups form one intersection roadblock
    let mut by_ends: BTreeMap<(Vec<usize>, Vec<usize>), usize> = BTreeMap::new();
    for i in 0..n {
        if d.lanes[i].kind != LaneKind::Connector {
            continue;
        }
        let ends = |v: &[u32]| {
            let mut r: Vec<usize> = v
                .iter()
                .map(|&j| j as usize)
                .filter(|&j| d.lanes.get(j).is_some_and(|l| l.kind == LaneKind::Lane))
                .map(|j| lane_root[j])
                .collect();
            r.sort_unstable();
            r.dedup();
            r
        };
        let k = (ends(&d.lanes[i].predecessors), ends(&d.lanes[i].successors));
        if k.0.is_empty() || k.1.is_empty() {
            continue;
        }
        match by_ends.get(&k) {
            Some(&first) => join_sets(&mut uf, i, first),
            None => {
                by_ends.insert(k, i);
            }
        }
    }
    d.roadblocks.clear();
    let mut block_of_root: HashMap<usize, u32> = HashMap::new();
    for i in 0..n {
        let r = set_root(&mut uf, i);
        let next = block_of_root.len() as u32;
        let b = *block_of_root.entry(r).or_insert(next);
        if b as usize == d.roadblocks.len() {
            d.roadblocks.push(Roadblock {
                kind: match d.lanes[i].kind {
                    LaneKind::Lane => RoadblockKind::Road,
                    LaneKind::Connector => RoadblockKind::Intersection,
                },
                lanes: vec![],
                successors: vec![],
                predecessors: vec![],
            });
        }
        d.roadblocks[b as usize].lanes.push(i as u32);
        d.lanes[i].roadblock = b;
    }
    order_roadblocks(d);
}

/// Intersection polygons for a map whose data gives none: connectors that share an entry or
/// an exit lane, or whose baselines come within their mean width of each other, form one
/// junction, whose polygon is the convex hull of its connectors' areas when one of them
/// turns by more than 30 degrees; each connector refers to its junction. The polygons go into `intersections` only (nuPlan's
/// INTERSECTION layer: TTC's widening and the route extraction read it), not into the
/// drivable area: a hull also covers the kerb corners that the turns go around. A map that
/// has intersections already is left as it is.
pub(crate) fn add_intersections(d: &mut MapData) {
    if !d.intersections.is_empty() {
        return;
    }
    let connectors: Vec<usize> = (0..d.lanes.len())
        .filter(|&i| d.lanes[i].kind == LaneKind::Connector)
        .collect();
    let mut uf: Vec<usize> = (0..d.lanes.len()).collect();
    for (k, &a) in connectors.iter().enumerate() {
        for &b in &connectors[k + 1..] {
            if connectors_meet(&d.lanes[a], &d.lanes[b]) {
                join_sets(&mut uf, a, b);
            }
        }
    }
    let mut junction_of_root: BTreeMap<usize, usize> = BTreeMap::new();
    let mut junctions: Vec<(Vec<u32>, Vec<Point>)> = Vec::new();
    for &i in &connectors {
        let root = set_root(&mut uf, i);
        let j = *junction_of_root.entry(root).or_insert_with(|| {
            junctions.push((Vec::new(), Vec::new()));
            junctions.len() - 1
        });
        junctions[j].0.push(i as u32);
        junctions[j].1.extend(d.lanes[i].polygon().vertices);
    }
    for (members, points) in junctions {
        // connectors that only run straight on (lane splits, pieces of a straight road) make
        // no junction
        let turns = members
            .iter()
            .any(|&m| turn_of(&d.lanes[m as usize].baseline).abs() > 30f64.to_radians());
        let hull = Polygon::convex_hull(&points);
        if !turns || hull.vertices.len() < 3 {
            continue;
        }
        let index = d.intersections.len() as u32;
        for m in members {
            d.lanes[m as usize].intersection = Some(index);
        }
        d.intersections.push(hull);
    }
}

/// Whether two connectors belong to one junction: a shared entry or exit lane, or baselines
/// closer than the connectors' mean width somewhere (sampled every metre).
fn connectors_meet(a: &Lane, b: &Lane) -> bool {
    if a.predecessors.iter().any(|x| b.predecessors.contains(x))
        || a.successors.iter().any(|x| b.successors.contains(x))
    {
        return true;
    }
    let reach = (a.width + b.width) / 2.0;
    let ([ax0, ay0, ax1, ay1], [bx0, by0, bx1, by1]) = (a.baseline.bounds(), b.baseline.bounds());
    if ax0 > bx1 + reach || bx0 > ax1 + reach || ay0 > by1 + reach || by0 > ay1 + reach {
        return false;
    }
    let n = (a.baseline.length().ceil() as usize).max(1);
    (0..=n).any(|k| {
        let p = a
            .baseline
            .point_at(a.baseline.length() * k as f64 / n as f64);
        b.baseline.project(p).distance < reach
    })
}

/// Orders each roadblock's lanes left to right, sets adjacent lanes as neighbours and the
/// roadblocks' successors / predecessors from the lanes'.
pub(crate) fn order_roadblocks(d: &mut MapData) {
    for b in 0..d.roadblocks.len() {
        let lanes = d.roadblocks[b].lanes.clone();
        let Some(reference) = lanes.iter().copied().max_by(|&a, &c| {
            d.lanes[a as usize]
                .baseline
                .length()
                .total_cmp(&d.lanes[c as usize].baseline.length())
        }) else {
            continue;
        };
        let rb = &d.lanes[reference as usize].baseline;
        let mut keyed: Vec<(f64, u32)> = lanes
            .iter()
            .map(|&l| {
                let bl = &d.lanes[l as usize].baseline;
                (rb.project(bl.point_at(bl.length() / 2.0)).lateral, l)
            })
            .collect();
        // left (positive lateral) first; ties by lane id
        keyed.sort_by(|a, c| c.0.total_cmp(&a.0).then(a.1.cmp(&c.1)));
        let ordered: Vec<u32> = keyed.iter().map(|x| x.1).collect();
        for (k, &l) in ordered.iter().enumerate() {
            let lane = &mut d.lanes[l as usize];
            lane.left_neighbor = (k > 0).then(|| ordered[k - 1]);
            lane.right_neighbor = ordered.get(k + 1).copied();
        }
        d.roadblocks[b].lanes = ordered;
    }
    for b in 0..d.roadblocks.len() {
        let mut succ = Vec::new();
        let mut pred = Vec::new();
        for &l in &d.roadblocks[b].lanes {
            let lane = &d.lanes[l as usize];
            succ.extend(
                lane.successors
                    .iter()
                    .map(|&s| d.lanes[s as usize].roadblock),
            );
            pred.extend(
                lane.predecessors
                    .iter()
                    .map(|&s| d.lanes[s as usize].roadblock),
            );
        }
        for v in [&mut succ, &mut pred] {
            v.sort_unstable();
            v.dedup();
            v.retain(|&x| x as usize != b);
        }
        d.roadblocks[b].successors = succ;
        d.roadblocks[b].predecessors = pred;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A straight ordinary lane from `a` to `b`, 3.5 m wide, sampled at 11 points.
    fn straight(a: Point, b: Point) -> Lane {
        let pts: Vec<Point> = (0..=10)
            .map(|i| {
                let u = i as f64 / 10.0;
                [a[0] + u * (b[0] - a[0]), a[1] + u * (b[1] - a[1])]
            })
            .collect();
        Lane::offset(LaneKind::Lane, Polyline::new(pts), 3.5, None)
    }

    /// A connector along a quarter circle of `radius` around `centre` from angle `a0` to
    /// `a1` (radians), 3.5 m wide.
    fn arc(centre: Point, radius: f64, a0: f64, a1: f64) -> Lane {
        let pts: Vec<Point> = (0..=12)
            .map(|i| {
                let a = a0 + (a1 - a0) * i as f64 / 12.0;
                [centre[0] + radius * a.cos(), centre[1] + radius * a.sin()]
            })
            .collect();
        Lane::offset(LaneKind::Connector, Polyline::new(pts), 3.5, None)
    }

    #[test]
    fn turning_connectors_that_meet_make_one_intersection() {
        use std::f64::consts::FRAC_PI_2;
        // lane 0 ends at (0, 0) heading +x; connector 1 turns right from it, connector 2
        // turns left from it; connector 3 turns far away; connector 4 runs straight on,
        // alone (a lane split), and makes no junction
        let mut d = MapData {
            lanes: vec![
                straight([-50.0, 0.0], [0.0, 0.0]),
                arc([0.0, -10.0], 10.0, FRAC_PI_2, 0.0),
                arc([0.0, 10.0], 10.0, -FRAC_PI_2, 0.0),
                arc([200.0, -10.0], 10.0, FRAC_PI_2, 0.0),
                {
                    let mut l = straight([0.0, 100.0], [20.0, 100.0]);
                    l.kind = LaneKind::Connector;
                    l
                },
            ],
            ..Default::default()
        };
        d.lanes[0].successors = vec![1, 2];
        d.lanes[1].predecessors = vec![0];
        d.lanes[2].predecessors = vec![0];
        add_intersections(&mut d);
        let ix: Vec<Option<u32>> = d.lanes.iter().map(|l| l.intersection).collect();
        assert_eq!(ix, vec![None, Some(0), Some(0), Some(1), None]);
        assert_eq!(d.intersections.len(), 2);
        // the hull spans both turns' areas: x from 0 to 10 + 1.75 (the half width across the
        // exits' ends), y from -10 to 10 (the exits' ends)
        // (within 0.2 m: the sides are offset along each 7.5-degree chord's heading)
        let [x0, y0, x1, y1] = d.intersections[0].bounds();
        let near = |a: f64, b: f64| (a - b).abs() < 0.2;
        assert!(near(x0, 0.0) && near(x1, 11.75), "{x0} {x1}");
        assert!(near(y0, -10.0) && near(y1, 10.0), "{y0} {y1}");
        for l in &d.lanes[1..3] {
            assert!(l
                .polygon()
                .vertices
                .iter()
                .all(|&p| d.intersections[0].contains(p)
                    || d.intersections[0].boundary_distance(p) < 1e-9));
        }
        assert!(!d.intersections[0].contains(d.lanes[3].baseline.point_at(5.0)));
        // a map that has intersections keeps them
        let before = d.clone();
        add_intersections(&mut d);
        assert_eq!(d, before);
    }

    #[test]
    fn parallel_lanes_are_grouped_left_to_right() {
        // lane 1 runs 3.5 m to the left of lane 0; lane 2 10 m to its right
        let mut d = MapData {
            lanes: vec![
                straight([0.0, 0.0], [100.0, 0.0]),
                straight([0.0, 3.5], [100.0, 3.5]),
                straight([0.0, -10.0], [100.0, -10.0]),
            ],
            ..Default::default()
        };
        let pairs = neighbor_pairs(&d);
        assert_eq!(pairs, vec![(0, 1)]);
        group_roadblocks(&mut d, &pairs);
        assert_eq!(d.roadblocks.len(), 2);
        assert_eq!(d.roadblocks[0].lanes, vec![1, 0]);
        assert_eq!(d.roadblocks[1].lanes, vec![2]);
        assert!(d.roadblocks.iter().all(|r| r.kind == RoadblockKind::Road));
        let roadblock: Vec<u32> = d.lanes.iter().map(|l| l.roadblock).collect();
        assert_eq!(roadblock, vec![0, 0, 1]);
        let neighbors = |l: usize| (d.lanes[l].left_neighbor, d.lanes[l].right_neighbor);
        assert_eq!(neighbors(1), (None, Some(0)));
        assert_eq!(neighbors(0), (Some(1), None));
        assert_eq!(neighbors(2), (None, None));
    }

    #[test]
    fn lanes_one_after_another_are_not_grouped() {
        // lanes 1 and 2 follow each other 3.5 m to the left of lane 0
        let mut d = MapData {
            lanes: vec![
                straight([0.0, 0.0], [100.0, 0.0]),
                straight([0.0, 3.5], [50.0, 3.5]),
                straight([50.0, 3.5], [100.0, 3.5]),
            ],
            ..Default::default()
        };
        let pairs = neighbor_pairs(&d);
        assert_eq!(pairs.len(), 1, "{pairs:?}");
        group_roadblocks(&mut d, &pairs);
        assert_eq!(d.roadblocks.len(), 2);
        assert_ne!(d.lanes[1].roadblock, d.lanes[2].roadblock);
    }

    #[test]
    fn opposite_and_connector_lanes_are_not_paired() {
        // lane 1 runs the other way 3.5 m beside lane 0, lane 2 is a connector beside it
        let mut connector = straight([0.0, -3.5], [100.0, -3.5]);
        connector.kind = LaneKind::Connector;
        let d = MapData {
            lanes: vec![
                straight([0.0, 0.0], [100.0, 0.0]),
                straight([100.0, 3.5], [0.0, 3.5]),
                connector,
            ],
            ..Default::default()
        };
        assert!(neighbor_pairs(&d).is_empty());
    }
}
