//! Tests of the road and intersection layouts.

use super::road::Reference;
use super::*;
use crate::geometry::unwrap_angles;
use proptest::prelude::*;
use std::f64::consts::FRAC_PI_2;

fn road_params() -> RoadParams {
    RoadParams {
        length: 300.0,
        lanes_forward: 2,
        lanes_backward: 1,
        lane_width: 3.5,
        curvature: 0.0,
        speed_limit: 13.9,
        segment_length: 50.0,
        pickup_area: false,
        crosswalk_at: None,
    }
}

fn cross_params() -> IntersectionParams {
    IntersectionParams {
        arms: 4,
        arm_length: 80.0,
        lanes_in: 2,
        lanes_out: 2,
        lane_width: 3.5,
        speed_limit: 11.0,
        inner_half_size: 9.0,
        crosswalks: true,
    }
}

fn first(l: &Polyline) -> Point {
    l.points()[0]
}

fn last(l: &Polyline) -> Point {
    l.points()[l.len() - 1]
}

fn dist(a: Point, b: Point) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// Each lane's successors contain the next, and consecutive baselines meet exactly.
fn assert_connected(map: &Map, path: &LanePath) {
    assert!(!path.lanes.is_empty());
    for w in path.lanes.windows(2) {
        let (a, b) = (map.lane(w[0]), map.lane(w[1]));
        assert!(a.successors.contains(&w[1]), "{path:?}");
        assert!(b.predecessors.contains(&w[0]), "{path:?}");
        assert_eq!(last(&a.baseline), first(&b.baseline));
        assert_eq!(last(&a.left), first(&b.left));
        assert_eq!(last(&a.right), first(&b.right));
    }
}

/// Roadblock links mirror lane links, and roadblocks list exactly their lanes.
fn assert_roadblocks_consistent(map: &Map) {
    for (i, l) in map.lanes.iter().enumerate() {
        let i = i as u32;
        assert!(map.roadblocks[l.roadblock as usize].lanes.contains(&i));
        for &s in &l.successors {
            let rs = map.lane(s).roadblock;
            assert!(map.roadblocks[l.roadblock as usize]
                .successors
                .contains(&rs));
            assert!(map.roadblocks[rs as usize]
                .predecessors
                .contains(&l.roadblock));
            assert!(map.lane(s).predecessors.contains(&i));
        }
    }
    for (r, rb) in map.roadblocks.iter().enumerate() {
        for &l in &rb.lanes {
            assert_eq!(map.lane(l).roadblock, r as u32);
        }
        for &s in &rb.successors {
            let linked = rb.lanes.iter().any(|&l| {
                map.lane(l)
                    .successors
                    .iter()
                    .any(|&x| map.lane(x).roadblock == s)
            });
            assert!(linked, "roadblock {r} -> {s} has no lane link");
        }
    }
}

/// Every lane's area contains its baseline midpoint, which is drivable.
fn assert_midpoints_drivable(map: &Map) {
    for (i, l) in map.lanes.iter().enumerate() {
        let mid = l.baseline.point_at(0.5 * l.baseline.length());
        assert!(l.polygon().contains(mid), "lane {i}");
        assert!(map.is_drivable(mid), "lane {i}");
        assert!(map.lanes_containing(mid).any(|x| x == i as u32), "lane {i}");
    }
}

/// Headings of the chords of the polyline through the lanes of `path`, unwrapped.
fn chord_headings(map: &Map, lanes: &[u32]) -> (Vec<f64>, Vec<f64>) {
    let mut pts: Vec<Point> = Vec::new();
    for &l in lanes {
        let p = map.lane(l).baseline.points();
        let skip = usize::from(!pts.is_empty());
        pts.extend(&p[skip..]);
    }
    let mut h: Vec<f64> = pts
        .windows(2)
        .map(|w| (w[1][1] - w[0][1]).atan2(w[1][0] - w[0][0]))
        .collect();
    unwrap_angles(&mut h);
    let c = pts.windows(2).map(|w| dist(w[0], w[1])).collect();
    (h, c)
}

