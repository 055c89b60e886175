//! The map polygons of a scenario, resampled once (in the global frame) and then selected
//! and transformed into the ego frame at every step.
//!
//! Every lane (type 0), lane connector (type 1) and crosswalk (type 2) becomes a
//! [`CachedPolygon`] with three sides [centre, left, right], each resampled to P + 1 points
//! by arc length: the first P points, the P vectors to the next point and their
//! orientations. The polygon centre is (centre-line point P / 2, orientation of vector
//! P / 2). Crosswalk sides come from the crosswalk's minimum-area bounding rectangle with
//! corners c0..c3: the right side runs c3 -> c0, the left c2 -> c1, the centre is their
//! mean (a crosswalk of exactly 4 vertices is taken as its own rectangle, in its own vertex
//! order).

use gapsim_env::geometry::{Point, Polygon};
use gapsim_env::map::{LaneKind, Map};

use super::sample::SceneFeatures;
use super::{FeatureConfig, Frame};

/// The network's polygon types.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum PolygonType {
    /// A lane (0).
    Lane,
    /// A lane connector (1).
    Connector,
    /// A crosswalk (2).
    Crosswalk,
}

impl PolygonType {
    /// The type code the network embeds.
    pub fn code(self) -> u8 {
        match self {
            Self::Lane => 0,
            Self::Connector => 1,
            Self::Crosswalk => 2,
        }
    }
}

/// One map polygon resampled in the global frame.
#[derive(Debug, Clone, PartialEq)]
pub struct CachedPolygon {
    /// Lane, connector or crosswalk.
    pub kind: PolygonType,
    /// Lane id (lanes and connectors) or crosswalk index.
    pub id: u32,
    /// 3 x P points: sides [centre, left, right], P points each (global frame) [m].
    pub position: Vec<Point>,
    /// 3 x P vectors: next point minus point [m].
    pub vector: Vec<Point>,
    /// 3 x P orientations of the vectors [rad].
    pub orientation: Vec<f64>,
    /// (x, y, heading) of the centre: centre-line point P / 2 and the orientation there.
    pub center: [f64; 3],
    /// The lane's roadblock is on the scenario's route (false for crosswalks).
    pub on_route: bool,
    /// Speed limit [m/s], if known.
    pub speed_limit: Option<f64>,
    /// The traffic light bound to it (connectors), if any.
    pub traffic_light: Option<u32>,
    /// The polygon's area (lane: left boundary then right boundary backwards; crosswalk:
    /// its polygon), for the radius query.
    pub outline: Polygon,
    /// Axis-aligned bounds of the outline and the sides (min x, min y, max x, max y).
    pub bounds: [f64; 4],
}

/// Every polygon of a scenario's map, resampled once, in type then id order.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct MapCache {
    points: usize,
    polygons: Vec<CachedPolygon>,
}

impl MapCache {
    /// Resamples the lanes, connectors and crosswalks of `map` with `points` points per side
    /// (P >= 2); `route` is the chain of roadblock ids that marks lanes on route.
    pub fn new(map: &Map, route: &[u32], points: usize) -> Self {
        let points = points.max(2);
        let mut polygons = Vec::with_capacity(map.lanes.len() + map.crosswalks.len());
        for kind in [LaneKind::Lane, LaneKind::Connector] {
            for (id, lane) in map.lanes.iter().enumerate() {
                if lane.kind != kind {
                    continue;
                }
                let sides = [
                    lane.baseline.resample(points + 1),
                    lane.left.resample(points + 1),
                    lane.right.resample(points + 1),
                ];
                let outline = map.lane_polygon(id as u32).clone();
                polygons.push(CachedPolygon::from_sides(
                    match kind {
                        LaneKind::Lane => PolygonType::Lane,
                        LaneKind::Connector => PolygonType::Connector,
                    },
                    id as u32,
                    &sides,
                    outline,
                    route.contains(&lane.roadblock),
                    lane.speed_limit,
                    lane.traffic_light,
                ));
            }
        }
        for (id, cw) in map.crosswalks.iter().enumerate() {
            let Some([c0, c1, c2, c3]) = crosswalk_corners(cw) else {
                continue;
            };
            let right = segment_points(c3, c0, points + 1);
            let left = segment_points(c2, c1, points + 1);
            let centre = left
                .iter()
                .zip(&right)
                .map(|(l, r)| [(l[0] + r[0]) * 0.5, (l[1] + r[1]) * 0.5])
                .collect();
            polygons.push(CachedPolygon::from_sides(
                PolygonType::Crosswalk,
                id as u32,
                &[centre, left, right],
                cw.clone(),
                false,
                None,
                None,
            ));
        }
        Self { points, polygons }
    }

    /// Points per side P.
    pub fn points(&self) -> usize {
        self.points
    }

    /// The polygons, lanes first, then connectors, then crosswalks, each by id.
    pub fn polygons(&self) -> &[CachedPolygon] {
        &self.polygons
    }

