//! The PlanTF network (github.com/jchengai/planTF, `src/models/planTF/`), weight for weight.
//!
//! [`PlanTf`] is built on a `tch::nn::Path`; with the var store's root path the variable
//! names are exactly the original `state_dict` names (`pos_emb.0.weight`,
//! `agent_encoder.history_encoder.levels.0.blocks.0.attn.rpb`,
//! `map_encoder.polygon_encoder.first_mlp.1.running_mean`, ...), so the released checkpoint
//! loads by name with [`load_weights`] and [`save_weights`] writes the same layout.
//!
//! | sub-module | what |
//! |---|---|
//! | [`nat`] | 1-D neighbourhood attention (NATTEN semantics) and the NAT layer |
//! | [`history`] | agent history features and the NAT sequence encoder with its feature pyramid |
//! | [`state`] | the state attention dropout encoder (SDE) and the MLP state encoder |
//! | [`agent`] | the agent encoder (history + ego state + category) |
//! | [`map`] | the PointNet polygon encoder and the map embeddings |
//! | [`fusion`] | the pre-norm transformer blocks |
//! | [`decoder`] | the multi-modal trajectory decoder and the agent prediction head |
//! | [`loss`] | the imitation loss and the ego metrics |
//! | [`weights`] | safetensors loading / saving by original names |

pub mod agent;
pub mod decoder;
pub mod fusion;
pub mod history;
mod layers;
pub mod loss;
pub mod map;
pub mod nat;
pub mod sde;
pub mod weights;

use std::borrow::Borrow;

use tch::nn::{self, Module};
use tch::Tensor;

pub use loss::{ego_metrics, imitation_loss, EgoMetrics, LossTerms};
pub use weights::{load_weights, save_weights};

use self::agent::AgentEncoder;
use self::decoder::{AgentPredictor, TrajectoryDecoder};
use self::fusion::TransformerBlock;
use self::layers::{layer_norm, linspace, tap, Params, ReluMlp, Taps};
use self::map::MapEncoder;
use crate::batch::Batch;
use crate::config::PlanTfConfig;
use crate::error::PlannerError;

/// What the network returns (the original `forward`'s dict, plus `output_trajectory` in
/// both modes).
#[derive(Debug)]
pub struct ModelOutput {
    /// (B, modes, F, 4): x, y, cos θ, sin θ per mode, ego frame.
    pub trajectory: Tensor,
    /// (B, modes): raw mode logits (no softmax).
    pub probability: Tensor,
    /// (B, A - 1, F, 2): x, y of agents 1.. (padded rows included).
    pub prediction: Tensor,
    /// (B, F, 3): the best mode (argmax of the logits) as x, y, atan2(sin, cos).
    pub output_trajectory: Tensor,
}

/// The PlanTF network (planTF's `PlanningModel`).
///
/// Sub-modules and their state_dict prefixes: `pos_emb`, `agent_encoder`, `map_encoder`,
/// `encoder_blocks.i`, `norm`, `trajectory_decoder`, `agent_predictor`.
#[derive(Debug)]
pub struct PlanTf {
    cfg: PlanTfConfig,
    pos_emb: ReluMlp,
    agent_encoder: AgentEncoder,
    map_encoder: MapEncoder,
    encoder_blocks: Vec<TransformerBlock>,
    norm: nn::LayerNorm,
    trajectory_decoder: TrajectoryDecoder,
    agent_predictor: AgentPredictor,
}

impl PlanTf {
    /// Builds the network under `path` (use the var store's root for the original names),
    /// after validating `cfg`. Variables are initialised like planTF's `_init_weights`.
    pub fn new<'a, P: Borrow<nn::Path<'a>>>(
        path: P,
        cfg: &PlanTfConfig,
    ) -> Result<Self, PlannerError> {
        cfg.validate()?;
        let p = path.borrow();
        let dim = cfg.dim;
        let dpr = linspace(cfg.drop_path, cfg.encoder_depth as usize);
        Ok(Self {
            cfg: cfg.clone(),
            pos_emb: ReluMlp::new(p / "pos_emb", 4, dim, dim),
            agent_encoder: AgentEncoder::new(p / "agent_encoder", cfg),
            map_encoder: MapEncoder::new(p / "map_encoder", cfg.polygon_channel, dim),
            encoder_blocks: dpr
                .iter()
                .enumerate()
                .map(|(i, &dp)| {
                    TransformerBlock::new(p / "encoder_blocks" / i, dim, cfg.num_heads, dp)
                })
                .collect(),
            norm: layer_norm(p / "norm", dim),
            trajectory_decoder: TrajectoryDecoder::new(
                p / "trajectory_decoder",
                dim,
                cfg.num_modes,
                cfg.future_steps,
            ),
            agent_predictor: AgentPredictor::new(p / "agent_predictor", dim, cfg.future_steps),
        })
    }

