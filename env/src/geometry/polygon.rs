//! Polygons (drivable areas, crosswalks, intersections) and oriented boxes (vehicles).

use super::segment::{bounds_of, segment_distance};
use super::{Point, Pose};
use serde::{Deserialize, Serialize};

/// A simple polygon given by its vertices (either orientation, not repeated at the end).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(transparent)]
pub struct Polygon {
    /// Vertices.
    pub vertices: Vec<Point>,
}

impl Polygon {
    /// A polygon from its vertices.
    pub fn new(vertices: Vec<Point>) -> Self {
        Self { vertices }
    }

    /// Even-odd point-in-polygon test (points on the boundary may go either way).
    pub fn contains(&self, p: Point) -> bool {
        let v = &self.vertices;
        let n = v.len();
        let mut inside = false;
        let mut j = n.wrapping_sub(1);
        for i in 0..n {
            let (a, b) = (v[i], v[j]);
            if (a[1] > p[1]) != (b[1] > p[1])
                && p[0] < (b[0] - a[0]) * (p[1] - a[1]) / (b[1] - a[1]) + a[0]
            {
                inside = !inside;
            }
            j = i;
        }
        inside
    }

    /// Distance from `p` to the polygon's boundary.
    pub fn boundary_distance(&self, p: Point) -> f64 {
        let v = &self.vertices;
        let n = v.len();
        (0..n)
            .map(|i| segment_distance(p, v[i], v[(i + 1) % n]))
            .fold(f64::INFINITY, f64::min)
    }

    /// Signed distance: negative inside, positive outside.
    pub fn signed_distance(&self, p: Point) -> f64 {
        let d = self.boundary_distance(p);
        if self.contains(p) {
            -d
        } else {
            d
        }
    }

    /// Area (absolute value of the shoelace formula).
    pub fn area(&self) -> f64 {
        let v = &self.vertices;
        let n = v.len();
        let twice: f64 = (0..n)
            .map(|i| {
                let (a, b) = (v[i], v[(i + 1) % n]);
                a[0] * b[1] - b[0] * a[1]
            })
            .sum();
        twice.abs() / 2.0
    }

    /// Axis-aligned bounds (min x, min y, max x, max y).
    pub fn bounds(&self) -> [f64; 4] {
        bounds_of(&self.vertices)
    }

    /// The convex hull of `points` (Andrew's monotone chain), counter-clockwise, without
    /// collinear or repeated vertices; fewer than 3 vertices when the points span no area.
    pub fn convex_hull(points: &[Point]) -> Self {
        let mut p: Vec<Point> = points.to_vec();
        p.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
        p.dedup();
        if p.len() < 3 {
            return Self::new(p);
        }
        let cross = |o: Point, a: Point, b: Point| {
            (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
        };
        // the lower chain left to right, then the upper one right to left; each chain pops
        // only its own points, and its last point is the next chain's first
        let mut hull: Vec<Point> = Vec::with_capacity(2 * p.len());
        let push = |hull: &mut Vec<Point>, q: Point, start: usize| {
            while hull.len() >= start + 2
                && cross(hull[hull.len() - 2], hull[hull.len() - 1], q) <= 0.0
            {
                hull.pop();
            }
            hull.push(q);
        };
        for &q in &p {
            push(&mut hull, q, 0);
        }
        hull.pop();
        let start = hull.len();
        for &q in p.iter().rev() {
            push(&mut hull, q, start);
        }
        hull.pop();
        Self::new(hull)
    }
}

/// An oriented rectangle: centre pose, length along the heading, width across.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct OrientedBox {
    /// Centre and heading.
    pub center: Pose,
    /// Extent along the heading [m].
    pub length: f64,
    /// Extent across the heading [m].
    pub width: f64,
}

impl OrientedBox {
    /// A box from centre pose and size.
    pub fn new(center: Pose, length: f64, width: f64) -> Self {
        Self {
            center,
            length,
            width,
        }
    }

    /// Corners in nuPlan's order: front-left, rear-left, rear-right, front-right.
    pub fn corners(&self) -> [Point; 4] {
        let (s, c) = self.center.heading.sin_cos();
        let (hl, hw) = (self.length / 2.0, self.width / 2.0);
        let at = |l: f64, w: f64| [self.center.x + l * c - w * s, self.center.y + l * s + w * c];
        [at(hl, hw), at(-hl, hw), at(-hl, -hw), at(hl, -hw)]
    }