    /// Indices (into [`MapCache::polygons`], in order) of the polygons whose area comes
    /// within `radius` of `p`.
    pub fn near(&self, p: Point, radius: f64) -> impl Iterator<Item = usize> + '_ {
        self.polygons
            .iter()
            .enumerate()
            .filter(move |(_, poly)| poly.within(p, radius))
            .map(|(i, _)| i)
    }

    /// Writes the map arrays of `out` in `frame`: the polygons within the query radius of
    /// the frame's origin, their validity by the box, traffic-light codes from `lights`
    /// (indexed by light id; unknown 3 where missing).
    pub(crate) fn write(
        &self,
        out: &mut SceneFeatures,
        frame: &Frame,
        lights: &[u8],
        config: &FeatureConfig,
    ) {
        let p = self.points;
        out.points = p;
        out.polygons = 0;
        out.map_point_position.clear();
        out.map_point_vector.clear();
        out.map_point_orientation.clear();
        out.map_polygon_center.clear();
        out.map_polygon_type.clear();
        out.map_polygon_on_route.clear();
        out.map_polygon_tl_status.clear();
        out.map_polygon_has_speed_limit.clear();
        out.map_polygon_speed_limit.clear();
        out.map_valid_mask.clear();
        let bx = config.valid_box;
        let origin = [frame.x, frame.y];
        for poly in &self.polygons {
            if !poly.within(origin, config.map_radius) {
                continue;
            }
            let mask_len = out.map_valid_mask.len();
            let pos_len = out.map_point_position.len();
            let mut any = false;
            for (k, q) in poly.position.iter().enumerate() {
                let l = frame.point(q[0], q[1]);
                if k < p {
                    let valid = l[0].abs() < bx && l[1].abs() < bx;
                    any |= valid;
                    out.map_valid_mask.push(valid);
                }
                out.map_point_position.push(l[0] as f32);
                out.map_point_position.push(l[1] as f32);
            }
            if !any && config.drop_invalid_polygons {
                out.map_valid_mask.truncate(mask_len);
                out.map_point_position.truncate(pos_len);
                continue;
            }
            for v in &poly.vector {
                let l = frame.vector(v[0], v[1]);
                out.map_point_vector.push(l[0] as f32);
                out.map_point_vector.push(l[1] as f32);
            }
            out.map_point_orientation
                .extend(poly.orientation.iter().map(|&o| (o - frame.heading) as f32));
            let c = frame.point(poly.center[0], poly.center[1]);
            out.map_polygon_center.extend([
                c[0] as f32,
                c[1] as f32,
                (poly.center[2] - frame.heading) as f32,
            ]);
            out.map_polygon_type.push(poly.kind.code() as f32);
            out.map_polygon_on_route.push(poly.on_route);
            let tl = poly
                .traffic_light
                .map_or(3, |l| lights.get(l as usize).copied().unwrap_or(3));
            out.map_polygon_tl_status.push(tl as f32);
            out.map_polygon_has_speed_limit
                .push(poly.speed_limit.is_some());
            out.map_polygon_speed_limit
                .push(poly.speed_limit.unwrap_or(0.0) as f32);
            out.polygons += 1;
        }
    }
}

impl CachedPolygon {
    #[allow(clippy::too_many_arguments)]
    fn from_sides(
        kind: PolygonType,
        id: u32,
        sides: &[Vec<Point>; 3],
        outline: Polygon,
        on_route: bool,
        speed_limit: Option<f64>,
        traffic_light: Option<u32>,
    ) -> Self {
        let p = sides[0].len() - 1;
        let mut position = Vec::with_capacity(3 * p);
        let mut vector = Vec::with_capacity(3 * p);
        let mut orientation = Vec::with_capacity(3 * p);
        let mut bounds = outline.bounds();
        for side in sides {
            for w in side.windows(2) {
                let v = [w[1][0] - w[0][0], w[1][1] - w[0][1]];
                position.push(w[0]);
                vector.push(v);
                orientation.push(v[1].atan2(v[0]));
            }
            for q in side {
                bounds = [
                    bounds[0].min(q[0]),
                    bounds[1].min(q[1]),
                    bounds[2].max(q[0]),
                    bounds[3].max(q[1]),
                ];
            }
        }
        let mid = p / 2;
        let center = [position[mid][0], position[mid][1], orientation[mid]];
        Self {
            kind,
            id,
            position,
            vector,
            orientation,
            center,
            on_route,
            speed_limit,
            traffic_light,
            outline,
            bounds,
        }
    }

    /// Whether the polygon's area comes within `radius` of `p` (bounding box first, the
    /// exact distance to the outline only when the box straddles the circle).
    pub fn within(&self, p: Point, radius: f64) -> bool {
        let b = &self.bounds;
        let nx = (b[0] - p[0]).max(p[0] - b[2]).max(0.0);
        let ny = (b[1] - p[1]).max(p[1] - b[3]).max(0.0);
        let r2 = radius * radius;
        if nx * nx + ny * ny > r2 {
            return false;
        }
        let fx = (p[0] - b[0]).abs().max((b[2] - p[0]).abs());
        let fy = (p[1] - b[1]).abs().max((b[3] - p[1]).abs());
        if fx * fx + fy * fy <= r2 {
            return true;
        }
        if self.outline.vertices.len() < 3 {
            // a degenerate outline: the sides' points decide
            return self
                .position
                .iter()
                .any(|q| (q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2) <= r2);
        }
        self.outline.contains(p) || self.outline.boundary_distance(p) <= radius
    }
}

