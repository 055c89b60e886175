//! PlanTF's imitation loss and the ego trajectory metrics used for validation.
//!
//! Loss (planTF's `_compute_objectives`, weights 1):
//! * ego target = `target[:, 0]` (B, F, 3) as (x, y, cos h, sin h);
//! * best mode = argmin over modes of the summed-over-time L2 position error;
//! * `ego_reg`: smooth L1 (beta 1, mean) of the best mode's 4 channels against the ego target;
//! * `ego_cls`: cross-entropy of the mode logits with the best mode;
//! * `agent_reg`: smooth L1 (beta 1, mean) of the agent predictions against
//!   `target[:, 1:, :, :2]` over the valid future steps `valid[:, 1:]`.
//!
//! Difference from planTF: the ego terms are masked by the ego's future valid mask too
//! (planTF assumes a fully valid ego future): invalid steps are left out of the best-mode
//! error and of the `ego_reg` mean. A term with no valid element is 0.

use tch::{Kind, Reduction, Tensor};

use super::ModelOutput;
use crate::batch::{Batch, Targets};
use crate::error::PlannerError;

/// Displacement above which the best-by-FDE mode counts as a miss (m).
pub const MISS_THRESHOLD: f64 = 2.0;

/// The loss terms, each a scalar tensor (differentiable, except nothing flows through the
/// best-mode choice).
#[derive(Debug)]
pub struct LossTerms {
    /// Smooth L1 of the best mode against the ego target.
    pub ego_reg: Tensor,
    /// Cross-entropy of the mode logits with the best mode.
    pub ego_cls: Tensor,
    /// Smooth L1 of the agent predictions on valid future steps.
    pub agent_reg: Tensor,
    /// `ego_reg + ego_cls + agent_reg`.
    pub total: Tensor,
}

fn shape_err(field: &str, problem: String) -> PlannerError {
    PlannerError::Batch {
        field: field.to_owned(),
        problem,
    }
}

/// Mean of `loss` over the elements where `mask` (broadcastable, bool) holds; 0 when none.
fn masked_mean(loss: &Tensor, mask: &Tensor) -> Tensor {
    let mask = mask.expand_as(loss);
    let sum = loss.where_self(&mask, &loss.zeros_like()).sum(Kind::Float);
    let count = mask.to_kind(Kind::Float).sum(Kind::Float).clamp_min(1.0);
    sum / count
}

/// The best mode per sample (B,) Int64: argmin over modes of the summed L2 position error
/// over the valid steps. `target_xy` (B, F, 2), `valid` (B, F) bool.
pub fn best_mode(trajectory: &Tensor, target_xy: &Tensor, valid: &Tensor) -> Tensor {
    tch::no_grad(|| {
        let err = (trajectory.detach().narrow(-1, 0, 2) - target_xy.unsqueeze(1))
            .square()
            .sum_dim_intlist(-1, false, Kind::Float)
            .sqrt();
        let err = err.where_self(&valid.unsqueeze(1), &err.zeros_like());
        err.sum_dim_intlist(-1, false, Kind::Float)
            .argmin(-1, false)
    })
}

/// The PlanTF loss of `out` against `targets` (target (B, A, F, 3), valid (B, A, F)).
pub fn imitation_loss(out: &ModelOutput, targets: &Targets) -> Result<LossTerms, PlannerError> {
    let ts = out.trajectory.size();
    let (b, f) = (ts[0], ts[2]);
    let tsize = targets.target.size();
    if tsize.len() != 4 || tsize[0] != b || tsize[2] != f || tsize[3] != 3 {
        return Err(shape_err(
            "target",
            format!("expected (B {b}, A, F {f}, 3), got {tsize:?}"),
        ));
    }
    let a = tsize[1];
    if targets.valid.size() != [b, a, f] {
        return Err(shape_err(
            "target.valid",
            format!("expected {:?}, got {:?}", [b, a, f], targets.valid.size()),
        ));
    }
    if out.prediction.size() != [b, a - 1, f, 2] {
        return Err(shape_err(
            "prediction",
            format!(
                "targets have {a} agents, the prediction is {:?}",
                out.prediction.size()
            ),
        ));
    }
    let valid = targets.valid.to_kind(Kind::Bool);
    // Targets at invalid steps may hold anything: zero them so that no inf/NaN enters.
    let raw = targets.target.to_kind(out.trajectory.kind());
    let target = raw.where_self(&valid.unsqueeze(-1), &raw.zeros_like());

    let ego = target.select(1, 0);
    let ego_valid = valid.select(1, 0);
    let heading = ego.select(-1, 2);
    let ego_target = Tensor::cat(
        &[
            ego.narrow(-1, 0, 2),
            Tensor::stack(&[heading.cos(), heading.sin()], -1),
        ],
        -1,
    );
    let best = best_mode(&out.trajectory, &ego_target.narrow(-1, 0, 2), &ego_valid);
    let best_traj = out
        .trajectory
        .gather(
            1,
            &best.reshape([b, 1, 1, 1]).expand([b, 1, f, 4], false),
            false,
        )
        .squeeze_dim(1);
    let ego_reg = masked_mean(
        &best_traj.smooth_l1_loss(&ego_target, Reduction::None, 1.0),
        &ego_valid.unsqueeze(-1),
    );
    let ego_cls = out.probability.cross_entropy_for_logits(&best);
    let agent_reg = masked_mean(
        &out.prediction.smooth_l1_loss(
            &target.narrow(1, 1, a - 1).narrow(-1, 0, 2),
            Reduction::None,
            1.0,
        ),
        &valid.narrow(1, 1, a - 1).unsqueeze(-1),
    );
    let total = &ego_reg + &ego_cls + &agent_reg;
    Ok(LossTerms {
        ego_reg,
        ego_cls,
        agent_reg,
        total,
    })
}

