//! A network that plans from PlanTF features, served as a simulator planner: per scenario a
//! cached [`FeatureBuilder`] (the map polygons are resampled once), the batch collated,
//! one forward pass for all scenarios of a call, the poses converted by
//! [`poses_to_trajectory`].

use std::collections::HashMap;

use gapsim_env::planner::{BatchPlanner, PlanError, Planner, PlannerInput};
use gapsim_env::scenario::Scenario;
use gapsim_env::state::EgoState;
use gapsim_env::trajectory::Trajectory;
use tch::{Kind, Tensor};

use crate::batch::Batch;
use crate::error::PlannerError;
use crate::features::{collate, FeatureBuilder, FeatureConfig, SceneFeatures};
use crate::plan::poses_to_trajectory;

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

/// A [`PlanNetwork`] as a [`Planner`] and a [`BatchPlanner`].
pub struct NeuralPlanner<N> {
    net: N,
    builders: HashMap<(usize, String), FeatureBuilder>,
    scenes: Vec<SceneFeatures>,
    states: Vec<EgoState>,
    max_batch: usize,
}

impl<N: PlanNetwork> NeuralPlanner<N> {
    /// Serves `net`, with at most `max_batch` scenes per forward pass (larger calls are
    /// split; results do not depend on the split beyond float rounding of batched kernels).
    pub fn new(net: N, max_batch: usize) -> Self {
        Self {
            net,
            builders: HashMap::new(),
            scenes: Vec::new(),
            states: Vec::with_capacity(81),
            max_batch: max_batch.max(1),
        }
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

    /// Builds the features of `inputs` into `self.scenes`.
    fn build_features(&mut self, inputs: &[PlannerInput<'_>]) -> Result<(), PlanError> {
        self.scenes.clear();
        for input in inputs {
            let key = (
                input.scenario as *const Scenario as usize,
                input.scenario.name.clone(),
            );
            if !self.builders.contains_key(&key) {
                let builder =
                    FeatureBuilder::new(input.scenario, self.net.feature_config().clone())
                        .map_err(|e| self.fail(e.to_string()))?;
                self.builders.insert(key.clone(), builder);
            }
            let builder = self.builders.get_mut(&key).expect("inserted above");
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
        self.build_features(inputs)?;
        for start in (0..inputs.len()).step_by(self.max_batch) {
            let end = (start + self.max_batch).min(inputs.len());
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
                let input = &inputs[start + j];
                let current = input
                    .ego_history
                    .last()
                    .ok_or_else(|| self.fail("empty ego history".to_owned()))?;
                poses_to_trajectory(
                    self.net.name(),
                    current,
                    &poses_buf,
                    &mut self.states,
                    outs[start + j],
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
