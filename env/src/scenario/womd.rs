//! Importer for real logged driving in the GPUDrive / Waymo Open Motion JSON layout.
//!
//! Layout read: `objects[]` (`position[T]{x,y,z}`, `velocity[T]{x,y}`, `heading[T]` in
//! radians, `valid[T]`, `width`, `length`, `height`, `type` vehicle / pedestrian / cyclist
//! (`other` becomes a static object), `id`), `roads[]` (`geometry[{x,y,z}]`, `type` lane /
//! road_line / road_edge / stop_sign / crosswalk / speed_bump / driveway), `tl_states`
//! (lane id -> `{"state": [T]}`, Waymo signal names or codes; often empty) and
//! `metadata.sdc_track_index`. Invalid samples hold -10000. WOMD logs are 9.1 s at 10 Hz
//! with the current frame at index 10, so imported scenarios have 10 history frames and
//! 80 iterations.
//!
//! The file has no lane connectivity, widths, intersections or speed limits; gapsim infers
//! what it needs and approximates the rest (see `docs/womd-import.md`):
//! - successors: a lane's end within 1.5 m of another's start with headings within 45 deg;
//! - neighbours: a lane whose baseline runs 2.5-5 m to the side with a heading within 20 deg;
//! - widths: twice the distance to the nearest road line / edge on each side, sampled along
//!   the lane (clamped to 2.5-5.5 m; 3.7 m when nothing bounds it);
//! - connectors: lanes shorter than 50 m whose heading turns by more than 30 deg, or that
//!   connect lanes of different headings (turns at intersections);
//! - roadblocks: one per lane (parallel grouping is not recovered);
//! - drivable area: the lanes' areas plus the driveway polygons;
//! - stop signs: a stop line across the nearest lane end;
//! - the ego's rear axle: the SDC box centre moved back by the Pacifica's 1.461 m; yaw rate,
//!   acceleration and steering angle by finite differences of the log.

use super::{
    AgentKind, AgentState, AgentTrack, LightState, Metadata, Scenario, TrafficLightTrack,
    SCENARIO_FORMAT,
};
use crate::geometry::{wrap_angle, Point, Polygon, Polyline};
use crate::map::{
    AreaKind, DrivableArea, Lane, LaneKind, LineKind, Map, MapData, MapLine, Roadblock,
    RoadblockKind, StopLine, TrafficLight,
};
use crate::state::EgoState;
use crate::vehicle::VehicleParameters;
use serde_json::Value;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// Value marking an invalid sample.
const INVALID: f64 = -10000.0;
/// WOMD's current frame.
const CURRENT_FRAME: usize = 10;
/// Version of this importer, recorded in the scenario metadata.
pub const IMPORTER_VERSION: &str = "womd-import/1";

/// Why a WOMD file could not be imported.
#[derive(Debug, Error)]
pub enum ImportError {
    /// The file could not be read.
    #[error("{path}: cannot read: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file is not JSON.
    #[error("{path}: not valid JSON: {message}")]
    Json {
        /// The file.
        path: PathBuf,
        /// serde's message.
        message: String,
    },
    /// A field is missing or has the wrong shape.
    #[error("{path}: field `{field}`: {problem}")]
    Field {
        /// The file.
        path: PathBuf,
        /// Dotted field path.
        field: String,
        /// What is wrong.
        problem: String,
    },
}

struct Reader<'a> {
    path: &'a Path,
}

