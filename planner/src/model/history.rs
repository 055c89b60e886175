//! The agent history encoder (planTF's `NATSequenceEncoder`): a Conv1d tokenizer, three
//! levels of neighbourhood-attention layers with stride-2 convolutional downsampling, and a
//! feature pyramid (lateral convs, top-down linear upsampling, a final conv) whose last time
//! step is the agent's history encoding. Also the per-step input features.

use std::borrow::Borrow;

use tch::nn::{self, Module};
use tch::Tensor;

use super::layers::{conv1d, layer_norm, linspace, tap, Params, Taps};
use super::nat::NatLayer;

/// Level sizes of the encoder (planTF's defaults): layers, heads and kernel per level.
const DEPTHS: [usize; 3] = [2, 2, 2];
const HEADS: [i64; 3] = [2, 4, 8];
const KERNELS: [i64; 3] = [3, 3, 5];
const MLP_RATIO: i64 = 3;

/// The 9 channels of each of the T - 1 history difference steps of every agent:
/// `[dx, dy, dvx, dvy, cos dθ, sin dθ, width, length, pair valid]`, where a difference is
/// taken only where both steps t and t + 1 are valid (`torch.where`, zero elsewhere, so an
/// invalid step has cos 1, sin 0), and the shape is that of step t + 1 (`shape[:, :, 1:]`).
///
/// Inputs are the batch's agent tensors already cut to the T history frames. Returns
/// (B, A, T - 1, 9).
pub fn history_features(
    position: &Tensor,
    heading: &Tensor,
    velocity: &Tensor,
    shape: &Tensor,
    valid: &Tensor,
) -> Tensor {
    let t = valid.size()[2];
    let pair = valid
        .narrow(2, 1, t - 1)
        .logical_and(&valid.narrow(2, 0, t - 1));
    let to_vector = |f: &Tensor| {
        let diff = f.narrow(2, 1, t - 1) - f.narrow(2, 0, t - 1);
        let mut mask = pair.shallow_clone();
        while mask.dim() < diff.dim() {
            mask = mask.unsqueeze(-1);
        }
        diff.where_self(&mask, &diff.zeros_like())
    };
    let dh = to_vector(heading);
    Tensor::cat(
        &[
            to_vector(position),
            to_vector(velocity),
            Tensor::stack(&[dh.cos(), dh.sin()], -1),
            shape.narrow(2, 1, t - 1),
            pair.to_kind(position.kind()).unsqueeze(-1),
        ],
        -1,
    )
}

/// `ConvDownsampler`: `reduction` Conv1d(d, 2d, k3, stride 2, p1, no bias) + `norm`.
#[derive(Debug)]
struct Downsample {
    reduction: nn::Conv1D,
    norm: nn::LayerNorm,
}

impl Downsample {
    fn new(p: &nn::Path, dim: i64) -> Self {
        Self {
            reduction: conv1d(p / "reduction", dim, 2 * dim, 3, 2, 1, false),
            norm: layer_norm(p / "norm", 2 * dim),
        }
    }

    /// (N, L, d) -> (N, ceil(L / 2), 2d).
    fn forward(&self, x: &Tensor) -> Tensor {
        let y = self
            .reduction
            .forward(&x.permute([0, 2, 1]))
            .permute([0, 2, 1]);
        self.norm.forward(&y)
    }
}

impl Params for Downsample {
    fn params(&self, out: &mut Vec<Tensor>) {
        self.reduction.params(out);
        self.norm.params(out);
    }
}

/// `NATBlock`: the layers of one level and the optional downsampler.
#[derive(Debug)]
struct NatLevel {
    blocks: Vec<NatLayer>,
    downsample: Option<Downsample>,
}

impl Params for NatLevel {
    fn params(&self, out: &mut Vec<Tensor>) {
        self.blocks.iter().for_each(|b| b.params(out));
        if let Some(d) = &self.downsample {
            d.params(out);
        }
    }
}

/// planTF's `NATSequenceEncoder(in_chans, embed_dim, drop_path_rate)` with its default
/// levels (dims e, 2e, 4e; heads 2/4/8; kernels 3/3/5; 2 layers each; MLP ratio 3). The
/// stochastic-depth rates are linspace(0, drop_path, 6) over the 6 layers.
#[derive(Debug)]
pub struct NatSequenceEncoder {
    embed: nn::Conv1D,
    levels: Vec<NatLevel>,
    norms: Vec<nn::LayerNorm>,
    lateral_convs: Vec<nn::Conv1D>,
    fpn_conv: nn::Conv1D,
    out_dim: i64,
}

