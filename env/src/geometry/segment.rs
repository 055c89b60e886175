//! Primitives shared by polylines and polygons: the foot of a point on a segment, the
//! distance to a segment, and the bounds of a point set.

use super::Point;

/// The foot of `p` on the segment `a`-`b`: its parameter `u` in [0, 1] and the squared
/// distance from `p` to it.
#[inline]
pub(crate) fn segment_foot(p: Point, a: Point, b: Point) -> (f64, f64) {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let len2 = dx * dx + dy * dy;
    let u = if len2 > 0.0 {
        (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let (ex, ey) = (p[0] - a[0] - u * dx, p[1] - a[1] - u * dy);
    (u, ex * ex + ey * ey)
}

/// Distance from `p` to the segment `a`-`b`.
pub(crate) fn segment_distance(p: Point, a: Point, b: Point) -> f64 {
    segment_foot(p, a, b).1.sqrt()
}

/// Axis-aligned bounds of a point set (min x, min y, max x, max y).
pub(crate) fn bounds_of(points: &[Point]) -> [f64; 4] {
    let mut b = [
        f64::INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NEG_INFINITY,
    ];
    for p in points {
        b[0] = b[0].min(p[0]);
        b[1] = b[1].min(p[1]);
        b[2] = b[2].max(p[0]);
        b[3] = b[3].max(p[1]);
    }
    b
}