impl Reader<'_> {
    fn err(&self, field: impl Into<String>, problem: impl Into<String>) -> ImportError {
        ImportError::Field {
            path: self.path.to_owned(),
            field: field.into(),
            problem: problem.into(),
        }
    }

    fn get<'v>(&self, v: &'v Value, parent: &str, key: &str) -> Result<&'v Value, ImportError> {
        v.get(key)
            .ok_or_else(|| self.err(join(parent, key), "missing"))
    }

    fn array<'v>(
        &self,
        v: &'v Value,
        parent: &str,
        key: &str,
    ) -> Result<&'v Vec<Value>, ImportError> {
        self.get(v, parent, key)?
            .as_array()
            .ok_or_else(|| self.err(join(parent, key), "expected an array"))
    }

    fn num(&self, v: &Value, field: &str) -> Result<f64, ImportError> {
        let x = v
            .as_f64()
            .ok_or_else(|| self.err(field, "expected a number"))?;
        if x.is_finite() {
            Ok(x)
        } else {
            Err(self.err(field, "expected a finite number"))
        }
    }

    fn num_at(&self, v: &Value, parent: &str, key: &str) -> Result<f64, ImportError> {
        let f = join(parent, key);
        self.num(self.get(v, parent, key)?, &f)
    }

    fn xy(&self, v: &Value, field: &str) -> Result<Point, ImportError> {
        let x = self.num(
            v.get("x")
                .ok_or_else(|| self.err(format!("{field}.x"), "missing"))?,
            &format!("{field}.x"),
        )?;
        let y = self.num(
            v.get("y")
                .ok_or_else(|| self.err(format!("{field}.y"), "missing"))?,
            &format!("{field}.y"),
        )?;
        Ok([x, y])
    }
}

fn join(parent: &str, key: &str) -> String {
    if parent.is_empty() {
        key.to_owned()
    } else {
        format!("{parent}.{key}")
    }
}

fn is_invalid(p: Point) -> bool {
    p[0] == INVALID || p[1] == INVALID
}

/// One object's parsed log.
struct Track {
    kind: AgentKind,
    id: u64,
    size: [f64; 3],
    pos: Vec<Point>,
    vel: Vec<Point>,
    heading: Vec<f64>,
    valid: Vec<bool>,
}

fn parse_object(
    r: &Reader,
    o: &Value,
    i: usize,
    frames: Option<usize>,
) -> Result<Track, ImportError> {
    let f = format!("objects[{i}]");
    let pos: Vec<Point> = r
        .array(o, &f, "position")?
        .iter()
        .enumerate()
        .map(|(k, v)| r.xy(v, &format!("{f}.position[{k}]")))
        .collect::<Result<_, _>>()?;
    let n = pos.len();
    if n == 0 {
        return Err(r.err(format!("{f}.position"), "is empty"));
    }
    if let Some(t) = frames {
        if n != t {
            return Err(r.err(
                format!("{f}.position"),
                format!("has {n} entries, objects[0].position has {t}"),
            ));
        }
    }
    let vel: Vec<Point> = r
        .array(o, &f, "velocity")?
        .iter()
        .enumerate()
        .map(|(k, v)| r.xy(v, &format!("{f}.velocity[{k}]")))
        .collect::<Result<_, _>>()?;
    let heading: Vec<f64> = r
        .array(o, &f, "heading")?
        .iter()
        .enumerate()
        .map(|(k, v)| r.num(v, &format!("{f}.heading[{k}]")))
        .collect::<Result<_, _>>()?;
    let valid: Vec<bool> = r
        .array(o, &f, "valid")?
        .iter()
        .enumerate()
        .map(|(k, v)| {
            v.as_bool()
                .ok_or_else(|| r.err(format!("{f}.valid[{k}]"), "expected true or false"))
        })
        .collect::<Result<_, _>>()?;
    for (name, len) in [
        ("velocity", vel.len()),
        ("heading", heading.len()),
        ("valid", valid.len()),
    ] {
        if len != n {
            return Err(r.err(
                format!("{f}.{name}"),
                format!("has {len} entries, {f}.position has {n}"),
            ));
        }
    }
    let kind_name = r
        .get(o, &f, "type")?
        .as_str()
        .ok_or_else(|| r.err(format!("{f}.type"), "expected a string"))?;
    let kind = match kind_name {
        "vehicle" => AgentKind::Vehicle,
        "pedestrian" => AgentKind::Pedestrian,
        "cyclist" | "bicycle" => AgentKind::Bicycle,
        "other" | "unset" => AgentKind::StaticObject,
        other => {
            return Err(r.err(
                format!("{f}.type"),
                format!("unknown type \"{other}\": expected vehicle, pedestrian, cyclist or other"),
            ))
        }
    };
    let id = r
        .get(o, &f, "id")?
        .as_u64()
        .ok_or_else(|| r.err(format!("{f}.id"), "expected a non-negative integer"))?;
    let size = [
        r.num_at(o, &f, "length")?,
        r.num_at(o, &f, "width")?,
        r.num_at(o, &f, "height")?,
    ];
    if !(size[0] > 0.0 && size[1] > 0.0) {
        return Err(r.err(format!("{f}.length"), "length and width must be positive"));
    }
    let valid = valid
        .iter()
        .zip(&pos)
        .map(|(&v, &p)| v && !is_invalid(p))
        .collect();
    Ok(Track {
        kind,
        id,
        size,
        pos,
        vel,
        heading,
        valid,
    })
}

