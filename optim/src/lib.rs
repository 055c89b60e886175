//! AdamW (PyTorch's `torch.optim.AdamW`: decoupled weight decay; `torch.optim.Adam` when no
//! parameter decays) with global gradient-norm clipping (`clip_grad_norm_`), written with
//! tensor ops so that its state (first and second moments, step count) can be saved and
//! restored exactly: tch's built-in optimizers keep theirs inside libtorch, out of reach of
//! a checkpoint. Both of gapsim's trainers use it: PPO for the RL adapter (Adam) and PlanTF's
//! imitation training (AdamW with planTF's weight-decay groups).

use tch::{TchError, Tensor};

/// First-moment decay.
pub const BETA1: f64 = 0.9;
/// Second-moment decay.
pub const BETA2: f64 = 0.999;

/// Errors restoring an optimizer state.
#[derive(Debug, thiserror::Error)]
pub enum OptimError {
    /// The saved state has another number of moment pairs than there are parameters.
    #[error("optimizer state: {got} moment pairs for {expected} parameters")]
    MomentCount {
        /// Parameters.
        expected: usize,
        /// Moment pairs given.
        got: usize,
    },
    /// A saved moment does not have its parameter's shape.
    #[error(
        "optimizer state: the moments of `{name}` have shape {got:?}, the parameter {expected:?}"
    )]
    MomentShape {
        /// Parameter name.
        name: String,
        /// The parameter's shape.
        expected: Vec<i64>,
        /// The saved moment's shape.
        got: Vec<i64>,
    },
    /// A libtorch operation failed.
    #[error("torch: {0}")]
    Torch(#[from] TchError),
}

/// One optimised tensor.
struct Param {
    name: String,
    tensor: Tensor,
    decay: bool,
    m: Tensor,
    v: Tensor,
}

/// AdamW over a fixed list of named trainable parameters.
pub struct AdamW {
    params: Vec<Param>,
    step: u64,
    eps: f64,
    weight_decay: f64,
}

impl AdamW {
    /// Adam (no weight decay) with zero moments over `params`, denominator epsilon `eps`
    /// (torch's default is 1e-8).
    pub fn new(params: Vec<(String, Tensor)>, eps: f64) -> Result<Self, OptimError> {
        let params = params
            .into_iter()
            .map(|(name, tensor)| {
                Ok(Param {
                    m: tensor.f_zeros_like()?,
                    v: tensor.f_zeros_like()?,
                    name,
                    tensor,
                    decay: false,
                })
            })
            .collect::<Result<_, TchError>>()?;
        Ok(Self {
            params,
            step: 0,
            eps,
            weight_decay: 0.0,
        })
    }

    /// Decoupled weight decay `weight_decay` on the parameters `decays(name, rank)` selects
    /// (PyTorch's parameter groups with and without decay).
    pub fn with_weight_decay(
        mut self,
        weight_decay: f64,
        decays: impl Fn(&str, usize) -> bool,
    ) -> Self {
        for p in &mut self.params {
            p.decay = decays(&p.name, p.tensor.dim());
        }
        self.weight_decay = weight_decay;
        self
    }

    /// Steps taken (the exponent of the bias corrections).
    pub fn step_count(&self) -> u64 {
        self.step
    }

    /// (name, first moment, second moment) per parameter, in the order of construction.
    pub fn moments(&self) -> impl Iterator<Item = (&str, &Tensor, &Tensor)> {
        self.params.iter().map(|p| (p.name.as_str(), &p.m, &p.v))
    }

    /// Names of the parameters that decay (for the tests).
    #[cfg(test)]
    fn decayed(&self) -> impl Iterator<Item = &str> {
        self.params
            .iter()
            .filter(|p| p.decay)
            .map(|p| p.name.as_str())
    }

