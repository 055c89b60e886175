//! A network that plans from PlanTF features, served as a simulator planner: per scenario a
//! cached [`FeatureBuilder`] (the map polygons are resampled once), the batch collated,
//! one forward pass for all scenarios of a call, the poses converted by
//! [`poses_to_trajectory`].
//!
//! With a replan interval N > 1 (planTF's `replan_interval`) the network plans at an
//! episode's steps 0, N, 2N, ...; in between, the last plan's global poses are followed with
//! their first pose dropped (as planTF's `ImitationPlanner` does), and their velocities and
//! accelerations are fitted again over the new ego history ([`plan_states`]).

use std::collections::HashMap;

use gapsim_env::planner::{BatchPlanner, PlanError, Planner, PlannerInput};
use gapsim_env::scenario::Scenario;
use gapsim_env::state::EgoState;
use gapsim_env::trajectory::Trajectory;
use tch::{Kind, Tensor};

use crate::batch::Batch;
use crate::error::PlannerError;
use crate::features::{collate, FeatureBuilder, FeatureConfig, SceneFeatures};
use crate::plan::{plan_states, poses_to_trajectory};

/// A network that maps a [`Batch`] to planned poses.
pub trait PlanNetwork: Send {
    /// The planner's name (`plantf`, `torchscript`).
    fn name(&self) -> &str;
    /// The features the network takes.
    fn feature_config(&self) -> &FeatureConfig;
    /// Planned poses (B, F, 3): x, y, heading in each scene's ego rear-axle frame, one per
    /// 0.1 s from 0.1 s on (F >= 1).
    fn plan_poses(&self, batch: &Batch) -> Result<Tensor, PlannerError>;
}

/// The largest replan interval: a plan of 80 poses followed this long keeps 41 of them.
pub const MAX_REPLAN_INTERVAL: usize = 40;

/// A [`PlanNetwork`] as a [`Planner`] and a [`BatchPlanner`].
pub struct NeuralPlanner<N> {
    net: N,
    builders: HashMap<usize, (String, FeatureBuilder)>,
    scenes: Vec<SceneFeatures>,
    global: Vec<[f64; 3]>,
    states: Vec<EgoState>,
    max_batch: usize,
    replan_interval: usize,
}

impl<N: PlanNetwork> NeuralPlanner<N> {
    /// Serves `net`, with at most `max_batch` scenes per forward pass (larger calls are
    /// split; results do not depend on the split beyond float rounding of batched kernels),
    /// planning at every iteration.
    pub fn new(net: N, max_batch: usize) -> Self {
        Self {
            net,
            builders: HashMap::new(),
            scenes: Vec::new(),
            global: Vec::with_capacity(80),
            states: Vec::with_capacity(81),
            max_batch: max_batch.max(1),
            replan_interval: 1,
        }
    }

    /// Plans only at every `interval`-th step of an episode and follows the last plan in
    /// between (planTF's `replan_interval`; 1 plans every step). Errors outside
    /// `1..=`[`MAX_REPLAN_INTERVAL`].
    pub fn with_replan_interval(mut self, interval: usize) -> Result<Self, PlannerError> {
        if !(1..=MAX_REPLAN_INTERVAL).contains(&interval) {
            return Err(PlannerError::Config {
                field: "replan_interval",
                problem: format!("must be in 1..={MAX_REPLAN_INTERVAL}, got {interval}"),
            });
        }
        self.replan_interval = interval;
        Ok(self)
    }

    /// The replan interval (1: every step).
    pub fn replan_interval(&self) -> usize {
        self.replan_interval
    }

    /// The network.
    pub fn network(&self) -> &N {
        &self.net
    }

    fn fail(&self, reason: String) -> PlanError {
        PlanError::Failed {
            planner: self.net.name().to_owned(),
            reason,
        }
    }

    /// Whether `input` is planned by the network (otherwise the previous plan in `out`,
    /// which has at least two poses after its first state, is followed).
    fn replans(&self, input: &PlannerInput<'_>, out: &Trajectory) -> bool {
        input.episode_step.is_multiple_of(self.replan_interval) || out.states().len() < 3
    }

