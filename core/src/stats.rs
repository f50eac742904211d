//! The summaries every table of pofd prints: medians of timings (with their range over
//! rounds), means and spreads of returns, and the bootstrap interval a result is judged by.

use rand::{Rng, SeedableRng};

/// The median of timings: for an even count the mean of the two middle ones, so two
/// rounds print their mean, not whichever of them is the faster (or slower) one.
pub fn median(mut v: Vec<f64>) -> f64 {
    assert!(!v.is_empty(), "a median needs at least one value");
    v.sort_by(f64::total_cmp);
    let mid = v.len() / 2;
    if v.len().is_multiple_of(2) {
        (v[mid - 1] + v[mid]) / 2.0
    } else {
        v[mid]
    }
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

/// Resamples behind the bootstrap intervals: enough that an interval's ends move by well
/// under a hundredth of the spread between seeds when the resampling seed changes.
const BOOTSTRAP_RESAMPLES: usize = 10_000;

/// The `level` (say 0.95) percentile interval of `stat` under rliable's stratified
/// bootstrap: each stratum (the seeds of one env and method) resampled with replacement,
/// within itself, and `stat` taken over the resampled strata. Seeded, so the same scores
/// give the same interval wherever a table is rebuilt.
pub fn stratified_bootstrap_ci(
    strata: &[&[f64]],
    stat: impl Fn(&[Vec<f64>]) -> f64,
    level: f64,
) -> (f64, f64) {
    assert!(
        strata.iter().all(|s| !s.is_empty()),
        "a bootstrap needs at least one score in every stratum"
    );
    let mut rng = rand_pcg::Pcg64::seed_from_u64(0x5eed);
    let mut resampled: Vec<Vec<f64>> = strata.iter().map(|s| s.to_vec()).collect();
    let mut stats: Vec<f64> = (0..BOOTSTRAP_RESAMPLES)
        .map(|_| {
            for (out, s) in resampled.iter_mut().zip(strata) {
                out.iter_mut()
                    .for_each(|x| *x = s[rng.random_range(0..s.len())]);
            }
            stat(&resampled)
        })
        .collect();
    stats.sort_by(f64::total_cmp);
    let tail = (1.0 - level) / 2.0;
    let at = |q: f64| stats[((q * (BOOTSTRAP_RESAMPLES - 1) as f64).round()) as usize];
    (at(tail), at(1.0 - tail))
}

/// The `level` percentile-bootstrap interval of the mean of `scores`, one score per seed
/// (one stratum: the seeds resampled with replacement). One score gives the point itself.
pub fn bootstrap_mean_ci(scores: &[f64], level: f64) -> (f64, f64) {
    stratified_bootstrap_ci(&[scores], |s| mean_std(&s[0]).0, level)
}

/// The interquartile mean: the mean of what is left once a quarter of the scores is cut
/// from each end (scipy's `trim_mean(x, 0.25)`, as rliable computes it).
pub fn iqm(scores: &[f64]) -> f64 {
    let mut sorted = scores.to_vec();
    sorted.sort_by(f64::total_cmp);
    let cut = scores.len() / 4;
    mean_std(&sorted[cut..scores.len() - cut]).0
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

    #[test]
    fn an_even_count_takes_the_mean_of_its_two_middle_values() {
        assert_eq!(median(vec![3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(vec![4.0, 1.0]), 2.5);
        assert_eq!(median(vec![10.0, 1.0, 3.0, 5.0]), 4.0);
        assert_eq!(median_range(&[4.0, 1.0]), (2.5, 1.0, 4.0));
    }

    #[test]
    fn the_iqm_cuts_a_quarter_from_each_end() {
        assert_eq!(iqm(&[100.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, -50.0]), 3.5);
        assert_eq!(iqm(&[1.0, 2.0, 3.0]), 2.0);
    }

    /// Each stratum is resampled within itself: a stratum of one score never moves, so the
    /// interval of a sum is the other stratum's, shifted (up to the resampling's noise).
    #[test]
    fn strata_are_resampled_apart() {
        let sum = |s: &[Vec<f64>]| mean_std(&s[0]).0 + mean_std(&s[1]).0;
        let spread = [1.0, 2.0, 3.0, 4.0];
        let (lo, hi) = stratified_bootstrap_ci(&[&spread, &[10.0]], sum, 0.95);
        let (mlo, mhi) = bootstrap_mean_ci(&spread, 0.95);
        assert!((lo - 10.0 - mlo).abs() <= 0.25 && (hi - 10.0 - mhi).abs() <= 0.25);
        assert!(lo > 10.0 && hi < 14.0, "[{lo}, {hi}]");
    }
}
