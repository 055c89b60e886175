//! A `ScenarioDescription` as a gapsim [`Scenario`]: tracks, timing, ego, agents, lights.
//!
//! - Time: `metadata.ts` gives each step's time; logs at 10 Hz (steps 0.1 s +- 0.01 s, Waymo's
//!   jitter included) are taken step for step, others are resampled to 10 Hz by linear
//!   interpolation (headings on the shortest arc, a frame valid when both neighbouring
//!   samples are, lights from the nearer sample).
//! - Frame: everything is shifted by the SDC's first valid position (as MetaDrive does);
//!   the offset is recorded in the metadata's origin.
//! - Ego: the SDC's box centre moved back to the Pacifica's rear axle over its valid span
//!   (interior gaps interpolated); a box wider than long (the nuScenes converter writes the
//!   ego's size swapped) is turned.
//! - History: `metadata.current_time_index` when the file gives one after the first frame
//!   (Waymo's "now"), else nuPlan's 2 s (21 frames) or what the log allows; the scenario
//!   ends 0.4 s before the SDC's last valid frame, so that the last plan still reaches the
//!   iLQR tracker's third pose (it needs 3 at 0.2 s) and every tracker runs the scenario
//!   to its last iteration.

use super::map::build_map;
use super::pickle::Value;
use super::value::{entries, field_err, get, id, join, number, req, string, table, Table};
use super::{read_pickle, ImportError, Imported, IMPORTER_VERSION};
use crate::geometry::{wrap_angle, Point};
use crate::map::{Map, TrafficLight};
use crate::scenario::generate::HISTORY_FRAMES;
use crate::scenario::import::{ego_log, future_frames, route_of, stop_line_across, LoggedTrack};
use crate::scenario::tag;
use crate::scenario::{
    AgentKind, AgentState, AgentTrack, LightState, Metadata, Scenario, ScenarioType,
    TrafficLightTrack, SCENARIO_FORMAT,
};
use std::collections::BTreeMap;
use std::path::Path;

/// Reads one ScenarioNet scenario file into a gapsim scenario.
pub fn import_file(path: &Path) -> Result<Imported, ImportError> {
    let root = read_pickle(path)?;
    import_value(&root, path)
}

/// For each 10 Hz frame, the source steps around it and the weight of the second.
struct Timeline {
    steps: Vec<(usize, usize, f64)>,
}

impl Timeline {
    fn new(ts: &[f64]) -> Self {
        let at_10hz = ts.windows(2).all(|w| ((w[1] - w[0]) - 0.1).abs() < 0.01);
        if at_10hz {
            return Self {
                steps: (0..ts.len()).map(|i| (i, i, 0.0)).collect(),
            };
        }
        let span = ts[ts.len() - 1] - ts[0];
        let frames = (span / 0.1 + 1e-6).floor() as usize + 1;
        let mut steps = Vec::with_capacity(frames);
        let mut i = 0;
        for k in 0..frames {
            let t = ts[0] + k as f64 * 0.1;
            while i + 1 < ts.len() - 1 && ts[i + 1] <= t {
                i += 1;
            }
            let j = (i + 1).min(ts.len() - 1);
            let u = if j == i {
                0.0
            } else {
                ((t - ts[i]) / (ts[j] - ts[i])).clamp(0.0, 1.0)
            };
            steps.push(if u < 1e-6 {
                (i, i, 0.0)
            } else if u > 1.0 - 1e-6 {
                (j, j, 0.0)
            } else {
                (i, j, u)
            });
        }
        Self { steps }
    }

    fn frames(&self) -> usize {
        self.steps.len()
    }

    fn resampled(&self) -> bool {
        self.steps
            .iter()
            .enumerate()
            .any(|(k, s)| *s != (k, k, 0.0))
    }
}

/// One track as read, per source step.
struct RawTrack {
    key: String,
    kind: AgentKind,
    pos: Vec<Point>,
    vel: Option<Vec<Point>>,
    heading: Vec<f64>,
    valid: Vec<bool>,
    size: [f64; 3],
}