#[test]
fn straight_road_has_lanes_in_series() {
    let layout = road(&road_params()).unwrap();
    let map = &layout.map;
    // 300 m in 50 m segments: 6 segments of 2 forward + 1 backward lanes.
    assert_eq!(map.lanes.len(), 18);
    assert_eq!(map.roadblocks.len(), 12);
    assert_eq!(layout.paths.len(), 3);
    assert!(layout.signal_groups.is_empty() && layout.crosswalk_lanes.is_empty());
    for path in &layout.paths {
        assert_eq!(path.lanes.len(), 6);
        assert_eq!(path.turn, None);
        assert_connected(map, path);
        let total: f64 = path
            .lanes
            .iter()
            .map(|&l| map.lane(l).baseline.length())
            .sum();
        assert!((total - 300.0).abs() < 1e-6, "{total}");
        for &l in &path.lanes {
            assert!((map.lane(l).baseline.length() - 50.0).abs() < 1e-9);
            // straight lanes are sampled at least every 5 m
            let s = map.lane(l).baseline.arc_lengths();
            assert!(s.windows(2).all(|w| w[1] - w[0] <= 5.0 + 1e-9));
        }
    }
    // the ends of the lane chains have no successor / predecessor
    for path in &layout.paths {
        assert!(map.lane(path.lanes[0]).predecessors.is_empty());
        assert!(map.lane(path.lanes[5]).successors.is_empty());
    }
    // forward lanes head +x and lie right of the reference line, backward ones the reverse
    let f0 = map.lane(layout.paths[0].lanes[0]);
    assert_eq!(first(&f0.baseline), [0.0, -1.75]);
    assert_eq!(first(&f0.left), [0.0, 0.0]);
    assert_eq!(first(&f0.right), [0.0, -3.5]);
    let b0 = map.lane(layout.paths[2].lanes[0]);
    assert_eq!(first(&b0.baseline), [300.0, 1.75]);
    assert_eq!(first(&b0.left), [300.0, 0.0]);
    assert_eq!(first(&b0.right), [300.0, 3.5]);
    assert_roadblocks_consistent(map);
    assert_midpoints_drivable(map);
}

#[test]
fn neighbours_link_same_direction_lanes_only() {
    let mut p = road_params();
    p.lanes_forward = 3;
    p.lanes_backward = 2;
    let layout = road(&p).unwrap();
    let map = &layout.map;
    for rb in &map.roadblocks {
        for (i, &l) in rb.lanes.iter().enumerate() {
            let lane = map.lane(l);
            let left = i.checked_sub(1).map(|j| rb.lanes[j]);
            let right = rb.lanes.get(i + 1).copied();
            assert_eq!(lane.left_neighbor, left);
            assert_eq!(lane.right_neighbor, right);
        }
    }
    // The left neighbour lies to the left: its baseline is one lane width away on the left.
    for l in &map.lanes {
        if let Some(n) = l.left_neighbor {
            let mid = l.baseline.point_at(25.0);
            let pr = map.lane(n).baseline.project(mid);
            assert!((pr.lateral + 3.5).abs() < 1e-9, "{pr:?}");
        }
    }
    // Forward lane 0 and backward lane 0 touch at the reference line but are not neighbours.
    let f = map.lane(layout.paths[0].lanes[0]);
    let b = map.lane(*layout.paths[3].lanes.last().unwrap());
    assert_eq!(f.left_neighbor, None);
    assert_eq!(b.left_neighbor, None);
    assert_eq!(layout.paths.len(), 5);
}

