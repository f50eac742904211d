//! docs/RESULTS.md's at-a-glance table, rebuilt from the per-run results committed beside it
//! (`docs/results/at-a-glance.jsonl`) and judged by [`goal_parts`]: the rule that
//! `pofd reproduce` judges its own tables by; then the aggregates across envs
//! ([`aggregate`]) and their performance profiles as a PNG. A test compares the committed
//! tables with the rebuilt ones, so the tables cannot say more than their data.
//!
//! Each line of the data is a `row` (an env at its budget: the demonstration's return, how its
//! configuration departs from the paper's, and the section of RESULTS.md its runs come from) or a `run` (one method and seed: its final
//! policy's 500-episode mean returns, env steps, and whether its seed was declared before
//! the row's runs were made, or added after).

use std::path::Path;

use plotters::prelude::SeriesLabelPosition;
use serde::Deserialize;

use pofd_core::stats::mean_std;

use super::aggregate::{EnvScores, aggregate};
use super::table::{goal_parts, leading_number};
use super::tasks::{Method, Task};
use crate::error::{Error, Result};
use crate::plot::{Axes, draw_curves};

#[derive(Debug, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
enum Line {
    Row {
        env: String,
        budget: u64,
        demo_return: f64,
        /// How the runs' configuration departs from the paper's (TRPO, a constant lambda1,
        /// a critic reading the observation alone).
        beyond_the_paper: String,
        section: String,
    },
    Run {
        env: String,
        budget: u64,
        method: String,
        seed: u64,
        dense_return: f64,
        sparse_return: Option<f64>,
        env_steps: u64,
        declared: bool,
    },
}

/// One run's score as the row reports it, and whether its seed was declared beforehand.
struct Scored {
    method: String,
    score: f64,
    declared: bool,
}

/// "150k", "3M": a budget as the table writes it.
fn budget_label(steps: u64) -> String {
    if steps.is_multiple_of(1_000_000) {
        format!("{}M", steps / 1_000_000)
    } else {
        format!("{}k", steps / 1000)
    }
}

/// "mean (n)" over the declared seeds, "-" without runs.
fn mean_cell(scores: &[f64]) -> String {
    match scores {
        [] => "-".into(),
        s => format!("{:.2} ({})", mean_std(s).0, s.len()),
    }
}

/// The methods of the at-a-glance table, in its order.
const GLANCE_METHODS: [Method; 4] = [
    Method::Expert,
    Method::PpoSparse,
    Method::Gail,
    Method::Pofd,
];

/// The at-a-glance table and the aggregate table (markdown) from the data's text, with the
/// performance profiles drawn into `profile_png` when one is given.
pub fn at_a_glance(jsonl: &str, profile_png: Option<&Path>) -> Result<String> {
    let mut lines = Vec::new();
    for (i, text) in jsonl
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
    {
        let line: Line = serde_json::from_str(text)
            .map_err(|e| Error::Invalid(format!("at-a-glance data, line {}: {e}", i + 1)))?;
        lines.push(line);
    }
    // A seed twice, or a run past its row's budget, is a slip in the data, not a result.
    let mut seen = std::collections::BTreeSet::new();
    for line in &lines {
        if let Line::Run {
            env,
            budget,
            method,
            seed,
            env_steps,
            ..
        } = line
        {
            if !seen.insert((env, budget, method, seed)) {
                return Err(Error::Invalid(format!(
                    "at-a-glance data: {env} {method} seed {seed} at {budget} twice"
                )));
            }
            if env_steps > budget {
                return Err(Error::Invalid(format!(
                    "at-a-glance data: {env} {method} seed {seed} ran {env_steps} steps, past \
                     its row's budget {budget}"
                )));
            }
        }
    }
    let mut envs = Vec::new();
    let mut table = String::from(
        "| env | budget | demo (ours) | paper POfD | expert | pofd | ppo-sparse | gail | POfD part \
         | PPO-sparse part | GAIL part | beyond the paper's setting | section |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for line in &lines {
        let Line::Row {
            env,
            budget,
            demo_return,
            beyond_the_paper,
            section,
        } = line
        else {
            continue;
        };
        let task = Task::named(env)
            .ok_or_else(|| Error::Invalid(format!("at-a-glance data: unknown env {env}")))?;
        let runs: Vec<Scored> = lines
            .iter()
            .filter_map(|l| match l {
                Line::Run {
                    env: e,
                    budget: b,
                    method,
                    dense_return,
                    sparse_return,
                    declared,
                    ..
                } if e == env && b == budget => Some(Scored {
                    method: method.clone(),
                    score: if task.report_sparse {
                        sparse_return.unwrap_or(f64::NAN)
                    } else {
                        *dense_return
                    },
                    declared: *declared,
                }),
                _ => None,
            })
            .collect();
        let scores = |m: Method, declared: bool| -> Vec<f64> {
            runs.iter()
                .filter(|r| r.method == m.name() && (r.declared || !declared))
                .map(|r| r.score)
                .collect()
        };
        let [pofd_part, ppo_part, gail_part, _] =
            goal_parts(leading_number(task.paper[2]), *demo_return, |m| {
                scores(m, true)
            });
        let mut pofd_cell = mean_cell(&scores(Method::Pofd, true));
        let all = scores(Method::Pofd, false);
        if all.len() > scores(Method::Pofd, true).len() {
            pofd_cell += &format!("; {} with seeds added after", mean_cell(&all));
        }
        envs.push(EnvScores {
            demo_return: *demo_return,
            paper_expert: leading_number(task.paper[1]),
            runs: GLANCE_METHODS
                .iter()
                .map(|&m| (m, scores(m, true)))
                .collect(),
        });
        let paper = task.paper[2].split_whitespace().next().unwrap_or("-");
        let sparse = if task.report_sparse { " (sparse)" } else { "" };
        table += &format!(
            "| {env}{sparse} | {} | {demo_return:.2} | {paper} | {} | {pofd_cell} | {} | {} | \
             {pofd_part} | {ppo_part} | {gail_part} | {beyond_the_paper} | {section} |\n",
            budget_label(*budget),
            mean_cell(&scores(Method::Expert, true)),
            mean_cell(&scores(Method::PpoSparse, true)),
            mean_cell(&scores(Method::Gail, true)),
        );
    }
    let (aggregates, profiles) = aggregate(&envs, &GLANCE_METHODS);
    if let Some(png) = profile_png {
        let axes = Axes {
            title: "performance profiles: runs above tau of the paper's expert",
            x: "tau (0: the demonstration, 1: the paper's expert)",
            y: "share of runs above tau",
            legend: SeriesLabelPosition::UpperRight,
        };
        draw_curves(png, &axes, &profiles)?;
    }
    Ok(format!("{table}\n{aggregates}"))
}

