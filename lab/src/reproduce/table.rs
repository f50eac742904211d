//! table.md: our means beside the paper's, each env judged against the goal part by part,
//! and every run on its own line.

use pofd_core::stats::{bootstrap_mean_ci, mean_std};

use super::runs::RunResult;
use super::tasks::{Method, Task};

/// What a run is judged on: its final policy's mean dense return (Reacher: sparse).
pub(super) fn score(task: &Task, r: &RunResult) -> f64 {
    if task.report_sparse {
        r.evaluation.mean_sparse_return.unwrap_or(f64::NAN)
    } else {
        r.evaluation.mean_return
    }
}

/// The finished runs of one method.
pub(super) fn runs_of(results: &[RunResult], method: Method) -> Vec<&RunResult> {
    results
        .iter()
        .filter(|r| r.method == method.name())
        .collect()
}

/// One method's scores, one per seed it has results for.
pub(super) fn scores_of(task: &Task, results: &[RunResult], method: Method) -> Vec<f64> {
    runs_of(results, method)
        .into_iter()
        .map(|r| score(task, r))
        .collect()
}

/// Seeds declared for every method and env before any run is made: the paper's count. A
/// judgement on fewer says so.
pub const DECLARED_SEEDS: usize = 5;

/// The rule a result is judged by against the paper's number, written once: **met** when the
/// mean over seeds is at or above the paper's, **level** when the paper's number lies inside
/// the 95% bootstrap interval of that mean ([`bootstrap_mean_ci`]), **short** otherwise; with
/// the distance, the interval, and the seed count where it is under [`DECLARED_SEEDS`].
pub(super) fn against_paper(scores: &[f64], paper: f64) -> String {
    let (mean, _) = mean_std(scores);
    let (lo, hi) = bootstrap_mean_ci(scores, 0.95);
    let distance = mean - paper;
    let verdict = if distance >= 0.0 {
        format!("met: {distance:.2} above the paper's;")
    } else if lo <= paper && paper <= hi {
        format!("level: {:.2} below the paper's, inside the", -distance)
    } else {
        format!("short: {:.2} below the paper's, outside the", -distance)
    };
    let seeds = match scores.len() {
        n if n < DECLARED_SEEDS => format!("; {n} of {DECLARED_SEEDS} seeds"),
        _ => String::new(),
    };
    format!("{verdict} 95% CI [{lo:.2}, {hi:.2}]{seeds}")
}

/// The goal for one env, part by part: POfD against the paper's POfD by
/// [`against_paper`] (our own dense expert beside it, never in its place), PPO-sparse below
/// POfD, GAIL at or below the demonstration, the off-policy baseline (DQfD or DDPGfD,
/// whichever fits the env) below POfD. "-" where a part's methods have no results.
pub(super) fn goal_parts(
    paper_pofd: f64,
    demo_return: f64,
    scores: impl Fn(Method) -> Vec<f64>,
) -> [String; 4] {
    let mean = |m| {
        let s = scores(m);
        (!s.is_empty()).then(|| mean_std(&s).0)
    };
    let pofd = mean(Method::Pofd);
    let pofd_scores = scores(Method::Pofd);
    let pofd_part = if pofd_scores.is_empty() {
        "-".into()
    } else {
        let expert = mean(Method::Expert).map_or(String::new(), |e| format!("; our expert {e:.2}"));
        format!("{}{expert}", against_paper(&pofd_scores, paper_pofd))
    };
    let below_pofd = |baseline: Option<f64>| match (baseline, pofd) {
        (Some(s), Some(p)) if s < p => format!("met: {:.2} below POfD", p - s),
        (Some(s), Some(p)) => format!("short: {:.2} above POfD", s - p),
        _ => "-".into(),
    };
    let ppo_part = below_pofd(mean(Method::PpoSparse));
    let off_policy_part = below_pofd(mean(Method::Dqfd).or(mean(Method::Ddpgfd)));
    let gail_part = mean(Method::Gail).map_or("-".into(), |g| {
        if g <= demo_return {
            format!("met: {:.2} below the demonstration", demo_return - g)
        } else {
            format!("short: {:.2} above the demonstration", g - demo_return)
        }
    });
    [pofd_part, ppo_part, gail_part, off_policy_part]
}

/// One env's line of the goal table.
pub(super) fn goal_line(task: &Task, demo_return: f64, results: &[RunResult]) -> String {
    let paper_pofd = leading_number(task.paper[2]);
    let parts = goal_parts(paper_pofd, demo_return, |m| scores_of(task, results, m));
    format!("| {} | {} |", task.env, parts.join(" | "))
}

/// The number a paper column starts with (`9823.43 +- 2015.48` is 9823.43).
pub(super) fn leading_number(column: &str) -> f64 {
    column
        .split_whitespace()
        .next()
        .and_then(|n| n.parse().ok())
        .unwrap_or(f64::NAN)
}