    /// The configuration the network was built with.
    pub fn config(&self) -> &PlanTfConfig {
        &self.cfg
    }

    /// Trainable parameters (scalars); 2,023,277 for [`PlanTfConfig::paper`].
    pub fn num_parameters(&self) -> i64 {
        let mut params = Vec::new();
        self.params(&mut params);
        params.iter().map(|t| t.numel() as i64).sum()
    }

    /// Runs the network. `train` selects training behaviour (DropPath, SDE state dropout,
    /// BatchNorm batch statistics with running-stat update); randomness comes from torch's
    /// generator. Panics on a malformed batch (shapes, category values); see
    /// [`PlanTf::f_forward_t`].
    pub fn forward_t(&self, batch: &Batch, train: bool) -> ModelOutput {
        self.f_forward_t(batch, train)
            .unwrap_or_else(|e| panic!("PlanTf::forward_t: {e}"))
    }

    /// [`PlanTf::forward_t`] that reports a malformed batch as an error.
    pub fn f_forward_t(&self, batch: &Batch, train: bool) -> Result<ModelOutput, PlannerError> {
        self.run(batch, train, None, None)
    }

    /// [`PlanTf::f_forward_t`] that also returns the outputs of sub-modules, named like the
    /// conformance fixtures' intermediates (`pos_emb:out`, `agent_encoder:out`,
    /// `encoder_blocks.0:out`, ...).
    pub fn forward_with_intermediates(
        &self,
        batch: &Batch,
        train: bool,
    ) -> Result<(ModelOutput, Vec<(String, Tensor)>), PlannerError> {
        let taps = Taps::default();
        let out = self.run(batch, train, Some(&taps), None)?;
        Ok((out, taps.into_vec()))
    }

    /// [`PlanTf::f_forward_t`] in evaluation mode, with the wall time of each stage
    /// [s] in order: `checks` (batch validation), `embedding` (position embedding and
    /// masks), `agent_encoder`, `map_encoder`, `fusion` (the transformer blocks and the
    /// norm), `trajectory_decoder`, `agent_predictor`, `selection` (the best mode). On the
    /// CPU libtorch returns when an operation is done, so the times are the stages' own
    /// (`gapsim bench planner`).
    pub fn forward_timed(&self, batch: &Batch) -> Result<(ModelOutput, StageTimes), PlannerError> {
        let clock = StageClock::default();
        let out = self.run(batch, false, None, Some(&clock))?;
        Ok((out, clock.stages.into_inner()))
    }

