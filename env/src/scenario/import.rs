//! Building blocks shared by the importers of real logged driving ([`super::womd`],
//! [`super::scenarionet`]): the ego log at the rear axle from a box-centre track, lane
//! geometry inferred from road lines, lane successors and neighbours inferred from the
//! geometry, stop lines at stop signs, and the route along the ego's logged lanes.

use crate::geometry::{wrap_angle, Point, Polygon, Polyline};
use crate::map::{Map, MapData, StopLine};
use crate::state::EgoState;
use crate::vehicle::VehicleParameters;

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

/// Left and right boundaries at `half` metres from the baseline.
pub(crate) fn offset_sides(baseline: &Polyline, half: f64) -> (Polyline, Polyline) {
    let pts = baseline.points();
    let n = pts.len();
    let mut left = Vec::with_capacity(n);
    let mut right = Vec::with_capacity(n);
    for i in 0..n {
        let (a, b) = (pts[i.saturating_sub(1)], pts[(i + 1).min(n - 1)]);
        let h = (b[1] - a[1]).atan2(b[0] - a[0]);
        let (s, c) = h.sin_cos();
        left.push([pts[i][0] - half * s, pts[i][1] + half * c]);
        right.push([pts[i][0] + half * s, pts[i][1] - half * c]);
    }
    (Polyline::new(left), Polyline::new(right))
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