/// One env's table row: ours beside the paper's.
pub(super) fn row(
    task: &Task,
    demo_return: f64,
    methods: &[Method],
    results: &[RunResult],
) -> String {
    let mut cells = vec![
        task.env.to_string(),
        format!("{} / {demo_return:.2}", task.paper[0]),
        task.paper[1].to_string(),
        task.paper[2].to_string(),
    ];
    let (mut steps, mut wall) = (Vec::new(), 0.0);
    for m in Method::ALL {
        if !m.fits(task) {
            cells.push("n/a".into());
            continue;
        }
        if !methods.contains(&m) {
            cells.push("-".into());
            continue;
        }
        let of = runs_of(results, m);
        if of.is_empty() {
            // Every run of it failed or is going on elsewhere (listed under the tables).
            cells.push("- (0)".into());
            continue;
        }
        let scores: Vec<f64> = of.iter().map(|r| score(task, r)).collect();
        let (mean, std) = mean_std(&scores);
        cells.push(format!("{mean:.2} +- {std:.2} ({})", of.len()));
        steps.extend(of.iter().map(|r| r.env_steps));
        wall += of.iter().map(|r| r.wall_s).sum::<f64>();
    }
    let max_steps = steps.iter().max().copied().unwrap_or(0);
    cells.push(format!("{max_steps}"));
    cells.push(format!("{:.0}", wall));
    format!("| {} |", cells.join(" | "))
}

/// The fractions of the budget at which [`efficiency_lines`] reads each run's curve.
pub(super) const BUDGET_FRACTIONS: [f64; 4] = [0.25, 0.5, 0.75, 1.0];

/// A training curve's mean return at `fraction` of `budget` env steps: its first point at or
/// past it, or none when the run stopped before.
fn at_fraction(curve: &[(u64, f64)], budget: u64, fraction: f64) -> Option<f64> {
    let at = (fraction * budget as f64).round() as u64;
    curve
        .iter()
        .find(|(steps, _)| *steps >= at)
        .map(|&(_, r)| r)
}

/// One line per method of one env: its runs, their mean training seconds, and the mean
/// over them of the training return (the recent episodes' mean, as the curves plot it) at
/// each of [`BUDGET_FRACTIONS`] of the env's budget (its longest run): sample efficiency,
/// beside the final evaluation's one number. `curves[i]` is `results[i]`'s.
pub(super) fn efficiency_lines(
    task: &Task,
    results: &[RunResult],
    curves: &[Vec<(u64, f64)>],
) -> Vec<String> {
    let budget = results.iter().map(|r| r.env_steps).max().unwrap_or(0);
    Method::ALL
        .into_iter()
        .filter_map(|m| {
            let runs: Vec<usize> = (0..results.len())
                .filter(|&i| results[i].method == m.name())
                .collect();
            if runs.is_empty() {
                return None;
            }
            let wall = runs.iter().map(|&i| results[i].wall_s).sum::<f64>() / runs.len() as f64;
            let cells: Vec<String> = BUDGET_FRACTIONS
                .iter()
                .map(|&f| {
                    let at: Vec<f64> = runs
                        .iter()
                        .filter_map(|&i| at_fraction(&curves[i], budget, f))
                        .collect();
                    match at.len() {
                        0 => "-".into(),
                        n if n == runs.len() => format!("{:.2}", mean_std(&at).0),
                        n => format!("{:.2} ({n})", mean_std(&at).0),
                    }
                })
                .collect();
            Some(format!(
                "| {} | {} | {} | {wall:.0} | {} |",
                task.env,
                m.name(),
                runs.len(),
                cells.join(" | ")
            ))
        })
        .collect()
}

