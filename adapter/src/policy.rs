//! The actor-critic: a Gaussian policy and a value function, two separate tanh MLPs.
//!
//! As CleanRL's `Agent`: the actor maps the (normalised) observation to the mean of a
//! diagonal Gaussian over actions; the log standard deviation is a free parameter or a
//! head on the actor's last hidden layer ([`LogStd`]); the critic maps the observation to
//! a value. Weights are orthogonal (gain sqrt(2) on hidden layers, 0.01 on the actor's
//! output, 1 on the critic's), biases zero. The random matrices of the initialisation
//! come from a ChaCha RNG seeded by the caller, not from torch's global generator, so a
//! seed gives the same network on every run and device.
//!
//! Sampling noise is an argument of [`ActorCritic::act`] for the same reason. Public
//! methods check the shapes of their tensor arguments; past that check, the tensor
//! arithmetic cannot fail on shapes and uses tch's (panicking) operators for readability.

use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use tch::{nn, Device, Kind, Tensor};

use crate::config::LogStd;
use crate::AdapterError;

/// Lower bound of a state-dependent log standard deviation.
pub const LOG_STD_MIN: f64 = -5.0;
/// Upper bound of a state-dependent log standard deviation.
pub const LOG_STD_MAX: f64 = 2.0;

/// 0.5 * ln(2 pi), the constant of the Gaussian log density.
const HALF_LN_2PI: f64 = 0.918_938_533_204_672_8;

/// A fully connected layer `y = x W^T + b`.
struct Dense {
    weight: Tensor,
    bias: Tensor,
}

impl Dense {
    /// A layer with orthogonal weights of the given gain and a constant bias, registered
    /// under `path` as `weight` and `bias`.
    fn new(
        path: nn::Path,
        rng: &mut ChaCha8Rng,
        inputs: usize,
        outputs: usize,
        gain: f64,
        bias: f64,
    ) -> Result<Self, tch::TchError> {
        let weight = path.f_var_copy("weight", &orthogonal(rng, outputs, inputs, gain)?)?;
        let bias = path.f_var_copy(
            "bias",
            &Tensor::f_full([outputs as i64], bias, (Kind::Float, Device::Cpu))?,
        )?;
        Ok(Self { weight, bias })
    }

    fn forward(&self, x: &Tensor) -> Tensor {
        x.linear(&self.weight, Some(&self.bias))
    }
}

/// Hidden layers with tanh activations.
struct Mlp {
    layers: Vec<Dense>,
}

impl Mlp {
    /// Layers of the given sizes after an input of `inputs`, registered as `path/0`, ...
    fn new(
        path: &nn::Path,
        rng: &mut ChaCha8Rng,
        inputs: usize,
        hidden: &[usize],
    ) -> Result<Self, tch::TchError> {
        let mut layers = Vec::with_capacity(hidden.len());
        let mut width = inputs;
        for (i, &size) in hidden.iter().enumerate() {
            layers.push(Dense::new(path / i, rng, width, size, 2f64.sqrt(), 0.0)?);
            width = size;
        }
        Ok(Self { layers })
    }

    fn forward(&self, x: &Tensor) -> Tensor {
        let mut h = x.shallow_clone();
        for layer in &self.layers {
            h = layer.forward(&h).tanh();
        }
        h
    }
}

/// Where the log standard deviation comes from.
enum LogStdHead {
    /// A `[1, action_size]` parameter.
    Parameter(Tensor),
    /// A linear head on the actor's last hidden layer.
    Head(Dense),
}

/// The actor-critic networks and the variable store holding their weights.
pub struct ActorCritic {
    vs: nn::VarStore,
    actor: Mlp,
    mean: Dense,
    log_std: LogStdHead,
    critic: Mlp,
    value: Dense,
    obs_size: usize,
    action_size: usize,
}