    /// Restores a saved state: the step count and, per parameter in the order of
    /// [`moments`](Self::moments), its first and second moments (copied onto the
    /// parameter's device; shapes must match the parameters').
    pub fn restore(&mut self, step: u64, moments: &[(Tensor, Tensor)]) -> Result<(), OptimError> {
        if moments.len() != self.params.len() {
            return Err(OptimError::MomentCount {
                expected: self.params.len(),
                got: moments.len(),
            });
        }
        for (p, (m, v)) in self.params.iter().zip(moments) {
            let expected = p.tensor.size();
            for saved in [m, v] {
                if saved.size() != expected {
                    return Err(OptimError::MomentShape {
                        name: p.name.clone(),
                        expected,
                        got: saved.size(),
                    });
                }
            }
        }
        tch::no_grad(|| -> Result<(), TchError> {
            for (p, (m, v)) in self.params.iter_mut().zip(moments) {
                p.m.f_copy_(m)?;
                p.v.f_copy_(v)?;
            }
            Ok(())
        })?;
        self.step = step;
        Ok(())
    }

    /// Clears the gradients.
    pub fn zero_grad(&mut self) {
        for p in &mut self.params {
            p.tensor.zero_grad();
        }
    }

    /// Scales the gradients so that their global L2 norm is at most `max_norm` (as torch,
    /// by `min(1, max_norm / (norm + 1e-6))`, on the parameters' device) and returns the
    /// norm before clipping as a scalar tensor (not read back to the host; `None` when no
    /// parameter has a gradient).
    pub fn clip_grad_norm(&mut self, max_norm: f64) -> Option<Tensor> {
        tch::no_grad(|| {
            let grads: Vec<Tensor> = self
                .params
                .iter()
                .map(|p| p.tensor.grad())
                .filter(|g| g.defined())
                .collect();
            if grads.is_empty() {
                return None;
            }
            let norms: Vec<Tensor> = grads.iter().map(|g| g.norm()).collect();
            let total = Tensor::stack(&norms, 0).norm();
            let coef = (max_norm / (&total + 1e-6)).clamp_max(1.0);
            for mut g in grads {
                g *= &coef;
            }
            Some(total)
        })
    }

    /// One step at learning rate `lr` from the current gradients (parameters without a
    /// gradient are left alone).
    pub fn step(&mut self, lr: f64) {
        self.step += 1;
        let t = self.step as f64;
        let bias_correction1 = 1.0 - BETA1.powf(t);
        let bias_correction2_sqrt = (1.0 - BETA2.powf(t)).sqrt();
        let step_size = lr / bias_correction1;
        let (wd, eps) = (self.weight_decay, self.eps);
        tch::no_grad(|| {
            for p in &mut self.params {
                let g = p.tensor.grad();
                if !g.defined() {
                    continue;
                }
                if p.decay && wd > 0.0 {
                    p.tensor *= 1.0 - lr * wd;
                }
                let _ = p.m.lerp_(&g, 1.0 - BETA1);
                p.v *= BETA2;
                let _ = p.v.addcmul_(&(&g * (1.0 - BETA2)), &g);
                let denom = p.v.sqrt() / bias_correction2_sqrt + eps;
                let _ = p.tensor.addcdiv_(&(&p.m * -step_size), &denom);
            }
        });
    }
}

#[cfg(test)]
mod tests {
    use tch::{Device, Kind};

    use super::*;

    /// Two steps on f(x) = sum(x^2) by hand: with g = 2x, the first bias-corrected step
    /// moves each component by lr * g / (|g| + eps) ~ lr; the second by the same formula
    /// from the updated moments.
    #[test]
    fn matches_the_adam_formulas() {
        let x = Tensor::from_slice(&[1.0f32, -2.0]).set_requires_grad(true);
        let mut adam = AdamW::new(vec![("x".into(), x.shallow_clone())], 1e-8).unwrap();
        let lr = 0.1;
        let (mut m, mut v, mut xs) = ([0.0f64; 2], [0.0f64; 2], [1.0f64, -2.0]);
        for step in 1..=2 {
            adam.zero_grad();
            (&x * &x).sum(Kind::Float).backward();
            adam.step(lr);
            for i in 0..2 {
                let g = 2.0 * xs[i];
                m[i] = BETA1 * m[i] + (1.0 - BETA1) * g;
                v[i] = BETA2 * v[i] + (1.0 - BETA2) * g * g;
                let m_hat = m[i] / (1.0 - BETA1.powi(step));
                let v_hat = v[i] / (1.0 - BETA2.powi(step));
                xs[i] -= lr * m_hat / (v_hat.sqrt() + 1e-8);
            }
        }
        let got = Vec::<f32>::try_from(&x).unwrap();
        for i in 0..2 {
            assert!(
                (f64::from(got[i]) - xs[i]).abs() < 1e-6,
                "{got:?} vs {xs:?}"
            );
        }
        assert_eq!(adam.step_count(), 2);
    }

