//! planTF's optimiser settings for [`gapsim_optim::AdamW`] (whose state goes into the
//! checkpoint, so that a resumed run continues exactly): the weight-decay groups and the
//! warm-up + cosine learning-rate schedule.

/// AdamW's denominator epsilon (torch's default).
pub const EPS: f64 = 1e-8;

/// Whether planTF's `configure_optimizers` puts a parameter in the weight-decay group:
/// the weights of Linear, Conv1d and MultiheadAttention layers; not biases, norms,
/// embeddings, the relative position biases, the learned query or position embeddings.
/// By name and rank: a tensor of rank >= 2 whose name ends in `weight` and is not an
/// `nn.Embedding`'s (`*_emb.weight`).
pub fn decays(name: &str, rank: usize) -> bool {
    rank >= 2 && name.ends_with("weight") && !name.ends_with("_emb.weight")
}

/// planTF's `WarmupCosLR`: linear warm-up from 0 to `lr` over `warmup` steps, then cosine
/// decay to `min_lr` at `total` steps (and `min_lr` after).
pub fn warmup_cosine(step: u64, warmup: u64, total: u64, lr: f64, min_lr: f64) -> f64 {
    if step < warmup {
        return lr * (step + 1) as f64 / warmup as f64;
    }
    if step >= total || total <= warmup {
        return min_lr;
    }
    let progress = (step - warmup) as f64 / (total - warmup) as f64;
    min_lr + 0.5 * (lr - min_lr) * (1.0 + (std::f64::consts::PI * progress).cos())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weight_decay_groups_follow_plantf() {
        assert!(decays("pos_emb.0.weight", 2));
        assert!(decays("agent_encoder.ego_state_emb.attn.in_proj_weight", 2));
        assert!(decays("agent_encoder.history_encoder.fpn_conv.weight", 3));
        assert!(!decays("agent_encoder.type_emb.weight", 2));
        assert!(!decays("map_encoder.unknown_speed_emb.weight", 2));
        assert!(decays("map_encoder.speed_limit_emb.0.weight", 2));
        assert!(!decays("norm.weight", 1));
        assert!(!decays("pos_emb.0.bias", 1));
        assert!(!decays(
            "agent_encoder.history_encoder.levels.0.blocks.0.attn.rpb",
            2
        ));
        assert!(!decays("agent_encoder.ego_state_emb.query", 3));
    }

    #[test]
    fn schedule_warms_up_then_decays_to_the_floor() {
        let lr = |s| warmup_cosine(s, 10, 110, 1e-3, 1e-6);
        assert!((lr(0) - 1e-4).abs() < 1e-12);
        assert!((lr(9) - 1e-3).abs() < 1e-12);
        assert!((lr(10) - 1e-3).abs() < 1e-12);
        assert!((lr(60) - (1e-6 + 0.5 * (1e-3 - 1e-6))).abs() < 1e-12);
        assert_eq!(lr(110), 1e-6);
        assert!(lr(30) > lr(31));
    }
}