impl ActorCritic {
    /// Builds the networks on `device`, initialised from `rng` (the same RNG state gives
    /// the same weights). Variables are named `actor.hidden.{i}.weight`,
    /// `actor.mean.weight`, `actor.log_std` (or `actor.log_std.weight` for a head),
    /// `critic.hidden.{i}.bias`, `critic.value.weight`, ...
    pub fn new(
        obs_size: usize,
        action_size: usize,
        hidden: &[usize],
        log_std: LogStd,
        device: Device,
        rng: &mut ChaCha8Rng,
    ) -> Result<Self, AdapterError> {
        for (what, size) in [("observation size", obs_size), ("action size", action_size)] {
            if size == 0 {
                return Err(AdapterError::Shape {
                    what,
                    expected: 1,
                    got: 0,
                });
            }
        }
        let vs = nn::VarStore::new(device);
        let root = vs.root();
        let last = hidden.last().copied().unwrap_or(obs_size);
        let actor_path = &root / "actor";
        let actor = Mlp::new(&(&actor_path / "hidden"), rng, obs_size, hidden)?;
        let mean = Dense::new(&actor_path / "mean", rng, last, action_size, 0.01, 0.0)?;
        let log_std = match log_std {
            LogStd::StateIndependent { init } => LogStdHead::Parameter(actor_path.f_var_copy(
                "log_std",
                &Tensor::f_full([1, action_size as i64], init, (Kind::Float, Device::Cpu))?,
            )?),
            LogStd::StateDependent { init } => LogStdHead::Head(Dense::new(
                &actor_path / "log_std",
                rng,
                last,
                action_size,
                0.01,
                init,
            )?),
        };
        let critic_path = &root / "critic";
        let critic = Mlp::new(&(&critic_path / "hidden"), rng, obs_size, hidden)?;
        let value = Dense::new(&critic_path / "value", rng, last, 1, 1.0, 0.0)?;
        Ok(Self {
            vs,
            actor,
            mean,
            log_std,
            critic,
            value,
            obs_size,
            action_size,
        })
    }

    /// The name and shape of every variable [`ActorCritic::new`] creates for these sizes,
    /// sorted by name as [`ActorCritic::named_parameters`], computed without building
    /// anything (the checkpoint loader compares them with the stored tensors before it
    /// allocates a network).
    pub fn parameter_shapes(
        obs_size: usize,
        action_size: usize,
        hidden: &[usize],
        log_std: LogStd,
    ) -> Vec<(String, Vec<i64>)> {
        let (obs, act) = (obs_size as i64, action_size as i64);
        let last = hidden.last().map_or(obs, |&h| h as i64);
        let mut shapes = Vec::with_capacity(4 * hidden.len() + 6);
        for net in ["actor", "critic"] {
            let mut width = obs;
            for (i, &size) in hidden.iter().enumerate() {
                let size = size as i64;
                shapes.push((format!("{net}.hidden.{i}.weight"), vec![size, width]));
                shapes.push((format!("{net}.hidden.{i}.bias"), vec![size]));
                width = size;
            }
        }
        shapes.push(("actor.mean.weight".to_owned(), vec![act, last]));
        shapes.push(("actor.mean.bias".to_owned(), vec![act]));
        match log_std {
            LogStd::StateIndependent { .. } => {
                shapes.push(("actor.log_std".to_owned(), vec![1, act]));
            }
            LogStd::StateDependent { .. } => {
                shapes.push(("actor.log_std.weight".to_owned(), vec![act, last]));
                shapes.push(("actor.log_std.bias".to_owned(), vec![act]));
            }
        }
        shapes.push(("critic.value.weight".to_owned(), vec![1, last]));
        shapes.push(("critic.value.bias".to_owned(), vec![1]));
        shapes.sort_by(|a, b| a.0.cmp(&b.0));
        shapes
    }

    /// Length of an observation row.
    pub fn obs_size(&self) -> usize {
        self.obs_size
    }

    /// Length of an action row.
    pub fn action_size(&self) -> usize {
        self.action_size
    }

    /// The device of the weights.
    pub fn device(&self) -> Device {
        self.vs.device()
    }

    /// The variable store holding the weights.
    pub fn var_store(&self) -> &nn::VarStore {
        &self.vs
    }

    /// Every variable with its name, sorted by name (shallow copies sharing storage).
    pub fn named_parameters(&self) -> Vec<(String, Tensor)> {
        let mut params: Vec<_> = self.vs.variables().into_iter().collect();
        params.sort_by(|a, b| a.0.cmp(&b.0));
        params
    }

    /// Samples `action = mean + std * noise` for observations `[n, obs_size]` with
    /// standard normal `noise` `[n, action_size]`; returns the action `[n, action_size]`,
    /// its log probability `[n]` and the state value `[n]`. No gradient is recorded.
    pub fn act(
        &self,
        obs: &Tensor,
        noise: &Tensor,
    ) -> Result<(Tensor, Tensor, Tensor), AdapterError> {
        let n = check_rows(obs, self.obs_size, "observation tensor columns")?;
        check_shape(noise, [n, self.action_size as i64], "noise tensor elements")?;
        Ok(tch::no_grad(|| {
            let (mean, log_std) = self.distribution(obs);
            let action = &mean + log_std.exp() * noise;
            let log_prob = gaussian_log_prob(&mean, &log_std, &action);
            (action, log_prob, self.critic_value(obs))
        }))
    }

