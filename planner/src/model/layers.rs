//! Building blocks shared by the PlanTF sub-networks: layers created with the original
//! parameter names and planTF's `_init_weights` initialisation, multi-head attention laid
//! out like `torch.nn.MultiheadAttention`, the small MLPs of the heads, and stochastic
//! depth (`DropPath`).
//!
//! Initialisation (only relevant when training from scratch): `Linear` xavier-uniform with
//! zero bias; `LayerNorm` and `BatchNorm1d` weight 1, bias 0; `Embedding` N(0, 0.02);
//! multi-head attention `in_proj_weight` xavier-uniform over its (3 dim, dim) shape with a
//! zero `in_proj_bias`; `Conv1d` keeps PyTorch's default (kaiming-uniform with a = sqrt 5,
//! i.e. U(-1/sqrt(fan_in), 1/sqrt(fan_in)) for weight and bias).

use std::borrow::Borrow;
use std::cell::RefCell;

use tch::nn::{self, Module, ModuleT};
use tch::{Kind, Tensor};

/// Collects the trainable tensors of a sub-network (used to count parameters).
pub(crate) trait Params {
    /// Appends every trainable tensor of `self` to `out`.
    fn params(&self, out: &mut Vec<Tensor>);
}

/// Records named intermediate tensors during a forward pass (debugging / conformance).
/// Names follow the original intermediates files: `<module path>:out`, `:out.<i>`, `:in`.
#[derive(Default)]
pub(crate) struct Taps {
    inner: RefCell<Vec<(String, Tensor)>>,
}

impl Taps {
    /// Stores `t` (a shallow clone) under `name`.
    pub(crate) fn put(&self, name: &str, t: &Tensor) {
        self.inner
            .borrow_mut()
            .push((name.to_owned(), t.shallow_clone()));
    }

    /// The recorded tensors in recording order.
    pub(crate) fn into_vec(self) -> Vec<(String, Tensor)> {
        self.inner.into_inner()
    }
}

/// Records `t` under `name` when `taps` is set.
pub(crate) fn tap(taps: Option<&Taps>, name: &str, t: &Tensor) {
    if let Some(taps) = taps {
        taps.put(name, t);
    }
}

/// Xavier (Glorot) uniform for a weight with the given fans.
pub(crate) fn xavier_uniform(fan_in: i64, fan_out: i64) -> nn::Init {
    let bound = (6.0 / (fan_in + fan_out) as f64).sqrt();
    nn::Init::Uniform {
        lo: -bound,
        up: bound,
    }
}

/// `nn.Linear(i, o, bias)` named `weight` / `bias`, xavier-uniform weight, zero bias.
pub(crate) fn linear<'a, P: Borrow<nn::Path<'a>>>(p: P, i: i64, o: i64, bias: bool) -> nn::Linear {
    nn::linear(
        p,
        i,
        o,
        nn::LinearConfig {
            ws_init: xavier_uniform(i, o),
            bs_init: Some(nn::Init::Const(0.0)),
            bias,
        },
    )
}

/// `nn.Conv1d(i, o, k, stride, padding, bias)` with PyTorch's default initialisation.
pub(crate) fn conv1d<'a, P: Borrow<nn::Path<'a>>>(
    p: P,
    i: i64,
    o: i64,
    k: i64,
    stride: i64,
    padding: i64,
    bias: bool,
) -> nn::Conv1D {
    let bound = 1.0 / ((i * k) as f64).sqrt();
    let init = nn::Init::Uniform {
        lo: -bound,
        up: bound,
    };
    nn::conv1d(
        p,
        i,
        o,
        k,
        nn::ConvConfig {
            stride,
            padding,
            bias,
            ws_init: init,
            bs_init: init,
            ..Default::default()
        },
    )
}

/// `nn.LayerNorm(d)` (eps 1e-5, weight 1, bias 0).
pub(crate) fn layer_norm<'a, P: Borrow<nn::Path<'a>>>(p: P, d: i64) -> nn::LayerNorm {
    nn::layer_norm(p, vec![d], Default::default())
}

/// `nn.Embedding(n, d)` initialised N(0, 0.02).
pub(crate) fn embedding<'a, P: Borrow<nn::Path<'a>>>(p: P, n: i64, d: i64) -> nn::Embedding {
    nn::embedding(
        p,
        n,
        d,
        nn::EmbeddingConfig {
            ws_init: nn::Init::Randn {
                mean: 0.0,
                stdev: 0.02,
            },
            ..Default::default()
        },
    )
}

impl Params for nn::Linear {
    fn params(&self, out: &mut Vec<Tensor>) {
        out.push(self.ws.shallow_clone());
        if let Some(b) = &self.bs {
            out.push(b.shallow_clone());
        }
    }
}

impl Params for nn::Conv1D {
    fn params(&self, out: &mut Vec<Tensor>) {
        out.push(self.ws.shallow_clone());
        if let Some(b) = &self.bs {
            out.push(b.shallow_clone());
        }
    }
}

