//! Streamed training data: every epoch trains on scenarios generated for it and never seen
//! before, instead of passing over one suite again and again.
//!
//! Epoch `e` of a run with seed `s` is the suite [`STREAM_SUITE`] generated with seed
//! `mix(s, e)`; the validation scenarios are the suite [`STREAM_VAL_SUITE`] with seed `s`.
//! Any scenario seed that belongs to a test or validation suite (synth-test14-random and
//! synth-val14 with seed 0, which contains synth-test14-hard) is replaced by a derived one,
//! so a streamed run never trains on a scenario it is evaluated on.
//!
//! [`EpochStream`] generates the next epoch's scenarios and builds their samples on its own
//! thread pool while the current epoch trains.

use std::collections::HashSet;
use std::sync::Arc;
use std::thread::JoinHandle;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use gapsim_env::scenario::generate::{generate, mix, suite_jobs, suite_size, MAX_PER_TYPE};
use gapsim_env::scenario::{Scenario, ScenarioType};

use super::Dataset;
use crate::error::PlannerError;
use crate::features::FeatureConfig;

/// Suite name of the streamed training scenarios.
pub const STREAM_SUITE: &str = "synth-train-stream";
/// Suite name of a streamed run's validation scenarios.
pub const STREAM_VAL_SUITE: &str = "synth-train-stream-val";
/// The evaluation suites (name, seed) whose scenarios a stream never generates.
pub const RESERVED_SUITES: [(&str, u64); 2] = [("synth-test14-random", 0), ("synth-val14", 0)];

/// How a streamed run draws its scenarios.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StreamConfig {
    /// Fresh scenarios of each of the 14 types per epoch.
    pub per_type: usize,
    /// Validation scenarios of each type (one fixed set for the run).
    pub val_per_type: usize,
    /// Threads of the pool that generates the next epoch while one trains.
    pub threads: usize,
}

impl Default for StreamConfig {
    fn default() -> Self {
        Self {
            per_type: 80,
            val_per_type: 8,
            threads: 1,
        }
    }
}

impl StreamConfig {
    /// Checks the values.
    pub fn validate(&self) -> Result<(), PlannerError> {
        let bad = |problem: String| {
            Err(PlannerError::Config {
                field: "stream",
                problem,
            })
        };
        for (name, n) in [
            ("per_type", self.per_type),
            ("val_per_type", self.val_per_type),
        ] {
            if !(1..=MAX_PER_TYPE).contains(&n) {
                return bad(format!("{name} must be in 1..={MAX_PER_TYPE}, got {n}"));
            }
        }
        if self.threads == 0 || self.threads > 256 {
            return bad(format!("threads must be in 1..=256, got {}", self.threads));
        }
        Ok(())
    }
}

/// Scenario seeds of the evaluation suites ([`RESERVED_SUITES`]).
pub fn reserved_seeds() -> HashSet<u64> {
    RESERVED_SUITES
        .iter()
        .flat_map(|&(name, seed)| {
            let per_type = suite_size(name, None).expect("the reserved suites have sizes");
            suite_jobs(name, seed, per_type).into_iter().map(|(_, s)| s)
        })
        .collect()
}

/// `jobs` with every reserved seed replaced by the first derived seed that is not.
fn clear_of(
    mut jobs: Vec<(ScenarioType, u64)>,
    reserved: &HashSet<u64>,
) -> Vec<(ScenarioType, u64)> {
    for (_, seed) in &mut jobs {
        let mut k = 0;
        while reserved.contains(seed) {
            k += 1;
            *seed = mix(*seed, k);
        }
    }
    jobs
}

/// The (type, seed) pairs of epoch `epoch` of a stream with `seed`.
pub fn epoch_jobs(
    seed: u64,
    epoch: usize,
    per_type: usize,
    reserved: &HashSet<u64>,
) -> Vec<(ScenarioType, u64)> {
    clear_of(
        suite_jobs(STREAM_SUITE, mix(seed, epoch as u64), per_type),
        reserved,
    )
}

/// The (type, seed) pairs of the validation scenarios of a stream with `seed`.
pub fn validation_jobs(
    seed: u64,
    per_type: usize,
    reserved: &HashSet<u64>,
) -> Vec<(ScenarioType, u64)> {
    clear_of(suite_jobs(STREAM_VAL_SUITE, seed, per_type), reserved)
}

/// Generates the scenarios of `jobs` in parallel (in job order).
pub fn generate_jobs(jobs: &[(ScenarioType, u64)]) -> Result<Vec<Scenario>, PlannerError> {
    jobs.par_iter()
        .map(|&(t, s)| {
            generate(t, s).map_err(|e| PlannerError::Config {
                field: "stream",
                problem: e.to_string(),
            })
        })
        .collect()
}

/// What an epoch of a streamed run trains on.
pub struct EpochData {
    /// The samples.
    pub data: Dataset,
    /// Seconds its generation and sample building took (on the stream's pool).
    pub build_s: f64,
}