#[test]
fn curved_road_follows_its_curvature() {
    let mut p = road_params();
    p.curvature = 0.005; // radius 200 m: the road turns 1.5 rad to the left
    let layout = road(&p).unwrap();
    let map = &layout.map;
    for (i, path) in layout.paths.iter().enumerate() {
        assert_connected(map, path);
        // offset of the lane from the reference line, positive left
        let d = match i {
            0 => -1.75,
            1 => -5.25,
            _ => 1.75,
        };
        // a backward lane runs the other way: its curvature has the other sign
        let sign = if i < 2 { 1.0 } else { -1.0 };
        let expect = sign * p.curvature / (1.0 - p.curvature * d);
        let (h, c) = chord_headings(map, &path.lanes);
        let turned = h[h.len() - 1] - h[0];
        // chord headings are the tangents at chord midpoints
        let run: f64 = c.iter().sum::<f64>() - 0.5 * (c[0] + c[c.len() - 1]);
        let kappa = turned / run;
        assert!(
            (kappa - expect).abs() < 1e-3 * expect.abs(),
            "{kappa} {expect}"
        );
        assert!((kappa - sign * p.curvature).abs() < 0.03 * p.curvature);
        // total length is that of the offset arc
        let total: f64 = c.iter().sum();
        assert!(
            (total - 300.0 * (1.0 - p.curvature * d)).abs() < 0.01,
            "{total}"
        );
        // arcs are sampled about every metre
        assert!(c.iter().all(|&x| x > 0.9 && x < 1.1));
    }
    assert_midpoints_drivable(map);
    assert_roadblocks_consistent(map);
}

#[test]
fn boundaries_stay_half_a_width_from_the_baseline() {
    for curvature in [0.0, 0.01, -0.01] {
        let mut p = road_params();
        p.curvature = curvature;
        p.lanes_backward = 2;
        let map = road(&p).unwrap().map;
        for l in &map.lanes {
            for q in l.left.points() {
                let pr = l.baseline.project(*q);
                // chords of a 100 m radius 1 m long sag by 1/800 m
                assert!((pr.lateral - 1.75).abs() < 2e-3, "{pr:?}");
            }
            for q in l.right.points() {
                let pr = l.baseline.project(*q);
                assert!((pr.lateral + 1.75).abs() < 2e-3, "{pr:?}");
            }
            assert_eq!(l.left.len(), l.baseline.len());
            assert_eq!(l.right.len(), l.baseline.len());
            assert_eq!(l.width, 3.5);
            assert_eq!(l.speed_limit, Some(13.9));
        }
    }
}

#[test]
fn pickup_area_is_beside_the_rightmost_lane() {
    let mut p = road_params();
    p.pickup_area = true;
    let map = road(&p).unwrap().map;
    let pickups: Vec<&DrivableArea> = map
        .drivable
        .iter()
        .filter(|a| a.kind == AreaKind::PickupDropoff)
        .collect();
    assert_eq!(pickups.len(), 1);
    assert!((pickups[0].polygon.area() - 180.0).abs() < 1e-9);
    // 3 m outside the right edge (-7 m) in the middle of the road: drivable, in no lane
    let centre = [150.0, -10.0];
    assert!(map.is_drivable(centre));
    assert_eq!(map.lanes_containing(centre).count(), 0);
    assert!(!map.is_drivable([150.0, -13.5]));
    // bounds: s 135..165, the middle third of 300 m
    let b = pickups[0].polygon.bounds();
    assert_eq!(b, [135.0, -13.0, 165.0, -7.0]);
    assert_eq!(map.lanes.len(), 18);
    assert_eq!(map.drivable.len(), 19);

    // on a curve the area follows the road
    p.curvature = -0.004;
    let map = road(&p).unwrap().map;
    let r = Reference { curvature: -0.004 };
    assert!(map.is_drivable(r.at(150.0, -10.0)));
    assert!(map.is_drivable(r.at(136.0, -12.5)));
    assert!(!map.is_drivable(r.at(130.0, -10.0)));
}

#[test]
fn crosswalk_lists_the_lanes_it_crosses() {
    let mut p = road_params();
    p.crosswalk_at = Some(120.0);
    let layout = road(&p).unwrap();
    let map = &layout.map;
    assert_eq!(map.crosswalks.len(), 1);
    // 4 m along x 10.5 m across
    assert!((map.crosswalks[0].area() - 42.0).abs() < 1e-9);
    let (id, lanes) = &layout.crosswalk_lanes[0];
    assert_eq!(*id, 0);
    // 118..122 m lies in segment 2 (100..150) only: its 2 forward and 1 backward lanes
    assert_eq!(lanes.len(), 3);
    let cw = &map.crosswalks[0];
    for (i, l) in map.lanes.iter().enumerate() {
        let listed = lanes.contains(&(i as u32));
        let foot = l.baseline.point_at(l.baseline.project([120.0, 0.0]).s);
        assert_eq!(cw.contains(foot), listed, "lane {i}");
    }
    // at a segment boundary it crosses the lanes of both segments
    p.crosswalk_at = Some(150.0);
    assert_eq!(road(&p).unwrap().crosswalk_lanes[0].1.len(), 6);
}