impl Params for nn::LayerNorm {
    fn params(&self, out: &mut Vec<Tensor>) {
        out.extend(self.ws.iter().map(Tensor::shallow_clone));
        out.extend(self.bs.iter().map(Tensor::shallow_clone));
    }
}

impl Params for nn::Embedding {
    fn params(&self, out: &mut Vec<Tensor>) {
        out.push(self.ws.shallow_clone());
    }
}

/// `nn.BatchNorm1d(d)` (eps 1e-5, momentum 0.1, weight 1, bias 0) with the
/// `num_batches_tracked` buffer (I64 scalar, counted up by each training forward).
#[derive(Debug)]
pub(crate) struct BatchNorm1d {
    bn: nn::BatchNorm,
    num_batches_tracked: Tensor,
}

impl BatchNorm1d {
    /// Creates `weight`, `bias`, `running_mean`, `running_var`, `num_batches_tracked` under `p`.
    pub(crate) fn new<'a, P: Borrow<nn::Path<'a>>>(p: P, d: i64) -> Self {
        let p = p.borrow();
        let bn = nn::batch_norm1d(
            p,
            d,
            nn::BatchNormConfig {
                ws_init: nn::Init::Const(1.0),
                bs_init: nn::Init::Const(0.0),
                ..Default::default()
            },
        );
        let nbt = p.add(
            "num_batches_tracked",
            Tensor::zeros([], (Kind::Int64, p.device())),
            false,
        );
        Self {
            bn,
            num_batches_tracked: nbt,
        }
    }

    /// Normalises (N, d). In training with at least two rows: batch statistics and a
    /// running-stat update (as `nn.BatchNorm1d`); otherwise the running statistics (PyTorch
    /// refuses a single-row training batch; using the running statistics keeps it finite).
    pub(crate) fn forward_t(&self, x: &Tensor, train: bool) -> Tensor {
        let use_batch = train && x.size()[0] > 1;
        if use_batch {
            tch::no_grad(|| {
                let _ = self.num_batches_tracked.shallow_clone().g_add_scalar_(1);
            });
        }
        self.bn.forward_t(x, use_batch)
    }
}

impl Params for BatchNorm1d {
    fn params(&self, out: &mut Vec<Tensor>) {
        out.extend(self.bn.ws.iter().map(Tensor::shallow_clone));
        out.extend(self.bn.bs.iter().map(Tensor::shallow_clone));
    }
}

/// `torch.nn.MultiheadAttention(dim, heads, batch_first=True)` without bias_k/bias_v and
/// without dropout: `in_proj_weight` (3 dim, dim), `in_proj_bias`, `out_proj.{weight,bias}`.
#[derive(Debug)]
pub(crate) struct MultiheadAttention {
    in_proj_weight: Tensor,
    in_proj_bias: Tensor,
    out_proj: nn::Linear,
    dim: i64,
    heads: i64,
}

impl MultiheadAttention {
    /// Creates the attention under `p`.
    pub(crate) fn new<'a, P: Borrow<nn::Path<'a>>>(p: P, dim: i64, heads: i64) -> Self {
        let p = p.borrow();
        Self {
            in_proj_weight: p.var(
                "in_proj_weight",
                &[3 * dim, dim],
                xavier_uniform(dim, 3 * dim),
            ),
            in_proj_bias: p.var("in_proj_bias", &[3 * dim], nn::Init::Const(0.0)),
            out_proj: linear(p / "out_proj", dim, dim, true),
            dim,
            heads,
        }
    }

    /// Attention of `query` (B, Lq, dim) over `key_value` (B, Lk, dim); `key_padding_mask`
    /// (B, Lk) bool is true for keys to ignore. A query row whose keys are all masked
    /// gives NaN, as in PyTorch: callers make sure at least one key is visible.
    pub(crate) fn forward(
        &self,
        query: &Tensor,
        key_value: &Tensor,
        key_padding_mask: Option<&Tensor>,
    ) -> Tensor {
        let (b, lq, d) = (query.size()[0], query.size()[1], self.dim);
        let lk = key_value.size()[1];
        let (h, hd) = (self.heads, self.dim / self.heads);
        let w = |i: i64| self.in_proj_weight.narrow(0, i * d, d);
        let bias = |i: i64| self.in_proj_bias.narrow(0, i * d, d);
        let split = |x: &Tensor, l: i64| x.reshape([b, l, h, hd]).transpose(1, 2);
        let q = split(&query.linear(&w(0), Some(&bias(0))), lq) * (hd as f64).powf(-0.5);
        let k = split(&key_value.linear(&w(1), Some(&bias(1))), lk);
        let v = split(&key_value.linear(&w(2), Some(&bias(2))), lk);
        let mut logits = q.matmul(&k.transpose(-2, -1));
        if let Some(mask) = key_padding_mask {
            logits = logits.masked_fill(&mask.reshape([b, 1, 1, lk]), f64::NEG_INFINITY);
        }
        let attn = logits.softmax(-1, Kind::Float);
        let out = attn.matmul(&v).transpose(1, 2).reshape([b, lq, d]);
        self.out_proj.forward(&out)
    }
}

