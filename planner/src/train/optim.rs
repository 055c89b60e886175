//! AdamW (PyTorch's `torch.optim.AdamW`: decoupled weight decay) over named parameters, with
//! planTF's weight-decay groups, global gradient-norm clipping and a warm-up + cosine
//! learning-rate schedule. Written with tensor ops so that the state (moments, step count)
//! goes into the checkpoint and a resumed run continues exactly.

use tch::Tensor;

/// First-moment decay.
pub const BETA1: f64 = 0.9;
/// Second-moment decay.
pub const BETA2: f64 = 0.999;
/// Denominator epsilon.
pub const EPS: f64 = 1e-8;

/// Whether planTF's `configure_optimizers` puts a parameter in the weight-decay group:
/// the weights of Linear, Conv1d and MultiheadAttention layers; not biases, norms,
/// embeddings, the relative position biases, the learned query or position embeddings.
/// By name and rank: a tensor of rank >= 2 whose name ends in `weight` and is not an
/// `nn.Embedding`'s (`*_emb.weight`).
pub fn decays(name: &str, rank: usize) -> bool {
    rank >= 2 && name.ends_with("weight") && !name.ends_with("_emb.weight")
}

/// AdamW over a fixed list of named trainable parameters.
pub struct AdamW {
    params: Vec<(String, Tensor, bool)>,
    m: Vec<Tensor>,
    v: Vec<Tensor>,
    step: u64,
    weight_decay: f64,
}

impl AdamW {
    /// AdamW with zero moments; `weight_decay` applies to the parameters [`decays`] selects.
    pub fn new(params: Vec<(String, Tensor)>, weight_decay: f64) -> Self {
        let m = params.iter().map(|(_, p)| p.zeros_like()).collect();
        let v = params.iter().map(|(_, p)| p.zeros_like()).collect();
        let params = params
            .into_iter()
            .map(|(n, p)| {
                let d = decays(&n, p.dim());
                (n, p, d)
            })
            .collect();
        Self {
            params,
            m,
            v,
            step: 0,
            weight_decay,
        }
    }

    /// Steps taken.
    pub fn step_count(&self) -> u64 {
        self.step
    }

    /// (name, first moment, second moment) per parameter.
    pub fn moments(&self) -> impl Iterator<Item = (&str, &Tensor, &Tensor)> {
        self.params
            .iter()
            .zip(self.m.iter().zip(&self.v))
            .map(|((n, _, _), (m, v))| (n.as_str(), m, v))
    }

    /// Mutable moments, for restoring a checkpoint (then [`AdamW::set_step_count`]).
    pub fn moments_mut(&mut self) -> impl Iterator<Item = (&str, &mut Tensor, &mut Tensor)> {
        self.params
            .iter()
            .zip(self.m.iter_mut().zip(self.v.iter_mut()))
            .map(|((n, _, _), (m, v))| (n.as_str(), m, v))
    }

    /// Sets the step count (restoring a checkpoint).
    pub fn set_step_count(&mut self, step: u64) {
        self.step = step;
    }

    /// Names of the parameters in the weight-decay group.
    pub fn decayed(&self) -> impl Iterator<Item = &str> {
        self.params.iter().filter(|p| p.2).map(|p| p.0.as_str())
    }

    /// Clears the gradients.
    pub fn zero_grad(&mut self) {
        for (_, p, _) in &mut self.params {
            p.zero_grad();
        }
    }

    /// Scales the gradients to a global L2 norm of at most `max_norm` (as
    /// `clip_grad_norm_`); returns the norm before clipping.
    pub fn clip_grad_norm(&mut self, max_norm: f64) -> f64 {
        tch::no_grad(|| {
            let grads: Vec<Tensor> = self
                .params
                .iter()
                .map(|(_, p, _)| p.grad())
                .filter(|g| g.defined())
                .collect();
            if grads.is_empty() {
                return 0.0;
            }
            let norms: Vec<Tensor> = grads.iter().map(|g| g.norm()).collect();
            let total = Tensor::stack(&norms, 0).norm();
            let coef = (max_norm / (&total + 1e-6)).clamp_max(1.0);
            for mut g in grads {
                g *= &coef;
            }
            total.double_value(&[])
        })
    }

    /// One step at learning rate `lr` (parameters without a gradient are left alone).
    pub fn step(&mut self, lr: f64) {
        self.step += 1;
        let t = self.step as f64;
        let bias_correction1 = 1.0 - BETA1.powf(t);
        let bias_correction2_sqrt = (1.0 - BETA2.powf(t)).sqrt();
        let step_size = lr / bias_correction1;
        let wd = self.weight_decay;
        tch::no_grad(|| {
            for (((_, p, decay), m), v) in self.params.iter_mut().zip(&mut self.m).zip(&mut self.v)
            {
                let g = p.grad();
                if !g.defined() {
                    continue;
                }
                if *decay && wd > 0.0 {
                    *p *= 1.0 - lr * wd;
                }
                let _ = m.lerp_(&g, 1.0 - BETA1);
                *v *= BETA2;
                let _ = v.addcmul_(&(&g * (1.0 - BETA2)), &g);
                let denom = v.sqrt() / bias_correction2_sqrt + EPS;
                let _ = p.addcdiv_(&(&*m * -step_size), &denom);
            }
        });
    }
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
    use tch::Kind;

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

    /// One step by hand: decoupled decay p *= 1 - lr wd, then the Adam step (the first
    /// bias-corrected step moves by lr * g / (|g| + eps)).
    #[test]
    fn matches_the_adamw_formulas() {
        let w = Tensor::from_slice(&[1.0f32, -2.0, 0.5, 3.0])
            .view([2, 2])
            .set_requires_grad(true);
        let b = Tensor::from_slice(&[1.0f32, -1.0]).set_requires_grad(true);
        let mut opt = AdamW::new(
            vec![
                ("fc.weight".into(), w.shallow_clone()),
                ("fc.bias".into(), b.shallow_clone()),
            ],
            0.1,
        );
        assert_eq!(opt.decayed().collect::<Vec<_>>(), ["fc.weight"]);
        opt.zero_grad();
        ((&w * &w).sum(Kind::Float) + (&b * 3.0).sum(Kind::Float)).backward();
        opt.step(0.01);
        let got_w = Vec::<f32>::try_from(w.flatten(0, -1)).unwrap();
        for (g, x0) in got_w.iter().zip([1.0f64, -2.0, 0.5, 3.0]) {
            let want = x0 * (1.0 - 0.01 * 0.1) - 0.01 * x0.signum();
            assert!((f64::from(*g) - want).abs() < 1e-6, "{g} vs {want}");
        }
        let got_b = Vec::<f32>::try_from(&b).unwrap();
        assert!((got_b[0] - 0.99).abs() < 1e-6 && (got_b[1] + 1.01).abs() < 1e-6);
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