/// One line per run of one env: its own evaluation and cost, behind the row's means.
pub(super) fn run_lines(task: &Task, results: &[RunResult]) -> Vec<String> {
    results
        .iter()
        .map(|r| {
            let e = &r.evaluation;
            let sparse = e
                .mean_sparse_return
                .map_or("-".into(), |s| format!("{s:.2}"));
            format!(
                "| {} | {} | {} | {:.2} +- {:.2} | {sparse} | {:.1} | {} | {:.0} |",
                task.env,
                r.method,
                r.seed,
                e.mean_return,
                e.std_return,
                e.mean_length,
                r.env_steps,
                r.wall_s
            )
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reproduce::tasks::TASKS;

    fn scores(
        expert: &[f64],
        ppo_sparse: &[f64],
        gail: &[f64],
        pofd: &[f64],
    ) -> impl Fn(Method) -> Vec<f64> {
        let [e, p, g, o] = [expert, ppo_sparse, gail, pofd].map(<[f64]>::to_vec);
        move |m| match m {
            Method::Expert => e.clone(),
            Method::PpoSparse => p.clone(),
            Method::Gail => g.clone(),
            Method::Pofd => o.clone(),
            Method::Dqfd | Method::Ddpgfd | Method::Sac | Method::Rlpd => Vec::new(),
        }
    }

    /// docs/RESULTS.md's MountainCar row (POfD's seeds -99.90, -97.67, -98.29 against the
    /// paper's -98.35): level, never "met against our expert".
    #[test]
    fn pofd_below_the_papers_number_is_level_or_short_and_the_expert_stays_beside() {
        let parts = goal_parts(
            -98.35,
            -160.0,
            scores(&[-113.01], &[-165.85], &[-200.0], &[-99.90, -97.67, -98.29]),
        );
        assert_eq!(
            parts,
            [
                "level: 0.27 below the paper's, inside the 95% CI [-99.90, -97.67]; 3 of 5 \
                 seeds; our expert -113.01",
                "met: 67.23 below POfD",
                "met: 40.00 below the demonstration",
                "-",
            ]
        );
        // Walker2d's six seeds at 3M, far under the paper's 7687.47: short, with the distance.
        let walker = [3360.68, 5458.22, 5672.04, 5028.75, 5090.88, 5512.16];
        let part = &goal_parts(7687.47, 1656.75, scores(&[4885.97], &[], &[], &walker))[0];
        assert!(
            part.starts_with("short: 2667.02 below the paper's, outside the 95% CI ["),
            "{part}"
        );
        assert!(
            !part.contains("seeds;"),
            "six seeds are more than declared: {part}"
        );
    }

    #[test]
    fn each_part_says_how_far_short_it_falls() {
        // CartPole's GAIL survives; PPO-sparse above POfD.
        let parts = goal_parts(
            3652.23,
            46.0,
            scores(&[], &[3500.0], &[500.0], &[3439.5; 5]),
        );
        assert_eq!(
            parts,
            [
                "short: 212.73 below the paper's, outside the 95% CI [3439.50, 3439.50]",
                "short: 60.50 above POfD",
                "short: 454.00 above the demonstration",
                "-",
            ]
        );
        // At the paper's number is met; at the demonstration is met.
        let level = goal_parts(500.0, 500.0, scores(&[], &[], &[500.0], &[500.0; 5]));
        assert!(
            level[0].starts_with("met: 0.00 above the paper's; 95% CI"),
            "{}",
            level[0]
        );
        assert_eq!(level[2], "met: 0.00 below the demonstration");
    }

    #[test]
    fn a_part_without_its_methods_results_is_a_dash() {
        let parts = goal_parts(1.0, 0.0, scores(&[2.0], &[0.5], &[], &[]));
        assert_eq!(parts, ["-", "-", "-", "-"]);
    }

    /// docs/TRAINING.md's DQfD on sparse MountainCar (-124.40, -130.82, -123.47) against
    /// POfD's -98.62; a DDPGfD above POfD falls short.
    #[test]
    fn the_off_policy_baseline_is_judged_against_pofd_whichever_fits_the_env() {
        let dqfd = |m| match m {
            Method::Pofd => vec![-98.62],
            Method::Dqfd => vec![-126.23],
            _ => Vec::new(),
        };
        assert_eq!(goal_parts(-98.35, -160.0, dqfd)[3], "met: 27.61 below POfD");
        let ddpgfd = |m| match m {
            Method::Pofd => vec![3000.0],
            Method::Ddpgfd => vec![3100.0],
            _ => Vec::new(),
        };
        assert_eq!(
            goal_parts(3652.23, 848.0, ddpgfd)[3],
            "short: 100.00 above POfD"
        );
        let discrete: Vec<&str> = TASKS
            .iter()
            .filter(|t| Method::Dqfd.fits(t))
            .map(|t| t.key)
            .collect();
        assert_eq!(discrete, ["cartpole", "mountaincar"]);
        assert!(
            TASKS
                .iter()
                .all(|t| Method::Dqfd.fits(t) != Method::Ddpgfd.fits(t))
        );
    }

    #[test]
    fn every_papers_pofd_column_starts_with_its_number() {
        for task in &TASKS {
            assert!(leading_number(task.paper[2]).is_finite(), "{}", task.env);
        }
        assert_eq!(leading_number("9823.43 +- 2015.48"), 9823.43);
    }

    /// docs/METHOD.md's demonstration: close to the paper's demo column, never above its expert.
    /// Reacher is left out: its paper columns are sparse returns, its band a dense one.
    #[test]
    fn every_demonstration_band_holds_its_stop_return_below_the_papers_expert() {
        for task in TASKS.iter().filter(|t| !t.report_sparse) {
            let band = task.demo_band;
            let expert: f64 = task.paper[1].parse().unwrap();
            assert!(
                band.low <= task.demonstrator_stop && task.demonstrator_stop <= band.high,
                "{}: stop {} outside {band:?}",
                task.env,
                task.demonstrator_stop
            );
            assert!(
                band.high < expert,
                "{}: {band:?} reaches the expert",
                task.env
            );
        }
    }
}
