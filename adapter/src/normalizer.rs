//! Running mean and variance of observations, used to normalise the policy's input.
//!
//! The statistics are accumulated in f64 with the parallel form of Welford's algorithm
//! (Chan et al.): each batch's mean and sum of squared deviations are merged into the
//! running ones, which is exact up to rounding whatever the batch sizes. Observations are
//! normalised as `clip((x - mean) / sqrt(var + EPSILON), -CLIP, CLIP)`, as gymnasium's
//! `NormalizeObservation` does. The statistics are serialisable: they are part of the model
//! and travel in its checkpoint.

use serde::{Deserialize, Serialize};

/// Normalised observations are clipped to `[-CLIP, CLIP]`.
pub const CLIP: f64 = 10.0;

/// Added to the variance before taking its square root.
pub const EPSILON: f64 = 1e-8;

/// Running per-component mean and (population) variance of observation rows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObsNormalizer {
    mean: Vec<f64>,
    var: Vec<f64>,
    count: f64,
}

impl ObsNormalizer {
    /// Statistics of rows of `size` components, before any observation: mean 0 and
    /// variance 1, so that normalising is (nearly) the identity until the first update.
    pub fn new(size: usize) -> Self {
        Self {
            mean: vec![0.0; size],
            var: vec![1.0; size],
            count: 0.0,
        }
    }

    /// Number of components of a row.
    pub fn size(&self) -> usize {
        self.mean.len()
    }

    /// Number of rows accumulated.
    pub fn count(&self) -> f64 {
        self.count
    }

    /// Per-component mean.
    pub fn mean(&self) -> &[f64] {
        &self.mean
    }

    /// Per-component population variance.
    pub fn var(&self) -> &[f64] {
        &self.var
    }

    /// Whether the statistics are usable: matching lengths, finite values, non-negative
    /// variances and count (a check for statistics read from a file).
    pub fn is_valid(&self) -> bool {
        self.mean.len() == self.var.len()
            && self.count.is_finite()
            && self.count >= 0.0
            && self.mean.iter().all(|m| m.is_finite())
            && self.var.iter().all(|v| v.is_finite() && *v >= 0.0)
    }

    /// Merges a batch of rows (row-major, `batch.len()` a multiple of [`size`](Self::size))
    /// into the statistics. Allocates nothing.
    ///
    /// # Panics
    /// If `batch.len()` is not a multiple of the row size (the callers in this crate check
    /// the shapes of what they pass).
    pub fn update(&mut self, batch: &[f32]) {
        let size = self.size();
        assert!(
            size > 0 && batch.len().is_multiple_of(size),
            "normalizer: batch of {} values is not made of rows of {size}",
            batch.len()
        );
        let rows = batch.len() / size;
        if rows == 0 {
            return;
        }
        let n_batch = rows as f64;
        let total = self.count + n_batch;
        for j in 0..size {
            let column = batch.iter().skip(j).step_by(size).map(|&x| f64::from(x));
            let batch_mean = column.clone().sum::<f64>() / n_batch;
            let batch_m2: f64 = column.map(|x| (x - batch_mean) * (x - batch_mean)).sum();
            let delta = batch_mean - self.mean[j];
            let m2 =
                self.var[j] * self.count + batch_m2 + delta * delta * self.count * n_batch / total;
            self.mean[j] += delta * n_batch / total;
            self.var[j] = m2 / total;
        }
        self.count = total;
    }

    /// Merges statistics accumulated elsewhere (another worker's rows) into these, as if
    /// their rows had been merged here: Chan et al.'s pairwise combination.
    ///
    /// # Panics
    /// If the row sizes differ.
    pub fn merge(&mut self, other: &ObsNormalizer) {
        assert_eq!(
            self.size(),
            other.size(),
            "normalizer: cannot merge statistics of rows of {} into rows of {}",
            other.size(),
            self.size()
        );
        if other.count == 0.0 {
            return;
        }
        let total = self.count + other.count;
        for j in 0..self.size() {
            let delta = other.mean[j] - self.mean[j];
            let m2 = self.var[j] * self.count
                + other.var[j] * other.count
                + delta * delta * self.count * other.count / total;
            self.mean[j] += delta * other.count / total;
            self.var[j] = m2 / total;
        }
        self.count = total;
    }

