//! Polylines: lane baselines and boundaries, with cumulative arc length, interpolation by
//! arc length, projection of a point and resampling.

use super::segment::{bounds_of, segment_foot};
use super::Point;
use serde::{Deserialize, Serialize};

/// An open polyline of at least one point, with its cumulative arc length.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(from = "Vec<Point>", into = "Vec<Point>")]
pub struct Polyline {
    points: Vec<Point>,
    #[serde(skip)]
    s: Vec<f64>,
}

impl From<Vec<Point>> for Polyline {
    fn from(points: Vec<Point>) -> Self {
        Self::new(points)
    }
}

impl From<Polyline> for Vec<Point> {
    fn from(p: Polyline) -> Self {
        p.points
    }
}

/// Where a point projects onto a polyline.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Projection {
    /// Arc length of the foot point [m].
    pub s: f64,
    /// Signed lateral offset, positive to the left of the direction of travel [m].
    pub lateral: f64,
    /// Distance to the foot point [m].
    pub distance: f64,
    /// Heading of the segment at the foot point [rad].
    pub heading: f64,
}

impl Polyline {
    /// A polyline through `points`.
    pub fn new(points: Vec<Point>) -> Self {
        let mut s = Vec::with_capacity(points.len());
        let mut acc = 0.0;
        for (i, p) in points.iter().enumerate() {
            if i > 0 {
                let q = points[i - 1];
                acc += (p[0] - q[0]).hypot(p[1] - q[1]);
            }
            s.push(acc);
        }
        Self { points, s }
    }

