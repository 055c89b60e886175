//! The fusion transformer: planTF's pre-norm `TransformerEncoderLayer` over the agent and
//! polygon tokens.

use std::borrow::Borrow;

use tch::nn::{self, Module};
use tch::Tensor;

use super::layers::{drop_path, layer_norm, GeluMlp, MultiheadAttention, Params};

/// Hidden width of the fusion MLP relative to `dim` (planTF's `mlp_ratio = 4`).
const MLP_RATIO: i64 = 4;

/// `encoder_blocks.i`: `x + DropPath(attn(norm1(x)))`, then `x + DropPath(mlp(norm2(x)))`,
/// with `attn` = `nn.MultiheadAttention(dim, heads, batch_first)` (in-proj bias, no
/// bias_k/bias_v) and `mlp` dim -> 4 dim -> dim (GELU).
#[derive(Debug)]
pub struct TransformerBlock {
    norm1: nn::LayerNorm,
    attn: MultiheadAttention,
    norm2: nn::LayerNorm,
    mlp: GeluMlp,
    drop_path: f64,
}

impl TransformerBlock {
    /// Creates the block under `p` with stochastic-depth rate `drop_path`.
    pub fn new<'a, P: Borrow<nn::Path<'a>>>(p: P, dim: i64, heads: i64, drop_path: f64) -> Self {
        let p = p.borrow();
        Self {
            norm1: layer_norm(p / "norm1", dim),
            attn: MultiheadAttention::new(p / "attn", dim, heads),
            norm2: layer_norm(p / "norm2", dim),
            mlp: GeluMlp::new(p / "mlp", dim, dim * MLP_RATIO),
            drop_path,
        }
    }

    /// x (B, S, dim); `key_padding_mask` (B, S) bool, true for tokens to ignore as keys.
    pub fn forward_t(&self, x: &Tensor, key_padding_mask: &Tensor, train: bool) -> Tensor {
        let h = self.norm1.forward(x);
        let a = self.attn.forward(&h, &h, Some(key_padding_mask));
        let x = x + drop_path(&a, self.drop_path, train);
        let m = self.mlp.forward(&self.norm2.forward(&x));
        &x + drop_path(&m, self.drop_path, train)
    }
}

impl Params for TransformerBlock {
    fn params(&self, out: &mut Vec<Tensor>) {
        self.norm1.params(out);
        self.attn.params(out);
        self.norm2.params(out);
        self.mlp.params(out);
    }
}