impl Params for MultiheadAttention {
    fn params(&self, out: &mut Vec<Tensor>) {
        out.push(self.in_proj_weight.shallow_clone());
        out.push(self.in_proj_bias.shallow_clone());
        self.out_proj.params(out);
    }
}

/// timm's `Mlp`: `fc1` -> GELU (exact erf) -> `fc2`, no dropout.
#[derive(Debug)]
pub(crate) struct GeluMlp {
    fc1: nn::Linear,
    fc2: nn::Linear,
}

impl GeluMlp {
    /// `fc1` dim -> hidden, `fc2` hidden -> dim.
    pub(crate) fn new<'a, P: Borrow<nn::Path<'a>>>(p: P, dim: i64, hidden: i64) -> Self {
        let p = p.borrow();
        Self {
            fc1: linear(p / "fc1", dim, hidden, true),
            fc2: linear(p / "fc2", hidden, dim, true),
        }
    }

    /// Applies the MLP on the last dimension.
    pub(crate) fn forward(&self, x: &Tensor) -> Tensor {
        self.fc2.forward(&self.fc1.forward(x).gelu("none"))
    }
}

impl Params for GeluMlp {
    fn params(&self, out: &mut Vec<Tensor>) {
        self.fc1.params(out);
        self.fc2.params(out);
    }
}

/// `nn.Sequential(Linear(i, h), ReLU, Linear(h, o))`: children `0` and `2`.
#[derive(Debug)]
pub(crate) struct ReluMlp {
    l0: nn::Linear,
    l2: nn::Linear,
}

impl ReluMlp {
    /// Creates `p.0` (i -> h) and `p.2` (h -> o).
    pub(crate) fn new<'a, P: Borrow<nn::Path<'a>>>(p: P, i: i64, h: i64, o: i64) -> Self {
        let p = p.borrow();
        Self {
            l0: linear(p / "0", i, h, true),
            l2: linear(p / "2", h, o, true),
        }
    }

    /// Applies the MLP on the last dimension.
    pub(crate) fn forward(&self, x: &Tensor) -> Tensor {
        self.l2.forward(&self.l0.forward(x).relu())
    }
}

impl Params for ReluMlp {
    fn params(&self, out: &mut Vec<Tensor>) {
        self.l0.params(out);
        self.l2.params(out);
    }
}

/// planTF's `build_mlp(i, [h, o], norm="ln")` and the decoder heads:
/// `Sequential(Linear(i, h), LayerNorm(h), ReLU, Linear(h, o))`: children `0`, `1`, `3`.
#[derive(Debug)]
pub(crate) struct LnMlp {
    l0: nn::Linear,
    ln1: nn::LayerNorm,
    l3: nn::Linear,
}

impl LnMlp {
    /// Creates the head; `first_bias` is false for `build_mlp` (`agent_predictor.0`).
    pub(crate) fn new<'a, P: Borrow<nn::Path<'a>>>(
        p: P,
        i: i64,
        h: i64,
        o: i64,
        first_bias: bool,
    ) -> Self {
        let p = p.borrow();
        Self {
            l0: linear(p / "0", i, h, first_bias),
            ln1: layer_norm(p / "1", h),
            l3: linear(p / "3", h, o, true),
        }
    }

    /// Applies the head on the last dimension.
    pub(crate) fn forward(&self, x: &Tensor) -> Tensor {
        self.l3
            .forward(&self.ln1.forward(&self.l0.forward(x)).relu())
    }
}

impl Params for LnMlp {
    fn params(&self, out: &mut Vec<Tensor>) {
        self.l0.params(out);
        self.ln1.params(out);
        self.l3.params(out);
    }
}

/// Stochastic depth per sample (timm's `drop_path`, `scale_by_keep`): in training each
/// sample (first dimension) is zeroed with probability `rate` and the others scaled by
/// 1 / (1 - rate). The identity in eval mode or for a zero rate. Uses torch's generator.
pub(crate) fn drop_path(x: &Tensor, rate: f64, train: bool) -> Tensor {
    if !train || rate <= 0.0 {
        return x.shallow_clone();
    }
    let keep = 1.0 - rate;
    let mut shape = vec![1i64; x.dim()];
    shape[0] = x.size()[0];
    let mut mask = Tensor::empty(shape.as_slice(), (x.kind(), x.device()));
    let _ = mask.bernoulli_float_(keep);
    x * (mask / keep)
}

/// `torch.linspace(0, end, n)` as f64 values (rates of stochastic depth).
pub(crate) fn linspace(end: f64, n: usize) -> Vec<f64> {
    match n {
        0 => vec![],
        1 => vec![0.0],
        _ => (0..n).map(|i| end * i as f64 / (n - 1) as f64).collect(),
    }
}