/// Reads a WOMD (GPUDrive JSON) file into a gapsim scenario; the SDC becomes the ego.
pub fn import_womd(path: &Path) -> Result<Scenario, ImportError> {
    let text = std::fs::read_to_string(path).map_err(|source| ImportError::Io {
        path: path.to_owned(),
        source,
    })?;
    let root: Value = serde_json::from_str(&text).map_err(|e| ImportError::Json {
        path: path.to_owned(),
        message: e.to_string(),
    })?;
    let r = Reader { path };
    let objects = r.array(&root, "", "objects")?;
    if objects.is_empty() {
        return Err(r.err("objects", "is empty"));
    }
    let meta = r.get(&root, "", "metadata")?;
    let sdc = r
        .get(meta, "metadata", "sdc_track_index")?
        .as_u64()
        .ok_or_else(|| {
            r.err(
                "metadata.sdc_track_index",
                "expected a non-negative integer",
            )
        })? as usize;
    if sdc >= objects.len() {
        return Err(r.err(
            "metadata.sdc_track_index",
            format!("is {sdc}, but there are {} objects", objects.len()),
        ));
    }
    let mut tracks = Vec::with_capacity(objects.len());
    let mut frames = None;
    for (i, o) in objects.iter().enumerate() {
        let t = parse_object(&r, o, i, frames)?;
        frames = Some(t.pos.len());
        tracks.push(t);
    }
    let frames = frames.unwrap_or(0);
    let ego_track = &tracks[sdc];
    let first = ego_track.valid.iter().position(|&v| v);
    let last = ego_track.valid.iter().rposition(|&v| v);
    let (first, last) = match (first, last) {
        (Some(a), Some(b)) => (a, b),
        _ => {
            return Err(r.err(
                format!("objects[{sdc}].valid"),
                "the SDC (ego) is invalid in every frame",
            ))
        }
    };
    if first > CURRENT_FRAME || last <= CURRENT_FRAME {
        return Err(r.err(
            format!("objects[{sdc}].valid"),
            format!(
                "the SDC (ego) must be valid at the current frame {CURRENT_FRAME} and after it (valid frames {first}..={last})"
            ),
        ));
    }
    let range = first..last + 1;
    let ego = ego_log(ego_track, range.clone());

    let (mut map_data, lane_ids) = build_map(&r, &root)?;
    let traffic_lights =
        traffic_light_tracks(&r, &root, &mut map_data, &lane_ids, frames, range.clone())?;
    let map = Map::new(map_data).map_err(|e| r.err("roads", e.to_string()))?;
    let agents = tracks
        .iter()
        .enumerate()
        .filter(|(i, _)| *i != sdc)
        .map(|(_, t)| AgentTrack {
            id: t.id,
            kind: t.kind,
            length: t.size[0],
            width: t.size[1],
            height: t.size[2],
            states: range
                .clone()
                .map(|k| AgentState {
                    x: t.pos[k][0],
                    y: t.pos[k][1],
                    heading: t.heading[k],
                    vx: t.vel[k][0],
                    vy: t.vel[k][1],
                    valid: t.valid[k],
                })
                .collect(),
        })
        .filter(|a| a.states.iter().any(|s| s.valid))
        .collect();
    let route = route_of(&map, &ego);
    let history_frames = CURRENT_FRAME - first;
    let iterations = ego.len() - 1 - history_frames;
    let name = root
        .get("scenario_id")
        .and_then(Value::as_str)
        .map(|s| format!("womd_{s}"))
        .unwrap_or_else(|| {
            format!(
                "womd_{}",
                path.file_stem()
                    .map(|s| s.to_string_lossy())
                    .unwrap_or_default()
            )
        });
    let scenario = Scenario {
        format: SCENARIO_FORMAT.to_owned(),
        name,
        scenario_type: None,
        dt_us: 100_000,
        history_frames,
        iterations,
        map,
        ego,
        ego_size: [ego_track.size[0], ego_track.size[1]],
        agents,
        traffic_lights,
        route,
        metadata: Metadata {
            source: "womd".into(),
            version: IMPORTER_VERSION.into(),
            seed: None,
            origin: root
                .get("name")
                .and_then(Value::as_str)
                .map(str::to_owned)
                .or_else(|| Some(path.display().to_string())),
        },
    };
    scenario
        .validate()
        .map_err(|m| r.err("objects", format!("imported scenario is inconsistent: {m}")))?;
    let mut scenario = scenario;
    scenario.scenario_type = super::generate::tag::classify(&scenario);
    Ok(scenario)
}