#[test]
fn bad_road_parameters_are_rejected() {
    let ok = road_params();
    let bad = [
        RoadParams {
            lanes_forward: 0,
            ..ok
        },
        RoadParams { length: -1.0, ..ok },
        RoadParams {
            lane_width: f64::NAN,
            ..ok
        },
        RoadParams {
            segment_length: 0.0,
            ..ok
        },
        // radius 5 m inside a 7 m wide carriageway
        RoadParams {
            curvature: 0.2,
            ..ok
        },
        RoadParams {
            crosswalk_at: Some(299.0),
            ..ok
        },
    ];
    for p in bad {
        assert!(
            matches!(road(&p), Err(MapError::BadLane { lane: u32::MAX, .. })),
            "{p:?}"
        );
    }
    // a segment longer than the road gives one segment
    let one = road(&RoadParams {
        segment_length: 1000.0,
        ..ok
    })
    .unwrap();
    assert_eq!(one.map.lanes.len(), 3);
}

#[test]
fn cross_intersection_has_all_connectors() {
    let p = cross_params();
    let layout = intersection(&p).unwrap();
    let map = &layout.map;
    // 4 arms x (2 straight + 1 left + 1 right)
    let connectors: Vec<u32> = (0..map.lanes.len() as u32)
        .filter(|&l| map.lane(l).kind == LaneKind::Connector)
        .collect();
    assert_eq!(connectors.len(), 16);
    assert_eq!(map.lanes.len(), 16 + 4 * (2 + 2));
    assert_eq!(layout.paths.len(), 16);
    for turn in [Turn::Left, Turn::Right] {
        let n = layout.paths.iter().filter(|x| x.turn == Some(turn)).count();
        assert_eq!(n, 4);
    }
    for c in &connectors {
        let l = map.lane(*c);
        assert_eq!(l.intersection, Some(0));
        assert_eq!(l.speed_limit, Some(11.0));
        assert_eq!(
            map.roadblocks[l.roadblock as usize].kind,
            RoadblockKind::Intersection
        );
        assert_eq!(l.predecessors.len(), 1);
        assert_eq!(l.successors.len(), 1);
    }
    assert_eq!(map.intersections.len(), 1);
    assert_eq!(map.intersections[0].area(), 18.0 * 18.0);
    assert_roadblocks_consistent(map);
    assert_midpoints_drivable(map);
    // the box is drivable, and so are the drivable areas' kinds
    assert!(map.is_drivable([0.0, 0.0]));
    let count = |k: AreaKind| map.drivable.iter().filter(|a| a.kind == k).count();
    assert_eq!(count(AreaKind::Connector), 16);
    assert_eq!(count(AreaKind::Lane), 16);
    assert_eq!(count(AreaKind::Intersection), 1);
}