#[cfg(test)]
mod tests {
    use std::path::PathBuf;

    use super::*;

    fn repository_file(path: &str) -> String {
        // The runner's CARGO_MANIFEST_DIR, not the compile-time one: CI reuses one target
        // directory across clones, and an unchanged test binary keeps the builder's path.
        let manifest = std::env::var_os("CARGO_MANIFEST_DIR")
            .map_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")), PathBuf::from);
        let root = manifest.join("..");
        std::fs::read_to_string(root.join(path)).unwrap_or_else(|e| panic!("{path}: {e}"))
    }

    /// The committed table is the one its committed data makes (on a mismatch the rebuilt
    /// table is printed: paste it into docs/RESULTS.md).
    #[test]
    fn the_at_a_glance_table_is_rebuilt_from_its_committed_data() {
        let png = std::env::temp_dir().join(format!("pofd-profiles-{}.png", std::process::id()));
        let data = repository_file("docs/results/at-a-glance.jsonl");
        let rebuilt = at_a_glance(&data, Some(&png)).unwrap();
        assert!(
            std::fs::metadata(&png).unwrap().len() > 10_000,
            "a drawn PNG"
        );
        std::fs::remove_file(&png).ok();
        let results = repository_file("docs/RESULTS.md");
        for table in rebuilt.split("\n\n") {
            assert!(
                results.contains(table),
                "docs/RESULTS.md lacks this table, as its data makes it:\n{table}"
            );
        }
        let rows = rebuilt
            .lines()
            .filter(|l| l.starts_with("| ") && !l.starts_with("| env"));
        assert_eq!(
            rows.count(),
            8 + 1 + 4,
            "a row per env, a header, a row per method:\n{rebuilt}"
        );
    }

    #[test]
    fn bad_data_is_refused_naming_the_line() {
        let err = at_a_glance("{\"kind\": \"row\", \"env\": \"CartPole-v1\"}\n", None).unwrap_err();
        assert!(err.to_string().contains("line 1"), "{err}");
        let unknown = "{\"kind\": \"row\", \"env\": \"Pong-v5\", \"budget\": 1, \
                       \"demo_return\": 0, \"beyond_the_paper\": \"-\", \"section\": \"-\"}";
        let err = at_a_glance(unknown, None).unwrap_err();
        assert!(err.to_string().contains("unknown env Pong-v5"), "{err}");
        let run = "{\"kind\": \"run\", \"env\": \"CartPole-v1\", \"budget\": 100, \
                   \"method\": \"pofd\", \"seed\": 0, \"dense_return\": 9, \
                   \"sparse_return\": null, \"env_steps\": 100, \"declared\": true}";
        let err = at_a_glance(&format!("{run}\n{run}\n"), None).unwrap_err();
        assert!(err.to_string().contains("seed 0 at 100 twice"), "{err}");
        let long = run.replace("\"env_steps\": 100", "\"env_steps\": 101");
        let err = at_a_glance(&long, None).unwrap_err();
        assert!(
            err.to_string().contains("past its row's budget 100"),
            "{err}"
        );
    }
}