    /// Follows the previous plan in `out`: its poses after the first, fitted again over the
    /// current history.
    fn follow(&mut self, input: &PlannerInput<'_>, out: &mut Trajectory) -> Result<(), PlanError> {
        self.global.clear();
        self.global
            .extend(out.states()[2..].iter().map(|s| [s.x, s.y, s.heading]));
        plan_states(
            self.net.name(),
            input.ego_history,
            &self.global,
            &mut self.states,
            out,
        )
    }

    /// Builds the features of `inputs` into `self.scenes`.
    fn build_features(&mut self, inputs: &[&PlannerInput<'_>]) -> Result<(), PlanError> {
        self.scenes.clear();
        for input in inputs {
            // keyed by address; the name guards against another scenario at a freed one
            let key = input.scenario as *const Scenario as usize;
            let name = &input.scenario.name;
            if self.builders.get(&key).is_none_or(|(n, _)| n != name) {
                let builder =
                    FeatureBuilder::new(input.scenario, self.net.feature_config().clone())
                        .map_err(|e| self.fail(e.to_string()))?;
                self.builders.insert(key, (name.clone(), builder));
            }
            let (_, builder) = self.builders.get_mut(&key).expect("inserted above");
            self.scenes.push(builder.build(input));
        }
        Ok(())
    }
}

impl<N: PlanNetwork> BatchPlanner for NeuralPlanner<N> {
    fn name(&self) -> &str {
        self.net.name()
    }

    fn plan_batch(
        &mut self,
        inputs: &[PlannerInput<'_>],
        outs: &mut [&mut Trajectory],
    ) -> Result<(), PlanError> {
        let mut planned = Vec::with_capacity(inputs.len());
        for (i, (input, out)) in inputs.iter().zip(outs.iter_mut()).enumerate() {
            if self.replans(input, out) {
                planned.push(i);
            } else {
                self.follow(input, out)?;
            }
        }
        let planned_inputs: Vec<&PlannerInput<'_>> = planned.iter().map(|&i| &inputs[i]).collect();
        self.build_features(&planned_inputs)?;
        for start in (0..planned.len()).step_by(self.max_batch) {
            let end = (start + self.max_batch).min(planned.len());
            let scenes: Vec<&SceneFeatures> = self.scenes[start..end].iter().collect();
            let batch = collate(&scenes);
            let poses = tch::no_grad(|| self.net.plan_poses(&batch))
                .map_err(|e| self.fail(e.to_string()))?;
            let size = poses.size();
            if size.len() != 3 || size[0] != (end - start) as i64 || size[1] < 1 || size[2] != 3 {
                return Err(self.fail(format!(
                    "the network returned poses of shape {size:?}, expected ({}, F, 3)",
                    end - start
                )));
            }
            let flat: Vec<f32> = Vec::try_from(poses.to_kind(Kind::Float).flatten(0, -1))
                .map_err(|e: tch::TchError| self.fail(e.to_string()))?;
            let per_scene = (size[1] * 3) as usize;
            let mut poses_buf: Vec<[f32; 3]> = Vec::with_capacity(size[1] as usize);
            for (j, chunk) in flat.chunks_exact(per_scene).enumerate() {
                poses_buf.clear();
                poses_buf.extend(chunk.chunks_exact(3).map(|p| [p[0], p[1], p[2]]));
                let i = planned[start + j];
                poses_to_trajectory(
                    self.net.name(),
                    inputs[i].ego_history,
                    &poses_buf,
                    &mut self.global,
                    &mut self.states,
                    outs[i],
                )?;
            }
        }
        Ok(())
    }
}

impl<N: PlanNetwork> Planner for NeuralPlanner<N> {
    fn name(&self) -> &str {
        self.net.name()
    }

    fn plan(&mut self, input: &PlannerInput, out: &mut Trajectory) -> Result<(), PlanError> {
        self.plan_batch(std::slice::from_ref(input), &mut [out])
    }
}
