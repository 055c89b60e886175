//! The network's configuration: the released PlanTF model (`config/model/planTF.yaml`) and
//! the switches of the paper's ablations.

use serde::{Deserialize, Serialize};

use crate::error::PlannerError;

/// The largest token width a config may ask for (8 times the released model's).
pub const MAX_DIM: i64 = 1024;
/// The most fusion layers a config may ask for.
pub const MAX_ENCODER_DEPTH: i64 = 32;
/// The most trajectory modes a config may ask for.
pub const MAX_MODES: i64 = 64;
/// The most planned poses a config may ask for (30 s at 10 Hz).
pub const MAX_FUTURE_STEPS: i64 = 300;
/// The most history frames a config may ask for (10 s at 10 Hz).
pub const MAX_HISTORY_STEPS: i64 = 101;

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
        if self.dim <= 0 || self.dim % 8 != 0 || self.dim > MAX_DIM {
            return bad(
                "dim",
                format!(
                    "must be a positive multiple of 8 up to {MAX_DIM}, got {}",
                    self.dim
                ),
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
        for (field, value, low, high) in [
            ("history_steps", self.history_steps, 2, MAX_HISTORY_STEPS),
            ("future_steps", self.future_steps, 1, MAX_FUTURE_STEPS),
            ("num_modes", self.num_modes, 1, MAX_MODES),
            ("encoder_depth", self.encoder_depth, 1, MAX_ENCODER_DEPTH),
        ] {
            if !(low..=high).contains(&value) {
                return bad(field, format!("must lie in {low}..={high}, got {value}"));
            }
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_beyond_their_bounds_are_refused_naming_the_field() {
        assert!(PlanTfConfig::paper().validate().is_ok());
        let check = |edit: &dyn Fn(&mut PlanTfConfig), field: &str| {
            let mut c = PlanTfConfig::paper();
            edit(&mut c);
            let e = c.validate().expect_err("refused");
            assert!(
                matches!(&e, PlannerError::Config { field: f, .. } if *f == field),
                "{e}"
            );
        };
        check(&|c| c.dim = 2048, "dim");
        check(&|c| c.dim = 12, "dim");
        check(&|c| c.encoder_depth = 33, "encoder_depth");
        check(&|c| c.encoder_depth = 0, "encoder_depth");
        check(&|c| c.num_modes = 65, "num_modes");
        check(&|c| c.future_steps = 301, "future_steps");
        check(&|c| c.history_steps = 1, "history_steps");
        // the bounds themselves are accepted
        let mut c = PlanTfConfig::paper();
        (c.dim, c.encoder_depth, c.num_modes) = (MAX_DIM, MAX_ENCODER_DEPTH, MAX_MODES);
        assert!(c.validate().is_ok());
    }
}