    /// Normalises rows of `obs` into `out` (same length, a multiple of the row size).
    ///
    /// # Panics
    /// If the lengths differ or are not a multiple of the row size.
    pub fn normalize(&self, obs: &[f32], out: &mut [f32]) {
        let size = self.size();
        assert!(
            size > 0 && obs.len() == out.len() && obs.len().is_multiple_of(size),
            "normalizer: cannot normalise {} values into {} with rows of {size}",
            obs.len(),
            out.len()
        );
        for (row_in, row_out) in obs.chunks_exact(size).zip(out.chunks_exact_mut(size)) {
            for (j, (&x, y)) in row_in.iter().zip(row_out.iter_mut()).enumerate() {
                let z = (f64::from(x) - self.mean[j]) / (self.var[j] + EPSILON).sqrt();
                *y = z.clamp(-CLIP, CLIP) as f32;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Merging batches one by one gives the statistics of their concatenation.
    #[test]
    fn batches_merge_to_the_statistics_of_the_whole() {
        let data: Vec<f32> = (0..60)
            .map(|i| ((i * 37) % 23) as f32 * 0.5 - 3.0)
            .collect();
        let mut whole = ObsNormalizer::new(3);
        whole.update(&data);
        let mut parts = ObsNormalizer::new(3);
        for chunk in [&data[..9], &data[9..12], &data[12..45], &data[45..]] {
            parts.update(chunk);
        }
        assert_eq!(whole.count(), 20.0);
        assert_eq!(parts.count(), 20.0);
        for j in 0..3 {
            let column: Vec<f64> = data
                .iter()
                .skip(j)
                .step_by(3)
                .map(|&x| f64::from(x))
                .collect();
            let mean = column.iter().sum::<f64>() / 20.0;
            let var = column.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / 20.0;
            assert!((whole.mean()[j] - mean).abs() < 1e-12);
            assert!((whole.var()[j] - var).abs() < 1e-12);
            assert!((parts.mean()[j] - mean).abs() < 1e-12);
            assert!((parts.var()[j] - var).abs() < 1e-12);
        }
    }

    /// Statistics merged from two workers equal those of one normaliser that saw both
    /// workers' rows.
    #[test]
    fn merged_statistics_equal_those_of_the_union() {
        let data: Vec<f32> = (0..48).map(|i| ((i * 29) % 17) as f32 - 6.5).collect();
        let mut whole = ObsNormalizer::new(2);
        whole.update(&data[..10]);
        whole.update(&data[10..]);
        let mut first = ObsNormalizer::new(2);
        first.update(&data[..10]);
        let mut second = ObsNormalizer::new(2);
        second.update(&data[10..30]);
        second.update(&data[30..]);
        first.merge(&second);
        first.merge(&ObsNormalizer::new(2)); // nothing seen: no change
        assert_eq!(first.count(), 24.0);
        for j in 0..2 {
            assert!((first.mean()[j] - whole.mean()[j]).abs() < 1e-12);
            assert!((first.var()[j] - whole.var()[j]).abs() < 1e-12);
        }
    }

    /// Normalisation centres and scales, and clips at +-10.
    #[test]
    fn normalizes_and_clips() {
        let mut norm = ObsNormalizer::new(2);
        norm.update(&[1.0, 10.0, 3.0, 10.0]);
        // Component 0: mean 2, variance 1. Component 1: mean 10, variance 0.
        let mut out = [0.0; 4];
        norm.normalize(&[4.0, 10.0, 2.0, 10.01], &mut out);
        assert!((out[0] - 2.0).abs() < 1e-6);
        assert_eq!(out[1], 0.0);
        assert_eq!(out[2], 0.0);
        assert_eq!(out[3], 10.0);
        assert!(norm.is_valid());
    }
}