/// One track at 10 Hz in the shifted frame.
struct Track {
    pos: Vec<Point>,
    vel: Vec<Point>,
    heading: Vec<f64>,
    valid: Vec<bool>,
}

fn count(dropped: &mut BTreeMap<String, usize>, what: impl Into<String>, n: usize) {
    if n > 0 {
        *dropped.entry(what.into()).or_default() += n;
    }
}

fn kind_of(t: &str) -> Option<AgentKind> {
    Some(match t {
        "VEHICLE" => AgentKind::Vehicle,
        "PEDESTRIAN" => AgentKind::Pedestrian,
        "CYCLIST" => AgentKind::Bicycle,
        "OTHER" | "TRAFFIC_CONE" | "TRAFFIC_BARRIER" | "TRAFFIC_OBJECT" => AgentKind::StaticObject,
        _ => return None,
    })
}

/// AV2's sizes per type, used when a track has none.
fn default_size(kind: AgentKind) -> [f64; 3] {
    match kind {
        AgentKind::Vehicle => [4.0, 2.0, 1.0],
        AgentKind::Bicycle => [2.0, 0.7, 1.0],
        AgentKind::Pedestrian => [0.5, 0.5, 1.0],
        AgentKind::StaticObject => [1.0, 1.0, 1.0],
    }
}

/// A per-step table of `t` rows with `cols` columns ((T,) and (T, 1) both read as one
/// column).
fn per_step(
    v: &Value,
    path: &Path,
    field: &str,
    t: usize,
    cols: usize,
) -> Result<Table, ImportError> {
    let tab = table(v, path, field)?;
    if tab.rows != t || tab.cols < cols || (cols == 1 && tab.cols != 1) {
        let shape = if cols == 1 {
            format!("({t},) or ({t}, 1)")
        } else {
            format!("({t}, {cols}) or more columns")
        };
        return Err(field_err(
            path,
            field,
            format!("expected shape {shape}, found ({}, {})", tab.rows, tab.cols),
        ));
    }
    Ok(tab)
}

fn parse_track(
    key: &str,
    v: &Value,
    path: &Path,
    t: usize,
    dropped: &mut BTreeMap<String, usize>,
) -> Result<RawTrack, ImportError> {
    let f = format!("tracks.{key}");
    let ty = string(req(v, path, &f, "type")?, path, &join(&f, "type"))?;
    let kind = kind_of(ty).ok_or_else(|| {
        field_err(
            path,
            join(&f, "type"),
            format!("unknown object type \"{ty}\": expected VEHICLE, PEDESTRIAN, CYCLIST, OTHER, TRAFFIC_CONE, TRAFFIC_BARRIER or TRAFFIC_OBJECT"),
        )
    })?;
    let sf = join(&f, "state");
    let state = req(v, path, &f, "state")?;
    let pf = join(&sf, "position");
    let pos_t = per_step(req(state, path, &sf, "position")?, path, &pf, t, 2)?;
    let hf = join(&sf, "heading");
    let head_t = per_step(req(state, path, &sf, "heading")?, path, &hf, t, 1)?;
    let valid: Vec<bool> = match get(state, "valid") {
        Some(x) => {
            let vt = per_step(x, path, &join(&sf, "valid"), t, 1)?;
            vt.data.iter().map(|&x| x != 0.0 && !x.is_nan()).collect()
        }
        None => {
            count(
                dropped,
                "tracks without `valid` (taken as valid throughout)",
                1,
            );
            vec![true; t]
        }
    };
    let mut pos = Vec::with_capacity(t);
    let mut heading = Vec::with_capacity(t);
    for (k, &ok) in valid.iter().enumerate() {
        let p = [pos_t.at(k, 0), pos_t.at(k, 1)];
        let h = head_t.at(k, 0);
        if ok && !(p[0].is_finite() && p[1].is_finite()) {
            return Err(field_err(
                path,
                format!("{pf}[{k}]"),
                "non-finite coordinate at a valid step",
            ));
        }
        if ok && !h.is_finite() {
            return Err(field_err(
                path,
                format!("{hf}[{k}]"),
                "non-finite heading at a valid step",
            ));
        }
        pos.push(p);
        heading.push(h);
    }
    let vel = match get(state, "velocity") {
        Some(x) => {
            let vf = join(&sf, "velocity");
            let vt = per_step(x, path, &vf, t, 2)?;
            let mut out = Vec::with_capacity(t);
            for (k, &ok) in valid.iter().enumerate() {
                let q = [vt.at(k, 0), vt.at(k, 1)];
                if ok && !(q[0].is_finite() && q[1].is_finite()) {
                    return Err(field_err(
                        path,
                        format!("{vf}[{k}]"),
                        "non-finite velocity at a valid step",
                    ));
                }
                out.push(q);
            }
            Some(out)
        }
        None => None,
    };
    let mut size = default_size(kind);
    let mut sized = 0;
    for (c, name) in ["length", "width", "height"].into_iter().enumerate() {
        let Some(x) = get(state, name) else { continue };
        let st = per_step(x, path, &join(&sf, name), t, 1)?;
        let mut vals: Vec<f64> = (0..t)
            .filter(|&k| valid[k])
            .map(|k| st.at(k, 0))
            .filter(|x| x.is_finite() && *x > 0.0)
            .collect();
        if !vals.is_empty() {
            vals.sort_by(f64::total_cmp);
            size[c] = vals[vals.len() / 2];
            sized += 1;
        }
    }
    if sized < 2 {
        count(
            dropped,
            "tracks without a box size (the type's default used)",
            1,
        );
    }
    Ok(RawTrack {
        key: key.to_owned(),
        kind,
        pos,
        vel,
        heading,
        valid,
        size,
    })
}