    /// Exact intersection test by separating axes (touching counts as intersecting).
    pub fn intersects(&self, other: &OrientedBox) -> bool {
        let a = self.corners();
        let b = other.corners();
        for h in [self.center.heading, other.center.heading] {
            let (s, c) = h.sin_cos();
            for axis in [[c, s], [-s, c]] {
                let proj = |pts: &[Point; 4]| {
                    let mut lo = f64::INFINITY;
                    let mut hi = f64::NEG_INFINITY;
                    for p in pts {
                        let d = p[0] * axis[0] + p[1] * axis[1];
                        lo = lo.min(d);
                        hi = hi.max(d);
                    }
                    (lo, hi)
                };
                let (alo, ahi) = proj(&a);
                let (blo, bhi) = proj(&b);
                if ahi < blo || bhi < alo {
                    return false;
                }
            }
        }
        true
    }

    /// The box as a polygon.
    pub fn polygon(&self) -> Polygon {
        Polygon::new(self.corners().to_vec())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn square_contains_and_distances() {
        let sq = Polygon::new(vec![[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 4.0]]);
        assert!(sq.contains([1.0, 1.0]) && !sq.contains([5.0, 1.0]));
        assert_eq!(sq.signed_distance([1.0, 2.0]), -1.0);
        assert_eq!(sq.signed_distance([6.0, 2.0]), 2.0);
        assert_eq!(sq.area(), 16.0);
    }

    #[test]
    fn convex_hull_of_a_square_with_inner_and_edge_points() {
        // the four corners, the centre, an edge midpoint and a repeated corner
        let pts = [
            [4.0, 4.0],
            [2.0, 2.0],
            [0.0, 0.0],
            [2.0, 0.0],
            [4.0, 0.0],
            [0.0, 4.0],
            [0.0, 0.0],
        ];
        let hull = Polygon::convex_hull(&pts);
        assert_eq!(
            hull.vertices,
            vec![[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 4.0]],
            "counter-clockwise from the lowest-leftmost point, no collinear point"
        );
        assert_eq!(hull.area(), 16.0);
        assert_eq!(
            Polygon::convex_hull(&[[1.0, 1.0], [1.0, 1.0]])
                .vertices
                .len(),
            1
        );
        assert_eq!(
            Polygon::convex_hull(&[[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]])
                .vertices
                .len(),
            2
        );
    }

    proptest! {
        #[test]
        fn convex_hull_contains_its_points(pts in proptest::collection::vec((-50.0f64..50.0, -50.0f64..50.0), 3..40)) {
            let pts: Vec<Point> = pts.into_iter().map(|(x, y)| [x, y]).collect();
            let hull = Polygon::convex_hull(&pts);
            let v = &hull.vertices;
            prop_assume!(v.len() >= 3);
            // every turn is to the left, and every point is inside or on the boundary
            for i in 0..v.len() {
                let (a, b, c) = (v[i], v[(i + 1) % v.len()], v[(i + 2) % v.len()]);
                prop_assert!((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]) > 0.0);
            }
            for p in &pts {
                prop_assert!(hull.contains(*p) || hull.boundary_distance(*p) < 1e-9);
            }
        }
    }

    #[test]
    fn boxes_intersect_only_when_overlapping() {
        let a = OrientedBox::new(Pose::new(0.0, 0.0, 0.0), 4.0, 2.0);
        let b = OrientedBox::new(Pose::new(3.9, 0.0, 0.0), 4.0, 2.0);
        let c = OrientedBox::new(Pose::new(4.1, 0.0, 0.0), 4.0, 2.0);
        assert!(a.intersects(&b) && !a.intersects(&c));
        // a 2 m square turned 45 degrees reaches 1.41 m back from its centre, a 1 m one 0.71 m
        let d = OrientedBox::new(Pose::new(3.3, 0.0, std::f64::consts::FRAC_PI_4), 2.0, 2.0);
        assert!(a.intersects(&d));
        let e = OrientedBox::new(Pose::new(3.3, 0.0, std::f64::consts::FRAC_PI_4), 1.0, 1.0);
        assert!(!a.intersects(&e));
        let fl = a.corners()[0];
        assert_eq!(fl, [2.0, 1.0]);
    }

    proptest! {
        #[test]
        fn intersection_is_symmetric(x in -6.0f64..6.0, y in -6.0f64..6.0, h in -3.0f64..3.0) {
            let a = OrientedBox::new(Pose::new(0.0, 0.0, 0.3), 4.5, 1.9);
            let b = OrientedBox::new(Pose::new(x, y, h), 4.5, 1.9);
            prop_assert_eq!(a.intersects(&b), b.intersects(&a));
            // boxes whose centres are farther apart than their half diagonals never touch
            if x.hypot(y) > 4.5f64.hypot(1.9) {
                prop_assert!(!a.intersects(&b));
            }
            // a corner inside the other box means they intersect
            if b.corners().iter().any(|&c| a.polygon().contains(c)) {
                prop_assert!(a.intersects(&b));
            }
        }
    }
}
