//! Adam with global gradient-norm clipping, written with tensor ops so that its state
//! (first and second moments, step count) can be saved and restored exactly: tch's
//! built-in optimizers keep their state inside libtorch, out of reach of a checkpoint.
//!
//! The update is PyTorch's `torch.optim.Adam` (no weight decay, no amsgrad); the clipping is
//! `torch.nn.utils.clip_grad_norm_`.

use tch::Tensor;

use crate::AdapterError;

/// Adam's first-moment decay.
pub const BETA1: f64 = 0.9;
/// Adam's second-moment decay.
pub const BETA2: f64 = 0.999;

/// Adam over a fixed list of named parameters.
pub struct Adam {
    params: Vec<(String, Tensor)>,
    m: Vec<Tensor>,
    v: Vec<Tensor>,
    step: u64,
    eps: f64,
}

impl Adam {
    /// Adam with zero moments over `params` (the trainable tensors, named).
    pub fn new(params: Vec<(String, Tensor)>, eps: f64) -> Result<Self, AdapterError> {
        let zeros = |(_, p): &(String, Tensor)| p.f_zeros_like();
        let m = params.iter().map(zeros).collect::<Result<Vec<_>, _>>()?;
        let v = params.iter().map(zeros).collect::<Result<Vec<_>, _>>()?;
        Ok(Self {
            params,
            m,
            v,
            step: 0,
            eps,
        })
    }

    /// Number of steps taken (the exponent of the bias corrections).
    pub fn step_count(&self) -> u64 {
        self.step
    }

    /// The parameters' names and their first and second moments.
    pub fn moments(&self) -> impl Iterator<Item = (&str, &Tensor, &Tensor)> {
        self.params
            .iter()
            .zip(self.m.iter().zip(&self.v))
            .map(|((n, _), (m, v))| (n.as_str(), m, v))
    }

    /// Restores a saved state: the step count and, per parameter in the order of
    /// [`moments`](Self::moments), its first and second moments (copied in; shapes must
    /// match the parameters').
    pub fn restore(&mut self, step: u64, moments: &[(Tensor, Tensor)]) -> Result<(), AdapterError> {
        if moments.len() != self.params.len() {
            return Err(AdapterError::Shape {
                what: "Adam moment pairs",
                expected: self.params.len(),
                got: moments.len(),
            });
        }
        tch::no_grad(|| -> Result<(), AdapterError> {
            for ((m, v), (saved_m, saved_v)) in self.m.iter_mut().zip(&mut self.v).zip(moments) {
                m.f_copy_(saved_m)?;
                v.f_copy_(saved_v)?;
            }
            Ok(())
        })?;
        self.step = step;
        Ok(())
    }

    /// Clears the parameters' gradients.
    pub fn zero_grad(&mut self) {
        for (_, p) in &mut self.params {
            p.zero_grad();
        }
    }

    /// Scales the gradients so that their global L2 norm is at most `max_norm` (as torch,
    /// by `min(1, max_norm / (norm + 1e-6))`, without reading the norm back to the host).
    pub fn clip_grad_norm(&mut self, max_norm: f64) {
        tch::no_grad(|| {
            let grads: Vec<Tensor> = self.params.iter().map(|(_, p)| p.grad()).collect();
            let norms: Vec<Tensor> = grads.iter().map(|g| g.norm()).collect();
            let total = Tensor::stack(&norms, 0).norm();
            let coef = (max_norm / (total + 1e-6)).clamp_max(1.0);
            for mut g in grads {
                g *= &coef;
            }
        });
    }

    /// One Adam step at learning rate `lr` from the current gradients.
    pub fn step(&mut self, lr: f64) {
        self.step += 1;
        let t = self.step as f64;
        let bias_correction1 = 1.0 - BETA1.powf(t);
        let bias_correction2_sqrt = (1.0 - BETA2.powf(t)).sqrt();
        let step_size = lr / bias_correction1;
        tch::no_grad(|| {
            for (((_, p), m), v) in self.params.iter_mut().zip(&mut self.m).zip(&mut self.v) {
                let g = p.grad();
                let _ = m.lerp_(&g, 1.0 - BETA1);
                *v *= BETA2;
                let _ = v.addcmul_(&(&g * (1.0 - BETA2)), &g);
                let denom = v.sqrt() / bias_correction2_sqrt + self.eps;
                let _ = p.addcdiv_(&(&*m * -step_size), &denom);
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
        let mut adam = Adam::new(vec![("x".into(), x.shallow_clone())], 1e-8).unwrap();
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

    /// Gradients (3, 4) have norm 5: clipping at 1 scales them to (0.6, 0.8); clipping at
    /// 10 leaves them.
    #[test]
    fn clips_the_global_norm() {
        for (max_norm, expected) in [(1.0, [0.6f32, 0.8]), (10.0, [3.0, 4.0])] {
            let a = Tensor::zeros([1], (Kind::Float, Device::Cpu)).set_requires_grad(true);
            let b = Tensor::zeros([1], (Kind::Float, Device::Cpu)).set_requires_grad(true);
            let mut adam = Adam::new(
                vec![
                    ("a".into(), a.shallow_clone()),
                    ("b".into(), b.shallow_clone()),
                ],
                1e-8,
            )
            .unwrap();
            (&a * 3.0 + &b * 4.0).sum(Kind::Float).backward();
            adam.clip_grad_norm(max_norm);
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
}
