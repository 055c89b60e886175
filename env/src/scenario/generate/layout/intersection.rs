//! Signalised three- and four-arm intersections.

use super::*;

/// Unit vector from the centre out along each arm: west, east, south, north.
const ARM_DIRS: [Point; 4] = [[-1.0, 0.0], [1.0, 0.0], [0.0, -1.0], [0.0, 1.0]];
/// The arm reached by turning left, going straight or turning right from each arm.
const LEFT_OF: [usize; 4] = [3, 2, 0, 1];
const OPPOSITE: [usize; 4] = [1, 0, 3, 2];
const RIGHT_OF: [usize; 4] = [2, 3, 1, 0];

/// The point `r` out along `arm` and `lat` to the left of its incoming traffic (which is to
/// the right of its outgoing traffic). All coefficients are 0 or +-1, so the result is exact.
fn arm_point(arm: usize, r: f64, lat: f64) -> Point {
    let u = ARM_DIRS[arm];
    [r * u[0] + lat * u[1], r * u[1] - lat * u[0]]
}

/// The rectangle `r0..r1` out along `arm`, `lat0..lat1` across it.
fn arm_rect(arm: usize, r0: f64, r1: f64, lat0: f64, lat1: f64) -> Polygon {
    Polygon::new(vec![
        arm_point(arm, r0, lat0),
        arm_point(arm, r1, lat0),
        arm_point(arm, r1, lat1),
        arm_point(arm, r0, lat1),
    ])
}

/// A lane end on the box edge: centre, boundary points and direction of travel.
#[derive(Debug, Clone, Copy)]
struct End {
    point: Point,
    left: Point,
    right: Point,
    tangent: Point,
}

/// A cubic Bezier curve.
struct Bezier {
    p: [Point; 4],
}

impl Bezier {
    /// The curve tangent to `from` and `to`, its inner control points a third of the gap
    /// along each tangent.
    fn joining(from: &End, to: &End) -> Self {
        let (a, d) = (from.point, to.point);
        let g = (d[0] - a[0]).hypot(d[1] - a[1]) / 3.0;
        let (t0, t1) = (from.tangent, to.tangent);
        Self {
            p: [
                a,
                [a[0] + g * t0[0], a[1] + g * t0[1]],
                [d[0] - g * t1[0], d[1] - g * t1[1]],
                d,
            ],
        }
    }

    fn point(&self, t: f64) -> Point {
        let u = 1.0 - t;
        let c = [u * u * u, 3.0 * u * u * t, 3.0 * u * t * t, t * t * t];
        let p = &self.p;
        let x = c[0] * p[0][0] + c[1] * p[1][0] + c[2] * p[2][0] + c[3] * p[3][0];
        let y = c[0] * p[0][1] + c[1] * p[1][1] + c[2] * p[2][1] + c[3] * p[3][1];
        [x, y]
    }

    fn derivative(&self, t: f64) -> Point {
        let u = 1.0 - t;
        let p = &self.p;
        let c = [3.0 * u * u, 6.0 * u * t, 3.0 * t * t];
        let d = |k: usize| {
            c[0] * (p[1][k] - p[0][k]) + c[1] * (p[2][k] - p[1][k]) + c[2] * (p[3][k] - p[2][k])
        };
        [d(0), d(1)]
    }

    fn second_derivative(&self, t: f64) -> Point {
        let p = &self.p;
        let d = |k: usize| {
            6.0 * (1.0 - t) * (p[2][k] - 2.0 * p[1][k] + p[0][k])
                + 6.0 * t * (p[3][k] - 2.0 * p[2][k] + p[1][k])
        };
        [d(0), d(1)]
    }

    fn curvature(&self, t: f64) -> f64 {
        let (a, b) = (self.derivative(t), self.second_derivative(t));
        (a[0] * b[1] - a[1] * b[0]) / a[0].hypot(a[1]).powi(3)
    }
}

