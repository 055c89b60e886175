//! The `objects[]` of a WOMD file: one parsed track per object.

use super::*;

/// One object's parsed log.
pub(super) struct Track {
    pub(super) kind: AgentKind,
    pub(super) id: u64,
    pub(super) size: [f64; 3],
    pub(super) pos: Vec<Point>,
    pub(super) vel: Vec<Point>,
    pub(super) heading: Vec<f64>,
    pub(super) valid: Vec<bool>,
}

pub(super) fn parse_object(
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