    /// One step by hand: decoupled decay p *= 1 - lr wd on the selected tensor only, then
    /// the Adam step (the first bias-corrected step moves by lr * g / (|g| + eps)).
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
            1e-8,
        )
        .unwrap()
        .with_weight_decay(0.1, |name, rank| rank >= 2 && name.ends_with("weight"));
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

    /// Gradients (3, 4) have norm 5: clipping at 1 scales them to (0.6, 0.8); clipping at
    /// 10 leaves them; the norm before clipping is returned either way.
    #[test]
    fn clips_the_global_norm() {
        for (max_norm, expected) in [(1.0, [0.6f32, 0.8]), (10.0, [3.0, 4.0])] {
            let a = Tensor::zeros([1], (Kind::Float, Device::Cpu)).set_requires_grad(true);
            let b = Tensor::zeros([1], (Kind::Float, Device::Cpu)).set_requires_grad(true);
            let mut adam = AdamW::new(
                vec![
                    ("a".into(), a.shallow_clone()),
                    ("b".into(), b.shallow_clone()),
                ],
                1e-8,
            )
            .unwrap();
            (&a * 3.0 + &b * 4.0).sum(Kind::Float).backward();
            let norm = adam.clip_grad_norm(max_norm).unwrap();
            assert!((norm.double_value(&[]) - 5.0).abs() < 1e-5);
            let got = [
                a.grad().double_value(&[0]) as f32,
                b.grad().double_value(&[0]) as f32,
            ];
            assert!(
                (got[0] - expected[0]).abs() < 1e-5 && (got[1] - expected[1]).abs() < 1e-5,
                "{got:?}"
            );
        }
    }

    /// A restored state continues exactly as the uninterrupted optimizer; a state of the
    /// wrong count or shape is refused with the parameter named.
    #[test]
    fn restores_its_state_exactly() {
        let run = |split: Option<usize>| {
            let x = Tensor::from_slice(&[0.5f32, -1.5, 2.0]).set_requires_grad(true);
            let mut opt = AdamW::new(vec![("x".into(), x.shallow_clone())], 1e-8).unwrap();
            for k in 0..4 {
                if split == Some(k) {
                    let saved: Vec<(Tensor, Tensor)> = opt
                        .moments()
                        .map(|(_, m, v)| (m.copy(), v.copy()))
                        .collect();
                    let step = opt.step_count();
                    opt = AdamW::new(vec![("x".into(), x.shallow_clone())], 1e-8).unwrap();
                    opt.restore(step, &saved).unwrap();
                }
                opt.zero_grad();
                (&x * &x * &x).sum(Kind::Float).backward();
                opt.step(0.05);
            }
            Vec::<f32>::try_from(&x).unwrap()
        };
        assert_eq!(run(None), run(Some(2)));

        let x = Tensor::zeros([3], (Kind::Float, Device::Cpu)).set_requires_grad(true);
        let mut opt = AdamW::new(vec![("x".into(), x.shallow_clone())], 1e-8).unwrap();
        assert!(matches!(
            opt.restore(1, &[]),
            Err(OptimError::MomentCount {
                expected: 1,
                got: 0
            })
        ));
        let wrong = Tensor::zeros([2], (Kind::Float, Device::Cpu));
        let err = opt.restore(1, &[(wrong.copy(), wrong)]).unwrap_err();
        assert!(err.to_string().contains("`x`"), "{err}");
    }
}