#[test]
fn connectors_join_their_lanes_smoothly() {
    for params in [
        cross_params(),
        IntersectionParams {
            lanes_in: 1,
            lanes_out: 3,
            inner_half_size: 12.5,
            ..cross_params()
        },
        IntersectionParams {
            arms: 3,
            ..cross_params()
        },
    ] {
        let layout = intersection(&params).unwrap();
        let map = &layout.map;
        for path in &layout.paths {
            assert_connected(map, path);
            let (a, c, z) = (
                map.lane(path.lanes[0]),
                map.lane(path.lanes[1]),
                map.lane(path.lanes[2]),
            );
            assert_eq!(a.kind, LaneKind::Lane);
            assert_eq!(c.kind, LaneKind::Connector);
            assert!(dist(last(&a.baseline), first(&c.baseline)) < 1e-6);
            assert!(dist(last(&c.baseline), first(&z.baseline)) < 1e-6);
            let ha = a.baseline.heading_at(a.baseline.length());
            let hc0 = c.baseline.heading_at(0.0);
            let hc1 = c.baseline.heading_at(c.baseline.length());
            let hz = z.baseline.heading_at(0.0);
            assert!(crate::geometry::wrap_angle(hc0 - ha).abs() < 1e-3);
            assert!(crate::geometry::wrap_angle(hz - hc1).abs() < 1e-3);
            // heading change through the connector
            let (h, ch) = chord_headings(map, &path.lanes[1..2]);
            let turned = h[h.len() - 1] - h[0];
            let expect = match path.turn {
                Some(Turn::Left) => FRAC_PI_2,
                Some(Turn::Right) => -FRAC_PI_2,
                _ => 0.0,
            };
            assert!((turned - expect).abs() < 1e-3, "{path:?} {turned}");
            // it turns one way only
            assert!(h.windows(2).all(|w| (w[1] - w[0]) * expect >= -1e-12));
            // sampled about every metre, besides the short end segments
            let n = ch.len();
            assert!(ch[1..n - 1].iter().all(|&x| x < 1.05), "{ch:?}");
            // boundaries half a width either side
            for q in c.left.points() {
                assert!((c.baseline.project(*q).lateral - 1.75).abs() < 0.05);
            }
            for q in c.right.points() {
                assert!((c.baseline.project(*q).lateral + 1.75).abs() < 0.05);
            }
            // the connector stays in the box
            let hsz = params.inner_half_size + 1e-9;
            assert!(c
                .baseline
                .points()
                .iter()
                .all(|q| q[0].abs() <= hsz && q[1].abs() <= hsz));
        }
    }
}

#[test]
fn arms_have_the_documented_directions() {
    let layout = intersection(&cross_params()).unwrap();
    let map = &layout.map;
    // arm 0 (west): incoming heads east right of the arm's centre line, i.e. at y < 0
    let in0 = map.lane(layout.paths[0].lanes[0]);
    assert_eq!(first(&in0.baseline), [-89.0, -1.75]);
    assert_eq!(last(&in0.baseline), [-9.0, -1.75]);
    // its left turn goes north (arm 3), its straight east, its right south
    for path in layout
        .paths
        .iter()
        .filter(|x| x.lanes[0] == layout.paths[0].lanes[0])
    {
        let out = map.lane(path.lanes[2]);
        let end = last(&out.baseline);
        match path.turn {
            Some(Turn::Left) => assert_eq!(end, [1.75, 89.0]),
            Some(Turn::Straight) => assert_eq!(end, [89.0, -1.75]),
            _ => unreachable!(),
        }
    }
    let right = layout
        .paths
        .iter()
        .find(|x| x.turn == Some(Turn::Right) && map.lane(x.lanes[0]).roadblock == 0)
        .unwrap();
    assert_eq!(last(&map.lane(right.lanes[2]).baseline), [-5.25, -89.0]);
    // arm 2 (south) incoming heads north at x > 0
    let in2 = layout
        .paths
        .iter()
        .map(|x| map.lane(x.lanes[0]))
        .find(|l| l.roadblock == 4)
        .unwrap();
    assert_eq!(last(&in2.baseline)[1], -9.0);
    assert!(last(&in2.baseline)[0] > 0.0);
}

