//! Importer for real logged driving in the GPUDrive / Waymo Open Motion JSON layout.
//!
//! Layout read: `objects[]` (`position[T]{x,y,z}`, `velocity[T]{x,y}`, `heading[T]` in
//! radians, `valid[T]`, `width`, `length`, `height`, `type` vehicle / pedestrian / cyclist
//! (`other` becomes a static object), `id`), `roads[]` (`geometry[{x,y,z}]`, `type` lane /
//! road_line / road_edge / stop_sign / crosswalk / speed_bump / driveway), `tl_states`
//! (lane id -> `{"state": [T]}`, Waymo signal names or codes; often empty) and
//! `metadata.sdc_track_index`. Invalid samples hold -10000. WOMD logs are 9.1 s at 10 Hz
//! with the current frame at index 10, so imported scenarios have 10 history frames and
//! 77 iterations: the last 0.4 s of log stay beyond the last iteration, so that its
//! log-replay plan still reaches the iLQR tracker's third pose (as ScenarioNet imports do).
//!
//! The file has no lane connectivity, widths, intersections or speed limits; gapsim infers
//! what it needs and approximates the rest (see `docs/womd-import.md`):
//! - successors: a lane's end within 1.5 m of another's start with headings within 45 deg;
//! - neighbours: the adjacent lanes of the lane's roadblock (the file has no neighbour ids);
//! - widths: twice the distance to the nearest road line / edge on each side, sampled along
//!   the lane (clamped to 2.5-5.5 m; 3.7 m when nothing bounds it);
//! - connectors: lanes shorter than 50 m whose heading turns by more than 30 deg, or that
//!   connect lanes of different headings (turns at intersections);
//! - roadblocks: ordinary lanes that run side by side share one, ordered left to right:
//!   of the points every 2 m along the shorter lane, 60% lie beside the other lane (heading
//!   within 15 deg, about a lane width away: 0.7 times the narrower lane's width to 1.3
//!   times the wider's, within 1.5-5 m) and all on one side of it; lanes one after the
//!   other are never grouped. Connectors leading from the same roadblocks into the same
//!   roadblocks share an intersection roadblock;
//! - drivable area: the lanes' areas plus the driveway polygons;
//! - stop signs: a stop line across the nearest lane end;
//! - the ego's rear axle: the SDC box centre moved back by the Pacifica's 1.461 m; yaw rate,
//!   acceleration and steering angle by finite differences of the log.

use super::import::{
    add_stop_line, dedup, ego_log, future_frames, group_roadblocks, infer_successors, infer_width,
    neighbor_pairs, route_of, LoggedTrack,
};
use super::{
    AgentKind, AgentState, AgentTrack, LightState, Metadata, Scenario, TrafficLightTrack,
    SCENARIO_FORMAT,
};
use crate::geometry::{wrap_angle, Point, Polygon, Polyline};
use crate::map::{
    AreaKind, DrivableArea, Lane, LaneKind, LineKind, Map, MapData, MapLine, TrafficLight,
};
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
    let future = future_frames();
    if first > CURRENT_FRAME || last <= CURRENT_FRAME + future {
        return Err(r.err(
            format!("objects[{sdc}].valid"),
            format!(
                "the SDC (ego) must be valid at the current frame {CURRENT_FRAME} and more than {future} frames after it (valid frames {first}..={last})"
            ),
        ));
    }
    let range = first..last + 1;
    let ego = ego_log(
        &LoggedTrack {
            pos: &ego_track.pos,
            vel: &ego_track.vel,
            heading: &ego_track.heading,
            valid: &ego_track.valid,
        },
        range.clone(),
    );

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
    let iterations = ego.len() - history_frames - future;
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
    scenario.scenario_type = super::tag::classify(&scenario);
    Ok(scenario)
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

/// Successors from the geometry; short turning lanes become connectors; roadblocks of the
/// lanes that run side by side (the file gives no neighbours) and of the connectors between
/// the same roadblocks, whose adjacent lanes become neighbours.
fn connect_lanes(d: &mut MapData) {
    infer_successors(d);
    // Connectors: short turning lanes.
    for lane in &mut d.lanes {
        let b = &lane.baseline;
        let turn = wrap_angle(b.heading_at(b.length()) - b.heading_at(0.0));
        if b.length() < 50.0 && turn.abs() > 30f64.to_radians() {
            lane.kind = LaneKind::Connector;
        }
    }
    let pairs = neighbor_pairs(d);
    group_roadblocks(d, &pairs);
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
