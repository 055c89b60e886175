//! The map of a `ScenarioDescription` (`map_features`) as a gapsim lane graph.
//!
//! - Lanes: every `LANE_*` feature but bike lanes, centre line = the polyline's x, y (its
//!   3rd column is z for Waymo and yaw for nuScenes; neither is used). Connectors are
//!   `LANE_SURFACE_UNSTRUCTURE` lanes; nuScenes files of the older converter type lane
//!   connectors as streets and tell them by their missing polygon; files with neither
//!   (Waymo) use the WOMD importer's rule (short turning lanes).
//! - Width: from the lane polygon (twice the median distance of the centre line to its
//!   outline), else from the `width` field, else from the nearest road lines / edges, as
//!   for WOMD; 2.5-5.5 m.
//! - Connectivity: `exit_lanes` / `entry_lanes`; files without them (nuScenes) get the
//!   successors inferred from the geometry (ends within 1.5 m, headings within 45 deg).
//! - Roadblocks: lanes grouped through their neighbours (`left_neighbor` /
//!   `right_neighbor`, or parallel baselines 2.5-5 m apart where the file has none), and
//!   connectors grouped by the roadblocks they come from and lead into; within a roadblock
//!   the lanes are ordered left to right and neighbour their adjacent lanes.
//! - Drivable area: lane and connector areas, driveways, and the road-surface outlines the
//!   dataset gives (closed `boundary_*` rings; a ring inside another is a hole and stays a
//!   road edge only).
//! - Crosswalks, speed bumps, road lines and edges, stop signs (a stop line across the
//!   nearest lane end).

use super::value::{entries, field_err, get, id, join, number, points, req, string};
use super::ImportError;
use crate::geometry::{Point, Polygon, Polyline};
use crate::map::{AreaKind, DrivableArea, Lane, LaneKind, LineKind, MapData, MapLine};
use crate::scenario::import::{
    add_intersections, add_lane_areas, add_stop_line, dedup, group_roadblocks, infer_neighbors,
    infer_successors, infer_width, is_turning_connector, mark_straight_crossings,
};
use crate::scenario::scenarionet::pickle::Value;
use std::collections::{BTreeMap, HashMap};
use std::path::Path;

/// The map's tables with the feature id of each lane.
pub(crate) struct BuiltMap {
    /// The tables.
    pub data: MapData,
    /// Lane index by ScenarioNet feature id.
    pub lane_of: HashMap<String, u32>,
}