#[test]
fn traffic_lights_stop_lines_and_crosswalks() {
    let layout = intersection(&cross_params()).unwrap();
    let map = &layout.map;
    assert_eq!(map.traffic_lights.len(), 4);
    assert_eq!(
        layout.signal_groups,
        vec![vec![0], vec![1], vec![2], vec![3]]
    );
    for (arm, light) in map.traffic_lights.iter().enumerate() {
        assert_eq!(light.connectors.len(), 4);
        for &c in &light.connectors {
            let l = map.lane(c);
            assert_eq!(l.traffic_light, Some(arm as u32));
            // the connector leaves an incoming lane with a stop line
            let a = map.lane(l.predecessors[0]);
            let sl = &map.stop_lines[a.stop_line.unwrap() as usize];
            assert_eq!(sl.lane, l.predecessors[0]);
            assert!(sl
                .polygon
                .contains(a.baseline.point_at(a.baseline.length() - 0.25)));
            assert!((sl.polygon.area() - 0.5 * 3.5).abs() < 1e-9);
        }
    }
    // arm 0's light sits between its two stop lines
    assert_eq!(map.traffic_lights[0].position, [-9.25, -3.5]);
    assert_eq!(map.stop_lines.len(), 8);
    let with_stop = map.lanes.iter().filter(|l| l.stop_line.is_some()).count();
    assert_eq!(with_stop, 8);
    // crosswalks: one per arm, 4 m x 14 m, crossing the arm's 4 lanes and no connector
    assert_eq!(map.crosswalks.len(), 4);
    assert_eq!(layout.crosswalk_lanes.len(), 4);
    for (id, lanes) in &layout.crosswalk_lanes {
        let cw = &map.crosswalks[*id as usize];
        assert!((cw.area() - 4.0 * 14.0).abs() < 1e-9);
        assert_eq!(lanes.len(), 4);
        for (i, l) in map.lanes.iter().enumerate() {
            let crosses = l.baseline.points().iter().any(|q| cw.contains(*q))
                || l.baseline
                    .points()
                    .windows(2)
                    .any(|w| cw.contains([0.5 * (w[0][0] + w[1][0]), 0.5 * (w[0][1] + w[1][1])]));
            assert_eq!(crosses, lanes.contains(&(i as u32)), "lane {i}");
        }
    }
    // arm 0's crosswalk spans x -14..-10
    assert_eq!(map.crosswalks[0].bounds(), [-14.0, -7.0, -10.0, 7.0]);
}

#[test]
fn t_intersection_has_no_straight_from_the_stem() {
    let p = IntersectionParams {
        arms: 3,
        ..cross_params()
    };
    let layout = intersection(&p).unwrap();
    let map = &layout.map;
    // arm 0: 2 straight + right; arm 1: 2 straight + left; arm 2: left + right
    let connectors = map
        .lanes
        .iter()
        .filter(|l| l.kind == LaneKind::Connector)
        .count();
    assert_eq!(connectors, 8);
    assert_eq!(layout.paths.len(), 8);
    assert_eq!(map.traffic_lights.len(), 3);
    assert_eq!(layout.signal_groups.len(), 3);
    assert_eq!(map.crosswalks.len(), 3);
    let lens: Vec<usize> = map
        .traffic_lights
        .iter()
        .map(|t| t.connectors.len())
        .collect();
    assert_eq!(lens, vec![3, 3, 2]);
    // 3 arms of 2 + 2 lanes; nothing leaves for the north
    assert_eq!(map.lanes.len(), 3 * 4 + 8);
    for path in &layout.paths {
        let a = map.lane(path.lanes[0]);
        let z = map.lane(path.lanes[2]);
        assert!(last(&z.baseline)[1] < p.inner_half_size, "{path:?}");
        if a.roadblock == 4 {
            // the stem
            assert_ne!(path.turn, Some(Turn::Straight));
        }
        assert_connected(map, path);
    }
    assert_roadblocks_consistent(map);
    assert_midpoints_drivable(map);
}

#[test]
fn asymmetric_lanes_give_one_straight_per_lane_pair() {
    let p = IntersectionParams {
        lanes_in: 1,
        lanes_out: 3,
        inner_half_size: 12.5,
        ..cross_params()
    };
    let layout = intersection(&p).unwrap();
    // per arm: 1 straight + 1 left + 1 right
    assert_eq!(layout.paths.len(), 12);
    assert_eq!(layout.map.lanes.len(), 12 + 4 * 4);
    for (_, lanes) in &layout.crosswalk_lanes {
        assert_eq!(lanes.len(), 4);
    }
}

#[test]
fn bad_intersection_parameters_are_rejected() {
    let ok = cross_params();
    let bad = [
        IntersectionParams { arms: 5, ..ok },
        IntersectionParams { arms: 2, ..ok },
        IntersectionParams { lanes_in: 0, ..ok },
        // lanes of 7 m do not fit in a 6 m half box
        IntersectionParams {
            inner_half_size: 6.0,
            ..ok
        },
        // the right turn from (-7, -5.25) to (-5.25, -7) has a radius under 1.75 m
        IntersectionParams {
            inner_half_size: 7.0,
            ..ok
        },
        IntersectionParams {
            arm_length: 4.0,
            ..ok
        },
    ];
    for p in bad {
        assert!(
            matches!(
                intersection(&p),
                Err(MapError::BadLane { lane: u32::MAX, .. })
            ),
            "{p:?}"
        );
    }
    // short arms are fine without crosswalks
    let short = IntersectionParams {
        arm_length: 4.0,
        crosswalks: false,
        ..ok
    };
    assert!(intersection(&short).unwrap().crosswalk_lanes.is_empty());
}