/// The track at 10 Hz, shifted by `-offset`; velocities from positions when the file has
/// none.
fn resample(r: &RawTrack, tl: &Timeline, offset: Point, dt_src: &[f64]) -> Track {
    let n = tl.frames();
    let mut out = Track {
        pos: Vec::with_capacity(n),
        vel: Vec::with_capacity(n),
        heading: Vec::with_capacity(n),
        valid: Vec::with_capacity(n),
    };
    let vel_at = |i: usize| -> Point {
        match &r.vel {
            Some(v) => v[i],
            None => {
                let (a, b) = (i.saturating_sub(1), (i + 1).min(r.pos.len() - 1));
                let dt = dt_src[b] - dt_src[a];
                if b > a && dt > 0.0 && r.valid[a] && r.valid[b] {
                    [
                        (r.pos[b][0] - r.pos[a][0]) / dt,
                        (r.pos[b][1] - r.pos[a][1]) / dt,
                    ]
                } else {
                    [0.0, 0.0]
                }
            }
        }
    };
    for &(i, j, u) in &tl.steps {
        let valid = r.valid[i] && r.valid[j];
        let (vi, vj) = (vel_at(i), vel_at(j));
        let lerp = |a: f64, b: f64| a + u * (b - a);
        if valid {
            out.pos.push([
                lerp(r.pos[i][0], r.pos[j][0]) - offset[0],
                lerp(r.pos[i][1], r.pos[j][1]) - offset[1],
            ]);
            out.vel.push([lerp(vi[0], vj[0]), lerp(vi[1], vj[1])]);
            out.heading.push(wrap_angle(
                r.heading[i] + u * wrap_angle(r.heading[j] - r.heading[i]),
            ));
        } else {
            out.pos.push([0.0, 0.0]);
            out.vel.push([0.0, 0.0]);
            out.heading.push(0.0);
        }
        out.valid.push(valid);
    }
    out
}

