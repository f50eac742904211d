//! Across envs, as rliable (Agarwal et al. 2021) recommends: each run's score normalised so
//! that 0 is the env's demonstration and 1 the paper's expert, then per method the mean and
//! the interquartile mean over every run of every env, the probability that POfD beats it,
//! and its performance profile, each with a stratified-bootstrap 95% interval (the seeds of
//! each env resampled within that env).

use pofd_core::stats::{iqm, mean_std, stratified_bootstrap_ci};

use super::tasks::Method;
use crate::plot::Curve;

/// One env's runs, by method, with the two ends of its normalisation.
pub(super) struct EnvScores {
    pub(super) demo_return: f64,
    pub(super) paper_expert: f64,
    pub(super) runs: Vec<(Method, Vec<f64>)>,
}

impl EnvScores {
    /// The method's scores, normalised: 0 the demonstration, 1 the paper's expert.
    fn normalised(&self, method: Method) -> Vec<f64> {
        let scale = self.paper_expert - self.demo_return;
        self.runs
            .iter()
            .filter(|(m, _)| *m == method)
            .flat_map(|(_, s)| s.iter().map(|x| (x - self.demo_return) / scale))
            .collect()
    }
}

/// The normalised scores of each env (one stratum per env) for `method`; None unless every
/// env has runs of it.
fn strata(envs: &[EnvScores], method: Method) -> Option<Vec<Vec<f64>>> {
    let strata: Vec<Vec<f64>> = envs.iter().map(|e| e.normalised(method)).collect();
    strata.iter().all(|s| !s.is_empty()).then_some(strata)
}

/// Every run of every stratum, pooled.
fn pooled(strata: &[Vec<f64>]) -> Vec<f64> {
    strata.concat()
}

/// P(X > Y) per env, over every pair of a run of X and a run of Y (a tie counts half), then
/// averaged over envs: rliable's probability of improvement.
fn probability_of_improvement(x: &[Vec<f64>], y: &[Vec<f64>]) -> f64 {
    let per_env = x.iter().zip(y).map(|(xs, ys)| {
        let wins: f64 = xs
            .iter()
            .flat_map(|a| {
                ys.iter()
                    .map(move |b| f64::from(u8::from(a > b)) + 0.5 * f64::from(u8::from(a == b)))
            })
            .sum();
        wins / (xs.len() * ys.len()) as f64
    });
    per_env.sum::<f64>() / x.len() as f64
}

/// The share of runs whose normalised score is above `tau`.
fn above(scores: &[f64], tau: f64) -> f64 {
    scores.iter().filter(|&&s| s > tau).count() as f64 / scores.len() as f64
}

/// The thresholds a performance profile is drawn at: 0 to 1.5 of the paper's expert.
fn thresholds() -> impl Iterator<Item = f64> {
    (0..=60).map(|i| f64::from(i) * 0.025)
}

fn interval(v: f64, (lo, hi): (f64, f64)) -> String {
    format!("{v:.2} [{lo:.2}, {hi:.2}]")
}

/// The aggregate table (markdown) and each method's performance profile.
pub(super) fn aggregate(envs: &[EnvScores], methods: &[Method]) -> (String, Vec<Curve>) {
    let mut table = String::from(
        "| method | runs | mean (95% CI) | IQM (95% CI) | P(POfD > method) (95% CI) |\n\
         |---|---|---|---|---|\n",
    );
    let mut profiles = Vec::new();
    let pofd = strata(envs, Method::Pofd);
    for &method in methods {
        let Some(s) = strata(envs, method) else {
            table += &format!("| {} | not run on every env | - | - | - |\n", method.name());
            continue;
        };
        let views: Vec<&[f64]> = s.iter().map(Vec::as_slice).collect();
        let all = pooled(&s);
        let mean = mean_std(&all).0;
        let mean_ci = stratified_bootstrap_ci(&views, |r| mean_std(&pooled(r)).0, 0.95);
        let iqm_ci = stratified_bootstrap_ci(&views, |r| iqm(&pooled(r)), 0.95);
        let improvement = match &pofd {
            Some(p) if method != Method::Pofd => {
                let both: Vec<&[f64]> = p.iter().chain(&s).map(Vec::as_slice).collect();
                let n = p.len();
                let ci = stratified_bootstrap_ci(
                    &both,
                    |r| probability_of_improvement(&r[..n], &r[n..]),
                    0.95,
                );
                interval(probability_of_improvement(p, &s), ci)
            }
            _ => "-".into(),
        };
        table += &format!(
            "| {} | {} | {} | {} | {improvement} |\n",
            method.name(),
            all.len(),
            interval(mean, mean_ci),
            interval(iqm(&all), iqm_ci),
        );
        let points = thresholds()
            .map(|tau| {
                let (lo, hi) = stratified_bootstrap_ci(&views, |r| above(&pooled(r), tau), 0.95);
                (tau, above(&all, tau), lo, hi)
            })
            .collect();
        profiles.push(Curve {
            label: format!("{} ({} runs)", method.name(), all.len()),
            points,
        });
    }
    (table, profiles)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn env(pofd: &[f64], gail: &[f64]) -> EnvScores {
        EnvScores {
            demo_return: 0.0,
            paper_expert: 10.0,
            runs: vec![(Method::Pofd, pofd.to_vec()), (Method::Gail, gail.to_vec())],
        }
    }

    #[test]
    fn a_method_that_wins_every_pair_wins_with_probability_one() {
        let envs = [
            env(&[10.0, 12.0], &[1.0, 2.0]),
            env(&[5.0, 6.0], &[5.0, 1.0]),
        ];
        let p = strata(&envs, Method::Pofd).unwrap();
        let g = strata(&envs, Method::Gail).unwrap();
        // Env 1: 4 of 4; env 2: 5 > 5 ties (half), the other three win: 3.5 of 4.
        assert_eq!(probability_of_improvement(&p, &g), (1.0 + 3.5 / 4.0) / 2.0);
        assert_eq!(p[0], [1.0, 1.2], "normalised by the paper's expert");
    }

    #[test]
    fn the_table_has_a_row_per_method_and_says_which_were_not_run_everywhere() {
        let mut envs = vec![
            env(&[10.0, 12.0], &[1.0, 2.0]),
            env(&[5.0, 7.0], &[5.0, 1.0]),
        ];
        envs[1].runs.retain(|(m, _)| *m == Method::Pofd);
        let (table, profiles) = aggregate(&envs, &[Method::Gail, Method::Pofd]);
        assert!(table.contains("| gail | not run on every env |"), "{table}");
        assert!(table.contains("| pofd | 4 | 0.85 ["), "{table}");
        assert_eq!(profiles.len(), 1);
        let at_zero = profiles[0].points[0];
        assert_eq!(
            (at_zero.0, at_zero.1),
            (0.0, 1.0),
            "every run is above the demonstration"
        );
    }
}
