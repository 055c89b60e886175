//! Agents: categories, the selection of the nearest agents and their history in the ego
//! frame (row 0 is the ego), and the training targets.

use gapsim_env::geometry::wrap_angle;
use gapsim_env::scenario::{AgentKind, AgentState, AgentTrack, Scenario};
use gapsim_env::state::EgoState;

use super::sample::{SceneFeatures, SceneTargets};
use super::Frame;

/// Category of the ego (row 0).
pub const CATEGORY_EGO: u8 = 0;
/// Category of vehicles.
pub const CATEGORY_VEHICLE: u8 = 1;
/// Category of pedestrians.
pub const CATEGORY_PEDESTRIAN: u8 = 2;
/// Category of bicycles.
pub const CATEGORY_BICYCLE: u8 = 3;

/// The network's category of an agent kind; `None` for kinds it does not see (static
/// objects).
pub fn category_of(kind: AgentKind) -> Option<u8> {
    match kind {
        AgentKind::Vehicle => Some(CATEGORY_VEHICLE),
        AgentKind::Pedestrian => Some(CATEGORY_PEDESTRIAN),
        AgentKind::Bicycle => Some(CATEGORY_BICYCLE),
        AgentKind::StaticObject => None,
    }
}

/// Where agent states come from, addressed by (frames back from the current one, scenario
/// agent index).
#[derive(Debug, Clone, Copy)]
pub(crate) enum AgentRows<'a> {
    /// The simulator's history buffer: one row per entry, oldest first, the last row the
    /// current one; row entries indexed by scenario agent.
    Buffer(&'a [Vec<AgentState>]),
    /// The scenario's logs, the current frame `frame`.
    Log {
        /// The tracks.
        tracks: &'a [AgentTrack],
        /// The current frame.
        frame: usize,
    },
}

impl AgentRows<'_> {
    /// The state of agent `i` `back` frames before the current one, if there is such a row.
    #[inline]
    pub fn get(&self, back: usize, i: usize) -> Option<AgentState> {
        match *self {
            AgentRows::Buffer(rows) => {
                let n = rows.len();
                if back >= n {
                    None
                } else {
                    rows[n - 1 - back].get(i).copied()
                }
            }
            AgentRows::Log { tracks, frame } => {
                if back > frame {
                    None
                } else {
                    tracks
                        .get(i)
                        .and_then(|t| t.states.get(frame - back).copied())
                }
            }
        }
    }

    /// Number of agents in the current row.
    pub fn current_len(&self) -> usize {
        match *self {
            AgentRows::Buffer(rows) => rows.last().map_or(0, Vec::len),
            AgentRows::Log { tracks, .. } => tracks.len(),
        }
    }
}

/// Fixed attributes of the scenario's agents, by scenario index.
#[derive(Debug, Clone, Default)]
pub(crate) struct AgentStatics {
    /// Category, `None` for excluded kinds.
    pub category: Vec<Option<u8>>,
    /// (width, length) [m].
    pub shape: Vec<[f32; 2]>,
}

impl AgentStatics {
    pub fn new(scenario: &Scenario) -> Self {
        Self {
            category: scenario
                .agents
                .iter()
                .map(|a| category_of(a.kind))
                .collect(),
            shape: scenario
                .agents
                .iter()
                .map(|a| [a.width as f32, a.length as f32])
                .collect(),
        }
    }
}

/// Selects the agents of a seen category valid at the current frame, the `max` nearest to
/// `center` (the ego's box centre), sorted by distance (ties by scenario index), into
/// `selected` (scenario indices).
pub(crate) fn select(
    rows: &AgentRows,
    statics: &AgentStatics,
    center: [f64; 2],
    max: usize,
    scratch: &mut Vec<(f64, usize)>,
    selected: &mut Vec<usize>,
) {
    scratch.clear();
    let n = rows.current_len().min(statics.category.len());
    for i in 0..n {
        if statics.category[i].is_none() {
            continue;
        }
        match rows.get(0, i) {
            Some(s) if s.valid => {
                let d2 = (s.x - center[0]).powi(2) + (s.y - center[1]).powi(2);
                scratch.push((d2, i));
            }
            _ => {}
        }
    }
    scratch.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    selected.clear();
    selected.extend(scratch.iter().take(max).map(|&(_, i)| i));
}