/// MetaDrive's simplification of a light state (Waymo and nuPlan names, WOMD codes).
fn light_state(v: &Value, path: &Path, field: &str) -> Result<LightState, ImportError> {
    Ok(match v {
        Value::None => LightState::Unknown,
        Value::Int(c) => match c {
            1 | 4 => LightState::Red,
            2 | 5 | 8 => LightState::Yellow,
            3 | 6 => LightState::Green,
            0 | 7 => LightState::Unknown,
            _ => {
                return Err(field_err(
                    path,
                    field,
                    format!("unknown light state code {c} (0-8)"),
                ))
            }
        },
        Value::Str(s) => match s.as_str() {
            "LANE_STATE_UNKNOWN" | "LANE_STATE_FLASHING_STOP" | "TRAFFIC_LIGHT_UNKNOWN" => {
                LightState::Unknown
            }
            "LANE_STATE_ARROW_STOP" | "LANE_STATE_STOP" | "TRAFFIC_LIGHT_RED" => LightState::Red,
            "LANE_STATE_ARROW_CAUTION"
            | "LANE_STATE_CAUTION"
            | "LANE_STATE_FLASHING_CAUTION"
            | "TRAFFIC_LIGHT_YELLOW" => LightState::Yellow,
            "LANE_STATE_ARROW_GO" | "LANE_STATE_GO" | "TRAFFIC_LIGHT_GREEN" => LightState::Green,
            other => {
                return Err(field_err(
                    path,
                    field,
                    format!(
                    "unknown light state \"{other}\" (expected LANE_STATE_* or TRAFFIC_LIGHT_*)"
                ),
                ))
            }
        },
        other => {
            return Err(field_err(
                path,
                field,
                format!(
                    "expected a light state string or None, found {}",
                    super::value::type_name(other)
                ),
            ))
        }
    })
}