/// The ego log at the rear axle over `range`, interior invalid frames interpolated.
fn ego_log(t: &Track, range: std::ops::Range<usize>) -> Vec<EgoState> {
    let d = VehicleParameters::pacifica().rear_axle_to_center;
    let wheel_base = VehicleParameters::pacifica().wheel_base;
    // Fill interior gaps by linear interpolation between valid neighbours.
    let mut pos = t.pos.clone();
    let mut vel = t.vel.clone();
    let mut heading = t.heading.clone();
    let mut last_valid = range.start;
    for k in range.clone() {
        if t.valid[k] {
            let gap = k - last_valid;
            if gap > 1 {
                for j in last_valid + 1..k {
                    let u = (j - last_valid) as f64 / gap as f64;
                    for c in 0..2 {
                        pos[j][c] = pos[last_valid][c] + u * (pos[k][c] - pos[last_valid][c]);
                        vel[j][c] = vel[last_valid][c] + u * (vel[k][c] - vel[last_valid][c]);
                    }
                    heading[j] =
                        heading[last_valid] + u * wrap_angle(heading[k] - heading[last_valid]);
                }
            }
            last_valid = k;
        }
    }
    let idx: Vec<usize> = range.collect();
    let n = idx.len();
    let dt = 0.1;
    let yaw_rate: Vec<f64> = (0..n)
        .map(|i| {
            let (a, b) = (idx[i.saturating_sub(1)], idx[(i + 1).min(n - 1)]);
            let span = (b - a) as f64 * dt;
            if span > 0.0 {
                wrap_angle(heading[b] - heading[a]) / span
            } else {
                0.0
            }
        })
        .collect();
    let mut states: Vec<EgoState> = (0..n)
        .map(|i| {
            let k = idx[i];
            let h = wrap_angle(heading[k]);
            let (s, c) = h.sin_cos();
            let (gvx, gvy) = (vel[k][0], vel[k][1]);
            let vx = c * gvx + s * gvy;
            let vy_center = -s * gvx + c * gvy;
            let w = yaw_rate[i];
            let steering = if vx.abs() > 0.2 {
                (wheel_base * w / vx)
                    .atan()
                    .clamp(-std::f64::consts::FRAC_PI_3, std::f64::consts::FRAC_PI_3)
            } else {
                0.0
            };
            EgoState {
                time_us: i as i64 * 100_000,
                x: pos[k][0] - d * c,
                y: pos[k][1] - d * s,
                heading: h,
                vx,
                vy: vy_center - d * w,
                steering_angle: steering,
                yaw_rate: w,
                ..Default::default()
            }
        })
        .collect();
    for i in 0..n {
        let (a, b) = (i.saturating_sub(1), (i + 1).min(n - 1));
        let span = (b - a) as f64 * dt;
        if span > 0.0 {
            states[i].ax = (states[b].vx - states[a].vx) / span;
            states[i].yaw_accel = (states[b].yaw_rate - states[a].yaw_rate) / span;
        }
    }
    states
}

/// Road geometry of one `roads[]` entry.
struct Road {
    kind: String,
    id: i64,
    points: Vec<Point>,
}

