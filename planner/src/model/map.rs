//! planTF's `MapEncoder`: a PointNet-style encoder of each polygon's centre line plus the
//! type, on-route, traffic-light and speed-limit embeddings.

use std::borrow::Borrow;

use tch::nn::{self, Module};
use tch::{Kind, Tensor};

use super::history::gather_rows;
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
    /// Computed on the valid points alone ([`PointsEncoder::forward_valid`]), in training
    /// and inference: planTF's dense formulation is the same function with (N, P, 512)
    /// intermediates (the tests keep the two equal, values and gradients).
    pub fn forward_t(&self, x: &Tensor, mask: &Tensor, train: bool) -> Tensor {
        self.forward_valid(x, mask, train)
    }

    /// planTF's formulation: the valid points' features scattered into a zero-filled
    /// (N, P, 256) tensor, its max over the points concatenated to every point (N, P, 512),
    /// the valid rows gathered again for `second_mlp`, scattered and max-pooled. The
    /// reference that [`PointsEncoder::forward_valid`] is tested against.
    #[cfg(test)]
    fn forward_dense(&self, x: &Tensor, mask: &Tensor, train: bool) -> Tensor {
        let size = x.size();
        let (n, pts, c) = (size[0], size[1], size[2]);
        let (valid, idx) = gather_rows(&x.reshape([n * pts, c]), &mask.reshape([-1]));
        if valid.size()[0] == 0 {
            return Tensor::zeros([n, self.out_dim], (x.kind(), x.device()));
        }
        let h = self.first_mlp.forward_t(&valid, train);
        let hc = h.size()[1];
        use super::history::scatter_rows;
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

    /// The same function without the dense (N, P, ...) tensors: the max-pools reduce the valid rows per polygon (`scatter_reduce`, amax: `index_reduce`
    /// does the same but prints libtorch's "beta" warning), clamped at 0
    /// where a polygon has invalid points (the dense max sees their zeros); the pooled
    /// half of `second_mlp`'s first layer is applied once per polygon
    /// (`W [h, p] = W_h h + W_p p`) instead of to a concatenation at every point. In
    /// training BatchNorm normalises over the same valid rows as the dense form, and the
    /// gradients of `amax` reach the same maximal rows as `max_dim`'s.
    pub fn forward_valid(&self, x: &Tensor, mask: &Tensor, train: bool) -> Tensor {
        let size = x.size();
        let (n, pts, c) = (size[0], size[1], size[2]);
        let (valid, idx) = gather_rows(&x.reshape([n * pts, c]), &mask.reshape([-1]));
        let options = (x.kind(), x.device());
        if valid.size()[0] == 0 {
            return Tensor::zeros([n, self.out_dim], options);
        }
        let polygon = idx.floor_divide_scalar(pts);
        let partial = mask
            .sum_dim_intlist(1, false, Kind::Int64)
            .lt(pts)
            .unsqueeze(1);
        let pool = |rows: &Tensor| {
            let width = rows.size()[1];
            let index = polygon.unsqueeze(1).expand([-1, width], false);
            let max = Tensor::zeros([n, width], options)
                .internal_scatter_reduce(0, &index, rows, "amax", false);
            max.clamp_min(0.0).where_self(&partial, &max)
        };
        let h = self.first_mlp.forward_t(&valid, train);
        let hc = h.size()[1];
        let pooled = pool(&h);
        let first = &self.second_mlp.l0;
        let (w_h, w_p) = (first.ws.narrow(1, 0, hc), first.ws.narrow(1, hc, hc));
        let mut per_polygon = pooled.matmul(&w_p.tr());
        if let Some(b) = &first.bs {
            per_polygon += b;
        }
        let z = h.matmul(&w_h.tr()) + per_polygon.index_select(0, &polygon);
        let h2 = self
            .second_mlp
            .l3
            .forward(&self.second_mlp.bn1.forward_t(&z, train).relu());
        pool(&h2)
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

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{nn::VarStore, Device};

    /// Inference on the valid points alone equals planTF's dense formulation, for full
    /// polygons, polygons with some invalid points (whose zeros the dense max sees) and
    /// polygons without a valid point (0), with BatchNorm statistics that are not the
    /// identity.
    #[test]
    fn valid_points_inference_equals_the_dense_formulation() {
        tch::manual_seed(7);
        let vs = VarStore::new(Device::Cpu);
        let enc = PointsEncoder::new(vs.root() / "enc", 6, 32);
        // running statistics away from (0, 1), as a trained network has them
        for (name, t) in vs.variables() {
            if name.ends_with("running_mean") || name.ends_with("running_var") {
                tch::no_grad(|| {
                    let _ = t.shallow_clone().uniform_(0.2, 1.5);
                });
            }
        }
        let (n, pts) = (9, 20);
        let x = Tensor::randn([n, pts, 6], (Kind::Float, Device::Cpu));
        let mask = Tensor::rand([n, pts], (Kind::Float, Device::Cpu)).gt(0.3);
        let _ = mask.get(0).fill_(1); // full
        let _ = mask.get(1).fill_(0); // empty
        let _ = mask.get(2).narrow(0, 5, 15).fill_(0); // partial
        let dense = tch::no_grad(|| enc.forward_dense(&x, &mask, false));
        let valid = tch::no_grad(|| enc.forward_valid(&x, &mask, false));
        assert_eq!(valid.size(), vec![n, 32]);
        let diff = f64::try_from((&dense - &valid).abs().max()).unwrap();
        assert!(diff < 1e-5, "max difference {diff}");
        assert_eq!(
            f64::try_from(valid.get(1).abs().sum(Kind::Float)).unwrap(),
            0.0
        );
        assert!(f64::try_from(valid.get(2).min()).unwrap() >= 0.0);
        // and with no valid point at all
        let none = mask.zeros_like();
        let zeros = tch::no_grad(|| enc.forward_valid(&x, &none, false));
        assert_eq!(f64::try_from(zeros.abs().sum(Kind::Float)).unwrap(), 0.0);
    }

    /// In training (BatchNorm on batch statistics, with gradients) the valid-points path
    /// gives the dense formulation's output, parameter gradients and running statistics.
    #[test]
    fn valid_points_training_equals_the_dense_formulation() {
        tch::manual_seed(11);
        let vs = VarStore::new(Device::Cpu);
        let enc = PointsEncoder::new(vs.root() / "enc", 6, 32);
        let (n, pts) = (12, 20);
        let x = Tensor::randn([n, pts, 6], (Kind::Float, Device::Cpu));
        let mask = Tensor::rand([n, pts], (Kind::Float, Device::Cpu)).gt(0.4);
        let _ = mask.get(0).fill_(1); // full
        let _ = mask.get(1).fill_(0); // empty
        let _ = mask.get(2).narrow(0, 3, 17).fill_(0); // partial
        let weights = Tensor::randn([n, 32], (Kind::Float, Device::Cpu));
        let start: Vec<(String, Tensor)> = vs
            .variables()
            .into_iter()
            .map(|(k, t)| (k, t.copy()))
            .collect();
        // from the same start: the output, and each variable's gradient (the running
        // statistics, which have none, by value)
        let run = |dense: bool| {
            tch::no_grad(|| {
                for (k, t) in &start {
                    vs.variables()[k].shallow_clone().copy_(t);
                }
            });
            for t in vs.trainable_variables() {
                let mut g = t.grad();
                if g.defined() {
                    let _ = g.zero_();
                }
            }
            let out = if dense {
                enc.forward_dense(&x, &mask, true)
            } else {
                enc.forward_valid(&x, &mask, true)
            };
            (&out * &weights).sum(Kind::Float).backward();
            let mut named: Vec<(String, Tensor)> = vs
                .variables()
                .into_iter()
                .map(|(k, t)| {
                    let g = t.grad();
                    let v = if g.defined() {
                        g.copy()
                    } else {
                        t.detach().copy()
                    };
                    (k, v)
                })
                .collect();
            named.sort_by(|a, b| a.0.cmp(&b.0));
            (out.detach(), named)
        };
        let (out_d, grads_d) = run(true);
        let (out_v, grads_v) = run(false);
        let diff = f64::try_from((&out_d - &out_v).abs().max()).unwrap();
        assert!(diff < 1e-5, "output difference {diff}");
        assert_eq!(grads_d.len(), grads_v.len());
        for ((name, d), (_, v)) in grads_d.iter().zip(&grads_v) {
            let scale = f64::try_from(d.abs().max()).unwrap().max(1.0);
            let diff = f64::try_from((d - v).abs().max()).unwrap();
            assert!(
                diff < 1e-4 * scale,
                "{name}: difference {diff} (scale {scale})"
            );
        }
        // the first layer's gradient is not zero, so the comparison compares something
        let (_, g) = grads_v
            .iter()
            .find(|(k, _)| k.ends_with("first_mlp.0.weight"))
            .unwrap();
        assert!(f64::try_from(g.abs().sum(Kind::Float)).unwrap() > 1e-3);
    }
}
