//! The open-loop score: the planner's trajectories against the expert's log, as nuPlan's
//! `planner_expert_*_within_bound` and `planner_miss_rate_within_bound` metrics compare them.

use crate::geometry::wrap_angle;
use crate::scenario::Scenario;
use crate::sim::SimulationHistory;
use crate::vehicle::VehicleParameters;

/// Comparison horizons [s].
const HORIZONS: [usize; 3] = [3, 5, 8];
/// Maximum displacement above which a frame misses, per horizon [m].
const MISS_DISPLACEMENT: [f64; 3] = [6.0, 8.0, 16.0];
/// Largest tolerated share of missing frames.
const MAX_MISS_RATE: f64 = 0.3;
/// Average / final displacement error at which their scores reach 0 [m].
const MAX_DISPLACEMENT_ERROR: f64 = 8.0;
/// Average / final heading error at which their scores reach 0 [rad].
const MAX_HEADING_ERROR: f64 = 0.8;

/// The OLS metrics of spec section 8 (ADE, FDE, AHE, FHE averaged over horizons 3, 5, 8 s, miss rate) and the score.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OpenLoopScore {
    /// Average displacement error [m].
    pub ade: f64,
    /// Final displacement error [m].
    pub fde: f64,
    /// Average heading error [rad].
    pub ahe: f64,
    /// Final heading error [rad].
    pub fhe: f64,
    /// True when, for some horizon, more than 30 % of the frames miss (the score is then 0).
    pub miss: bool,
    /// (ADE_s + FDE_s + 2 AHE_s + 2 FHE_s) / 6, or 0 on a miss.
    pub score: f64,
}

/// Errors of one frame at one horizon.
#[derive(Debug, Clone, Copy)]
struct FrameErrors {
    ade: f64,
    fde: f64,
    max: f64,
    ahe: f64,
    fhe: f64,
}

/// Computes the open-loop score.
///
/// Every second (every `1 s / dt` iterations that have a plan) the plan is compared with the
/// expert at 1 s steps up to each horizon, on box-centre poses: displacement and absolute
/// wrapped heading errors, averaged over the horizon's samples (ADE, AHE) and at its end
/// (FDE, FHE). A frame counts for a horizon only when the expert log and the plan both reach
/// the horizon's end. The errors are averaged over frames, then over horizons; all values
/// are NaN (and `miss` false) when no frame can be evaluated.
pub fn open_loop_score(scenario: &Scenario, history: &SimulationHistory) -> OpenLoopScore {
    let d = VehicleParameters::pacifica().rear_axle_to_center;
    let step = if scenario.dt_us > 0 {
        ((1e6 / scenario.dt_us as f64).round() as usize).max(1)
    } else {
        1
    };
    let mut per_horizon: [Vec<FrameErrors>; 3] = Default::default();
    for k in (0..history.plans.len()).step_by(step) {
        let plan = &history.plans[k];
        let base = history.first_frame + k;
        for (h, frames) in HORIZONS.iter().zip(per_horizon.iter_mut()) {
            let samples: Option<Vec<(f64, f64)>> = (1..=*h)
                .map(|i| {
                    let expert = scenario.ego.get(base + i * step)?;
                    let planned = plan.pose_at(expert.time_us).ok()?.forward(d);
                    let logged = expert.center(d);
                    Some((
                        (planned.x - logged.x).hypot(planned.y - logged.y),
                        wrap_angle(planned.heading - logged.heading).abs(),
                    ))
                })
                .collect();
            let Some(samples) = samples else { continue };
            let Some(&(last_d, last_h)) = samples.last() else {
                continue;
            };
            let count = samples.len() as f64;
            frames.push(FrameErrors {
                ade: samples.iter().map(|s| s.0).sum::<f64>() / count,
                fde: last_d,
                max: samples.iter().map(|s| s.0).fold(0.0, f64::max),
                ahe: samples.iter().map(|s| s.1).sum::<f64>() / count,
                fhe: last_h,
            });
        }
    }
    let evaluated: Vec<(usize, &Vec<FrameErrors>)> = per_horizon
        .iter()
        .enumerate()
        .filter(|(_, f)| !f.is_empty())
        .collect();
    if evaluated.is_empty() {
        return OpenLoopScore {
            ade: f64::NAN,
            fde: f64::NAN,
            ahe: f64::NAN,
            fhe: f64::NAN,
            miss: false,
            score: f64::NAN,
        };
    }
    let over_horizons = |get: fn(&FrameErrors) -> f64| {
        evaluated
            .iter()
            .map(|(_, f)| f.iter().map(get).sum::<f64>() / f.len() as f64)
            .sum::<f64>()
            / evaluated.len() as f64
    };
    let ade = over_horizons(|e| e.ade);
    let fde = over_horizons(|e| e.fde);
    let ahe = over_horizons(|e| e.ahe);
    let fhe = over_horizons(|e| e.fhe);
    let miss = evaluated.iter().any(|(h, f)| {
        let missed = f.iter().filter(|e| e.max > MISS_DISPLACEMENT[*h]).count();
        missed as f64 / f.len() as f64 > MAX_MISS_RATE
    });
    let sub = |x: f64, threshold: f64| (1.0 - x / threshold).max(0.0);
    let score = if miss {
        0.0
    } else {
        (sub(ade, MAX_DISPLACEMENT_ERROR)
            + sub(fde, MAX_DISPLACEMENT_ERROR)
            + 2.0 * sub(ahe, MAX_HEADING_ERROR)
            + 2.0 * sub(fhe, MAX_HEADING_ERROR))
            / 6.0
    };
    OpenLoopScore {
        ade,
        fde,
        ahe,
        fhe,
        miss,
        score,
    }
}