/// The epochs of a streamed run, each built one epoch ahead on a pool of its own.
pub struct EpochStream {
    seed: u64,
    config: StreamConfig,
    features: FeatureConfig,
    sample_every: usize,
    reserved: Arc<HashSet<u64>>,
    pool: Arc<rayon::ThreadPool>,
    next: Option<(usize, JoinHandle<Result<EpochData, PlannerError>>)>,
}

impl EpochStream {
    /// A stream with `seed` whose samples are built with `features` every `sample_every`
    /// frames.
    pub fn new(
        seed: u64,
        config: StreamConfig,
        features: FeatureConfig,
        sample_every: usize,
    ) -> Result<Self, PlannerError> {
        config.validate()?;
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(config.threads)
            .thread_name(|i| format!("stream-{i}"))
            .build()
            .map_err(|e| PlannerError::Config {
                field: "stream",
                problem: format!("cannot start the generator pool: {e}"),
            })?;
        Ok(Self {
            seed,
            config,
            features,
            sample_every,
            reserved: Arc::new(reserved_seeds()),
            pool: Arc::new(pool),
            next: None,
        })
    }

    /// The seeds this stream never draws (the evaluation suites', [`reserved_seeds`]).
    pub fn reserved(&self) -> &HashSet<u64> {
        &self.reserved
    }

    /// The validation samples (built now, on the stream's pool).
    pub fn validation(&self) -> Result<Dataset, PlannerError> {
        let jobs = validation_jobs(self.seed, self.config.val_per_type, &self.reserved);
        let (features, every) = (&self.features, self.sample_every);
        self.pool.install(|| {
            let scenarios = generate_jobs(&jobs)?;
            let refs: Vec<&Scenario> = scenarios.iter().collect();
            Dataset::from_scenarios(&refs, features, every)
        })
    }

    fn spawn(&self, epoch: usize) -> JoinHandle<Result<EpochData, PlannerError>> {
        let jobs = epoch_jobs(self.seed, epoch, self.config.per_type, &self.reserved);
        let (features, every, pool) = (self.features.clone(), self.sample_every, self.pool.clone());
        std::thread::spawn(move || {
            pool.install(|| {
                let start = std::time::Instant::now();
                let scenarios = generate_jobs(&jobs)?;
                let refs: Vec<&Scenario> = scenarios.iter().collect();
                let data = Dataset::from_scenarios(&refs, &features, every)?;
                Ok(EpochData {
                    data,
                    build_s: start.elapsed().as_secs_f64(),
                })
            })
        })
    }

    /// The data of `epoch` (waiting for it if it is still being built), and the build of
    /// `epoch + 1` started when `prefetch` says there is one.
    pub fn take(&mut self, epoch: usize, prefetch: bool) -> Result<EpochData, PlannerError> {
        let handle = match self.next.take() {
            Some((e, h)) if e == epoch => h,
            _ => self.spawn(epoch),
        };
        let data = handle.join().map_err(|_| PlannerError::Config {
            field: "stream",
            problem: format!("the generator thread of epoch {epoch} panicked"),
        })??;
        if prefetch {
            self.next = Some((epoch + 1, self.spawn(epoch + 1)));
        }
        Ok(data)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stream_sizes_are_bounded() {
        StreamConfig::default().validate().unwrap();
        for (per_type, val_per_type, field) in [
            (0, 8, "per_type must be in 1..=10000, got 0"),
            (10_001, 8, "per_type must be in 1..=10000, got 10001"),
            (80, usize::MAX, "val_per_type must be in 1..=10000"),
        ] {
            let e = StreamConfig {
                per_type,
                val_per_type,
                ..StreamConfig::default()
            }
            .validate()
            .unwrap_err()
            .to_string();
            assert!(e.contains(field), "{e}");
        }
    }

    #[test]
    fn streamed_epochs_differ_and_avoid_the_evaluation_suites() {
        let reserved = reserved_seeds();
        // 14 x 20 of synth-test14-random and 14 x 100 of synth-val14
        assert_eq!(reserved.len(), 14 * 120);
        let e0 = epoch_jobs(7, 0, 30, &reserved);
        let e1 = epoch_jobs(7, 1, 30, &reserved);
        assert_eq!(e0.len(), 14 * 30);
        assert_eq!(
            e0,
            epoch_jobs(7, 0, 30, &reserved),
            "a function of (seed, epoch)"
        );
        let s0: HashSet<u64> = e0.iter().map(|j| j.1).collect();
        assert!(
            e1.iter().all(|j| !s0.contains(&j.1)),
            "epochs never repeat a scenario"
        );
        let val: HashSet<u64> = validation_jobs(7, 8, &reserved)
            .iter()
            .map(|j| j.1)
            .collect();
        assert!(s0.iter().all(|s| !reserved.contains(s) && !val.contains(s)));
        // a reserved seed in a job list is replaced
        let (t, first) = suite_jobs("synth-val14", 0, 100)[0];
        let cleared = clear_of(vec![(t, first)], &reserved);
        assert_ne!(cleared[0].1, first);
        assert!(!reserved.contains(&cleared[0].1));
    }
}
