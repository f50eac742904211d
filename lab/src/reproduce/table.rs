//! table.md: our means beside the paper's, each env judged against the goal part by part,
//! and every run on its own line.

use pofd_core::stats::mean_std;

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

/// One method's mean score over the seeds it has results for.
pub(super) fn mean_score(task: &Task, results: &[RunResult], method: Method) -> Option<f64> {
    let scores: Vec<f64> = runs_of(results, method)
        .into_iter()
        .map(|r| score(task, r))
        .collect();
    (!scores.is_empty()).then(|| mean_std(&scores).0)
}

/// The goal for one env, part by part: POfD at or above the paper's POfD (or, where
/// the scale differs, our own dense expert), PPO-sparse below POfD, GAIL at or below the
/// demonstration, the off-policy baseline (DQfD or DDPGfD, whichever fits the env) below
/// POfD. "-" where a part's methods have no results.
pub(super) fn goal_parts(
    paper_pofd: f64,
    demo_return: f64,
    mean: impl Fn(Method) -> Option<f64>,
) -> [String; 4] {
    let pofd = mean(Method::Pofd);
    let pofd_part = pofd.map_or("-".into(), |p| {
        let to_paper = p - paper_pofd;
        match mean(Method::Expert) {
            _ if to_paper >= 0.0 => format!("met: {to_paper:.2} above the paper's"),
            Some(e) if p >= e => format!(
                "against our expert only: {:.2} above it, {:.2} below the paper's",
                p - e,
                -to_paper
            ),
            Some(e) => format!(
                "short: {:.2} below the paper's, {:.2} below our expert",
                -to_paper,
                e - p
            ),
            None => format!("short: {:.2} below the paper's (no expert run)", -to_paper),
        }
    });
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
    let parts = goal_parts(paper_pofd, demo_return, |m| mean_score(task, results, m));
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

    fn means(
        expert: Option<f64>,
        ppo_sparse: Option<f64>,
        gail: Option<f64>,
        pofd: Option<f64>,
    ) -> impl Fn(Method) -> Option<f64> {
        move |m| match m {
            Method::Expert => expert,
            Method::PpoSparse => ppo_sparse,
            Method::Gail => gail,
            Method::Pofd => pofd,
            Method::Dqfd | Method::Ddpgfd => None,
        }
    }

    /// docs/RESULTS.md's MountainCar row: POfD 0.27 under the paper's but above our expert.
    #[test]
    fn pofd_below_the_papers_number_meets_the_goal_only_against_our_expert() {
        let parts = goal_parts(
            -98.35,
            -160.0,
            means(Some(-113.01), Some(-165.85), Some(-200.0), Some(-98.62)),
        );
        assert_eq!(
            parts,
            [
                "against our expert only: 14.39 above it, 0.27 below the paper's",
                "met: 67.23 below POfD",
                "met: 40.00 below the demonstration",
                "-",
            ]
        );
    }

    #[test]
    fn each_part_says_how_far_short_it_falls() {
        // Hopper's 1M row: POfD under the paper's and our expert; CartPole's GAIL survives.
        let parts = goal_parts(
            3652.23,
            46.0,
            means(Some(3539.78), Some(3500.0), Some(500.0), Some(3439.5)),
        );
        assert_eq!(
            parts,
            [
                "short: 212.73 below the paper's, 100.28 below our expert",
                "short: 60.50 above POfD",
                "short: 454.00 above the demonstration",
                "-",
            ]
        );
        // Level is met (at or above, at or below); without an expert run only the paper's
        // number can be met.
        let level = goal_parts(500.0, 500.0, means(None, None, Some(500.0), Some(500.0)));
        assert_eq!(level[0], "met: 0.00 above the paper's");
        assert_eq!(level[2], "met: 0.00 below the demonstration");
        let alone = goal_parts(10.0, 0.0, means(None, None, None, Some(9.0)));
        assert_eq!(alone[0], "short: 1.00 below the paper's (no expert run)");
    }

    #[test]
    fn a_part_without_its_methods_results_is_a_dash() {
        let parts = goal_parts(1.0, 0.0, means(Some(2.0), Some(0.5), None, None));
        assert_eq!(parts, ["-", "-", "-", "-"]);
    }

    /// docs/TRAINING.md's DQfD on sparse MountainCar (-124.40, -130.82, -123.47) against
    /// POfD's -98.62; a DDPGfD above POfD falls short.
    #[test]
    fn the_off_policy_baseline_is_judged_against_pofd_whichever_fits_the_env() {
        let dqfd = |m| match m {
            Method::Pofd => Some(-98.62),
            Method::Dqfd => Some(-126.23),
            _ => None,
        };
        assert_eq!(goal_parts(-98.35, -160.0, dqfd)[3], "met: 27.61 below POfD");
        let ddpgfd = |m| match m {
            Method::Pofd => Some(3000.0),
            Method::Ddpgfd => Some(3100.0),
            _ => None,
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
