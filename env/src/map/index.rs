//! The map's spatial index: an R-tree (rstar) over the bounding boxes of lanes, drivable
//! polygons and crosswalks.

use super::MapData;
use crate::geometry::Point;
use rstar::{RTree, RTreeObject, AABB};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Item {
    Lane(u32),
    Area(u32),
    Crosswalk(u32),
}

#[derive(Debug, Clone)]
struct Entry {
    bounds: AABB<[f64; 2]>,
    item: Item,
}

impl RTreeObject for Entry {
    type Envelope = AABB<[f64; 2]>;
    fn envelope(&self) -> Self::Envelope {
        self.bounds
    }
}

/// R-tree over map elements.
#[derive(Debug, Clone)]
pub(super) struct SpatialIndex {
    tree: RTree<Entry>,
    bounds: [f64; 4],
}

fn aabb(b: [f64; 4]) -> AABB<[f64; 2]> {
    AABB::from_corners([b[0], b[1]], [b[2], b[3]])
}

fn union(a: [f64; 4], b: [f64; 4]) -> [f64; 4] {
    [
        a[0].min(b[0]),
        a[1].min(b[1]),
        a[2].max(b[2]),
        a[3].max(b[3]),
    ]
}

impl SpatialIndex {
    pub(super) fn build(d: &MapData) -> Self {
        let mut entries = Vec::new();
        let mut total = [
            f64::INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
        ];
        for (i, l) in d.lanes.iter().enumerate() {
            let b = union(
                union(l.baseline.bounds(), l.left.bounds()),
                l.right.bounds(),
            );
            total = union(total, b);
            entries.push(Entry {
                bounds: aabb(b),
                item: Item::Lane(i as u32),
            });
        }
        for (i, a) in d.drivable.iter().enumerate() {
            let b = a.polygon.bounds();
            total = union(total, b);
            entries.push(Entry {
                bounds: aabb(b),
                item: Item::Area(i as u32),
            });
        }
        for (i, c) in d.crosswalks.iter().enumerate() {
            let b = c.bounds();
            total = union(total, b);
            entries.push(Entry {
                bounds: aabb(b),
                item: Item::Crosswalk(i as u32),
            });
        }
        for l in &d.lines {
            total = union(total, l.line.bounds());
        }
        if !total[0].is_finite() {
            total = [0.0; 4];
        }
        Self {
            tree: RTree::bulk_load(entries),
            bounds: total,
        }
    }

    fn near(&self, p: Point, radius: f64) -> impl Iterator<Item = Item> + '_ {
        let r = radius.max(0.0);
        let env = AABB::from_corners([p[0] - r, p[1] - r], [p[0] + r, p[1] + r]);
        self.tree
            .locate_in_envelope_intersecting(env)
            .map(|e| e.item)
    }

    pub(super) fn lanes_near(&self, p: Point, radius: f64) -> impl Iterator<Item = u32> + '_ {
        self.near(p, radius).filter_map(|i| match i {
            Item::Lane(id) => Some(id),
            _ => None,
        })
    }

    pub(super) fn areas_near(&self, p: Point, radius: f64) -> impl Iterator<Item = u32> + '_ {
        self.near(p, radius).filter_map(|i| match i {
            Item::Area(id) => Some(id),
            _ => None,
        })
    }

    pub(super) fn crosswalks_near(&self, p: Point, radius: f64) -> impl Iterator<Item = u32> + '_ {
        self.near(p, radius).filter_map(|i| match i {
            Item::Crosswalk(id) => Some(id),
            _ => None,
        })
    }

    pub(super) fn bounds(&self) -> [f64; 4] {
        self.bounds
    }
}
