//! Scenes into one [`Batch`], padded as the original `NuplanFeature.collate` pads
//! (`pad_sequence(batch_first=True)`): every per-agent field to the largest A of the batch
//! and every per-polygon field to the largest M, with zeros (false for masks). Padded agents
//! thus have category 0 and no valid step; padded polygons type 0, tl status 0, no speed
//! limit and no valid point. A batch whose scenes have no polygon at all gets M = 1 (one
//! all-padding polygon), since the network needs M >= 1.

use tch::Tensor;

use super::sample::SceneFeatures;
use crate::batch::{Batch, Targets};

/// Concatenates `scenes` into padded rows: scene `b`'s `get(scene)` (its rows of `row`
/// elements each) lands at row `b * rows` of the result; the rest stays `T::default()`.
fn pad<T: Copy + Default>(
    scenes: &[&SceneFeatures],
    rows: usize,
    row: usize,
    get: impl Fn(&SceneFeatures) -> &[T],
) -> Vec<T> {
    let mut out = vec![T::default(); scenes.len() * rows * row];
    for (b, s) in scenes.iter().enumerate() {
        let data = get(s);
        let start = b * rows * row;
        out[start..start + data.len()].copy_from_slice(data);
    }
    out
}

/// Collates `scenes` (all with the same T, P and, for targets, F) into a CPU [`Batch`];
/// `Batch.target` is set when every scene has targets.
///
/// # Panics
/// When `scenes` is empty, or the scenes disagree on T or P (or their arrays do not match
/// their sizes).
pub fn collate(scenes: &[&SceneFeatures]) -> Batch {
    assert!(!scenes.is_empty(), "collate: no scene");
    let (t, p) = (scenes[0].steps, scenes[0].points);
    for s in scenes {
        assert!(
            s.steps == t && s.points == p,
            "collate: scenes with T {} P {} and T {t} P {p}",
            s.steps,
            s.points
        );
        if let Err(e) = s.check() {
            panic!("collate: {e}");
        }
    }
    let b = scenes.len() as i64;
    let a = scenes.iter().map(|s| s.agents).max().unwrap_or(1).max(1);
    let m = scenes.iter().map(|s| s.polygons).max().unwrap_or(0).max(1);
    let (ai, ti, mi, pi) = (a as i64, t as i64, m as i64, p as i64);
    let f32s = |rows: usize, row: usize, get: &dyn Fn(&SceneFeatures) -> &[f32]| {
        Tensor::from_slice(&pad(scenes, rows, row, get))
    };
    let bools = |rows: usize, row: usize, get: &dyn Fn(&SceneFeatures) -> &[bool]| {
        Tensor::from_slice(&pad(scenes, rows, row, get))
    };
    let current: Vec<f32> = scenes.iter().flat_map(|s| s.current_state).collect();
    let target = if scenes.iter().all(|s| s.target.is_some()) {
        let f = scenes[0].target.as_ref().map_or(0, |t| t.future_steps);
        assert!(
            scenes
                .iter()
                .all(|s| s.target.as_ref().is_some_and(|t| t.future_steps == f)),
            "collate: scenes with different future steps"
        );
        let fi = f as i64;
        Some(Targets {
            target: f32s(a, f * 3, &|s| &s.target.as_ref().expect("checked").target)
                .view([b, ai, fi, 3]),
            valid: bools(a, f, &|s| &s.target.as_ref().expect("checked").valid).view([b, ai, fi]),
        })
    } else {
        None
    };
    Batch {
        agent_position: f32s(a, t * 2, &|s| &s.agent_position).view([b, ai, ti, 2]),
        agent_heading: f32s(a, t, &|s| &s.agent_heading).view([b, ai, ti]),
        agent_velocity: f32s(a, t * 2, &|s| &s.agent_velocity).view([b, ai, ti, 2]),
        agent_shape: f32s(a, t * 2, &|s| &s.agent_shape).view([b, ai, ti, 2]),
        agent_category: f32s(a, 1, &|s| &s.agent_category).view([b, ai]),
        agent_valid_mask: bools(a, t, &|s| &s.agent_valid_mask).view([b, ai, ti]),
        map_point_position: f32s(m, 3 * p * 2, &|s| &s.map_point_position).view([b, mi, 3, pi, 2]),
        map_point_vector: f32s(m, 3 * p * 2, &|s| &s.map_point_vector).view([b, mi, 3, pi, 2]),
        map_point_orientation: f32s(m, 3 * p, &|s| &s.map_point_orientation).view([b, mi, 3, pi]),
        map_polygon_center: f32s(m, 3, &|s| &s.map_polygon_center).view([b, mi, 3]),
        map_polygon_type: f32s(m, 1, &|s| &s.map_polygon_type).view([b, mi]),
        map_polygon_on_route: bools(m, 1, &|s| &s.map_polygon_on_route).view([b, mi]),
        map_polygon_tl_status: f32s(m, 1, &|s| &s.map_polygon_tl_status).view([b, mi]),
        map_polygon_has_speed_limit: bools(m, 1, &|s| &s.map_polygon_has_speed_limit).view([b, mi]),
        map_polygon_speed_limit: f32s(m, 1, &|s| &s.map_polygon_speed_limit).view([b, mi]),
        map_valid_mask: bools(m, p, &|s| &s.map_valid_mask).view([b, mi, pi]),
        current_state: Tensor::from_slice(&current).view([b, 7]),
        target,
    }
}
