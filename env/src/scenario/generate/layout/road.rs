//! Straight or curved multi-lane roads.

use super::*;

/// A constant-curvature reference line from the origin, heading +x.
#[derive(Debug, Clone, Copy)]
pub(super) struct Reference {
    pub(super) curvature: f64,
}

impl Reference {
    /// The point at arc length `s`, offset `d` to the left (negative: right).
    pub(super) fn at(self, s: f64, d: f64) -> Point {
        let k = self.curvature;
        let h = k * s;
        let (sin, cos) = h.sin_cos();
        let (x, y) = if k == 0.0 {
            (s, 0.0)
        } else {
            // (1 - cos h) / k written so that it stays accurate for small h.
            (sin / k, 2.0 * (0.5 * h).sin().powi(2) / k)
        };
        [x - d * sin, y + d * cos]
    }
}

/// A road's reference line with its lane width and sampling step.
#[derive(Debug, Clone, Copy)]
struct RoadFrame {
    reference: Reference,
    width: f64,
    step: f64,
}

impl RoadFrame {
    /// A lane centred at offset `d` between stations `s0 < s1`, driven towards increasing arc
    /// length when `forward`, else towards decreasing.
    fn strip(self, s0: f64, s1: f64, d: f64, forward: bool) -> Strip {
        let mut ss = stations(s0, s1, self.step);
        if !forward {
            ss.reverse();
        }
        let half = if forward { 0.5 } else { -0.5 } * self.width;
        let at = |off: f64| -> Vec<Point> {
            ss.iter()
                .map(|&s| self.reference.at(s, off))
                .collect::<Vec<_>>()
        };
        Strip {
            baseline: at(d),
            left: at(d + half),
            right: at(d - half),
        }
    }

    /// The area between stations `s0 < s1` and offsets `d_lo < d_hi`.
    fn band(self, s0: f64, s1: f64, d_lo: f64, d_hi: f64) -> Polygon {
        let ss = stations(s0, s1, self.step);
        let mut v: Vec<Point> = ss.iter().map(|&s| self.reference.at(s, d_hi)).collect();
        v.extend(ss.iter().rev().map(|&s| self.reference.at(s, d_lo)));
        Polygon::new(v)
    }
}

fn validate_road(p: &RoadParams) -> Result<(), MapError> {
    positive("road length", p.length)?;
    positive("lane width", p.lane_width)?;
    positive("segment length", p.segment_length)?;
    if p.lanes_forward == 0 {
        return Err(invalid(
            "layout: a road needs at least one forward lane".into(),
        ));
    }
    if !p.speed_limit.is_finite() || p.speed_limit < 0.0 {
        return Err(invalid(format!(
            "layout: speed limit must be finite and non-negative, got {}",
            p.speed_limit
        )));
    }
    if !p.curvature.is_finite() {
        return Err(invalid(format!(
            "layout: curvature must be finite, got {}",
            p.curvature
        )));
    }
    let right =
        p.lanes_forward as f64 * p.lane_width + if p.pickup_area { PICKUP_WIDTH } else { 0.0 };
    let left = p.lanes_backward as f64 * p.lane_width;
    let reach = if p.curvature > 0.0 { right } else { left };
    if p.curvature.abs() * reach >= 1.0 {
        return Err(invalid(format!(
            "layout: curvature {} is too tight for a road reaching {reach} m to the inside of the bend",
            p.curvature
        )));
    }
    if let Some(s) = p.crosswalk_at {
        let half = 0.5 * CROSSWALK_WIDTH;
        if !s.is_finite() || s < half || s > p.length - half {
            return Err(invalid(format!(
                "layout: crosswalk at {s} m does not lie wholly on a road of {} m",
                p.length
            )));
        }
    }
    Ok(())
}