/// [`imitation_loss`] against the batch's targets (an error when the batch has none).
pub fn batch_loss(out: &ModelOutput, batch: &Batch) -> Result<LossTerms, PlannerError> {
    let targets = batch
        .target
        .as_ref()
        .ok_or_else(|| shape_err("target", "the batch has no targets".to_owned()))?;
    imitation_loss(out, targets)
}

/// Ego trajectory metrics averaged over the samples with a valid ego future.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EgoMetrics {
    /// Mean over samples of the smallest (over modes) average displacement (m), the average
    /// taken over the valid future steps.
    pub min_ade: f64,
    /// Mean over samples of the smallest (over modes) displacement at the last valid step (m).
    pub min_fde: f64,
    /// Fraction of samples whose best-by-FDE mode ends more than [`MISS_THRESHOLD`] away.
    pub miss_rate: f64,
    /// Samples counted (those with at least one valid ego future step).
    pub samples: usize,
}

/// minADE / minFDE / miss rate of the ego modes (`out.trajectory`) against
/// `targets.target[:, 0]`, as plain numbers.
pub fn ego_metrics(out: &ModelOutput, targets: &Targets) -> EgoMetrics {
    let ts = out.trajectory.size();
    let (b, modes, f) = (ts[0] as usize, ts[1] as usize, ts[2] as usize);
    let flat = |t: &Tensor, kind: Kind| {
        t.detach()
            .to_device(tch::Device::Cpu)
            .to_kind(kind)
            .reshape([-1])
    };
    let traj: Vec<f64> = Vec::try_from(flat(&out.trajectory, Kind::Double)).unwrap_or_default();
    let tgt: Vec<f64> =
        Vec::try_from(flat(&targets.target.select(1, 0), Kind::Double)).unwrap_or_default();
    let valid: Vec<bool> =
        Vec::try_from(flat(&targets.valid.select(1, 0), Kind::Bool)).unwrap_or_default();
    let (mut ade_sum, mut fde_sum, mut misses, mut n) = (0.0, 0.0, 0usize, 0usize);
    for s in 0..b {
        let steps: Vec<usize> = (0..f).filter(|&t| valid[s * f + t]).collect();
        let Some(&last) = steps.last() else { continue };
        let dist = |m: usize, t: usize| {
            let p = ((s * modes + m) * f + t) * 4;
            let q = (s * f + t) * 3;
            (traj[p] - tgt[q]).hypot(traj[p + 1] - tgt[q + 1])
        };
        let mut min_ade = f64::INFINITY;
        let mut min_fde = f64::INFINITY;
        for m in 0..modes {
            let ade = steps.iter().map(|&t| dist(m, t)).sum::<f64>() / steps.len() as f64;
            min_ade = min_ade.min(ade);
            min_fde = min_fde.min(dist(m, last));
        }
        ade_sum += min_ade;
        fde_sum += min_fde;
        misses += usize::from(min_fde > MISS_THRESHOLD);
        n += 1;
    }
    let avg = |x: f64| if n == 0 { 0.0 } else { x / n as f64 };
    EgoMetrics {
        min_ade: avg(ade_sum),
        min_fde: avg(fde_sum),
        miss_rate: avg(misses as f64),
        samples: n,
    }
}