    /// The points.
    pub fn points(&self) -> &[Point] {
        &self.points
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// True when there is no point.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// Total length [m].
    pub fn length(&self) -> f64 {
        self.s.last().copied().unwrap_or(0.0)
    }

    /// Cumulative arc length at each point.
    pub fn arc_lengths(&self) -> &[f64] {
        &self.s
    }

    fn segment_at(&self, s: f64) -> usize {
        let n = self.points.len();
        if n < 2 {
            return 0;
        }
        self.s.partition_point(|&v| v <= s).clamp(1, n - 1) - 1
    }

    /// The point at arc length `s` (clamped to the ends).
    pub fn point_at(&self, s: f64) -> Point {
        let n = self.points.len();
        if n == 0 {
            return [0.0, 0.0];
        }
        if n == 1 {
            return self.points[0];
        }
        let s = s.clamp(0.0, self.length());
        let i = self.segment_at(s);
        let len = self.s[i + 1] - self.s[i];
        let u = if len > 0.0 {
            (s - self.s[i]) / len
        } else {
            0.0
        };
        let (a, b) = (self.points[i], self.points[i + 1]);
        [a[0] + u * (b[0] - a[0]), a[1] + u * (b[1] - a[1])]
    }

    /// The heading of the segment at arc length `s` [rad].
    pub fn heading_at(&self, s: f64) -> f64 {
        if self.points.len() < 2 {
            return 0.0;
        }
        let i = self.segment_at(s.clamp(0.0, self.length()));
        let (a, b) = (self.points[i], self.points[i + 1]);
        (b[1] - a[1]).atan2(b[0] - a[0])
    }

    /// Projects `p` onto the polyline (nearest point over all segments).
    pub fn project(&self, p: Point) -> Projection {
        self.project_window(p, f64::NEG_INFINITY, f64::INFINITY)
    }

    /// Projects `p` onto the part of the polyline between arc lengths `s_lo` and `s_hi`
    /// (the segments overlapping that span).
    pub fn project_window(&self, p: Point, s_lo: f64, s_hi: f64) -> Projection {
        let n = self.points.len();
        if n == 0 {
            return Projection {
                s: 0.0,
                lateral: 0.0,
                distance: f64::INFINITY,
                heading: 0.0,
            };
        }
        if n == 1 {
            let q = self.points[0];
            let d = (p[0] - q[0]).hypot(p[1] - q[1]);
            return Projection {
                s: 0.0,
                lateral: 0.0,
                distance: d,
                heading: 0.0,
            };
        }
        // segments i..last (segment i joins points i and i + 1); at least one segment
        let first = self
            .s
            .partition_point(|&v| v <= s_lo)
            .saturating_sub(1)
            .min(n - 2);
        let last = self.s.partition_point(|&v| v < s_hi).min(n - 1);
        // Nearest segment by squared distance; the square roots and angle once at the end.
        let (mut best_i, mut best_u, mut best_d2) = (first, 0.0, f64::INFINITY);
        for i in first..last.max(first + 1).min(n - 1) {
            let (u, d2) = segment_foot(p, self.points[i], self.points[i + 1]);
            if d2 < best_d2 {
                (best_i, best_u, best_d2) = (i, u, d2);
            }
        }
        let (a, b) = (self.points[best_i], self.points[best_i + 1]);
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let d = best_d2.sqrt();
        let cross = dx * (p[1] - a[1]) - dy * (p[0] - a[0]);
        Projection {
            s: self.s[best_i] + best_u * (self.s[best_i + 1] - self.s[best_i]),
            lateral: if cross >= 0.0 { d } else { -d },
            distance: d,
            heading: dy.atan2(dx),
        }
    }

    /// `n` points evenly spaced by arc length from start to end (n >= 2).
    pub fn resample(&self, n: usize) -> Vec<Point> {
        let n = n.max(2);
        let len = self.length();
        (0..n)
            .map(|i| self.point_at(len * i as f64 / (n - 1) as f64))
            .collect()
    }

    /// Axis-aligned bounds (min x, min y, max x, max y).
    pub fn bounds(&self) -> [f64; 4] {
        bounds_of(&self.points)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn arc_length_and_projection() {
        let l = Polyline::new(vec![[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]]);
        assert_eq!(l.length(), 20.0);
        assert_eq!(l.point_at(15.0), [10.0, 5.0]);
        let p = l.project([5.0, 2.0]);
        assert!((p.s - 5.0).abs() < 1e-12 && (p.lateral - 2.0).abs() < 1e-12);
        let q = l.project([12.0, 5.0]);
        assert!((q.s - 15.0).abs() < 1e-12 && (q.lateral + 2.0).abs() < 1e-12);
        assert!((l.heading_at(15.0) - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    }

    #[test]
    fn resampling_a_straight_line_spaces_points_evenly() {
        let l = Polyline::new(vec![[0.0, 0.0], [10.0, 0.0], [20.0, 0.0]]);
        assert_eq!(
            l.resample(5),
            vec![
                [0.0, 0.0],
                [5.0, 0.0],
                [10.0, 0.0],
                [15.0, 0.0],
                [20.0, 0.0]
            ]
        );
    }

    proptest! {
        #[test]
        fn resampling_keeps_ends_and_spacing(pts in proptest::collection::vec((-50.0f64..50.0, -50.0f64..50.0), 2..10), n in 2usize..30) {
            let l = Polyline::new(pts.iter().map(|&(x, y)| [x, y]).collect());
            let r = Polyline::new(l.resample(n));
            prop_assert_eq!(r.len(), n);
            let close = |a: Point, b: Point| (a[0] - b[0]).abs() < 1e-9 && (a[1] - b[1]).abs() < 1e-9;
            // both ends kept
            prop_assert!(close(l.points()[0], r.points()[0]));
            prop_assert!(close(*l.points().last().unwrap(), *r.points().last().unwrap()));
            // consecutive points one arc spacing apart along the original: no chord longer
            let spacing = l.length() / (n - 1) as f64;
            for w in r.points().windows(2) {
                let chord = (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]);
                prop_assert!(chord <= spacing + 1e-9, "chord {} > spacing {}", chord, spacing);
            }
            prop_assert!(r.length() <= l.length() + 1e-9);
        }

        #[test]
        fn windowed_projection_never_panics(pts in proptest::collection::vec((-50.0f64..50.0, -50.0f64..50.0), 2..10), lo in -200.0f64..200.0, span in 0.0f64..100.0, x in -60.0f64..60.0) {
            let l = Polyline::new(pts.iter().map(|&(x, y)| [x, y]).collect());
            let w = l.project_window([x, 0.0], lo, lo + span);
            prop_assert!(w.distance.is_finite() && w.s >= 0.0 && w.s <= l.length() + 1e-9);
        }

        #[test]
        fn windowed_projection_agrees_inside_the_window(pts in proptest::collection::vec((-50.0f64..50.0, -50.0f64..50.0), 2..10), frac in 0.0f64..1.0) {
            let l = Polyline::new(pts.iter().map(|&(x, y)| [x, y]).collect());
            let s = frac * l.length();
            let p = l.point_at(s);
            let w = l.project_window(p, s - 1.0, s + 1.0);
            prop_assert!(w.distance < 1e-9);
            prop_assert!((l.point_at(w.s)[0] - p[0]).abs() < 1e-6);
        }

        #[test]
        fn projection_of_a_point_on_the_line_is_itself(pts in proptest::collection::vec((-50.0f64..50.0, -50.0f64..50.0), 2..10), frac in 0.0f64..1.0) {
            let l = Polyline::new(pts.iter().map(|&(x, y)| [x, y]).collect());
            let p = l.point_at(frac * l.length());
            prop_assert!(l.project(p).distance < 1e-9);
        }
    }
}
