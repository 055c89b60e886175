//! A drivable path: the baselines of a chain of lanes joined into one polyline, with the
//! arc-length span of each lane on it.

use super::Map;
use crate::geometry::{Point, Polyline, Pose};

/// One lane's span on a [`Path`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Span {
    /// The lane.
    pub lane: u32,
    /// Arc length where it starts on the path [m].
    pub start: f64,
    /// Arc length where it ends [m].
    pub end: f64,
}

/// A chain of lanes as one polyline.
#[derive(Debug, Clone)]
pub struct Path {
    /// The joined baselines.
    pub line: Polyline,
    /// Each lane's span, in order.
    pub spans: Vec<Span>,
}

impl Path {
    /// Joins the baselines of `lanes` (consecutive lanes meet end to start).
    pub fn new(map: &Map, lanes: &[u32]) -> Self {
        let mut pts: Vec<Point> = Vec::new();
        let mut spans = Vec::new();
        let mut s0 = 0.0;
        for &l in lanes {
            let b = &map.lane(l).baseline;
            let skip = usize::from(!pts.is_empty());
            pts.extend(b.points().iter().skip(skip));
            spans.push(Span {
                lane: l,
                start: s0,
                end: s0 + b.length(),
            });
            s0 += b.length();
        }
        Self {
            line: Polyline::new(pts),
            spans,
        }
    }

    /// Total length [m].
    pub fn length(&self) -> f64 {
        self.line.length()
    }

    /// Pose at arc length `s`.
    pub fn pose_at(&self, s: f64) -> Pose {
        let p = self.line.point_at(s);
        Pose::new(p[0], p[1], self.line.heading_at(s))
    }

    /// Pose at arc length `s`, `offset` metres to the left.
    pub fn offset_pose(&self, s: f64, offset: f64) -> Pose {
        let p = self.pose_at(s);
        let (sn, c) = p.heading.sin_cos();
        Pose::new(p.x - offset * sn, p.y + offset * c, p.heading)
    }

    /// Signed curvature at `s`, from the heading change over +-`half` metres.
    pub fn curvature_at(&self, s: f64, half: f64) -> f64 {
        let (a, b) = ((s - half).max(0.0), (s + half).min(self.length()));
        if b - a < 1e-6 {
            return 0.0;
        }
        crate::geometry::wrap_angle(self.line.heading_at(b) - self.line.heading_at(a)) / (b - a)
    }

    /// The lane at arc length `s`.
    pub fn lane_at(&self, s: f64) -> u32 {
        self.spans
            .iter()
            .find(|sp| s < sp.end)
            .or(self.spans.last())
            .map_or(0, |sp| sp.lane)
    }

    /// The lanes, in order.
    pub fn lanes(&self) -> impl Iterator<Item = u32> + '_ {
        self.spans.iter().map(|sp| sp.lane)
    }
}