/// The map's tables and the WOMD lane id of each gapsim lane.
fn build_map(r: &Reader, root: &Value) -> Result<(MapData, Vec<i64>), ImportError> {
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
        let (left, right) = offset_sides(&baseline, width / 2.0);
        let id = data.lanes.len() as u32;
        data.roadblocks.push(Roadblock {
            kind: RoadblockKind::Road,
            lanes: vec![id],
            successors: vec![],
            predecessors: vec![],
        });
        data.lanes.push(Lane {
            kind: LaneKind::Lane,
            roadblock: id,
            baseline,
            left,
            right,
            width,
            speed_limit: None,
            successors: vec![],
            predecessors: vec![],
            left_neighbor: None,
            right_neighbor: None,
            intersection: None,
            traffic_light: None,
            stop_line: None,
        });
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
    for l in &data.lanes {
        data.drivable.push(DrivableArea {
            kind: match l.kind {
                LaneKind::Lane => AreaKind::Lane,
                LaneKind::Connector => AreaKind::Connector,
            },
            polygon: l.polygon(),
        });
    }
    Ok((data, lane_ids))
}

fn dedup(points: &[Point]) -> Vec<Point> {
    let mut out: Vec<Point> = Vec::with_capacity(points.len());
    for &p in points {
        if out
            .last()
            .is_none_or(|q| (p[0] - q[0]).hypot(p[1] - q[1]) > 1e-3)
        {
            out.push(p);
        }
    }
    out
}

/// Lane width from the nearest road lines / edges on each side, sampled along the lane.
fn infer_width(baseline: &Polyline, boundaries: &[Polyline]) -> f64 {
    let mut halves = Vec::new();
    let len = baseline.length();
    let samples = ((len / 5.0).ceil() as usize).clamp(2, 20);
    for i in 0..samples {
        let s = len * (i as f64 + 0.5) / samples as f64;
        let p = baseline.point_at(s);
        let h = baseline.heading_at(s);
        let (mut left, mut right) = (f64::INFINITY, f64::INFINITY);
        for b in boundaries {
            let bb = b.bounds();
            if p[0] < bb[0] - 4.0 || p[0] > bb[2] + 4.0 || p[1] < bb[1] - 4.0 || p[1] > bb[3] + 4.0
            {
                continue;
            }
            let pr = b.project(p);
            if pr.distance > 4.0
                || wrap_angle(pr.heading - h)
                    .abs()
                    .min(std::f64::consts::PI - wrap_angle(pr.heading - h).abs())
                    > 0.5
            {
                continue;
            }
            // side of the boundary point relative to the lane direction
            let q = b.point_at(pr.s);
            let side = -(q[0] - p[0]) * h.sin() + (q[1] - p[1]) * h.cos();
            if side >= 0.0 {
                left = left.min(pr.distance);
            } else {
                right = right.min(pr.distance);
            }
        }
        for d in [left, right] {
            if d.is_finite() && d > 0.8 {
                halves.push(d);
            }
        }
    }
    if halves.is_empty() {
        return 3.7;
    }
    halves.sort_by(f64::total_cmp);
    (2.0 * halves[halves.len() / 2]).clamp(2.5, 5.5)
}

/// Left and right boundaries at `half` metres from the baseline.
fn offset_sides(baseline: &Polyline, half: f64) -> (Polyline, Polyline) {
    let pts = baseline.points();
    let n = pts.len();
    let mut left = Vec::with_capacity(n);
    let mut right = Vec::with_capacity(n);
    for i in 0..n {
        let (a, b) = (pts[i.saturating_sub(1)], pts[(i + 1).min(n - 1)]);
        let h = (b[1] - a[1]).atan2(b[0] - a[0]);
        let (s, c) = h.sin_cos();
        left.push([pts[i][0] - half * s, pts[i][1] + half * c]);
        right.push([pts[i][0] + half * s, pts[i][1] - half * c]);
    }
    (Polyline::new(left), Polyline::new(right))
}

/// Start and end of a lane baseline.
struct Ends {
    start: Point,
    start_heading: f64,
    end: Point,
    end_heading: f64,
    length: f64,
}

/// Nearest candidate so far: (lane, distance).
type Nearest = Option<(u32, f64)>;