    /// Log probability `[n]` of `actions` `[n, action_size]`, entropy `[n]` of the
    /// policy and state value `[n]`, at observations `[n, obs_size]`, with gradients.
    pub fn evaluate(
        &self,
        obs: &Tensor,
        actions: &Tensor,
    ) -> Result<(Tensor, Tensor, Tensor), AdapterError> {
        let n = check_rows(obs, self.obs_size, "observation tensor columns")?;
        check_shape(
            actions,
            [n, self.action_size as i64],
            "action tensor elements",
        )?;
        let (mean, log_std) = self.distribution(obs);
        let log_prob = gaussian_log_prob(&mean, &log_std, actions);
        let entropy = (log_std + 0.5 + HALF_LN_2PI).sum_dim_intlist(-1, false, Kind::Float);
        Ok((log_prob, entropy, self.critic_value(obs)))
    }

    /// The state value `[n]` of observations `[n, obs_size]`, without gradient.
    pub fn value(&self, obs: &Tensor) -> Result<Tensor, AdapterError> {
        check_rows(obs, self.obs_size, "observation tensor columns")?;
        Ok(tch::no_grad(|| self.critic_value(obs)))
    }

    /// The policy's mean `[n, action_size]` (its deterministic action, unclipped) at
    /// observations `[n, obs_size]`, without gradient.
    pub fn mean_action(&self, obs: &Tensor) -> Result<Tensor, AdapterError> {
        check_rows(obs, self.obs_size, "observation tensor columns")?;
        Ok(tch::no_grad(|| self.mean.forward(&self.actor.forward(obs))))
    }

    /// Mean and log standard deviation, both `[n, action_size]`.
    fn distribution(&self, obs: &Tensor) -> (Tensor, Tensor) {
        let h = self.actor.forward(obs);
        let mean = self.mean.forward(&h);
        let log_std = match &self.log_std {
            LogStdHead::Parameter(log_std) => log_std.expand_as(&mean),
            LogStdHead::Head(head) => head.forward(&h).clamp(LOG_STD_MIN, LOG_STD_MAX),
        };
        (mean, log_std)
    }

    fn critic_value(&self, obs: &Tensor) -> Tensor {
        self.value
            .forward(&self.critic.forward(obs))
            .squeeze_dim(-1)
    }
}

/// Log density `[n]` of `action` under the diagonal Gaussian (`[n, action_size]` each).
fn gaussian_log_prob(mean: &Tensor, log_std: &Tensor, action: &Tensor) -> Tensor {
    let z = (action - mean) / log_std.exp();
    (z.square() * -0.5 - log_std - HALF_LN_2PI).sum_dim_intlist(-1, false, Kind::Float)
}

/// Checks that `t` is a float matrix with `cols` columns; returns its number of rows.
fn check_rows(t: &Tensor, cols: usize, what: &'static str) -> Result<i64, AdapterError> {
    match t.size().as_slice() {
        [n, c] if *c == cols as i64 && t.kind() == Kind::Float => Ok(*n),
        _ => Err(AdapterError::Shape {
            what,
            expected: cols,
            got: shape_numel(t),
        }),
    }
}

/// Checks that `t` is a float tensor of the given shape.
fn check_shape(t: &Tensor, shape: [i64; 2], what: &'static str) -> Result<(), AdapterError> {
    if t.size() == shape && t.kind() == Kind::Float {
        Ok(())
    } else {
        Err(AdapterError::Shape {
            what,
            expected: (shape[0] * shape[1]) as usize,
            got: shape_numel(t),
        })
    }
}

fn shape_numel(t: &Tensor) -> usize {
    t.size().iter().product::<i64>().max(0) as usize
}

