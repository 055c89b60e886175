//! The map of a WOMD file: lanes, boundaries, crosswalks and stop signs from `roads[]`,
//! and the lane graph inferred from their geometry.

use super::*;

/// Road geometry of one `roads[]` entry.
pub(super) struct Road {
    kind: String,
    id: i64,
    points: Vec<Point>,
}

/// The map's tables and the WOMD lane id of each gapsim lane.
pub(super) fn build_map(r: &Reader, root: &Value) -> Result<(MapData, Vec<i64>), ImportError> {
    let roads_v = r.array(root, "", "roads")?;
    let mut roads = Vec::with_capacity(roads_v.len());
    for (i, v) in roads_v.iter().enumerate() {
        let f = format!("roads[{i}]");
        let kind = r
            .get(v, &f, "type")?
            .as_str()
            .ok_or_else(|| r.err(format!("{f}.type"), "expected a string"))?
            .to_owned();
        let id = v.get("id").and_then(Value::as_i64).unwrap_or(i as i64);
        let points: Vec<Point> = r
            .array(v, &f, "geometry")?
            .iter()
            .enumerate()
            .map(|(k, p)| r.xy(p, &format!("{f}.geometry[{k}]")))
            .collect::<Result<Vec<_>, _>>()?
            .into_iter()
            .filter(|p| !is_invalid(*p))
            .collect();
        roads.push(Road { kind, id, points });
    }
    let boundaries: Vec<Polyline> = roads
        .iter()
        .filter(|x| (x.kind == "road_line" || x.kind == "road_edge") && x.points.len() >= 2)
        .map(|x| Polyline::new(x.points.clone()))
        .collect();

    let mut data = MapData::default();
    let mut lane_ids = Vec::new();
    for road in roads.iter().filter(|x| x.kind == "lane") {
        let pts = dedup(&road.points);
        if pts.len() < 2 {
            continue;
        }
        let baseline = Polyline::new(pts);
        let width = infer_width(&baseline, &boundaries);
        // roadblocks are set by `connect_lanes`
        data.lanes
            .push(Lane::offset(LaneKind::Lane, baseline, width, None));
        lane_ids.push(road.id);
    }
    connect_lanes(&mut data);
    for road in &roads {
        match road.kind.as_str() {
            "road_line" | "road_edge" | "speed_bump" if road.points.len() >= 2 => {
                data.lines.push(MapLine {
                    kind: match road.kind.as_str() {
                        "road_line" => LineKind::RoadLine,
                        "road_edge" => LineKind::RoadEdge,
                        _ => LineKind::SpeedBump,
                    },
                    line: Polyline::new(road.points.clone()),
                })
            }
            "crosswalk" if road.points.len() >= 3 => {
                data.crosswalks.push(Polygon::new(road.points.clone()))
            }
            "driveway" if road.points.len() >= 3 => data.drivable.push(DrivableArea {
                kind: AreaKind::Driveway,
                polygon: Polygon::new(road.points.clone()),
            }),
            "stop_sign" if !road.points.is_empty() => add_stop_line(&mut data, road.points[0]),
            _ => {}
        }
    }
    add_lane_areas(&mut data);
    Ok((data, lane_ids))
}

/// Successors from the geometry; short turning lanes and the straight crossings beside them
/// become connectors; roadblocks of the
/// lanes that run side by side (the file gives no neighbours) and of the connectors between
/// the same roadblocks, whose adjacent lanes become neighbours.
pub(super) fn connect_lanes(d: &mut MapData) {
    infer_successors(d);
    // Connectors: short turning lanes.
    for lane in &mut d.lanes {
        if is_turning_connector(&lane.baseline) {
            lane.kind = LaneKind::Connector;
        }
    }
    mark_straight_crossings(d);
    let pairs = neighbor_pairs(d);
    group_roadblocks(d, &pairs);
    add_intersections(d);
}
