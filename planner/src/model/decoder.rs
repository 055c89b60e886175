//! The output heads: planTF's multi-modal `TrajectoryDecoder` on the ego token and the
//! `agent_predictor` on the other agents' tokens.

use std::borrow::Borrow;

use tch::nn::{self, Module};
use tch::Tensor;

use super::layers::{linear, LnMlp, Params};

/// Channels of a planned pose: x, y, cos θ, sin θ.
const POSE_CHANNELS: i64 = 4;

/// `trajectory_decoder`: `multimodal_proj` Linear(dim, modes dim) on the ego token, then per
/// mode `loc` (dim -> 2 dim -> LN -> ReLU -> F x 4) and `pi` (dim -> 2 dim -> LN -> ReLU -> 1).
#[derive(Debug)]
pub struct TrajectoryDecoder {
    multimodal_proj: nn::Linear,
    loc: LnMlp,
    pi: LnMlp,
    dim: i64,
    num_modes: i64,
    future_steps: i64,
}

impl TrajectoryDecoder {
    /// Creates the decoder under `p`.
    pub fn new<'a, P: Borrow<nn::Path<'a>>>(
        p: P,
        dim: i64,
        num_modes: i64,
        future_steps: i64,
    ) -> Self {
        let p = p.borrow();
        Self {
            multimodal_proj: linear(p / "multimodal_proj", dim, num_modes * dim, true),
            loc: LnMlp::new(p / "loc", dim, 2 * dim, future_steps * POSE_CHANNELS, true),
            pi: LnMlp::new(p / "pi", dim, 2 * dim, 1, true),
            dim,
            num_modes,
            future_steps,
        }
    }

    /// ego token (B, dim) -> (trajectory (B, modes, F, 4), logits (B, modes)).
    pub fn forward(&self, x: &Tensor) -> (Tensor, Tensor) {
        let x = self
            .multimodal_proj
            .forward(x)
            .reshape([-1, self.num_modes, self.dim]);
        let loc =
            self.loc
                .forward(&x)
                .reshape([-1, self.num_modes, self.future_steps, POSE_CHANNELS]);
        let pi = self.pi.forward(&x).squeeze_dim(-1);
        (loc, pi)
    }
}

impl Params for TrajectoryDecoder {
    fn params(&self, out: &mut Vec<Tensor>) {
        self.multimodal_proj.params(out);
        self.loc.params(out);
        self.pi.params(out);
    }
}

/// `agent_predictor` = planTF's `build_mlp(dim, [2 dim, F x 2], norm="ln")`:
/// Linear(dim, 2 dim, no bias), LayerNorm, ReLU, Linear(2 dim, F x 2).
#[derive(Debug)]
pub struct AgentPredictor {
    mlp: LnMlp,
}

impl AgentPredictor {
    /// Creates the head under `p`.
    pub fn new<'a, P: Borrow<nn::Path<'a>>>(p: P, dim: i64, future_steps: i64) -> Self {
        Self {
            mlp: LnMlp::new(p, dim, 2 * dim, future_steps * 2, false),
        }
    }

    /// Tokens (B, N, dim) -> (B, N, F x 2).
    pub fn forward(&self, x: &Tensor) -> Tensor {
        self.mlp.forward(x)
    }
}

impl Params for AgentPredictor {
    fn params(&self, out: &mut Vec<Tensor>) {
        self.mlp.params(out);
    }
}
