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
