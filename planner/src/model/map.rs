//! planTF's `MapEncoder`: a PointNet-style encoder of each polygon's centre line plus the
//! type, on-route, traffic-light and speed-limit embeddings.

use std::borrow::Borrow;

use tch::nn::{self, Module};
use tch::{Kind, Tensor};

use super::history::{gather_rows, scatter_rows};
use super::layers::{embedding, linear, tap, BatchNorm1d, Params, ReluMlp, Taps};
use crate::batch::{Batch, POLYGON_TYPES, TRAFFIC_LIGHT_STATUSES};

/// `Sequential(Linear(i, h), BatchNorm1d(h), ReLU, Linear(h, o))`: children `0`, `1`, `3`.
#[derive(Debug)]
struct BnMlp {
    l0: nn::Linear,
    bn1: BatchNorm1d,
    l3: nn::Linear,
}

impl BnMlp {
    fn new(p: &nn::Path, i: i64, h: i64, o: i64) -> Self {
        Self {
            l0: linear(p / "0", i, h, true),
            bn1: BatchNorm1d::new(p / "1", h),
            l3: linear(p / "3", h, o, true),
        }
    }

    fn forward_t(&self, x: &Tensor, train: bool) -> Tensor {
        self.l3
            .forward(&self.bn1.forward_t(&self.l0.forward(x), train).relu())
    }
}

impl Params for BnMlp {
    fn params(&self, out: &mut Vec<Tensor>) {
        self.l0.params(out);
        self.bn1.params(out);
        self.l3.params(out);
    }
}

/// planTF's `PointsEncoder(feat_channel, encoder_channel)`: `first_mlp` (C -> 128 -> 256)
/// on the valid points, a max over all points (zero-filled invalid points included), the
/// pooled vector concatenated to every point (512), `second_mlp` (512 -> 256 -> out) on the
/// valid points, and the same zero-filled max. BatchNorm sees the valid points only.
#[derive(Debug)]
pub struct PointsEncoder {
    first_mlp: BnMlp,
    second_mlp: BnMlp,
    out_dim: i64,
}

impl PointsEncoder {
    /// Creates `first_mlp.*` and `second_mlp.*` under `p`.
    pub fn new<'a, P: Borrow<nn::Path<'a>>>(p: P, feat_channel: i64, out_dim: i64) -> Self {
        let p = p.borrow();
        Self {
            first_mlp: BnMlp::new(&(p / "first_mlp"), feat_channel, 128, 256),
            second_mlp: BnMlp::new(&(p / "second_mlp"), 512, 256, out_dim),
            out_dim,
        }
    }

    /// x (N, P, C), mask (N, P) bool -> (N, out_dim). A polygon without valid points gives 0.
    pub fn forward_t(&self, x: &Tensor, mask: &Tensor, train: bool) -> Tensor {
        let size = x.size();
        let (n, pts, c) = (size[0], size[1], size[2]);
        let (valid, idx) = gather_rows(&x.reshape([n * pts, c]), &mask.reshape([-1]));
        if valid.size()[0] == 0 {
            return Tensor::zeros([n, self.out_dim], (x.kind(), x.device()));
        }
        let h = self.first_mlp.forward_t(&valid, train);
        let hc = h.size()[1];
        let feats = scatter_rows(n * pts, &idx, &h).reshape([n, pts, hc]);
        let pooled = feats.max_dim(1, false).0;
        let feats = Tensor::cat(
            &[feats, pooled.unsqueeze(1).expand([n, pts, hc], false)],
            -1,
        );
        let (valid2, _) = gather_rows(&feats.reshape([n * pts, 2 * hc]), &mask.reshape([-1]));
        let h2 = self.second_mlp.forward_t(&valid2, train);
        scatter_rows(n * pts, &idx, &h2)
            .reshape([n, pts, self.out_dim])
            .max_dim(1, false)
            .0
    }
}