/// An orthogonal `[rows, cols]` matrix scaled by `gain`, as `torch.nn.init.orthogonal_`:
/// the Q factor of a standard normal matrix (tall side first), its columns' signs fixed by
/// R's diagonal so that the distribution is uniform (Haar).
fn orthogonal(
    rng: &mut ChaCha8Rng,
    rows: usize,
    cols: usize,
    gain: f64,
) -> Result<Tensor, tch::TchError> {
    let (tall, short) = if rows < cols {
        (cols, rows)
    } else {
        (rows, cols)
    };
    let normal: Vec<f64> = (0..tall * short)
        .map(|_| rng.sample(StandardNormal))
        .collect();
    let a = Tensor::f_from_slice(&normal)?.f_view([tall as i64, short as i64])?;
    let (q, r) = Tensor::f_linalg_qr(&a, "reduced")?;
    let q = q.f_mul(&r.f_diag(0)?.f_sign()?)?;
    let q = if rows < cols { q.f_tr()? } else { q };
    q.f_mul_scalar(gain)?.f_to_kind(Kind::Float)?.f_contiguous()
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;

    use super::*;

    fn rng() -> ChaCha8Rng {
        ChaCha8Rng::seed_from_u64(7)
    }

    #[test]
    fn orthogonal_rows_or_columns_are_orthonormal_times_gain() {
        for (rows, cols) in [(64, 5), (3, 64), (16, 16)] {
            let w = orthogonal(&mut rng(), rows, cols, 2.0).unwrap();
            assert_eq!(w.size(), [rows as i64, cols as i64]);
            let gram = if rows >= cols {
                w.tr().matmul(&w)
            } else {
                w.matmul(&w.tr())
            };
            let k = rows.min(cols) as i64;
            let err = (gram - Tensor::eye(k, (Kind::Float, Device::Cpu)) * 4.0)
                .abs()
                .max();
            assert!(err.double_value(&[]) < 1e-5);
        }
    }

    #[test]
    fn same_seed_same_weights_and_names() {
        let build = || {
            ActorCritic::new(
                3,
                2,
                &[8, 8],
                LogStd::StateDependent { init: -0.5 },
                Device::Cpu,
                &mut rng(),
            )
            .unwrap()
        };
        let (a, b) = (build(), build());
        let (pa, pb) = (a.named_parameters(), b.named_parameters());
        let names: Vec<&str> = pa.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(
            names,
            [
                "actor.hidden.0.bias",
                "actor.hidden.0.weight",
                "actor.hidden.1.bias",
                "actor.hidden.1.weight",
                "actor.log_std.bias",
                "actor.log_std.weight",
                "actor.mean.bias",
                "actor.mean.weight",
                "critic.hidden.0.bias",
                "critic.hidden.0.weight",
                "critic.hidden.1.bias",
                "critic.hidden.1.weight",
                "critic.value.bias",
                "critic.value.weight",
            ]
        );
        for ((_, x), (_, y)) in pa.iter().zip(&pb) {
            assert!(x.equal(y));
        }
    }

    #[test]
    fn parameter_shapes_are_those_of_the_built_network() {
        for hidden in [vec![], vec![8], vec![8, 5, 3]] {
            for log_std in [
                LogStd::StateIndependent { init: 0.0 },
                LogStd::StateDependent { init: 0.0 },
            ] {
                let built = ActorCritic::new(3, 2, &hidden, log_std, Device::Cpu, &mut rng())
                    .unwrap()
                    .named_parameters()
                    .into_iter()
                    .map(|(name, t)| (name, t.size()))
                    .collect::<Vec<_>>();
                assert_eq!(
                    ActorCritic::parameter_shapes(3, 2, &hidden, log_std),
                    built,
                    "{hidden:?} {log_std:?}"
                );
            }
        }
    }

    /// With zero noise the action is the mean; the log probability and entropy match the
    /// closed forms of a Gaussian with the initial log std; evaluate agrees with act.
    #[test]
    fn act_and_evaluate_agree_with_the_gaussian_formulas() {
        let init = -0.5;
        let policy = ActorCritic::new(
            3,
            2,
            &[16],
            LogStd::StateIndependent { init },
            Device::Cpu,
            &mut rng(),
        )
        .unwrap();
        let obs = Tensor::from_slice(&[0.1f32, -0.2, 0.3, 1.0, 0.5, -1.0]).view([2, 3]);
        let zeros = Tensor::zeros([2, 2], (Kind::Float, Device::Cpu));
        let (action, log_prob, value) = policy.act(&obs, &zeros).unwrap();
        assert!(action.equal(&policy.mean_action(&obs).unwrap()));
        let expected = -2.0 * (init + HALF_LN_2PI);
        assert!((log_prob.double_value(&[0]) - expected).abs() < 1e-5);
        let (lp, entropy, v) = policy.evaluate(&obs, &action).unwrap();
        assert!((lp - &log_prob).abs().max().double_value(&[]) < 1e-6);
        assert!((entropy.double_value(&[1]) - 2.0 * (0.5 + HALF_LN_2PI + init)).abs() < 1e-5);
        assert!(v.equal(&value));
        assert!(policy
            .act(&obs, &Tensor::zeros([2, 3], (Kind::Float, Device::Cpu)))
            .is_err());
    }
}
