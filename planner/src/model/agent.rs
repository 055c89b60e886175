//! planTF's `AgentEncoder`: history encoding of every agent with any valid history step,
//! the ego state encoding, and the category embedding.

use std::borrow::Borrow;

use tch::nn::{self, Module};
use tch::{Kind, Tensor};

use super::history::{gather_rows, history_features, scatter_rows, NatSequenceEncoder};
use super::layers::{embedding, tap, Params, Taps};
use super::sde::EgoStateEncoder;
use crate::batch::{Batch, AGENT_CATEGORIES};
use crate::config::PlanTfConfig;

/// `agent_encoder`: `history_encoder`, `ego_state_emb`, `type_emb`.
///
/// The ego row: with `use_ego_history = false` (the released model) the ego's history
/// encoding is replaced by the state encoding, as in planTF. With `use_ego_history = true`
/// this port keeps the ego's history encoding and ADDS the state encoding to it (planTF
/// itself builds no state encoder in that case and uses the history alone; adding keeps the
/// `state_channel` / `state_attn_encoder` switches meaningful in the ablation).
#[derive(Debug)]
pub struct AgentEncoder {
    history_encoder: NatSequenceEncoder,
    ego_state_emb: EgoStateEncoder,
    type_emb: nn::Embedding,
    dim: i64,
    history_steps: i64,
    state_channel: i64,
    use_ego_history: bool,
}

impl AgentEncoder {
    /// Creates the encoder under `p` (`agent_encoder`).
    pub fn new<'a, P: Borrow<nn::Path<'a>>>(p: P, cfg: &PlanTfConfig) -> Self {
        let p = p.borrow();
        Self {
            history_encoder: NatSequenceEncoder::new(
                p / "history_encoder",
                cfg.history_channel,
                cfg.dim / 4,
                cfg.drop_path,
            ),
            ego_state_emb: EgoStateEncoder::new(
                p / "ego_state_emb",
                cfg.state_attn_encoder,
                cfg.state_channel,
                cfg.dim,
                cfg.state_dropout,
            ),
            type_emb: embedding(p / "type_emb", AGENT_CATEGORIES, cfg.dim),
            dim: cfg.dim,
            history_steps: cfg.history_steps,
            state_channel: cfg.state_channel,
            use_ego_history: cfg.use_ego_history,
        }
    }

    /// (B, A, dim) agent tokens. Agents without any valid history step get a zero history
    /// encoding (the history encoder runs only on the others).
    pub(crate) fn forward_t(&self, batch: &Batch, train: bool, taps: Option<&Taps>) -> Tensor {
        let t = self.history_steps;
        let cut = |x: &Tensor| x.narrow(2, 0, t);
        let valid = cut(&batch.agent_valid_mask);
        let feat = history_features(
            &cut(&batch.agent_position),
            &cut(&batch.agent_heading),
            &cut(&batch.agent_velocity),
            &cut(&batch.agent_shape),
            &valid,
        );
        let size = feat.size();
        let (b, a, steps, c) = (size[0], size[1], size[2], size[3]);
        let feat = feat.reshape([b * a, steps, c]);
        let valid_agent = valid.any_dim(-1, false).reshape([-1]);
        let (rows, idx) = gather_rows(&feat, &valid_agent);
        let x_agent = if rows.size()[0] > 0 {
            let enc = self.history_encoder.forward_t(
                &rows.permute([0, 2, 1]).contiguous(),
                train,
                taps,
                "agent_encoder.history_encoder",
            );
            scatter_rows(b * a, &idx, &enc)
        } else {
            Tensor::zeros([b * a, self.dim], (feat.kind(), feat.device()))
        }
        .reshape([b, a, self.dim]);

        let state = batch.current_state.narrow(1, 0, self.state_channel);
        let x_ego = self.ego_state_emb.forward_t(&state, train);
        tap(taps, "agent_encoder.ego_state_emb:out", &x_ego);
        let ego_row = if self.use_ego_history {
            x_agent.narrow(1, 0, 1) + x_ego.unsqueeze(1)
        } else {
            x_ego.unsqueeze(1)
        };
        let x_agent = Tensor::cat(&[ego_row, x_agent.narrow(1, 1, a - 1)], 1);
        let x_type = self
            .type_emb
            .forward(&batch.agent_category.to_kind(Kind::Int64));
        let out = x_agent + x_type;
        tap(taps, "agent_encoder:out", &out);
        out
    }
}

impl Params for AgentEncoder {
    fn params(&self, out: &mut Vec<Tensor>) {
        self.history_encoder.params(out);
        self.ego_state_emb.params(out);
        self.type_emb.params(out);
    }
}