/// Builds a straight or curved road: `lanes_forward` lanes right of the reference line and
/// `lanes_backward` opposite lanes left of it, each split into consecutive lanes (one roadblock
/// per direction and segment) of about `segment_length`. `paths` holds one route per lane from
/// start to end (forward lanes first, each group left to right).
///
/// # Errors
/// [`MapError::BadLane`] with lane `u32::MAX` when the parameters describe no valid road
/// (non-positive or non-finite sizes, no forward lane, a bend tighter than the road is wide,
/// a crosswalk off the road), or any error of [`Map::new`].
pub fn road(p: &RoadParams) -> Result<Layout, MapError> {
    validate_road(p)?;
    let frame = RoadFrame {
        reference: Reference {
            curvature: p.curvature,
        },
        width: p.lane_width,
        step: if p.curvature == 0.0 {
            STRAIGHT_STEP
        } else {
            ARC_STEP
        },
    };
    let len = p.length;
    let n_seg = ((len / p.segment_length).round() as usize).max(1);
    let station = |k: usize| {
        if k == n_seg {
            len
        } else {
            len * k as f64 / n_seg as f64
        }
    };
    let w = p.lane_width;
    let mut b = Builder::default();

    // forward[k][i]: forward lane i (left to right) of segment k; backward likewise.
    let mut forward: Vec<Vec<u32>> = Vec::with_capacity(n_seg);
    let mut backward: Vec<Vec<u32>> = Vec::with_capacity(n_seg);
    for k in 0..n_seg {
        let (s0, s1) = (station(k), station(k + 1));
        let rb = b.roadblock(RoadblockKind::Road);
        let ids: Vec<u32> = (0..p.lanes_forward)
            .map(|i| {
                let d = -(i as f64 + 0.5) * w;
                b.lane(
                    rb,
                    LaneKind::Lane,
                    frame.strip(s0, s1, d, true),
                    w,
                    p.speed_limit,
                )
            })
            .collect();
        b.set_neighbours(rb);
        forward.push(ids);
        if p.lanes_backward > 0 {
            let rb = b.roadblock(RoadblockKind::Road);
            let ids: Vec<u32> = (0..p.lanes_backward)
                .map(|j| {
                    let d = (j as f64 + 0.5) * w;
                    b.lane(
                        rb,
                        LaneKind::Lane,
                        frame.strip(s0, s1, d, false),
                        w,
                        p.speed_limit,
                    )
                })
                .collect();
            b.set_neighbours(rb);
            backward.push(ids);
        }
    }
    for pair in forward.windows(2) {
        for (&a, &z) in pair[0].iter().zip(&pair[1]) {
            b.link(a, z);
        }
    }
    for pair in backward.windows(2) {
        for (&z, &a) in pair[0].iter().zip(&pair[1]) {
            b.link(a, z);
        }
    }

    let mut paths: Vec<LanePath> = (0..p.lanes_forward)
        .map(|i| LanePath {
            lanes: forward.iter().map(|seg| seg[i]).collect(),
            turn: None,
        })
        .collect();
    paths.extend((0..p.lanes_backward).map(|j| LanePath {
        lanes: backward.iter().rev().map(|seg| seg[j]).collect(),
        turn: None,
    }));

    let mut crosswalk_lanes = Vec::new();
    if let Some(sc) = p.crosswalk_at {
        let half = 0.5 * CROSSWALK_WIDTH;
        let (c0, c1) = (sc - half, sc + half);
        b.data.crosswalks.push(frame.band(
            c0,
            c1,
            -(p.lanes_forward as f64) * w,
            p.lanes_backward as f64 * w,
        ));
        let mut crossed = Vec::new();
        for (k, seg) in forward.iter().enumerate() {
            if station(k) < c1 && station(k + 1) > c0 {
                crossed.extend(seg);
                if let Some(seg) = backward.get(k) {
                    crossed.extend(seg);
                }
            }
        }
        crosswalk_lanes.push((0, crossed));
    }

    if p.pickup_area {
        let half = 0.5 * PICKUP_LENGTH.min(len / 3.0);
        let edge = -(p.lanes_forward as f64) * w;
        b.data.drivable.push(DrivableArea {
            kind: AreaKind::PickupDropoff,
            polygon: frame.band(
                0.5 * len - half,
                0.5 * len + half,
                edge - PICKUP_WIDTH,
                edge,
            ),
        });
    }

    Ok(Layout {
        map: b.finish()?,
        paths,
        signal_groups: Vec::new(),
        crosswalk_lanes,
    })
}