/// Writes the agent arrays of `out` (sized for `1 + selected.len()` agents and `t` steps):
/// row 0 the ego from `ego` (oldest first, the last the current state; fewer than `t`
/// entries leave the first steps invalid), rows 1.. the selected agents.
#[allow(clippy::too_many_arguments)]
pub(crate) fn write_agents(
    out: &mut SceneFeatures,
    frame: &Frame,
    ego: &[EgoState],
    ego_shape: [f32; 2],
    rows: &AgentRows,
    statics: &AgentStatics,
    selected: &[usize],
) {
    let t_steps = out.steps;
    let a_count = 1 + selected.len();
    out.agents = a_count;
    let n = a_count * t_steps;
    out.agent_position.clear();
    out.agent_position.resize(2 * n, 0.0);
    out.agent_heading.clear();
    out.agent_heading.resize(n, 0.0);
    out.agent_velocity.clear();
    out.agent_velocity.resize(2 * n, 0.0);
    out.agent_shape.clear();
    out.agent_shape.resize(2 * n, 0.0);
    out.agent_valid_mask.clear();
    out.agent_valid_mask.resize(n, false);
    out.agent_category.clear();
    out.agent_category.push(CATEGORY_EGO as f32);
    out.agent_category.extend(
        selected
            .iter()
            .map(|&i| statics.category[i].unwrap_or(0) as f32),
    );

    // row 0: the ego's rear axle, body-frame velocity rotated into the ego frame
    for t in 0..t_steps {
        let back = t_steps - 1 - t;
        if back >= ego.len() {
            continue;
        }
        let e = &ego[ego.len() - 1 - back];
        let k = t;
        let p = frame.point(e.x, e.y);
        let rel = e.heading - frame.heading;
        let (s, c) = rel.sin_cos();
        out.agent_position[2 * k] = p[0] as f32;
        out.agent_position[2 * k + 1] = p[1] as f32;
        out.agent_heading[k] = rel as f32;
        out.agent_velocity[2 * k] = (c * e.vx - s * e.vy) as f32;
        out.agent_velocity[2 * k + 1] = (s * e.vx + c * e.vy) as f32;
        out.agent_shape[2 * k] = ego_shape[0];
        out.agent_shape[2 * k + 1] = ego_shape[1];
        out.agent_valid_mask[k] = true;
    }
    // rows 1..: box centres, global velocities rotated into the ego frame
    for (r, &i) in selected.iter().enumerate() {
        let shape = statics.shape[i];
        for t in 0..t_steps {
            let back = t_steps - 1 - t;
            let Some(st) = rows.get(back, i) else {
                continue;
            };
            if !st.valid {
                continue;
            }
            let k = (r + 1) * t_steps + t;
            let p = frame.point(st.x, st.y);
            let v = frame.vector(st.vx, st.vy);
            out.agent_position[2 * k] = p[0] as f32;
            out.agent_position[2 * k + 1] = p[1] as f32;
            out.agent_heading[k] = (st.heading - frame.heading) as f32;
            out.agent_velocity[2 * k] = v[0] as f32;
            out.agent_velocity[2 * k + 1] = v[1] as f32;
            out.agent_shape[2 * k] = shape[0];
            out.agent_shape[2 * k + 1] = shape[1];
            out.agent_valid_mask[k] = true;
        }
    }
}

/// The training targets at `frame` of `scenario` for the ego and the `selected` agents:
/// the future of each relative to its current pose (displacement in the ego frame, wrapped
/// heading change); the ego row is the expert's future rear axle.
pub(crate) fn write_targets(
    targets: &mut SceneTargets,
    frame: &Frame,
    scenario: &Scenario,
    current: usize,
    selected: &[usize],
    future_steps: usize,
) {
    let a_count = 1 + selected.len();
    let n = a_count * future_steps;
    targets.future_steps = future_steps;
    targets.target.clear();
    targets.target.resize(3 * n, 0.0);
    targets.valid.clear();
    targets.valid.resize(n, false);
    for f in 0..future_steps {
        let Some(e) = scenario.ego.get(current + 1 + f) else {
            continue;
        };
        let p = frame.point(e.x, e.y);
        targets.target[3 * f] = p[0] as f32;
        targets.target[3 * f + 1] = p[1] as f32;
        targets.target[3 * f + 2] = wrap_angle(e.heading - frame.heading) as f32;
        targets.valid[f] = true;
    }
    for (r, &i) in selected.iter().enumerate() {
        let states = &scenario.agents[i].states;
        let now = states[current];
        if !now.valid {
            continue;
        }
        for f in 0..future_steps {
            let Some(st) = states.get(current + 1 + f) else {
                continue;
            };
            if !st.valid {
                continue;
            }
            let k = (r + 1) * future_steps + f;
            let d = frame.vector(st.x - now.x, st.y - now.y);
            targets.target[3 * k] = d[0] as f32;
            targets.target[3 * k + 1] = d[1] as f32;
            targets.target[3 * k + 2] = wrap_angle(st.heading - now.heading) as f32;
            targets.valid[k] = true;
        }
    }
}