/// `n` points evenly spaced from `a` to `b`.
fn segment_points(a: Point, b: Point, n: usize) -> Vec<Point> {
    let n = n.max(2);
    (0..n)
        .map(|i| {
            let u = i as f64 / (n - 1) as f64;
            [a[0] + u * (b[0] - a[0]), a[1] + u * (b[1] - a[1])]
        })
        .collect()
}

/// The corners c0..c3 of a crosswalk's minimum-area bounding rectangle: the polygon itself
/// when it has exactly 4 vertices, otherwise the rectangle of the convex hull aligned with
/// one of its edges (corners counter-clockwise). `None` for fewer than 3 distinct points.
pub(crate) fn crosswalk_corners(polygon: &Polygon) -> Option<[Point; 4]> {
    let v = &polygon.vertices;
    if v.len() == 4 {
        return Some([v[0], v[1], v[2], v[3]]);
    }
    min_area_rectangle(v)
}

/// Minimum-area rectangle of a point set (rotating the frame to each convex hull edge).
pub(crate) fn min_area_rectangle(points: &[Point]) -> Option<[Point; 4]> {
    let hull = convex_hull(points);
    if hull.len() < 3 {
        return None;
    }
    let mut best: Option<(f64, [Point; 4])> = None;
    for i in 0..hull.len() {
        let (a, b) = (hull[i], hull[(i + 1) % hull.len()]);
        let len = (b[0] - a[0]).hypot(b[1] - a[1]);
        if len == 0.0 {
            continue;
        }
        let u = [(b[0] - a[0]) / len, (b[1] - a[1]) / len];
        let n = [-u[1], u[0]];
        let (mut ulo, mut uhi, mut nlo, mut nhi) = (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        );
        for q in &hull {
            let du = q[0] * u[0] + q[1] * u[1];
            let dn = q[0] * n[0] + q[1] * n[1];
            ulo = ulo.min(du);
            uhi = uhi.max(du);
            nlo = nlo.min(dn);
            nhi = nhi.max(dn);
        }
        let area = (uhi - ulo) * (nhi - nlo);
        if best.as_ref().is_none_or(|(a, _)| area < *a) {
            let at = |su: f64, sn: f64| [su * u[0] + sn * n[0], su * u[1] + sn * n[1]];
            best = Some((
                area,
                [at(ulo, nlo), at(uhi, nlo), at(uhi, nhi), at(ulo, nhi)],
            ));
        }
    }
    best.map(|(_, c)| c)
}

/// Convex hull (Andrew's monotone chain), counter-clockwise, without collinear points.
fn convex_hull(points: &[Point]) -> Vec<Point> {
    let mut p: Vec<Point> = points.to_vec();
    p.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    p.dedup();
    if p.len() < 3 {
        return p;
    }
    let cross = |o: Point, a: Point, b: Point| {
        (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    };
    let mut hull: Vec<Point> = Vec::with_capacity(2 * p.len());
    // the lower hull left to right, then the upper hull right to left
    for pass in 0..2 {
        let floor = hull.len() + 1;
        let seq: Box<dyn Iterator<Item = &Point>> = if pass == 0 {
            Box::new(p.iter())
        } else {
            Box::new(p.iter().rev().skip(1))
        };
        for &q in seq {
            while hull.len() >= floor.max(2)
                && cross(hull[hull.len() - 2], hull[hull.len() - 1], q) <= 0.0
            {
                hull.pop();
            }
            hull.push(q);
        }
    }
    hull.pop();
    hull
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hull_and_rectangle_of_a_rotated_rectangle_with_extra_points() {
        // a 4 x 2 rectangle turned 30 degrees, with points on its edges and inside
        let (s, c) = (0.5f64, 3f64.sqrt() / 2.0);
        let at = |x: f64, y: f64| [c * x - s * y + 10.0, s * x + c * y - 5.0];
        let pts = vec![
            at(0.0, 0.0),
            at(2.0, 0.0),
            at(4.0, 0.0),
            at(4.0, 2.0),
            at(1.0, 1.0),
            at(0.0, 2.0),
        ];
        let hull = convex_hull(&pts);
        assert_eq!(hull.len(), 4, "{hull:?}");
        let r = min_area_rectangle(&pts).unwrap();
        let area = Polygon::new(r.to_vec()).area();
        assert!((area - 8.0).abs() < 1e-9, "{area}");
        for q in [at(0.0, 0.0), at(4.0, 0.0), at(4.0, 2.0), at(0.0, 2.0)] {
            assert!(
                r.iter().any(|p| (p[0] - q[0]).hypot(p[1] - q[1]) < 1e-9),
                "{q:?} not a corner of {r:?}"
            );
        }
    }
}