/// Reads a parsed `ScenarioDescription` (`path` names it in errors).
pub(crate) fn import_value(root: &Value, path: &Path) -> Result<Imported, ImportError> {
    let mut dropped = BTreeMap::new();
    let sid = string(req(root, path, "", "id")?, path, "id")?;
    let version = string(req(root, path, "", "version")?, path, "version")?;
    let t = number(req(root, path, "", "length")?, path, "length")?;
    if !(t >= 2.0 && t.fract() == 0.0 && t < 1e7) {
        return Err(field_err(
            path,
            "length",
            format!("expected an integer of at least 2 steps, found {t}"),
        ));
    }
    let t = t as usize;
    let meta = req(root, path, "", "metadata")?;
    let ts_t = per_step(
        req(meta, path, "metadata", "ts")?,
        path,
        "metadata.ts",
        t,
        1,
    )?;
    let ts = ts_t.data;
    if let Some(k) = (0..t).find(|&k| !ts[k].is_finite() || (k > 0 && ts[k] <= ts[k - 1])) {
        return Err(field_err(
            path,
            format!("metadata.ts[{k}]"),
            "times must be finite and increasing",
        ));
    }
    let sdc_id = id(
        req(meta, path, "metadata", "sdc_id")?,
        path,
        "metadata.sdc_id",
    )?;
    let dataset = match get(meta, "dataset") {
        Some(v) => string(v, path, "metadata.dataset")?.to_owned(),
        None => String::new(),
    };

    let mut raw = Vec::new();
    for (key, v) in entries(req(root, path, "", "tracks")?, path, "tracks")? {
        raw.push(parse_track(key, v, path, t, &mut dropped)?);
    }
    let sdc = raw.iter().position(|r| r.key == sdc_id).ok_or_else(|| {
        field_err(
            path,
            "metadata.sdc_id",
            format!("\"{sdc_id}\" is not a key of `tracks`"),
        )
    })?;
    let Some(first_raw) = raw[sdc].valid.iter().position(|&v| v) else {
        return Err(field_err(
            path,
            format!("tracks.{sdc_id}.state.valid"),
            "the SDC (ego) is invalid at every step",
        ));
    };
    let offset = raw[sdc].pos[first_raw];
    let tl = Timeline::new(&ts);
    if tl.resampled() {
        count(
            &mut dropped,
            format!(
                "logs resampled to 10 Hz (scenarios; source steps {:.3} s)",
                (ts[t - 1] - ts[0]) / (t - 1) as f64
            ),
            1,
        );
    }
    let tracks: Vec<Track> = raw.iter().map(|r| resample(r, &tl, offset, &ts)).collect();

    // The ego's valid span and the scenario's timing.
    let ego_t = &tracks[sdc];
    let first = ego_t.valid.iter().position(|&v| v);
    let last = ego_t.valid.iter().rposition(|&v| v);
    let (first, last) = match (first, last) {
        (Some(a), Some(b)) if b > a => (a, b),
        _ => {
            return Err(field_err(
                path,
                format!("tracks.{sdc_id}.state.valid"),
                "the SDC (ego) must be valid at two 10 Hz frames at least",
            ))
        }
    };
    let span = last - first + 1;
    let current = match get(meta, "current_time_index") {
        Some(v) => {
            let c = number(v, path, "metadata.current_time_index")?;
            if !(c >= 0.0 && c.fract() == 0.0 && (c as usize) < t) {
                return Err(field_err(
                    path,
                    "metadata.current_time_index",
                    format!("expected a step index below {t}, found {c}"),
                ));
            }
            let frame = ((ts[c as usize] - ts[0]) / 0.1).round() as usize;
            (frame > first).then_some(frame)
        }
        None => None,
    };
    let future = future_frames();
    if span < future + 2 {
        return Err(field_err(
            path,
            format!("tracks.{sdc_id}.state.valid"),
            format!(
                "the SDC (ego) is valid over {span} 10 Hz frames, at least {} are needed",
                future + 2
            ),
        ));
    }
    let history_frames = match current {
        Some(c) => c - first,
        None => HISTORY_FRAMES,
    }
    .min(span - future - 1);
    let iterations = span - future - history_frames;
    let range = first..last + 1;
    let ego = ego_log(
        &LoggedTrack {
            pos: &ego_t.pos,
            vel: &ego_t.vel,
            heading: &ego_t.heading,
            valid: &ego_t.valid,
        },
        range.clone(),
    );
    let mut ego_size = [raw[sdc].size[0], raw[sdc].size[1]];
    if ego_size[1] > ego_size[0] {
        ego_size.swap(0, 1);
        count(
            &mut dropped,
            "SDC boxes wider than long (length and width swapped back)",
            1,
        );
    }

    // Agents.
    let numeric: Option<Vec<u64>> = raw
        .iter()
        .enumerate()
        .filter(|(i, _)| *i != sdc)
        .map(|(_, r)| r.key.parse().ok())
        .collect();
    let unique = numeric.as_ref().is_some_and(|ids| {
        let mut s = ids.clone();
        s.sort_unstable();
        s.windows(2).all(|w| w[0] != w[1])
    });
    let mut agents = Vec::new();
    let mut never_valid = 0;
    for (i, (r, tr)) in raw.iter().zip(&tracks).enumerate() {
        if i == sdc {
            continue;
        }
        if !range.clone().any(|k| tr.valid[k]) {
            never_valid += 1;
            continue;
        }
        let id = if unique {
            r.key.parse().unwrap_or(i as u64)
        } else {
            i as u64
        };
        agents.push(AgentTrack {
            id,
            kind: r.kind,
            length: r.size[0],
            width: r.size[1],
            height: r.size[2],
            states: range
                .clone()
                .map(|k| AgentState {
                    x: tr.pos[k][0],
                    y: tr.pos[k][1],
                    heading: tr.heading[k],
                    vx: tr.vel[k][0],
                    vy: tr.vel[k][1],
                    valid: tr.valid[k],
                })
                .collect(),
        });
    }
    count(
        &mut dropped,
        "tracks never valid while the SDC is",
        never_valid,
    );

    // Map and lights.
    let mut built = build_map(root, path, offset, dataset == "nuscenes", &mut dropped)?;
    let mut traffic_lights = Vec::new();
    let lights = match get(root, "dynamic_map_states") {
        Some(v) => entries(v, path, "dynamic_map_states")?,
        None => return Err(field_err(path, "dynamic_map_states", "missing")),
    };
    for (key, light) in lights {
        let f = format!("dynamic_map_states.{key}");
        let lane_key = match get(light, "lane") {
            Some(Value::None) | None => key.to_owned(),
            Some(v) => id(v, path, &join(&f, "lane"))?,
        };
        let state = req(light, path, &f, "state")?;
        let of = join(&f, "state.object_state");
        let states = match req(state, path, &join(&f, "state"), "object_state")? {
            Value::List(v) | Value::Tuple(v) if v.len() == t => v
                .iter()
                .enumerate()
                .map(|(k, x)| light_state(x, path, &format!("{of}[{k}]")))
                .collect::<Result<Vec<_>, _>>()?,
            other => {
                return Err(field_err(
                    path,
                    of,
                    format!(
                        "expected a list of {t} states, found {}",
                        super::value::type_name(other)
                    ),
                ))
            }
        };
        let stop_point = match get(light, "stop_point") {
            None | Some(Value::None) => None,
            Some(v) => {
                let sp = table(v, path, &join(&f, "stop_point"))?;
                let p = match (sp.rows, sp.cols) {
                    (r, 1) if r >= 2 => [sp.data[0], sp.data[1]],
                    (1, c) if c >= 2 => [sp.data[0], sp.data[1]],
                    _ => {
                        return Err(field_err(
                            path,
                            join(&f, "stop_point"),
                            "expected (x, y) or (x, y, z)",
                        ))
                    }
                };
                if !(p[0].is_finite() && p[1].is_finite()) {
                    return Err(field_err(
                        path,
                        join(&f, "stop_point"),
                        "non-finite coordinate",
                    ));
                }
                Some([p[0] - offset[0], p[1] - offset[1]])
            }
        };
        let Some(&lane) = built.lane_of.get(&lane_key) else {
            count(&mut dropped, "traffic lights on lanes not in the map", 1);
            continue;
        };
        let d = &mut built.data;
        if d.lanes[lane as usize].traffic_light.is_some() {
            count(&mut dropped, "second traffic lights on one lane", 1);
            continue;
        }
        let b = &d.lanes[lane as usize].baseline;
        let position = stop_point.unwrap_or_else(|| b.point_at(0.0));
        if let Some(p) = stop_point {
            let pr = b.project(p);
            if pr.distance < 5.0 && d.lanes[lane as usize].stop_line.is_none() {
                stop_line_across(d, lane, pr.s);
            }
        }
        let light_id = d.traffic_lights.len() as u32;
        d.traffic_lights.push(TrafficLight {
            connectors: vec![lane],
            position,
        });
        d.lanes[lane as usize].traffic_light = Some(light_id);
        traffic_lights.push(TrafficLightTrack {
            light: light_id,
            states: range
                .clone()
                .map(|k| {
                    let (i, j, u) = tl.steps[k];
                    states[if u < 0.5 { i } else { j }]
                })
                .collect(),
        });
    }
    let map = Map::new(built.data).map_err(|e| field_err(path, "map_features", e.to_string()))?;
    let route = route_of(&map, &ego);
    if route.is_empty() {
        count(
            &mut dropped,
            "scenarios whose ego never drives on a lane (empty route)",
            1,
        );
    }
    let name = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| sid.to_owned());
    let mut scenario = Scenario {
        format: SCENARIO_FORMAT.to_owned(),
        name,
        scenario_type: None,
        dt_us: 100_000,
        history_frames,
        iterations,
        map,
        ego,
        ego_size,
        agents,
        traffic_lights,
        route,
        metadata: Metadata {
            source: "scenarionet".into(),
            version: IMPORTER_VERSION.into(),
            seed: None,
            origin: Some(format!(
                "{}: {} {version} scenario {sid}; coordinates shifted by ({:.3}, {:.3}) m",
                path.display(),
                if dataset.is_empty() {
                    "unknown dataset"
                } else {
                    &dataset
                },
                -offset[0],
                -offset[1]
            )),
        },
    };
    scenario
        .validate()
        .map_err(|m| field_err(path, "", format!("imported scenario is inconsistent: {m}")))?;
    let given = get(meta, "scenario_type").and_then(|v| {
        if let Value::Str(s) = v {
            ScenarioType::from_name(s)
        } else {
            None
        }
    });
    scenario.scenario_type = given.or_else(|| tag::classify(&scenario));
    Ok(Imported { scenario, dropped })
}