/// The connector strip from `from` to `to` with its largest absolute curvature. Its ends are
/// exactly the given lane ends; it is sampled about every metre of arc, plus one point
/// [`END_STEP`] from each end.
fn connector_strip(from: &End, to: &End, width: f64) -> (Strip, f64) {
    let curve = Bezier::joining(from, to);
    // Dense table of (parameter, arc length) to place samples evenly by arc length.
    let mut table = Vec::with_capacity(BEZIER_TABLE + 1);
    let mut acc = 0.0;
    let mut prev = curve.point(0.0);
    let mut max_curvature = 0.0f64;
    for i in 0..=BEZIER_TABLE {
        let t = i as f64 / BEZIER_TABLE as f64;
        let q = curve.point(t);
        acc += (q[0] - prev[0]).hypot(q[1] - prev[1]);
        prev = q;
        table.push((t, acc));
        max_curvature = max_curvature.max(curve.curvature(t).abs());
    }
    let length = acc;
    let param_at = |s: f64| -> f64 {
        let i = table
            .partition_point(|&(_, v)| v < s)
            .clamp(1, table.len() - 1);
        let ((t0, s0), (t1, s1)) = (table[i - 1], table[i]);
        if s1 > s0 {
            t0 + (t1 - t0) * (s - s0) / (s1 - s0)
        } else {
            t0
        }
    };
    // |B'(0)| = |B'(1)| = 3 * gap / 3 = gap.
    let gap = 3.0 * (curve.p[1][0] - curve.p[0][0]).hypot(curve.p[1][1] - curve.p[0][1]);
    let te = (END_STEP / gap).min(0.25);
    let m = (length / ARC_STEP).ceil().max(1.0) as usize;
    let mut ts = vec![te];
    ts.extend((1..m).map(|q| param_at(length * q as f64 / m as f64)));
    ts.push(1.0 - te);
    let mut last = 0.0;
    ts.retain(|&t| {
        let keep = t > last && t < 1.0;
        if keep {
            last = t;
        }
        keep
    });

    let half = 0.5 * width;
    let mut strip = Strip {
        baseline: vec![from.point],
        left: vec![from.left],
        right: vec![from.right],
    };
    for &t in &ts {
        let q = curve.point(t);
        let d = curve.derivative(t);
        let n = d[0].hypot(d[1]);
        let normal = [-d[1] / n, d[0] / n];
        strip.baseline.push(q);
        strip
            .left
            .push([q[0] + half * normal[0], q[1] + half * normal[1]]);
        strip
            .right
            .push([q[0] - half * normal[0], q[1] - half * normal[1]]);
    }
    strip.baseline.push(to.point);
    strip.left.push(to.left);
    strip.right.push(to.right);
    (strip, max_curvature)
}

fn validate_intersection(p: &IntersectionParams) -> Result<(), MapError> {
    if p.arms != 3 && p.arms != 4 {
        return Err(invalid(format!(
            "layout: an intersection has 3 or 4 arms, not {}",
            p.arms
        )));
    }
    positive("arm length", p.arm_length)?;
    positive("lane width", p.lane_width)?;
    positive("intersection half size", p.inner_half_size)?;
    if p.lanes_in == 0 || p.lanes_out == 0 {
        return Err(invalid(
            "layout: every arm needs at least one incoming and one outgoing lane".into(),
        ));
    }
    if !p.speed_limit.is_finite() || p.speed_limit < 0.0 {
        return Err(invalid(format!(
            "layout: speed limit must be finite and non-negative, got {}",
            p.speed_limit
        )));
    }
    let need = p.lanes_in.max(p.lanes_out) as f64 * p.lane_width;
    if p.inner_half_size < need {
        return Err(invalid(format!(
            "layout: intersection half size {} m is narrower than the arms' lanes ({need} m)",
            p.inner_half_size
        )));
    }
    if p.crosswalks && p.arm_length <= CROSSWALK_GAP + CROSSWALK_WIDTH {
        return Err(invalid(format!(
            "layout: arms of {} m are too short for crosswalks {} m outside the box",
            p.arm_length,
            CROSSWALK_GAP + CROSSWALK_WIDTH
        )));
    }
    Ok(())
}

