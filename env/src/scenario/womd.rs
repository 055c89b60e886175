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
    add_intersections, add_lane_areas, add_stop_line, dedup, ego_log, future_frames,
    group_roadblocks, infer_successors, infer_width, is_turning_connector, mark_straight_crossings,
    neighbor_pairs, route_of, LoggedTrack,
};
use super::{
    AgentKind, AgentState, AgentTrack, LightState, Metadata, Scenario, TrafficLightTrack,
    SCENARIO_FORMAT,
};
use crate::geometry::{Point, Polygon, Polyline};
use crate::map::{
    AreaKind, DrivableArea, Lane, LaneKind, LineKind, Map, MapData, MapLine, TrafficLight,
};
use serde_json::Value;
use std::path::{Path, PathBuf};
use thiserror::Error;

mod lights;
mod map;
mod objects;

use lights::traffic_light_tracks;
use map::build_map;
use objects::parse_object;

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