fn connect_lanes(d: &mut MapData) {
    let n = d.lanes.len();
    let ends: Vec<Ends> = d
        .lanes
        .iter()
        .map(|l| {
            let b = &l.baseline;
            Ends {
                start: b.point_at(0.0),
                start_heading: b.heading_at(0.0),
                end: b.point_at(b.length()),
                end_heading: b.heading_at(b.length()),
                length: b.length(),
            }
        })
        .collect();
    for (i, a) in ends.iter().enumerate() {
        for (j, b) in ends.iter().enumerate() {
            let gap = (a.end[0] - b.start[0]).hypot(a.end[1] - b.start[1]);
            if i != j
                && gap < 1.5
                && wrap_angle(a.end_heading - b.start_heading).abs() < std::f64::consts::FRAC_PI_4
            {
                d.lanes[i].successors.push(j as u32);
                d.lanes[j].predecessors.push(i as u32);
            }
        }
    }
    // Connectors: short turning lanes.
    for (i, e) in ends.iter().enumerate() {
        if e.length < 50.0 && wrap_angle(e.end_heading - e.start_heading).abs() > 30f64.to_radians()
        {
            d.lanes[i].kind = LaneKind::Connector;
            d.roadblocks[i].kind = RoadblockKind::Intersection;
        }
    }
    // Neighbours: parallel baselines 2.5-5 m to the side at the lane's midpoint.
    for i in 0..n {
        let b = &d.lanes[i].baseline;
        let mid = b.point_at(b.length() / 2.0);
        let h = b.heading_at(b.length() / 2.0);
        let (mut best_l, mut best_r): (Nearest, Nearest) = (None, None);
        for j in 0..n {
            if i == j {
                continue;
            }
            let pr = d.lanes[j].baseline.project(mid);
            if !(2.5..=5.0).contains(&pr.distance)
                || wrap_angle(pr.heading - h).abs() > 20f64.to_radians()
            {
                continue;
            }
            // pr.lateral is the offset of `mid` from lane j; j is to the left when mid is to its right.
            let slot = if pr.lateral < 0.0 {
                &mut best_l
            } else {
                &mut best_r
            };
            if slot.is_none_or(|(_, dist)| pr.distance < dist) {
                *slot = Some((j as u32, pr.distance));
            }
        }
        d.lanes[i].left_neighbor = best_l.map(|x| x.0);
        d.lanes[i].right_neighbor = best_r.map(|x| x.0);
    }
    for i in 0..n {
        let succ: Vec<u32> = d.lanes[i].successors.clone();
        let pred: Vec<u32> = d.lanes[i].predecessors.clone();
        d.roadblocks[i].successors = succ;
        d.roadblocks[i].predecessors = pred;
    }
}

fn add_stop_line(d: &mut MapData, p: Point) {
    // Nearest lane end within 10 m.
    let best = d
        .lanes
        .iter()
        .enumerate()
        .map(|(i, l)| {
            let e = l.baseline.point_at(l.baseline.length());
            (i, (e[0] - p[0]).hypot(e[1] - p[1]))
        })
        .filter(|&(_, dist)| dist < 10.0)
        .min_by(|a, b| a.1.total_cmp(&b.1));
    if let Some((i, _)) = best {
        let l = &d.lanes[i];
        let s = l.baseline.length();
        let e = l.baseline.point_at(s);
        let h = l.baseline.heading_at(s);
        let (sn, cs) = h.sin_cos();
        let half = l.width / 2.0;
        let depth = 0.3;
        let corner = |a: f64, b: f64| [e[0] + a * cs - b * sn, e[1] + a * sn + b * cs];
        let polygon = Polygon::new(vec![
            corner(0.0, half),
            corner(-depth, half),
            corner(-depth, -half),
            corner(0.0, -half),
        ]);
        let id = d.stop_lines.len() as u32;
        d.stop_lines.push(StopLine {
            polygon,
            lane: i as u32,
        });
        d.lanes[i].stop_line = Some(id);
    }
}

