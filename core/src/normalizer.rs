//! Running mean and variance of observations (and of returns, for reward scaling), with
//! mergeable statistics so actors' partial statistics can be combined exactly.

use serde::{Deserialize, Serialize};

/// Welford-style running moments, merged with Chan's parallel formula.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunningMoments {
    pub count: f64,
    pub mean: Vec<f64>,
    /// Population variance (M2 / count).
    pub var: Vec<f64>,
}

impl RunningMoments {
    pub fn new(dim: usize) -> RunningMoments {
        RunningMoments {
            count: 0.0,
            mean: vec![0.0; dim],
            var: vec![1.0; dim],
        }
    }

    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// Adds a batch of rows (`rows.len()` a multiple of the dimension).
    pub fn update(&mut self, rows: &[f64]) {
        let d = self.dim();
        let n = rows.len() / d;
        if n == 0 {
            return;
        }
        let mut batch = RunningMoments {
            count: n as f64,
            mean: vec![0.0; d],
            var: vec![0.0; d],
        };
        for row in rows.chunks_exact(d) {
            for (m, x) in batch.mean.iter_mut().zip(row) {
                *m += x;
            }
        }
        batch.mean.iter_mut().for_each(|m| *m /= n as f64);
        for row in rows.chunks_exact(d) {
            for ((v, m), x) in batch.var.iter_mut().zip(&batch.mean).zip(row) {
                *v += (x - m) * (x - m);
            }
        }
        batch.var.iter_mut().for_each(|v| *v /= n as f64);
        self.merge(&batch);
    }

    /// Combines another set of statistics into this one, as if all samples had been seen here.
    pub fn merge(&mut self, other: &RunningMoments) {
        if other.count == 0.0 {
            return;
        }
        if self.count == 0.0 {
            *self = other.clone();
            return;
        }
        let total = self.count + other.count;
        for i in 0..self.dim() {
            let delta = other.mean[i] - self.mean[i];
            let m2 = self.var[i] * self.count
                + other.var[i] * other.count
                + delta * delta * self.count * other.count / total;
            self.mean[i] += delta * other.count / total;
            self.var[i] = m2 / total;
        }
        self.count = total;
    }
}

/// Observation normaliser: `clip((x - mean) / sqrt(var + eps), -clip, clip)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObsNormalizer {
    pub moments: RunningMoments,
    pub clip: f64,
}

impl ObsNormalizer {
    const EPS: f64 = 1e-8;

    pub fn new(dim: usize, clip: f64) -> ObsNormalizer {
        ObsNormalizer {
            moments: RunningMoments::new(dim),
            clip,
        }
    }

    /// Normalises rows of observations into `out` (f32, the networks' input type).
    pub fn normalize(&self, rows: &[f64], out: &mut Vec<f32>) {
        let d = self.moments.dim();
        out.clear();
        out.reserve(rows.len());
        for row in rows.chunks_exact(d) {
            for ((x, m), v) in row.iter().zip(&self.moments.mean).zip(&self.moments.var) {
                let z = (x - m) / (v + Self::EPS).sqrt();
                out.push(z.clamp(-self.clip, self.clip) as f32);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn merging_batches_equals_one_pass() {
        let data: Vec<f64> = (0..300)
            .map(|i| ((i * 37) % 101) as f64 * 0.1 - 3.0)
            .collect();
        let mut single = RunningMoments::new(3);
        single.update(&data);
        let mut merged = RunningMoments::new(3);
        let mut other = RunningMoments::new(3);
        merged.update(&data[..90]);
        other.update(&data[90..210]);
        merged.merge(&other);
        let mut last = RunningMoments::new(3);
        last.update(&data[210..]);
        merged.merge(&last);
        assert_eq!(merged.count, single.count);
        for i in 0..3 {
            assert!((merged.mean[i] - single.mean[i]).abs() < 1e-12);
            assert!((merged.var[i] - single.var[i]).abs() < 1e-12);
        }
        // And against the textbook formula.
        let col: Vec<f64> = data.iter().step_by(3).copied().collect();
        let mean = col.iter().sum::<f64>() / col.len() as f64;
        let var = col.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / col.len() as f64;
        assert!((single.mean[0] - mean).abs() < 1e-12 && (single.var[0] - var).abs() < 1e-12);
    }

    #[test]
    fn normalises_and_clips() {
        let mut n = ObsNormalizer::new(1, 5.0);
        n.moments.update(&[1.0, 3.0]);
        let mut out = Vec::new();
        n.normalize(&[2.0, 3.0, 1000.0], &mut out);
        assert!((out[0]).abs() < 1e-6 && (out[1] - 1.0).abs() < 1e-6);
        assert_eq!(out[2], 5.0);
    }
}