proptest! {
    #[test]
    fn random_roads_are_valid_and_connected(
        nf in 1usize..=4,
        nb in 0usize..=3,
        width in 3.0f64..4.0,
        curvature in -0.01f64..0.01,
        length in 100.0f64..400.0,
        segment in 20.0f64..120.0,
        pickup in any::<bool>(),
        crosswalk in proptest::option::of(0.0f64..1.0),
    ) {
        let p = RoadParams {
            length,
            lanes_forward: nf,
            lanes_backward: nb,
            lane_width: width,
            curvature,
            speed_limit: 10.0,
            segment_length: segment,
            pickup_area: pickup,
            crosswalk_at: crosswalk.map(|f| 2.0 + f * (length - 4.0)),
        };
        let layout = road(&p);
        prop_assert!(layout.is_ok(), "{:?}", layout.err());
        let layout = layout.unwrap();
        let map = &layout.map;
        let n_seg = ((length / segment).round() as usize).max(1);
        prop_assert_eq!(map.lanes.len(), n_seg * (nf + nb));
        prop_assert_eq!(layout.paths.len(), nf + nb);
        for (i, path) in layout.paths.iter().enumerate() {
            prop_assert_eq!(path.lanes.len(), n_seg);
            assert_connected(map, path);
            let d = if i < nf { -(i as f64 + 0.5) * width } else { (i - nf) as f64 * width + 0.5 * width };
            let total: f64 = path.lanes.iter().map(|&l| map.lane(l).baseline.length()).sum();
            prop_assert!((total - length * (1.0 - curvature * d)).abs() < 0.01);
        }
        assert_roadblocks_consistent(map);
        assert_midpoints_drivable(map);
        prop_assert_eq!(layout.crosswalk_lanes.len(), usize::from(crosswalk.is_some()));
        for (_, lanes) in &layout.crosswalk_lanes {
            prop_assert!(!lanes.is_empty() && lanes.len() % (nf + nb) == 0);
        }
    }

    #[test]
    fn random_intersections_are_valid_or_rejected(
        arms in 3usize..=4,
        lanes_in in 1usize..=3,
        lanes_out in 1usize..=3,
        width in 3.0f64..4.0,
        margin in 0.0f64..6.0,
    ) {
        let p = IntersectionParams {
            arms,
            arm_length: 40.0,
            lanes_in,
            lanes_out,
            lane_width: width,
            speed_limit: 10.0,
            inner_half_size: lanes_in.max(lanes_out) as f64 * width + margin,
            crosswalks: true,
        };
        match intersection(&p) {
            Ok(layout) => {
                let straight = lanes_in.min(lanes_out);
                let expect = if arms == 4 { 4 * (straight + 2) } else { 2 * straight + 4 };
                prop_assert_eq!(layout.paths.len(), expect);
                for path in &layout.paths {
                    assert_connected(&layout.map, path);
                }
                assert_roadblocks_consistent(&layout.map);
                assert_midpoints_drivable(&layout.map);
            }
            Err(e) => {
                // only a box too small for the right turns is refused
                prop_assert!(e.to_string().contains("bends with radius"), "{}", e);
            }
        }
    }
}

#[test]
fn the_documented_box_size_is_always_accepted() {
    for lanes_in in 1..=4 {
        for lanes_out in 1..=4 {
            for arms in [3, 4] {
                let p = IntersectionParams {
                    arms,
                    lanes_in,
                    lanes_out,
                    inner_half_size: lanes_in.max(lanes_out) as f64 * 3.5 + 2.0,
                    ..cross_params()
                };
                assert!(intersection(&p).is_ok(), "{p:?}");
            }
        }
    }
}
