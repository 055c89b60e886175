//! The traffic lights of a WOMD file (`tl_states`).

use super::*;

pub(super) fn light_state(v: &Value) -> LightState {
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
pub(super) fn traffic_light_tracks(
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
