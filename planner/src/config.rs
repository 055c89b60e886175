//! The network's configuration: the released PlanTF model (`config/model/planTF.yaml`) and
//! the switches of the paper's ablations.

use serde::{Deserialize, Serialize};

use crate::error::PlannerError;

/// Hyper-parameters of the PlanTF network. [`PlanTfConfig::paper`] is the released model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlanTfConfig {
    /// Token width.
    pub dim: i64,
    /// Ego state scalars fed to the network: 3 (x, y, yaw), 4 (+ v), 5 (+ a) or 6 (+ steering).
    pub state_channel: i64,
    /// Channels of a map point (6).
    pub polygon_channel: i64,
    /// Channels of an agent history step (9).
    pub history_channel: i64,
    /// History frames per agent (21: 2 s at 10 Hz).
    pub history_steps: i64,
    /// Planned poses (80: 8 s at 10 Hz).
    pub future_steps: i64,
    /// Transformer fusion layers.
    pub encoder_depth: i64,
    /// Attention heads of the fusion layers.
    pub num_heads: i64,
    /// Largest drop-path rate (linearly spaced over the layers; training only).
    pub drop_path: f64,
    /// Trajectory modes of the decoder.
    pub num_modes: i64,
    /// Probability with which each of state tokens 3.. is masked in training (SDE).
    pub state_dropout: f64,
    /// Feed the ego's history to the history encoder too (the paper's "with ego history").
    /// In this port the ego state encoding is then added to the ego's history encoding
    /// (planTF drops the state encoder in that case); see `model::agent::AgentEncoder`.
    pub use_ego_history: bool,
    /// Encode the ego state with the state attention dropout encoder (SDE); otherwise an
    /// MLP of the state vector (no state dropout).
    pub state_attn_encoder: bool,
}

impl Default for PlanTfConfig {
    fn default() -> Self {
        Self::paper()
    }
}

impl PlanTfConfig {
    /// The released PlanTF: dim 128, state6 + SDE (rate 0.75), 4 layers, 8 heads, 6 modes,
    /// no ego history; 2,023,277 parameters.
    pub fn paper() -> Self {
        Self {
            dim: 128,
            state_channel: 6,
            polygon_channel: 6,
            history_channel: 9,
            history_steps: 21,
            future_steps: 80,
            encoder_depth: 4,
            num_heads: 8,
            drop_path: 0.2,
            num_modes: 6,
            state_dropout: 0.75,
            use_ego_history: false,
            state_attn_encoder: true,
        }
    }

    /// Checks the values the network relies on.
    pub fn validate(&self) -> Result<(), PlannerError> {
        let bad =
            |field: &'static str, problem: String| Err(PlannerError::Config { field, problem });
        if self.dim <= 0 || self.dim % 8 != 0 {
            return bad(
                "dim",
                format!("must be a positive multiple of 8, got {}", self.dim),
            );
        }
        if self.num_heads <= 0 || self.dim % self.num_heads != 0 {
            return bad(
                "num_heads",
                format!("must divide dim {}, got {}", self.dim, self.num_heads),
            );
        }
        if !(3..=6).contains(&self.state_channel) {
            return bad(
                "state_channel",
                format!("must be 3, 4, 5 or 6, got {}", self.state_channel),
            );
        }
        if self.polygon_channel != 6 {
            return bad(
                "polygon_channel",
                format!("must be 6, got {}", self.polygon_channel),
            );
        }
        if self.history_channel != 9 {
            return bad(
                "history_channel",
                format!("must be 9, got {}", self.history_channel),
            );
        }
        if self.history_steps < 2 {
            return bad(
                "history_steps",
                format!("must be at least 2, got {}", self.history_steps),
            );
        }
        if self.future_steps < 1 || self.num_modes < 1 || self.encoder_depth < 1 {
            return bad(
                "future_steps/num_modes/encoder_depth",
                "must be at least 1".to_owned(),
            );
        }
        if !(0.0..1.0).contains(&self.drop_path) {
            return bad(
                "drop_path",
                format!("must be in [0, 1), got {}", self.drop_path),
            );
        }
        if !(0.0..1.0).contains(&self.state_dropout) {
            return bad(
                "state_dropout",
                format!("must be in [0, 1), got {}", self.state_dropout),
            );
        }
        Ok(())
    }
}