/// Builds a signalised intersection centred at the origin (see the module documentation for
/// the arms). Every arm has `lanes_in` lanes approaching the box and `lanes_out` leaving it,
/// each `arm_length` long, with a stop line at the end of every incoming lane. Connectors go
/// straight (incoming lane k to outgoing lane k of the opposite arm), left (leftmost to
/// leftmost of the arm to the left) and right (rightmost to rightmost of the arm to the right),
/// where those arms exist; connectors from one arm to another form one roadblock. Each arm has
/// one traffic light, at the centre of its stop lines, controlling all connectors leaving it.
/// `paths` lists every (approach, connector, exit) route, arm by arm.
///
/// # Errors
/// [`MapError::BadLane`] with lane `u32::MAX` when the parameters describe no valid
/// intersection: other than 3 or 4 arms, non-positive or non-finite sizes, no lanes, a box
/// narrower than the arms' lanes, arms too short for the crosswalks, or a box so small that a
/// connector bends tighter than half its width; or any error of [`Map::new`].
pub fn intersection(p: &IntersectionParams) -> Result<Layout, MapError> {
    validate_intersection(p)?;
    let (h, w, len) = (p.inner_half_size, p.lane_width, p.arm_length);
    let half = 0.5 * w;
    let lat_in = |k: usize| -(k as f64 + 0.5) * w;
    let lat_out = |k: usize| (k as f64 + 0.5) * w;
    let mut b = Builder::default();
    b.data
        .intersections
        .push(Polygon::new(vec![[-h, -h], [h, -h], [h, h], [-h, h]]));

    let rs = stations(h, h + len, STRAIGHT_STEP);
    let mut incoming: Vec<Vec<u32>> = Vec::with_capacity(p.arms);
    let mut outgoing: Vec<Vec<u32>> = Vec::with_capacity(p.arms);
    for arm in 0..p.arms {
        let rb = b.roadblock(RoadblockKind::Road);
        let ids: Vec<u32> = (0..p.lanes_in)
            .map(|k| {
                let lat = lat_in(k);
                let along = |off: f64| -> Vec<Point> {
                    rs.iter().rev().map(|&r| arm_point(arm, r, off)).collect()
                };
                let strip = Strip {
                    baseline: along(lat),
                    left: along(lat + half),
                    right: along(lat - half),
                };
                b.lane(rb, LaneKind::Lane, strip, w, p.speed_limit)
            })
            .collect();
        b.set_neighbours(rb);
        incoming.push(ids);

        let rb = b.roadblock(RoadblockKind::Road);
        let ids: Vec<u32> = (0..p.lanes_out)
            .map(|k| {
                let lat = lat_out(k);
                let along = |off: f64| -> Vec<Point> {
                    rs.iter().map(|&r| arm_point(arm, r, off)).collect()
                };
                let strip = Strip {
                    baseline: along(lat),
                    left: along(lat - half),
                    right: along(lat + half),
                };
                b.lane(rb, LaneKind::Lane, strip, w, p.speed_limit)
            })
            .collect();
        b.set_neighbours(rb);
        outgoing.push(ids);
    }

    // Stop lines and one traffic light per arm (light id = arm).
    for (arm, ids) in incoming.iter().enumerate() {
        for (k, &lane) in ids.iter().enumerate() {
            let lat = lat_in(k);
            b.data.lanes[lane as usize].stop_line = Some(b.data.stop_lines.len() as u32);
            b.data.stop_lines.push(StopLine {
                polygon: arm_rect(arm, h, h + STOP_LINE_DEPTH, lat - half, lat + half),
                lane,
            });
        }
        b.data.traffic_lights.push(TrafficLight {
            connectors: Vec::new(),
            position: arm_point(arm, h + 0.5 * STOP_LINE_DEPTH, -0.5 * p.lanes_in as f64 * w),
        });
    }

    let end_in = |arm: usize, k: usize| {
        let lat = lat_in(k);
        let u = ARM_DIRS[arm];
        End {
            point: arm_point(arm, h, lat),
            left: arm_point(arm, h, lat + half),
            right: arm_point(arm, h, lat - half),
            tangent: [-u[0], -u[1]],
        }
    };
    let start_out = |arm: usize, k: usize| {
        let lat = lat_out(k);
        End {
            point: arm_point(arm, h, lat),
            left: arm_point(arm, h, lat - half),
            right: arm_point(arm, h, lat + half),
            tangent: ARM_DIRS[arm],
        }
    };

    let mut paths = Vec::new();
    for arm in 0..p.arms {
        let turns = [
            (Turn::Left, LEFT_OF[arm], vec![(0, 0)]),
            (
                Turn::Straight,
                OPPOSITE[arm],
                (0..p.lanes_in.min(p.lanes_out)).map(|k| (k, k)).collect(),
            ),
            (
                Turn::Right,
                RIGHT_OF[arm],
                vec![(p.lanes_in - 1, p.lanes_out - 1)],
            ),
        ];
        for (turn, to, pairs) in turns {
            if to >= p.arms {
                continue;
            }
            let rb = b.roadblock(RoadblockKind::Intersection);
            for (ki, ko) in pairs {
                let (strip, kappa) = connector_strip(&end_in(arm, ki), &start_out(to, ko), w);
                if kappa * half >= 1.0 {
                    return Err(invalid(format!(
                        "layout: the {turn:?} connector from arm {arm} lane {ki} to arm {to} lane {ko} \
                         bends with radius {:.2} m, under half the lane width; enlarge the intersection",
                        1.0 / kappa
                    )));
                }
                let c = b.lane(rb, LaneKind::Connector, strip, w, p.speed_limit);
                let lane = &mut b.data.lanes[c as usize];
                lane.intersection = Some(0);
                lane.traffic_light = Some(arm as u32);
                b.data.traffic_lights[arm].connectors.push(c);
                let (a, z) = (incoming[arm][ki], outgoing[to][ko]);
                b.link(a, c);
                b.link(c, z);
                paths.push(LanePath {
                    lanes: vec![a, c, z],
                    turn: Some(turn),
                });
            }
            b.set_neighbours(rb);
        }
    }

    let mut crosswalk_lanes = Vec::new();
    if p.crosswalks {
        for arm in 0..p.arms {
            let id = b.data.crosswalks.len() as u32;
            let r0 = h + CROSSWALK_GAP;
            b.data.crosswalks.push(arm_rect(
                arm,
                r0,
                r0 + CROSSWALK_WIDTH,
                -(p.lanes_in as f64) * w,
                p.lanes_out as f64 * w,
            ));
            let lanes = incoming[arm]
                .iter()
                .chain(&outgoing[arm])
                .copied()
                .collect();
            crosswalk_lanes.push((id, lanes));
        }
    }

    b.data.drivable.push(DrivableArea {
        kind: AreaKind::Intersection,
        polygon: b.data.intersections[0].clone(),
    });

    Ok(Layout {
        map: b.finish()?,
        paths,
        signal_groups: (0..p.arms as u32).map(|arm| vec![arm]).collect(),
        crosswalk_lanes,
    })
}
