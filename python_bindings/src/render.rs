//! Top-down pictures of an environment's current state: the simulated ego (red), the logged
//! expert (grey outline), the current plan (blue), the agents as simulated.

use gapsim_env::render::{render_simulation_frame, Image, RenderError, RenderOptions};
use gapsim_env::scenario::Scenario;
use gapsim_env::sim::{AgentInfo, Episode, SimulationHistory};

/// Draws `episode`'s current iteration of `scenario` (`width` x `height` px, centred on
/// the ego).
pub fn render_episode(
    scenario: &Scenario,
    episode: &Episode,
    options: &RenderOptions,
) -> Result<Image, RenderError> {
    let history = SimulationHistory {
        dt_us: scenario.dt_us,
        first_frame: episode.frame(),
        ego: vec![*episode.ego()],
        agent_info: scenario
            .agents
            .iter()
            .map(|a| AgentInfo {
                id: a.id,
                kind: a.kind,
                length: a.length,
                width: a.width,
            })
            .collect(),
        agents: vec![episode.agents().to_vec()],
        plans: (!episode.trajectory().is_empty())
            .then(|| episode.trajectory().clone())
            .into_iter()
            .collect(),
    };
    render_simulation_frame(scenario, &history, 0, options)
}