impl NatSequenceEncoder {
    /// Creates `embed.proj`, `levels.*`, `norm{0,1,2}`, `lateral_convs.*`, `fpn_conv`.
    pub fn new<'a, P: Borrow<nn::Path<'a>>>(
        p: P,
        in_chans: i64,
        embed_dim: i64,
        drop_path: f64,
    ) -> Self {
        let p = p.borrow();
        let embed = conv1d(p / "embed" / "proj", in_chans, embed_dim, 3, 1, 1, true);
        let dpr = linspace(drop_path, DEPTHS.iter().sum());
        let dims: Vec<i64> = (0..3).map(|i| embed_dim << i).collect();
        let mut levels = Vec::new();
        let mut layer = 0;
        for i in 0..3 {
            let lp = p / "levels" / i;
            let blocks = (0..DEPTHS[i])
                .map(|j| {
                    let b = NatLayer::new(
                        &lp / "blocks" / j,
                        dims[i],
                        HEADS[i],
                        KERNELS[i],
                        MLP_RATIO,
                        dpr[layer],
                    );
                    layer += 1;
                    b
                })
                .collect();
            let downsample = (i < 2).then(|| Downsample::new(&(&lp / "downsample"), dims[i]));
            levels.push(NatLevel { blocks, downsample });
        }
        let out_dim = dims[2];
        let norms = (0..3)
            .map(|i| layer_norm(p / format!("norm{i}"), dims[i]))
            .collect();
        let lateral_convs = (0..3)
            .map(|i| conv1d(p / "lateral_convs" / i, dims[i], out_dim, 3, 1, 1, true))
            .collect();
        let fpn_conv = conv1d(p / "fpn_conv", out_dim, out_dim, 3, 1, 1, true);
        Self {
            embed,
            levels,
            norms,
            lateral_convs,
            fpn_conv,
            out_dim,
        }
    }

    /// Width of the encoding (4 `embed_dim`).
    pub fn out_dim(&self) -> i64 {
        self.out_dim
    }

    /// x (N, in_chans, L) -> (N, out_dim): the last step of the pyramid's output.
    /// `name` prefixes the recorded intermediates.
    pub(crate) fn forward_t(
        &self,
        x: &Tensor,
        train: bool,
        taps: Option<&Taps>,
        name: &str,
    ) -> Tensor {
        let mut x = self.embed.forward(x).permute([0, 2, 1]);
        tap(taps, &format!("{name}.embed:out"), &x);
        let mut outs = Vec::with_capacity(self.levels.len());
        for (i, level) in self.levels.iter().enumerate() {
            for (j, block) in level.blocks.iter().enumerate() {
                x = block.forward_t(&x, train, taps, &format!("{name}.levels.{i}.blocks.{j}"));
            }
            let xo = x.shallow_clone();
            if let Some(d) = &level.downsample {
                x = d.forward(&x);
            }
            tap(taps, &format!("{name}.levels.{i}:out.0"), &x);
            tap(taps, &format!("{name}.levels.{i}:out.1"), &xo);
            outs.push(self.norms[i].forward(&xo).permute([0, 2, 1]).contiguous());
        }
        let mut laterals: Vec<Tensor> = self
            .lateral_convs
            .iter()
            .zip(&outs)
            .map(|(c, o)| c.forward(o))
            .collect();
        for i in (1..laterals.len()).rev() {
            let (lo, hi) = (laterals[i - 1].size()[2], laterals[i].size()[2]);
            // F.interpolate(scale_factor = lo / hi (2.0 here), mode="linear",
            // align_corners=False).
            let up = laterals[i].upsample_linear1d([lo], false, Some(lo as f64 / hi as f64));
            laterals[i - 1] = &laterals[i - 1] + up;
        }
        let out = self.fpn_conv.forward(&laterals[0]);
        let last = out.size()[2] - 1;
        let out = out.select(2, last);
        tap(taps, &format!("{name}:out"), &out);
        out
    }
}

impl Params for NatSequenceEncoder {
    fn params(&self, out: &mut Vec<Tensor>) {
        self.embed.params(out);
        self.levels.iter().for_each(|l| l.params(out));
        self.norms.iter().for_each(|n| n.params(out));
        self.lateral_convs.iter().for_each(|c| c.params(out));
        self.fpn_conv.params(out);
    }
}

/// Gathers the rows of `x` (N, ...) where `keep` (N,) bool is true; returns the rows and
/// their indices (Int64), b-major like boolean indexing.
pub(crate) fn gather_rows(x: &Tensor, keep: &Tensor) -> (Tensor, Tensor) {
    let idx = keep.nonzero().reshape([-1]);
    (x.index_select(0, &idx), idx)
}

/// Zeros of (n, cols) with `rows` written at `idx` (the inverse of [`gather_rows`]).
pub(crate) fn scatter_rows(n: i64, idx: &Tensor, rows: &Tensor) -> Tensor {
    let mut shape = rows.size();
    shape[0] = n;
    Tensor::zeros(shape.as_slice(), (rows.kind(), rows.device())).index_copy(0, idx, rows)
}