    fn run(
        &self,
        batch: &Batch,
        train: bool,
        taps: Option<&Taps>,
        clock: Option<&StageClock>,
    ) -> Result<ModelOutput, PlannerError> {
        let lap = |stage| {
            if let Some(c) = clock {
                c.lap(stage);
            }
        };
        batch.check_shapes()?;
        batch.check_categories()?;
        lap("checks");
        let t = self.cfg.history_steps;
        let size = batch.agent_position.size();
        let (b, a, t_in) = (size[0], size[1], size[2]);
        if t_in < t {
            return Err(PlannerError::Batch {
                field: "agent.position".to_owned(),
                problem: format!("{t_in} frames, the network needs {t} history frames"),
            });
        }
        let f = self.cfg.future_steps;

        let agent_pos = batch.agent_position.select(2, t - 1);
        let agent_heading = batch.agent_heading.select(2, t - 1);
        let centre = &batch.map_polygon_center;
        let position = Tensor::cat(&[agent_pos, centre.narrow(-1, 0, 2)], 1);
        let angle = Tensor::cat(&[agent_heading, centre.select(-1, 2)], 1);
        let pos = Tensor::cat(
            &[position, Tensor::stack(&[angle.cos(), angle.sin()], -1)],
            -1,
        );
        let pos_embed = self.pos_emb.forward(&pos);
        tap(taps, "pos_emb:out", &pos_embed);

        let agent_valid = batch.agent_valid_mask.narrow(2, 0, t).any_dim(-1, false);
        let polygon_valid = batch.map_valid_mask.any_dim(-1, false);
        let key_padding_mask = Tensor::cat(
            &[agent_valid.logical_not(), polygon_valid.logical_not()],
            -1,
        );
        // A scene without a single valid token would make every attention row NaN (all
        // keys masked); let such a scene attend to all its tokens instead. Scenes with a
        // valid token (always the case with a valid ego) are unaffected.
        let nothing_valid = key_padding_mask.all_dim(-1, true);
        let key_padding_mask = key_padding_mask.logical_and(&nothing_valid.logical_not());
        lap("embedding");

        let x_agent = self.agent_encoder.forward_t(batch, train, taps);
        lap("agent_encoder");
        let x_polygon = self.map_encoder.forward_t(batch, train, taps);
        lap("map_encoder");
        let mut x = Tensor::cat(&[x_agent, x_polygon], 1) + pos_embed;
        for (i, block) in self.encoder_blocks.iter().enumerate() {
            x = block.forward_t(&x, &key_padding_mask, train);
            tap(taps, &format!("encoder_blocks.{i}:out"), &x);
        }
        let x = self.norm.forward(&x);
        tap(taps, "norm:out", &x);
        lap("fusion");

        let (trajectory, probability) = self.trajectory_decoder.forward(&x.select(1, 0));
        tap(taps, "trajectory_decoder:out.0", &trajectory);
        tap(taps, "trajectory_decoder:out.1", &probability);
        lap("trajectory_decoder");
        let prediction = self.agent_predictor.forward(&x.narrow(1, 1, a - 1));
        tap(taps, "agent_predictor:out", &prediction);
        let prediction = prediction.reshape([b, a - 1, f, 2]);
        lap("agent_predictor");

        let best = probability.argmax(-1, false);
        let best_traj = trajectory
            .gather(
                1,
                &best.reshape([b, 1, 1, 1]).expand([b, 1, f, 4], false),
                false,
            )
            .squeeze_dim(1);
        let heading = best_traj.select(-1, 3).atan2(&best_traj.select(-1, 2));
        let output_trajectory =
            Tensor::cat(&[best_traj.narrow(-1, 0, 2), heading.unsqueeze(-1)], -1);
        lap("selection");
        Ok(ModelOutput {
            trajectory,
            probability,
            prediction,
            output_trajectory,
        })
    }
}

impl Params for PlanTf {
    fn params(&self, out: &mut Vec<Tensor>) {
        self.pos_emb.params(out);
        self.agent_encoder.params(out);
        self.map_encoder.params(out);
        self.encoder_blocks.iter().for_each(|b| b.params(out));
        self.norm.params(out);
        self.trajectory_decoder.params(out);
        self.agent_predictor.params(out);
    }
}

/// Each stage's name and wall time [s], in order ([`PlanTf::forward_timed`]).
pub type StageTimes = Vec<(&'static str, f64)>;

/// Wall time between stage boundaries of one forward pass ([`PlanTf::forward_timed`]).
struct StageClock {
    last: std::cell::Cell<std::time::Instant>,
    stages: std::cell::RefCell<StageTimes>,
}

impl Default for StageClock {
    fn default() -> Self {
        Self {
            last: std::cell::Cell::new(std::time::Instant::now()),
            stages: std::cell::RefCell::new(Vec::with_capacity(8)),
        }
    }
}

impl StageClock {
    /// Ends `stage` now.
    fn lap(&self, stage: &'static str) {
        let now = std::time::Instant::now();
        let seconds = (now - self.last.get()).as_secs_f64();
        self.last.set(now);
        self.stages.borrow_mut().push((stage, seconds));
    }
}