/// What a feature becomes.
enum Class {
    Lane { connector: bool },
    Line(LineKind),
    Crosswalk,
    SpeedBump,
    Driveway,
    StopSign,
    Dropped(&'static str),
}

fn class_of(t: &str) -> Option<Class> {
    Some(match t {
        "LANE_SURFACE_STREET" | "LANE_FREEWAY" | "LANE_UNKNOWN" => Class::Lane { connector: false },
        "LANE_SURFACE_UNSTRUCTURE" => Class::Lane { connector: true },
        "LANE_BIKE_LANE" => Class::Dropped("bike lanes"),
        "ROAD_LINE_BROKEN_SINGLE_WHITE"
        | "ROAD_LINE_SOLID_SINGLE_WHITE"
        | "ROAD_LINE_SOLID_DOUBLE_WHITE"
        | "ROAD_LINE_BROKEN_SINGLE_YELLOW"
        | "ROAD_LINE_BROKEN_DOUBLE_YELLOW"
        | "ROAD_LINE_SOLID_SINGLE_YELLOW"
        | "ROAD_LINE_SOLID_DOUBLE_YELLOW"
        | "ROAD_LINE_PASSING_DOUBLE_YELLOW"
        | "UNKNOWN_LINE" => Class::Line(LineKind::RoadLine),
        "ROAD_EDGE_BOUNDARY" | "ROAD_EDGE_MEDIAN" | "UNKNOWN" => Class::Line(LineKind::RoadEdge),
        "ROAD_EDGE_SIDEWALK" => Class::Dropped("sidewalk polygons"),
        "CROSSWALK" => Class::Crosswalk,
        "SPEED_BUMP" => Class::SpeedBump,
        "DRIVEWAY" => Class::Driveway,
        "STOP_SIGN" => Class::StopSign,
        _ => return None,
    })
}

/// A lane feature before the graph is built.
struct RawLane {
    key: String,
    baseline: Polyline,
    polygon: Option<Polygon>,
    width_field: Option<f64>,
    connector: Option<bool>,
    speed_limit: Option<f64>,
    exits: Option<Vec<String>>,
    entries: Option<Vec<String>>,
    neighbors: Vec<String>,
}

/// The geometry of a feature: `polygon` if present and with 3 or more points, else
/// `polyline`, shifted by `-offset`.
fn shape(
    f: &Value,
    path: &Path,
    field: &str,
    key: &str,
    offset: Point,
) -> Result<Option<Vec<Point>>, ImportError> {
    match get(f, key) {
        None | Some(Value::None) => Ok(None),
        Some(v) => Ok(Some(
            points(v, path, &join(field, key))?
                .into_iter()
                .map(|p| [p[0] - offset[0], p[1] - offset[1]])
                .collect(),
        )),
    }
}

fn id_list(
    f: &Value,
    path: &Path,
    field: &str,
    key: &str,
) -> Result<Option<Vec<String>>, ImportError> {
    let fk = join(field, key);
    match get(f, key) {
        None | Some(Value::None) => Ok(None),
        Some(Value::List(v)) | Some(Value::Tuple(v)) | Some(Value::Set(v)) => v
            .iter()
            .enumerate()
            .map(|(i, x)| {
                let f = format!("{fk}[{i}]");
                match x {
                    // Waymo neighbours: {feature_id, ...}
                    Value::Dict(_) => id(
                        req(x, path, &f, "feature_id")?,
                        path,
                        &join(&f, "feature_id"),
                    ),
                    _ => id(x, path, &f),
                }
            })
            .collect::<Result<Vec<_>, _>>()
            .map(Some),
        Some(Value::Array(a)) => Ok(Some(
            (0..a.data.len())
                .map(|i| format!("{}", a.data.get_f64(i).unwrap_or(f64::NAN) as i64))
                .collect(),
        )),
        Some(other) => Err(field_err(
            path,
            fk,
            format!(
                "expected a list of lane ids, found {}",
                super::value::type_name(other)
            ),
        )),
    }
}

fn count(dropped: &mut BTreeMap<String, usize>, what: impl Into<String>) {
    *dropped.entry(what.into()).or_default() += 1;
}

/// Median distance of the baseline's inner points to the polygon's outline, doubled.
fn width_from_polygon(baseline: &Polyline, polygon: &Polygon) -> Option<f64> {
    let len = baseline.length();
    let mut d: Vec<f64> = (1..=5)
        .map(|i| baseline.point_at(len * (0.1 + 0.8 * i as f64 / 6.0)))
        .filter(|&p| polygon.contains(p))
        .map(|p| polygon.boundary_distance(p))
        .filter(|&x| x > 0.4)
        .collect();
    if d.is_empty() {
        return None;
    }
    d.sort_by(f64::total_cmp);
    Some((2.0 * d[d.len() / 2]).clamp(2.5, 5.5))
}

/// Builds the map of `map_features`, shifted by `-offset`; `nuscenes` selects the older
/// nuScenes converter's connector rule.
pub(crate) fn build_map(
    root: &Value,
    path: &Path,
    offset: Point,
    nuscenes: bool,
    dropped: &mut BTreeMap<String, usize>,
) -> Result<BuiltMap, ImportError> {
    let features = entries(req(root, path, "", "map_features")?, path, "map_features")?;
    let mut data = MapData::default();
    let mut raw_lanes = Vec::new();
    let mut rings: Vec<Polygon> = Vec::new();
    let mut stop_signs: Vec<Point> = Vec::new();
    for (key, f) in features {
        let field = format!("map_features.{key}");
        let t = string(req(f, path, &field, "type")?, path, &join(&field, "type"))?;
        let class = class_of(t).ok_or_else(|| {
            field_err(
                path,
                join(&field, "type"),
                format!("unknown map feature type \"{t}\" (expected a MetaDrive lane, road line, road edge or area type)"),
            )
        })?;
        let polyline = shape(f, path, &field, "polyline", offset)?;
        let polygon = shape(f, path, &field, "polygon", offset)?.filter(|p| p.len() >= 3);
        match class {
            Class::Lane { connector } => {
                let Some(line) = polyline else {
                    return Err(field_err(
                        path,
                        join(&field, "polyline"),
                        "missing (a lane needs its centre line)",
                    ));
                };
                let pts = dedup(&line);
                if pts.len() < 2 {
                    count(
                        dropped,
                        "lanes with fewer than 2 distinct centre-line points",
                    );
                    continue;
                }
                let width_field = match get(f, "width") {
                    Some(v @ (Value::Array(_) | Value::List(_))) => {
                        let t = super::value::table(v, path, &join(&field, "width"))?;
                        let mut w: Vec<f64> = (0..t.rows)
                            .map(|r| (0..t.cols.min(2)).map(|c| t.at(r, c)).sum::<f64>())
                            .filter(|x| x.is_finite() && *x > 0.5)
                            .collect();
                        w.sort_by(f64::total_cmp);
                        w.get(w.len() / 2).map(|x| x.clamp(2.5, 5.5))
                    }
                    _ => None,
                };
                let speed_limit = [
                    ("speed_limit_mps", 1.0),
                    ("speed_limit_kmh", 1.0 / 3.6),
                    ("speed_limit_mph", 0.44704),
                ]
                .iter()
                .find_map(|(k, scale)| match get(f, k) {
                    None | Some(Value::None) => None,
                    Some(v) => Some(number(v, path, &join(&field, k)).map(|x| x * scale)),
                })
                .transpose()?
                .filter(|x| x.is_finite() && *x > 0.0);
                let mut neighbors = id_list(f, path, &field, "left_neighbor")?.unwrap_or_default();
                neighbors.extend(id_list(f, path, &field, "right_neighbor")?.unwrap_or_default());
                raw_lanes.push(RawLane {
                    key: key.to_owned(),
                    baseline: Polyline::new(pts),
                    polygon: polygon.map(Polygon::new),
                    width_field,
                    connector: connector.then_some(true),
                    speed_limit,
                    exits: id_list(f, path, &field, "exit_lanes")?,
                    entries: id_list(f, path, &field, "entry_lanes")?,
                    neighbors,
                });
            }
            Class::Line(kind) => {
                let Some(line) = polyline.or(polygon) else {
                    return Err(field_err(path, join(&field, "polyline"), "missing"));
                };
                let pts = dedup(&line);
                if pts.len() < 2 {
                    count(dropped, "road lines with fewer than 2 distinct points");
                    continue;
                }
                let closed = pts.len() >= 4 && {
                    let (a, b) = (pts[0], pts[pts.len() - 1]);
                    (a[0] - b[0]).hypot(a[1] - b[1]) < 0.5
                };
                if key.starts_with("boundary_") && closed {
                    rings.push(Polygon::new(pts[..pts.len() - 1].to_vec()));
                }
                let kind = if key.starts_with("boundary_") {
                    LineKind::RoadEdge
                } else {
                    kind
                };
                data.lines.push(MapLine {
                    kind,
                    line: Polyline::new(pts),
                });
            }
            Class::Crosswalk | Class::SpeedBump | Class::Driveway => {
                let Some(pts) = polygon.or(polyline).filter(|p| p.len() >= 3) else {
                    count(dropped, format!("{t} features without a polygon"));
                    continue;
                };
                match class {
                    Class::Crosswalk => data.crosswalks.push(Polygon::new(pts)),
                    Class::Driveway => data.drivable.push(DrivableArea {
                        kind: AreaKind::Driveway,
                        polygon: Polygon::new(pts),
                    }),
                    _ => {
                        let mut closed = pts.clone();
                        closed.push(pts[0]);
                        data.lines.push(MapLine {
                            kind: LineKind::SpeedBump,
                            line: Polyline::new(closed),
                        })
                    }
                }
            }
            Class::StopSign => {
                let p = match get(f, "position") {
                    Some(v) => points(
                        &Value::List(vec![v.clone()]),
                        path,
                        &join(&field, "position"),
                    )?
                    .first()
                    .map(|p| [p[0] - offset[0], p[1] - offset[1]]),
                    None => polyline.and_then(|l| l.first().copied()),
                };
                match p {
                    Some(p) => stop_signs.push(p),
                    None => count(dropped, "stop signs without a position"),
                }
            }
            Class::Dropped(what) => count(dropped, what),
        }
    }

    // Lanes.
    let boundaries: Vec<Polyline> = data
        .lines
        .iter()
        .filter(|l| l.kind != LineKind::SpeedBump)
        .map(|l| l.line.clone())
        .collect();
    let has_unstructured = raw_lanes.iter().any(|l| l.connector == Some(true));
    let mut lane_of = HashMap::with_capacity(raw_lanes.len());
    for l in &mut raw_lanes {
        let width = l
            .polygon
            .as_ref()
            .and_then(|p| width_from_polygon(&l.baseline, p))
            .or(l.width_field)
            .unwrap_or_else(|| infer_width(&l.baseline, &boundaries));
        let connector = match l.connector {
            Some(c) => c,
            None if has_unstructured => false,
            None if nuscenes => l.polygon.is_none(),
            None => is_turning_connector(&l.baseline),
        };
        l.connector = Some(connector);
        lane_of.insert(l.key.clone(), data.lanes.len() as u32);
        let kind = if connector {
            LaneKind::Connector
        } else {
            LaneKind::Lane
        };
        data.lanes
            .push(Lane::offset(kind, l.baseline.clone(), width, l.speed_limit));
    }

    // Connectivity.
    let has_topology = raw_lanes
        .iter()
        .any(|l| l.exits.is_some() || l.entries.is_some());
    if has_topology {
        let mut edges = Vec::new();
        for (i, l) in raw_lanes.iter().enumerate() {
            for (list, forward) in [(&l.exits, true), (&l.entries, false)] {
                for other in list.iter().flatten() {
                    match lane_of.get(other) {
                        Some(&j) if j as usize != i => edges.push(if forward {
                            (i as u32, j)
                        } else {
                            (j, i as u32)
                        }),
                        Some(_) => {}
                        None => count(dropped, "lane connections to lanes not in the map"),
                    }
                }
            }
        }
        edges.sort_unstable();
        edges.dedup();
        for (a, b) in edges {
            data.lanes[a as usize].successors.push(b);
            data.lanes[b as usize].predecessors.push(a);
        }
    } else {
        infer_successors(&mut data);
    }
    if !has_unstructured && !nuscenes {
        // connectors by the WOMD importer's geometric rule: their straight crossings too
        mark_straight_crossings(&mut data);
    }

    // Roadblocks: lanes through their neighbours, then connectors by where they lead.
    let given_neighbors = raw_lanes.iter().any(|l| !l.neighbors.is_empty());
    let mut pairs: Vec<(u32, u32)> = Vec::new();
    if given_neighbors {
        for (i, l) in raw_lanes.iter().enumerate() {
            for other in &l.neighbors {
                // pairs of a lane and a connector are dropped by `group_roadblocks`
                match lane_of.get(other) {
                    Some(&j) => pairs.push((i as u32, j)),
                    None => count(dropped, "lane neighbours not in the map"),
                }
            }
        }
    } else {
        infer_neighbors(&mut data);
        for (i, l) in data.lanes.iter().enumerate() {
            for j in [l.left_neighbor, l.right_neighbor].into_iter().flatten() {
                if data.lanes[j as usize].kind == LaneKind::Lane && l.kind == LaneKind::Lane {
                    pairs.push((i as u32, j));
                }
            }
        }
    }
    group_roadblocks(&mut data, &pairs);
    add_intersections(&mut data);

    // Stop signs, road surface, lane areas.
    for p in stop_signs {
        add_stop_line(&mut data, p);
    }
    let mut holes = 0;
    for (i, r) in rings.iter().enumerate() {
        let inside_other = rings
            .iter()
            .enumerate()
            .any(|(j, o)| j != i && o.area().abs() > r.area().abs() && o.contains(r.vertices[0]));
        if inside_other {
            holes += 1;
        } else {
            data.drivable.push(DrivableArea {
                kind: AreaKind::Road,
                polygon: r.clone(),
            });
        }
    }
    if holes > 0 {
        *dropped
            .entry("road-surface holes (islands; drawn, not drivable)".into())
            .or_default() += holes;
    }
    add_lane_areas(&mut data);
    Ok(BuiltMap { data, lane_of })
}
