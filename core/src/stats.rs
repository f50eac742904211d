//! The summaries every table of pofd prints: medians of timings (with their range over
//! rounds), means and spreads of returns, and the bootstrap interval a result is judged by.

use rand::{Rng, SeedableRng};

/// The median of timings (the upper one for an even count).
pub fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// The median of timings with their lowest and highest.
pub fn median_range(v: &[f64]) -> (f64, f64, f64) {
    let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    (median(v.to_vec()), lo, hi)
}

/// Mean and (population) standard deviation.
pub fn mean_std(v: &[f64]) -> (f64, f64) {
    let m = v.iter().sum::<f64>() / v.len() as f64;
    let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64;
    (m, var.sqrt())
}

/// Resamples behind [`bootstrap_mean_ci`]: enough that the interval's ends move by well under
/// a hundredth of the spread between seeds when the resampling seed changes.
const BOOTSTRAP_RESAMPLES: usize = 10_000;

/// The `level` (say 0.95) percentile-bootstrap interval of the mean of `scores`, one score
/// per seed: the seeds resampled with replacement, as rliable's stratified bootstrap does
/// within one task. The resampling is seeded, so the same scores give the same interval
/// wherever a table is rebuilt. One score gives the point itself.
pub fn bootstrap_mean_ci(scores: &[f64], level: f64) -> (f64, f64) {
    assert!(!scores.is_empty(), "a bootstrap needs at least one score");
    let mut rng = rand_pcg::Pcg64::seed_from_u64(0x5eed);
    let n = scores.len();
    let mut means: Vec<f64> = (0..BOOTSTRAP_RESAMPLES)
        .map(|_| (0..n).map(|_| scores[rng.random_range(0..n)]).sum::<f64>() / n as f64)
        .collect();
    means.sort_by(f64::total_cmp);
    let tail = (1.0 - level) / 2.0;
    let at = |q: f64| means[((q * (BOOTSTRAP_RESAMPLES - 1) as f64).round()) as usize];
    (at(tail), at(1.0 - tail))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_bootstrap_interval_holds_the_mean_and_narrows_with_agreeing_seeds() {
        let spread = [3500.0, 3700.0, 3600.0, 3900.0, 3400.0];
        let (lo, hi) = bootstrap_mean_ci(&spread, 0.95);
        let (mean, _) = mean_std(&spread);
        assert!(lo < mean && mean < hi, "[{lo}, {hi}] around {mean}");
        assert!(
            lo >= 3400.0 && hi <= 3900.0,
            "[{lo}, {hi}] inside the scores"
        );
        let close = [3600.0, 3610.0, 3590.0, 3605.0, 3595.0];
        let (clo, chi) = bootstrap_mean_ci(&close, 0.95);
        assert!(
            chi - clo < (hi - lo) / 10.0,
            "[{clo}, {chi}] against [{lo}, {hi}]"
        );
        assert_eq!(bootstrap_mean_ci(&spread, 0.95), (lo, hi), "seeded");
        assert_eq!(bootstrap_mean_ci(&[7.0], 0.95), (7.0, 7.0));
    }
}
