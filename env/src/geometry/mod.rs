//! Planar geometry: angle wrapping and unwrapping as nuPlan (numpy) does them, SE(2) poses,
//! polylines with arc length and projection, polygons and oriented boxes.

mod polygon;
mod polyline;
mod segment;

pub use polygon::{OrientedBox, Polygon};
pub use polyline::{Polyline, Projection};

use std::f64::consts::PI;

/// A point in the plane [m].
pub type Point = [f64; 2];

/// Two pi.
pub const TAU: f64 = 2.0 * PI;

/// Wraps an angle to `[-pi, pi)`, exactly as nuPlan's `principal_value` (Python's float
/// modulo, whose result takes the sign of the divisor).
#[inline]
pub fn wrap_angle(angle: f64) -> f64 {
    let r = angle + PI;
    // `r % TAU` is `r` itself on [0, TAU): skip the (slow) float remainder there
    if (0.0..TAU).contains(&r) {
        r - PI
    } else {
        py_mod(r, TAU) - PI
    }
}

/// Python's `a % b` for floats: the result has the sign of `b` (numpy's `np.mod` agrees).
#[inline]
pub fn py_mod(a: f64, b: f64) -> f64 {
    let r = a % b;
    if r != 0.0 && ((r < 0.0) != (b < 0.0)) {
        r + b
    } else {
        r
    }
}

/// Unwraps a sequence of angles in place with numpy's `np.unwrap` semantics (period 2 pi,
/// discontinuity threshold pi): each jump larger than pi is replaced by its 2 pi complement.
pub fn unwrap_angles(angles: &mut [f64]) {
    let mut correction = 0.0;
    let mut prev_raw = match angles.first() {
        Some(&a) => a,
        None => return,
    };
    for a in angles.iter_mut().skip(1) {
        let raw = *a;
        if let Some(c) = unwrap_jump(prev_raw, raw) {
            correction += c;
        }
        prev_raw = raw;
        *a = raw + correction;
    }
}

/// The step [`unwrap_angles`] adds to its running correction at `raw` after `prev_raw`
/// (both as given, not unwrapped): `None` where the jump is below pi and the correction
/// stays as it is.
#[inline]
pub fn unwrap_jump(prev_raw: f64, raw: f64) -> Option<f64> {
    let d = raw - prev_raw;
    (d.abs() >= PI).then(|| {
        let mut dd = py_mod(d + PI, TAU) - PI;
        if dd == -PI && d > 0.0 {
            dd = PI;
        }
        dd - d
    })
}

/// A pose in SE(2): position and heading (radians).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct Pose {
    /// x coordinate [m].
    pub x: f64,
    /// y coordinate [m].
    pub y: f64,
    /// Heading [rad].
    pub heading: f64,
}

impl Pose {
    /// A pose from its components.
    pub const fn new(x: f64, y: f64, heading: f64) -> Self {
        Self { x, y, heading }
    }

    /// This pose moved by `distance` along its own heading.
    #[inline]
    pub fn forward(&self, distance: f64) -> Self {
        Self::new(
            self.x + distance * self.heading.cos(),
            self.y + distance * self.heading.sin(),
            self.heading,
        )
    }

    /// Expresses the global point `(x, y)` in this pose's frame.
    #[inline]
    pub fn to_local(&self, x: f64, y: f64) -> (f64, f64) {
        let (s, c) = self.heading.sin_cos();
        let dx = x - self.x;
        let dy = y - self.y;
        (c * dx + s * dy, -s * dx + c * dy)
    }

    /// Signed lateral offset of the global point `(x, y)` from this pose's x axis
    /// (positive to the left), as nuPlan's trackers compute their lateral error.
    #[inline]
    pub fn lateral_offset_of(&self, x: f64, y: f64) -> f64 {
        let (s, c) = self.heading.sin_cos();
        -(x - self.x) * s + (y - self.y) * c
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn wrap_matches_python_modulo_convention() {
        assert_eq!(wrap_angle(0.0), 0.0);
        assert_eq!(wrap_angle(PI), -PI);
        assert_eq!(wrap_angle(-PI), -PI);
        assert!((wrap_angle(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-15);
        assert!((wrap_angle(-3.0 * PI / 2.0) - PI / 2.0).abs() < 1e-15);
        assert_eq!(py_mod(-1.0, 3.0), 2.0);
        assert_eq!(py_mod(1.0, -3.0), -2.0);
    }

    #[test]
    fn unwrap_matches_numpy_on_a_wrapping_sequence() {
        // np.unwrap([3.0, -3.0, -2.9, 3.1]) = [3.0, 3.2831853, 3.3831853, 3.1]
        let mut a = [3.0, -3.0, -2.9, 3.1];
        unwrap_angles(&mut a);
        let expect = [3.0, -3.0 + TAU, -2.9 + TAU, 3.1];
        for (x, e) in a.iter().zip(expect) {
            assert!((x - e).abs() < 1e-12, "{a:?}");
        }
    }

    #[test]
    fn pose_frames() {
        let p = Pose::new(1.0, 2.0, PI / 2.0);
        let (lx, ly) = p.to_local(1.0, 3.0);
        assert!((lx - 1.0).abs() < 1e-12 && ly.abs() < 1e-12);
        assert!((p.lateral_offset_of(0.0, 2.0) - 1.0).abs() < 1e-12);
        let f = p.forward(2.0);
        assert!((f.x - 1.0).abs() < 1e-12 && (f.y - 4.0).abs() < 1e-12);
    }

    proptest! {
        #[test]
        fn wrap_lands_in_half_open_interval(a in -1e4f64..1e4) {
            let w = wrap_angle(a);
            prop_assert!((-PI..PI).contains(&w));
            // same angle modulo 2 pi
            let k = ((a - w) / TAU).round();
            prop_assert!((a - w - k * TAU).abs() < 1e-9);
        }

        #[test]
        fn wrap_is_idempotent(a in -100.0f64..100.0) {
            let w = wrap_angle(a);
            prop_assert!((wrap_angle(w) - w).abs() < 1e-15);
        }

        #[test]
        fn unwrap_removes_jumps_and_preserves_angles(steps in proptest::collection::vec(-3.0f64..3.0, 1..50), start in -3.0f64..3.0) {
            let mut raw = vec![start];
            for s in &steps { let last = *raw.last().unwrap(); raw.push(last + s); }
            let mut wrapped: Vec<f64> = raw.iter().map(|&a| wrap_angle(a)).collect();
            let orig = wrapped.clone();
            unwrap_angles(&mut wrapped);
            for w in wrapped.windows(2) {
                prop_assert!((w[1] - w[0]).abs() <= PI + 1e-9);
            }
            for (u, o) in wrapped.iter().zip(&orig) {
                prop_assert!((wrap_angle(*u) - wrap_angle(*o)).abs() < 1e-9 || ((wrap_angle(*u) - wrap_angle(*o)).abs() - TAU).abs() < 1e-9);
            }
        }
    }
}
