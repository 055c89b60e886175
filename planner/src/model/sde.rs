//! The ego state encoders: planTF's state attention dropout encoder (SDE,
//! `StateAttentionEncoder`) and the plain MLP of the `state_attn_encoder = false` ablation.

use std::borrow::Borrow;

use tch::nn::{self, Module};
use tch::{Device, Kind, Tensor};

use super::layers::{linear, MultiheadAttention, Params, ReluMlp};

/// Heads of the SDE's cross-attention (fixed in planTF).
const SDE_HEADS: i64 = 4;

/// State tokens that are never dropped (x, y, yaw).
pub const ALWAYS_VISIBLE_TOKENS: i64 = 3;

/// The SDE's attention key padding mask (B, state_channel) bool, true = token hidden.
///
/// In training (and for a positive `rate` and more than 3 tokens) tokens 0-2 (x, y, yaw)
/// are always visible and each of tokens 3.. (velocity, acceleration, steering) is hidden
/// independently with probability `rate`, drawn from torch's global generator (seed it with
/// `tch::manual_seed`). Otherwise `None`: no token is hidden (eval mode).
pub fn state_dropout_mask(
    batch: i64,
    state_channel: i64,
    rate: f64,
    train: bool,
    device: Device,
) -> Option<Tensor> {
    let droppable = state_channel - ALWAYS_VISIBLE_TOKENS;
    if !train || rate <= 0.0 || droppable <= 0 {
        return None;
    }
    let visible = Tensor::zeros([batch, ALWAYS_VISIBLE_TOKENS], (Kind::Bool, device));
    let dropped = Tensor::rand([batch, droppable], (Kind::Float, device)).lt(rate);
    Some(Tensor::cat(&[visible, dropped], 1))
}

/// planTF's `StateAttentionEncoder(state_channel, dim, state_dropout)`: one `linears.i`
/// Linear(1, dim) token per state scalar plus `pos_embed` (1, S, dim); a learned `query`
/// (1, 1, dim) attends over the tokens with `attn` (4 heads). In training the key padding
/// mask of [`state_dropout_mask`] hides some of tokens 3...
#[derive(Debug)]
pub struct StateAttentionEncoder {
    linears: Vec<nn::Linear>,
    attn: MultiheadAttention,
    pos_embed: Tensor,
    query: Tensor,
    state_dropout: f64,
}

impl StateAttentionEncoder {
    /// Creates the encoder under `p` (`pos_embed` and `query` N(0, 0.02)).
    pub fn new<'a, P: Borrow<nn::Path<'a>>>(
        p: P,
        state_channel: i64,
        dim: i64,
        state_dropout: f64,
    ) -> Self {
        let p = p.borrow();
        let normal = nn::Init::Randn {
            mean: 0.0,
            stdev: 0.02,
        };
        Self {
            linears: (0..state_channel)
                .map(|i| linear(p / "linears" / i, 1, dim, true))
                .collect(),
            attn: MultiheadAttention::new(p / "attn", dim, SDE_HEADS),
            pos_embed: p.var("pos_embed", &[1, state_channel, dim], normal),
            query: p.var("query", &[1, 1, dim], normal),
            state_dropout,
        }
    }

    /// state (B, state_channel) -> (B, dim).
    pub fn forward_t(&self, state: &Tensor, train: bool) -> Tensor {
        let b = state.size()[0];
        let tokens: Vec<Tensor> = self
            .linears
            .iter()
            .enumerate()
            .map(|(i, l)| l.forward(&state.narrow(1, i as i64, 1)))
            .collect();
        let tokens = Tensor::stack(&tokens, 1) + &self.pos_embed;
        let mask = state_dropout_mask(
            b,
            self.linears.len() as i64,
            self.state_dropout,
            train,
            state.device(),
        );
        let d = self.query.size()[2];
        let query = self.query.expand([b, 1, d], false);
        self.attn
            .forward(&query, &tokens, mask.as_ref())
            .select(1, 0)
    }
}

impl Params for StateAttentionEncoder {
    fn params(&self, out: &mut Vec<Tensor>) {
        self.linears.iter().for_each(|l| l.params(out));
        self.attn.params(out);
        out.push(self.pos_embed.shallow_clone());
        out.push(self.query.shallow_clone());
    }
}

/// The ego state encoder selected by `state_attn_encoder`.
#[derive(Debug)]
pub enum EgoStateEncoder {
    /// The SDE (`state_attn_encoder = true`, the released model).
    Attention(StateAttentionEncoder),
    /// `Sequential(Linear(state_channel, dim), ReLU, Linear(dim, dim))` (children `0`, `2`),
    /// no state dropout.
    Mlp(EgoStateMlp),
}

/// The MLP ego state encoder of the `state_attn_encoder = false` ablation.
#[derive(Debug)]
pub struct EgoStateMlp(ReluMlp);

impl EgoStateEncoder {
    /// Creates the encoder under `p` (`agent_encoder.ego_state_emb`).
    pub fn new<'a, P: Borrow<nn::Path<'a>>>(
        p: P,
        attention: bool,
        state_channel: i64,
        dim: i64,
        state_dropout: f64,
    ) -> Self {
        if attention {
            Self::Attention(StateAttentionEncoder::new(
                p,
                state_channel,
                dim,
                state_dropout,
            ))
        } else {
            Self::Mlp(EgoStateMlp(ReluMlp::new(p, state_channel, dim, dim)))
        }
    }

    /// state (B, state_channel) -> (B, dim).
    pub fn forward_t(&self, state: &Tensor, train: bool) -> Tensor {
        match self {
            Self::Attention(e) => e.forward_t(state, train),
            Self::Mlp(m) => m.0.forward(state),
        }
    }
}

impl Params for EgoStateEncoder {
    fn params(&self, out: &mut Vec<Tensor>) {
        match self {
            Self::Attention(e) => e.params(out),
            Self::Mlp(m) => m.0.params(out),
        }
    }
}
