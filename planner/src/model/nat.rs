//! 1-D neighbourhood attention (NATTEN 0.14.6 `NeighborhoodAttention1D`, dilation 1) and
//! the NAT transformer layer built on it.
//!
//! For a sequence of length L, kernel k and r = k / 2, query i attends to the k keys
//! j = s_i .. s_i + k - 1 with s_i = min(max(i - r, 0), L - k) (the window is shifted, not
//! clipped, at the ends), with logit q_i . k_j + rpb[head, (j - i) + (k - 1)] and q scaled
//! by d^-0.5. A sequence shorter than k is right-padded with zeros (before `qkv`) and the
//! output cropped back, as NATTEN does.
//!
//! Implementation: a dense (L, L) logit matrix plus a bias that is the relative position
//! bias inside the window and -inf outside it, then a softmax over all L keys. The
//! excluded keys get exactly zero weight, so this is the same function as NATTEN's
//! k-neighbour softmax (up to float summation order).

use std::borrow::Borrow;

use tch::nn::{self, Module};
use tch::{Device, Kind, Tensor};

use super::layers::{drop_path, layer_norm, linear, tap, GeluMlp, Params, Taps};

/// Window start of query `i` in a sequence of `len` with kernel `kernel` (`len >= kernel`).
pub fn window_start(i: i64, len: i64, kernel: i64) -> i64 {
    (i - kernel / 2).max(0).min(len - kernel)
}

/// NATTEN's `NeighborhoodAttention1D(dim, kernel_size, num_heads)`: `qkv` Linear(C, 3C),
/// `rpb` (heads, 2k - 1), `proj` Linear(C, C).
#[derive(Debug)]
pub struct NeighborhoodAttention1d {
    qkv: nn::Linear,
    proj: nn::Linear,
    rpb: Tensor,
    heads: i64,
    kernel: i64,
}

impl NeighborhoodAttention1d {
    /// Creates `qkv`, `rpb` (truncated normal, std 0.02) and `proj` under `p`.
    pub fn new<'a, P: Borrow<nn::Path<'a>>>(p: P, dim: i64, heads: i64, kernel: i64) -> Self {
        let p = p.borrow();
        let qkv = linear(p / "qkv", dim, 3 * dim, true);
        let rpb = p.var(
            "rpb",
            &[heads, 2 * kernel - 1],
            nn::Init::Randn {
                mean: 0.0,
                stdev: 0.02,
            },
        );
        // timm's trunc_normal_(std=0.02) truncates at +-2 (absolute).
        tch::no_grad(|| {
            let _ = rpb.shallow_clone().clamp_(-2.0, 2.0);
        });
        let proj = linear(p / "proj", dim, dim, true);
        Self {
            qkv,
            proj,
            rpb,
            heads,
            kernel,
        }
    }

    /// The (heads, L, L) additive bias: rpb inside each query's window, -inf outside.
    fn window_bias(&self, len: i64, device: Device) -> Tensor {
        let k = self.kernel;
        let n = (len * len) as usize;
        let mut rel = vec![0i64; n];
        let mut outside = vec![true; n];
        for i in 0..len {
            let s = window_start(i, len, k);
            for j in s..s + k {
                let at = (i * len + j) as usize;
                rel[at] = j - i + k - 1;
                outside[at] = false;
            }
        }
        let rel = Tensor::from_slice(&rel).to_device(device);
        let outside = Tensor::from_slice(&outside)
            .reshape([1, len, len])
            .to_device(device);
        self.rpb
            .index_select(1, &rel)
            .reshape([self.heads, len, len])
            .masked_fill(&outside, f64::NEG_INFINITY)
    }

    /// Applies the attention to x (N, L, C).
    pub fn forward(&self, x: &Tensor) -> Tensor {
        let size = x.size();
        let (n, l0, c) = (size[0], size[1], size[2]);
        let (x, l) = if l0 < self.kernel {
            (x.constant_pad_nd([0, 0, 0, self.kernel - l0]), self.kernel)
        } else {
            (x.shallow_clone(), l0)
        };
        let (h, hd) = (self.heads, c / self.heads);
        let qkv = self
            .qkv
            .forward(&x)
            .reshape([n, l, 3, h, hd])
            .permute([2, 0, 3, 1, 4]);
        let q = qkv.get(0) * (hd as f64).powf(-0.5);
        let (k, v) = (qkv.get(1), qkv.get(2));
        let logits = q.matmul(&k.transpose(-2, -1)) + self.window_bias(l, x.device()).unsqueeze(0);
        let attn = logits.softmax(-1, Kind::Float);
        let mut out = attn.matmul(&v).permute([0, 2, 1, 3]).reshape([n, l, c]);
        if l0 < l {
            out = out.narrow(1, 0, l0);
        }
        self.proj.forward(&out)
    }
}

impl Params for NeighborhoodAttention1d {
    fn params(&self, out: &mut Vec<Tensor>) {
        self.qkv.params(out);
        out.push(self.rpb.shallow_clone());
        self.proj.params(out);
    }
}

/// NAT layer: `x + DropPath(attn(norm1(x)))`, then `x + DropPath(mlp(norm2(x)))`.
#[derive(Debug)]
pub(crate) struct NatLayer {
    norm1: nn::LayerNorm,
    attn: NeighborhoodAttention1d,
    norm2: nn::LayerNorm,
    mlp: GeluMlp,
    drop_path: f64,
}

impl NatLayer {
    /// Creates `norm1`, `attn`, `norm2`, `mlp.fc1/fc2` (hidden `mlp_ratio * dim`).
    pub(crate) fn new<'a, P: Borrow<nn::Path<'a>>>(
        p: P,
        dim: i64,
        heads: i64,
        kernel: i64,
        mlp_ratio: i64,
        drop_path: f64,
    ) -> Self {
        let p = p.borrow();
        Self {
            norm1: layer_norm(p / "norm1", dim),
            attn: NeighborhoodAttention1d::new(p / "attn", dim, heads, kernel),
            norm2: layer_norm(p / "norm2", dim),
            mlp: GeluMlp::new(p / "mlp", dim, dim * mlp_ratio),
            drop_path,
        }
    }

    /// x (N, L, C) -> (N, L, C). Records `<name>.attn:in` / `:out` in `taps`.
    pub(crate) fn forward_t(
        &self,
        x: &Tensor,
        train: bool,
        taps: Option<&Taps>,
        name: &str,
    ) -> Tensor {
        let a_in = self.norm1.forward(x);
        let a = self.attn.forward(&a_in);
        tap(taps, &format!("{name}.attn:in"), &a_in);
        tap(taps, &format!("{name}.attn:out"), &a);
        let x = x + drop_path(&a, self.drop_path, train);
        let m = self.mlp.forward(&self.norm2.forward(&x));
        &x + drop_path(&m, self.drop_path, train)
    }
}

impl Params for NatLayer {
    fn params(&self, out: &mut Vec<Tensor>) {
        self.norm1.params(out);
        self.attn.params(out);
        self.norm2.params(out);
        self.mlp.params(out);
    }
}