impl Params for PointsEncoder {
    fn params(&self, out: &mut Vec<Tensor>) {
        self.first_mlp.params(out);
        self.second_mlp.params(out);
    }
}

/// `map_encoder`: `polygon_encoder`, `speed_limit_emb` (Linear 1 -> dim, ReLU, Linear),
/// `type_emb` (3), `on_route_emb` (2), `traffic_light_emb` (4), `unknown_speed_emb` (1).
#[derive(Debug)]
pub struct MapEncoder {
    polygon_encoder: PointsEncoder,
    speed_limit_emb: ReluMlp,
    type_emb: nn::Embedding,
    on_route_emb: nn::Embedding,
    traffic_light_emb: nn::Embedding,
    unknown_speed_emb: nn::Embedding,
}

impl MapEncoder {
    /// Creates the encoder under `p` (`map_encoder`).
    pub fn new<'a, P: Borrow<nn::Path<'a>>>(p: P, polygon_channel: i64, dim: i64) -> Self {
        let p = p.borrow();
        Self {
            polygon_encoder: PointsEncoder::new(p / "polygon_encoder", polygon_channel, dim),
            speed_limit_emb: ReluMlp::new(p / "speed_limit_emb", 1, dim, dim),
            type_emb: embedding(p / "type_emb", POLYGON_TYPES, dim),
            on_route_emb: embedding(p / "on_route_emb", 2, dim),
            traffic_light_emb: embedding(p / "traffic_light_emb", TRAFFIC_LIGHT_STATUSES, dim),
            unknown_speed_emb: embedding(p / "unknown_speed_emb", 1, dim),
        }
    }

    /// (B, M, dim) polygon tokens. Point features of the centre line:
    /// `[pos - polygon_center.xy, vector, cos θ, sin θ]`.
    pub(crate) fn forward_t(&self, batch: &Batch, train: bool, taps: Option<&Taps>) -> Tensor {
        let centre = |t: &Tensor| t.select(2, 0);
        let pos = centre(&batch.map_point_position)
            - batch.map_polygon_center.narrow(-1, 0, 2).unsqueeze(2);
        let ori = centre(&batch.map_point_orientation);
        let feat = Tensor::cat(
            &[
                pos,
                centre(&batch.map_point_vector),
                Tensor::stack(&[ori.cos(), ori.sin()], -1),
            ],
            -1,
        );
        let size = feat.size();
        let (b, m, pts, c) = (size[0], size[1], size[2], size[3]);
        let x = self.polygon_encoder.forward_t(
            &feat.reshape([b * m, pts, c]),
            &batch.map_valid_mask.reshape([b * m, pts]),
            train,
        );
        tap(taps, "map_encoder.polygon_encoder:out", &x);
        let x = x.reshape([b, m, -1]);
        let long = |t: &Tensor| t.to_kind(Kind::Int64);
        let x_type = self.type_emb.forward(&long(&batch.map_polygon_type));
        let x_route = self
            .on_route_emb
            .forward(&long(&batch.map_polygon_on_route));
        let x_tl = self
            .traffic_light_emb
            .forward(&long(&batch.map_polygon_tl_status));
        let known = self
            .speed_limit_emb
            .forward(&batch.map_polygon_speed_limit.unsqueeze(-1));
        let unknown = self.unknown_speed_emb.ws.reshape([1, 1, -1]);
        let x_speed = known.where_self(&batch.map_polygon_has_speed_limit.unsqueeze(-1), &unknown);
        let out = x + (x_type + x_route + x_tl + x_speed);
        tap(taps, "map_encoder:out", &out);
        out
    }
}

impl Params for MapEncoder {
    fn params(&self, out: &mut Vec<Tensor>) {
        self.polygon_encoder.params(out);
        self.speed_limit_emb.params(out);
        self.type_emb.params(out);
        self.on_route_emb.params(out);
        self.traffic_light_emb.params(out);
        self.unknown_speed_emb.params(out);
    }
}