fn light_state(v: &Value) -> LightState {
    match v {
        Value::String(s) => {
            let s = s.to_ascii_uppercase();
            if s.contains("STOP") || s.contains("RED") {
                LightState::Red
            } else if s.contains("CAUTION") || s.contains("YELLOW") {
                LightState::Yellow
            } else if s.contains("GO") || s.contains("GREEN") {
                LightState::Green
            } else {
                LightState::Unknown
            }
        }
        Value::Number(n) => match n.as_i64() {
            Some(1) | Some(4) | Some(7) => LightState::Red,
            Some(2) | Some(5) | Some(8) => LightState::Yellow,
            Some(3) | Some(6) => LightState::Green,
            _ => LightState::Unknown,
        },
        _ => LightState::Unknown,
    }
}

/// Traffic-light tracks from `tl_states` (lane id -> `{"state": [T]}`): each controlled lane
/// gets a light of its own, placed at the lane's end. Lanes not in the map are skipped.
fn traffic_light_tracks(
    r: &Reader,
    root: &Value,
    data: &mut MapData,
    lane_ids: &[i64],
    frames: usize,
    range: std::ops::Range<usize>,
) -> Result<Vec<TrafficLightTrack>, ImportError> {
    let tl = match root.get("tl_states") {
        None | Some(Value::Null) => return Ok(vec![]),
        Some(Value::Array(a)) if a.is_empty() => return Ok(vec![]),
        Some(Value::Object(o)) => o,
        Some(_) => return Err(r.err("tl_states", "expected an object keyed by lane id")),
    };
    let mut tracks = Vec::new();
    let mut keys: Vec<&String> = tl.keys().collect();
    keys.sort();
    for key in keys {
        let f = format!("tl_states.{key}");
        let states = r.array(&tl[key], &f, "state")?;
        if states.len() != frames {
            return Err(r.err(
                format!("{f}.state"),
                format!("has {} entries, the logs have {frames}", states.len()),
            ));
        }
        let lane_id: i64 = key
            .parse()
            .map_err(|_| r.err(&f, "key must be a lane id"))?;
        let Some(lane) = lane_ids.iter().position(|&id| id == lane_id) else {
            continue;
        };
        let light = data.traffic_lights.len() as u32;
        let b = &data.lanes[lane].baseline;
        data.traffic_lights.push(TrafficLight {
            connectors: vec![lane as u32],
            position: b.point_at(b.length()),
        });
        data.lanes[lane].traffic_light = Some(light);
        tracks.push(TrafficLightTrack {
            light,
            states: range.clone().map(|k| light_state(&states[k])).collect(),
        });
    }
    Ok(tracks)
}

/// The chain of roadblocks the ego log passes through. Per frame the ego keeps its lane
/// while it stays within 3 m of it with a matching heading, else moves to a successor of it,
/// else to the nearest lane with a matching heading; consecutive repeats are merged.
fn route_of(map: &Map, ego: &[EgoState]) -> Vec<u32> {
    let matches = |lane: u32, s: &EgoState| {
        let pr = map.lane(lane).baseline.project([s.x, s.y]);
        pr.distance <= 3.0 && wrap_angle(pr.heading - s.heading).abs() < std::f64::consts::FRAC_PI_4
    };
    let mut lanes: Vec<u32> = Vec::new();
    let mut current: Option<u32> = None;
    for s in ego {
        if current.is_some_and(|l| matches(l, s)) {
            continue;
        }
        let next = current
            .and_then(|l| {
                map.lane(l)
                    .successors
                    .iter()
                    .copied()
                    .find(|&n| matches(n, s))
            })
            .or_else(|| {
                map.lanes_near([s.x, s.y], 3.0)
                    .filter(|&l| matches(l, s))
                    .min_by(|&a, &b| {
                        let da = map.lane(a).baseline.project([s.x, s.y]).distance;
                        let db = map.lane(b).baseline.project([s.x, s.y]).distance;
                        da.total_cmp(&db)
                    })
            });
        if let Some(l) = next {
            current = Some(l);
            lanes.push(l);
        }
    }
    let mut route: Vec<u32> = Vec::new();
    for l in lanes {
        let rb = map.lane(l).roadblock;
        if route.last() != Some(&rb) {
            route.push(rb);
        }
    }
    route
}
