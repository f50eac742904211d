//! docs/RESULTS.md's at-a-glance table, rebuilt from the results committed beside it
//! (`docs/results/at-a-glance.jsonl`, the index, and the reproductions' raw data it names)
//! and judged by [`goal_parts`]: the rule that `pofd reproduce` judges its own tables by;
//! then the aggregates across envs ([`aggregate`]), per setting, and their performance
//! profiles as a PNG. A test compares the committed tables with the rebuilt ones, so the
//! tables cannot say more than their data.
//!
//! Each line of the index is a `row` (an env at its budget in the pofd setting, copied by
//! hand from the per-run tables of earlier machines: the demonstration's return, how its
//! configuration departs from the paper's, and the section of RESULTS.md its runs come from),
//! a `run` of such a row (one method and seed: its final policy's 500-episode mean returns,
//! env steps, and whether its seed was declared before the row's runs were made, or added
//! after), or `data`: a `pofd reproduce` data file (data.jsonl.gz) beside the index, each of
//! whose envs is a row of the line's setting, every run's seed declared before the runs were
//! made and its score read from its raw evaluation. Data files whose envs meet in a setting
//! are the parts of one reproduction made in several sittings (seeds 50-51 on one machine,
//! 52-54 on another): their runs make one row when the parts are the same experiment (the
//! budget, the demonstration by its hash, each method's configuration but for its seed, the
//! evaluation's episodes) and no run is in two of them.

use std::collections::BTreeMap;
use std::path::Path;

use plotters::prelude::SeriesLabelPosition;
use serde::Deserialize;

use pofd_core::stats::mean_std;
use pofd_learner::TrainConfig;

use super::aggregate::{EnvScores, aggregate};
use super::data::{self, EnvData};
use super::table::{goal_parts, leading_number, score};
use super::tasks::{Method, Setting, TASKS, Task};
use crate::error::{Error, Result, Within};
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
    Data {
        /// The data file, relative to the index's directory.
        file: String,
        /// The reproduction's `--setting` (checked against the command it records).
        setting: String,
        /// Per env id: how the runs' configuration departs from the paper's.
        beyond_the_paper: BTreeMap<String, String>,
        section: String,
    },
}

/// One run's score as the row reports it, and whether its seed was declared beforehand.
struct Scored {
    method: String,
    seed: u64,
    score: f64,
    declared: bool,
}

/// What a data file's row was trained and evaluated with, which another part of the same
/// reproduction must share.
struct Experiment {
    file: String,
    episodes: usize,
    /// The demonstration's hash (the runs without one, the experts', do not say).
    demos_hash: Option<String>,
    /// Per method, its runs' configuration with the seed and the demonstration's path
    /// taken out.
    configs: BTreeMap<String, TrainConfig>,
}

/// A row of the table: an env at its budget in one setting, with its runs.
struct Row {
    task: &'static Task,
    budget: u64,
    setting: Setting,
    demo_return: f64,
    beyond_the_paper: String,
    section: String,
    runs: Vec<Scored>,
    /// For a data file's row; a hand-copied row has none and cannot be merged.
    experiment: Option<Experiment>,
}

impl Row {
    /// The scores of `method`'s runs: the declared seeds', or every seed's.
    fn scores(&self, method: Method, declared_only: bool) -> Vec<f64> {
        self.runs
            .iter()
            .filter(|r| r.method == method.name() && (r.declared || !declared_only))
            .map(|r| r.score)
            .collect()
    }

    /// Takes in the runs of `part`, this row's env and setting from another data file, when
    /// the two are parts of the same experiment and share no run.
    fn absorb(&mut self, part: Row) -> Result<()> {
        let (env, setting) = (self.task.env, self.setting.name());
        let (Some(ours), Some(theirs)) = (&mut self.experiment, part.experiment) else {
            return Err(Error::Invalid(format!(
                "at-a-glance data: {env} has two rows in the {setting} setting (only data \
                 files can be parts of one)"
            )));
        };
        let between = format!("{} and {}", ours.file, theirs.file);
        let refuse = |what: &str| {
            Error::Invalid(format!(
                "at-a-glance data: {env} in the {setting} setting: {between} {what}, so they \
                 are not parts of one reproduction"
            ))
        };
        if self.budget != part.budget {
            return Err(refuse("have other budgets"));
        }
        let hashes_differ = ours.demos_hash.is_some()
            && theirs.demos_hash.is_some()
            && ours.demos_hash != theirs.demos_hash;
        if self.demo_return != part.demo_return || hashes_differ {
            return Err(refuse("have other demonstrations"));
        }
        if ours.episodes != theirs.episodes {
            return Err(refuse("evaluate on other numbers of episodes"));
        }
        if self.beyond_the_paper != part.beyond_the_paper || self.section != part.section {
            return Err(refuse("say other departures from the paper or sections"));
        }
        for (method, config) in theirs.configs {
            if ours.configs.get(&method).is_some_and(|c| *c != config) {
                return Err(refuse(&format!("configure {method} otherwise")));
            }
            ours.configs.insert(method, config);
        }
        ours.demos_hash = ours.demos_hash.take().or(theirs.demos_hash);
        for run in part.runs {
            if self
                .runs
                .iter()
                .any(|r| r.method == run.method && r.seed == run.seed)
            {
                return Err(refuse(&format!(
                    "both hold {} seed {}",
                    run.method, run.seed
                )));
            }
            self.runs.push(run);
        }
        Ok(())
    }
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

/// The at-a-glance table and, per setting, the aggregate table (markdown) from the index at
/// `index` and the data files it names, with the performance profiles drawn into
/// `profile_png` when one is given.
pub fn at_a_glance(index: &Path, profile_png: Option<&Path>) -> Result<String> {
    let text =
        std::fs::read_to_string(index).within(|| format!("cannot read {}", index.display()))?;
    let rows = rows(&text, index.parent().unwrap_or(Path::new(".")))?;
    render(&rows, profile_png)
}

/// The index's rows, data files read from `base`, in Table 1's env order and the pofd
/// setting before the paper's.
fn rows(index: &str, base: &Path) -> Result<Vec<Row>> {
    let mut lines = Vec::new();
    for (i, text) in index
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
    let task_named = |env: &str| {
        Task::named(env)
            .ok_or_else(|| Error::Invalid(format!("at-a-glance data: unknown env {env}")))
    };
    let mut rows = Vec::new();
    for line in &lines {
        match line {
            Line::Row {
                env,
                budget,
                demo_return,
                beyond_the_paper,
                section,
            } => {
                let task = task_named(env)?;
                let runs = lines
                    .iter()
                    .filter_map(|l| match l {
                        Line::Run {
                            env: e,
                            budget: b,
                            method,
                            seed,
                            dense_return,
                            sparse_return,
                            declared,
                            ..
                        } if e == env && b == budget => Some(Scored {
                            method: method.clone(),
                            seed: *seed,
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
                rows.push(Row {
                    task,
                    budget: *budget,
                    setting: Setting::Pofd,
                    demo_return: *demo_return,
                    beyond_the_paper: beyond_the_paper.clone(),
                    section: section.clone(),
                    runs,
                    experiment: None,
                });
            }
            Line::Data {
                file,
                setting,
                beyond_the_paper,
                section,
            } => rows.extend(data_rows(
                &base.join(file),
                setting,
                beyond_the_paper,
                section,
            )?),
            Line::Run { .. } => {}
        }
    }
    let order = |r: &Row| {
        let env = TASKS.iter().position(|t| t.env == r.task.env);
        (env, r.setting != Setting::Pofd)
    };
    // Stable: the parts of a row keep the index's order.
    rows.sort_by_key(order);
    let mut merged: Vec<Row> = Vec::new();
    for row in rows {
        match merged.last_mut() {
            Some(last) if order(last) == order(&row) => last.absorb(row)?,
            _ => merged.push(row),
        }
    }
    Ok(merged)
}

/// The rows of one reproduction's data file, in `setting`.
fn data_rows(
    path: &Path,
    setting: &str,
    beyond: &BTreeMap<String, String>,
    section: &str,
) -> Result<Vec<Row>> {
    let setting = Setting::named(setting).ok_or_else(|| {
        Error::Invalid(format!(
            "at-a-glance data: {}: setting {setting}, not pofd or paper",
            path.display()
        ))
    })?;
    let data = data::read(path)?;
    // The command a reproduction records says its setting only when it is the paper's.
    if data.command.contains("--setting paper") != (setting == Setting::Paper) {
        return Err(Error::Invalid(format!(
            "at-a-glance data: {} was made by `{}`, not in the {} setting",
            path.display(),
            data.command,
            setting.name()
        )));
    }
    let episodes = data.episodes;
    data.envs
        .into_iter()
        .map(|env| {
            let beyond_the_paper = beyond.get(env.task.env).cloned().ok_or_else(|| {
                Error::Invalid(format!(
                    "at-a-glance data: {} has runs of {} and its line no beyond_the_paper for it",
                    path.display(),
                    env.task.env
                ))
            })?;
            let runs = env
                .results
                .iter()
                .map(|r| Scored {
                    method: r.method.clone(),
                    seed: r.seed,
                    score: score(env.task, r),
                    declared: true,
                })
                .collect();
            let experiment = experiment(path, episodes, &env)?;
            Ok(Row {
                task: env.task,
                budget: env.budget,
                setting,
                demo_return: env.demo_return,
                beyond_the_paper,
                section: section.to_string(),
                runs,
                experiment: Some(experiment),
            })
        })
        .collect()
}

/// What the runs of `env` in the data file at `path` share, refused where they do not.
fn experiment(path: &Path, episodes: usize, env: &EnvData) -> Result<Experiment> {
    let file = path.display().to_string();
    let mut demos_hash: Option<String> = None;
    let mut configs: BTreeMap<String, TrainConfig> = BTreeMap::new();
    for (result, (config, hash)) in env.results.iter().zip(&env.runs) {
        let refuse = |what: &str| {
            Error::Invalid(format!(
                "at-a-glance data: {file}: {} {} seed {} {what} than the env's other runs",
                env.task.env, result.method, result.seed
            ))
        };
        if let Some(h) = hash
            && demos_hash.get_or_insert_with(|| h.clone()) != h
        {
            return Err(refuse("has another demonstration"));
        }
        let config = TrainConfig {
            seed: 0,
            demos: config.demos.as_ref().map(|_| String::new()),
            ..config.clone()
        };
        if configs
            .entry(result.method.clone())
            .or_insert_with(|| config.clone())
            != &config
        {
            return Err(refuse("is configured otherwise"));
        }
    }
    Ok(Experiment {
        file,
        episodes,
        demos_hash,
        configs,
    })
}

/// The table of `rows` and an aggregate table per setting, with the profiles drawn.
fn render(rows: &[Row], profile_png: Option<&Path>) -> Result<String> {
    let mut table = String::from(
        "| env | budget | setting | demo (ours) | paper POfD | expert | pofd | ppo-sparse | gail \
         | POfD part | PPO-sparse part | GAIL part | beyond the paper's setting | section |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for row in rows {
        let task = row.task;
        let [pofd_part, ppo_part, gail_part, _] =
            goal_parts(leading_number(task.paper[2]), row.demo_return, |m| {
                row.scores(m, true)
            });
        let mut pofd_cell = mean_cell(&row.scores(Method::Pofd, true));
        let all = row.scores(Method::Pofd, false);
        if all.len() > row.scores(Method::Pofd, true).len() {
            pofd_cell += &format!("; {} with seeds added after", mean_cell(&all));
        }
        let paper = task.paper[2].split_whitespace().next().unwrap_or("-");
        let sparse = if task.report_sparse { " (sparse)" } else { "" };
        table += &format!(
            "| {}{sparse} | {} | {} | {:.2} | {paper} | {} | {pofd_cell} | {} | {} | \
             {pofd_part} | {ppo_part} | {gail_part} | {} | {} |\n",
            task.env,
            budget_label(row.budget),
            row.setting.name(),
            row.demo_return,
            mean_cell(&row.scores(Method::Expert, true)),
            mean_cell(&row.scores(Method::PpoSparse, true)),
            mean_cell(&row.scores(Method::Gail, true)),
            row.beyond_the_paper,
            row.section,
        );
    }
    let mut out = table;
    let mut profiles = Vec::new();
    for setting in [Setting::Pofd, Setting::Paper] {
        let envs: Vec<EnvScores> = rows
            .iter()
            .filter(|r| r.setting == setting)
            .map(|r| EnvScores {
                demo_return: r.demo_return,
                paper_expert: leading_number(r.task.paper[1]),
                runs: GLANCE_METHODS
                    .iter()
                    .map(|&m| (m, r.scores(m, true)))
                    .collect(),
            })
            .collect();
        if envs.is_empty() {
            continue;
        }
        let (aggregates, curves) = aggregate(&envs, &GLANCE_METHODS);
        out += &format!(
            "\nThe {} setting, {} envs:\n\n{aggregates}",
            setting.name(),
            envs.len()
        );
        profiles.extend(curves.into_iter().map(|mut c| {
            c.label = format!("{}: {}", setting.name(), c.label);
            c
        }));
    }
    if let Some(png) = profile_png {
        let axes = Axes {
            title: "performance profiles: runs above tau of the paper's expert",
            x: "tau (0: the demonstration, 1: the paper's expert)",
            y: "share of runs above tau",
            legend: SeriesLabelPosition::UpperRight,
        };
        draw_curves(png, &axes, &profiles)?;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use std::path::PathBuf;

    use super::*;

    /// The paper setting's data file of seeds 50-54 (the index names it too).
    const PAPER_DATA: &str = "reproduce-paper-seeds-50-54.jsonl.gz";

    fn repository_root() -> PathBuf {
        // The runner's CARGO_MANIFEST_DIR, not the compile-time one: CI reuses one target
        // directory across clones, and an unchanged test binary keeps the builder's path.
        let manifest = std::env::var_os("CARGO_MANIFEST_DIR")
            .map_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")), PathBuf::from);
        manifest.join("..")
    }

    fn repository_file(path: &str) -> String {
        std::fs::read_to_string(repository_root().join(path))
            .unwrap_or_else(|e| panic!("{path}: {e}"))
    }

    /// The committed table is the one its committed data makes (on a mismatch the rebuilt
    /// table is printed: paste it into docs/RESULTS.md).
    #[test]
    fn the_at_a_glance_table_is_rebuilt_from_its_committed_data() {
        let png = std::env::temp_dir().join(format!("pofd-profiles-{}.png", std::process::id()));
        let index = repository_root().join("docs/results/at-a-glance.jsonl");
        let rebuilt = at_a_glance(&index, Some(&png)).unwrap();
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
        let main = rebuilt.split("\n\n").next().unwrap();
        for task in &TASKS {
            let pofd_rows = main
                .lines()
                .filter(|l| l.starts_with(&format!("| {}", task.env)) && l.contains(" | pofd | "));
            assert_eq!(
                pofd_rows.count(),
                1,
                "{} in the pofd setting:\n{main}",
                task.env
            );
        }
        assert!(
            main.contains(" | paper | "),
            "rows of the paper's setting:\n{main}"
        );
        assert_eq!(
            rebuilt.matches("| method | runs |").count(),
            2,
            "an aggregate table per setting:\n{rebuilt}"
        );
    }

    /// The paper-setting data's envs, each with a departure of "-".
    const EVERY: &str = "\"CartPole-v1\": \"-\", \"MountainCar-v0\": \"-\", \
                         \"InvertedDoublePendulum-v4\": \"-\", \"Reacher-v4\": \"-\"";

    /// An index line naming the data file `file` in `setting`, with the departures `beyond`.
    fn data_line(file: &str, setting: &str, beyond: &str) -> String {
        format!(
            "{{\"kind\": \"data\", \"file\": \"{file}\", \"setting\": \"{setting}\", \
             \"beyond_the_paper\": {{{beyond}}}, \"section\": \"-\"}}"
        )
    }

    #[test]
    fn a_data_file_of_another_setting_or_without_its_envs_departures_is_refused() {
        let base = repository_root().join("docs/results");
        let line = |setting: &str, beyond: &str| data_line(PAPER_DATA, setting, beyond);
        assert!(rows(&line("paper", EVERY), &base).is_ok());
        let err = rows(&line("pofd", EVERY), &base).err().unwrap();
        assert!(err.to_string().contains("not in the pofd setting"), "{err}");
        let err = rows(&line("papers", EVERY), &base).err().unwrap();
        assert!(err.to_string().contains("not pofd or paper"), "{err}");
        let err = rows(&line("paper", "\"CartPole-v1\": \"-\""), &base)
            .err()
            .unwrap();
        assert!(
            err.to_string().contains("no beyond_the_paper for it"),
            "{err}"
        );
        let twice = format!("{}\n{}\n", line("paper", EVERY), line("paper", EVERY));
        let err = rows(&twice, &base).err().unwrap();
        assert!(
            err.to_string().contains("both hold expert seed 50"),
            "{err}"
        );
    }

    /// The committed paper-setting data as two files, seeds 50-51 and 52-54, each run's
    /// line passed through `edit` (which is told the part and may change the line).
    fn two_parts(dir: &Path, edit: impl Fn(usize, &mut serde_json::Value)) -> String {
        use std::io::{BufRead, Write};
        let whole = repository_root().join("docs/results").join(PAPER_DATA);
        let reader = std::io::BufReader::new(flate2::read::GzDecoder::new(
            std::fs::File::open(whole).unwrap(),
        ));
        let mut parts = [Vec::new(), Vec::new()];
        for line in reader.lines() {
            let line: serde_json::Value = serde_json::from_str(&line.unwrap()).unwrap();
            match line["result"]["seed"].as_u64() {
                Some(seed) => {
                    let part = usize::from(seed >= 52);
                    let mut line = line;
                    edit(part, &mut line);
                    parts[part].push(line);
                }
                None => parts.iter_mut().for_each(|p| p.push(line.clone())),
            }
        }
        let mut index = String::new();
        for (i, lines) in parts.iter().enumerate() {
            let file = dir.join(format!("part{i}.jsonl.gz"));
            let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
            for line in lines {
                writeln!(gz, "{line}").unwrap();
            }
            std::fs::write(&file, gz.finish().unwrap()).unwrap();
            index += &data_line(&file.display().to_string(), "paper", EVERY);
            index.push('\n');
        }
        index
    }

    /// A reproduction made in two sittings, one data file each, is one row per env, the same
    /// as its whole data file's; parts of other experiments are refused, saying how.
    #[test]
    fn the_parts_of_one_reproduction_make_its_rows() {
        let dir = std::env::temp_dir().join(format!("pofd-parts-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let scores = |rows: &[Row]| {
            rows.iter()
                .map(|r| {
                    let mut s: Vec<(String, u64, String)> = r
                        .runs
                        .iter()
                        .map(|s| (s.method.clone(), s.seed, format!("{:.6}", s.score)))
                        .collect();
                    s.sort();
                    (r.task.env, s)
                })
                .collect::<Vec<_>>()
        };
        let whole = data_line(PAPER_DATA, "paper", EVERY);
        let whole = rows(&whole, &repository_root().join("docs/results")).unwrap();
        let merged = rows(&two_parts(&dir, |_, _| {}), &dir).unwrap();
        assert_eq!(merged.len(), 4);
        assert_eq!(scores(&merged), scores(&whole));
        assert!(merged[0].runs.iter().any(|r| r.seed == 54));

        let refused = |edit: &dyn Fn(usize, &mut serde_json::Value)| {
            rows(&two_parts(&dir, edit), &dir)
                .err()
                .unwrap()
                .to_string()
        };
        let err = refused(&|part, line| {
            if part == 1 && line["result"]["method"] == "pofd" {
                line["config"]["pofd"]["lambda1"] = 0.5.into();
            }
        });
        assert!(err.contains("configure pofd otherwise"), "{err}");
        let err = refused(&|part, line| {
            if part == 1 && line["demos_hash"].is_string() {
                line["demos_hash"] = "another".into();
            }
        });
        assert!(err.contains("have other demonstrations"), "{err}");
        let err = refused(&|part, line| {
            if part == 1 && line["result"]["seed"] == 53 && line["result"]["method"] == "gail" {
                line["config"]["discriminator"]["lr"] = 1.0.into();
            }
        });
        assert!(
            err.contains("gail seed 53 is configured otherwise"),
            "{err}"
        );
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn bad_data_is_refused_naming_the_line() {
        // The error of the index's text alone (no data file is named).
        let refused = |text: &str| rows(text, Path::new(".")).err().unwrap();
        let err = refused("{\"kind\": \"row\", \"env\": \"CartPole-v1\"}\n");
        assert!(err.to_string().contains("line 1"), "{err}");
        let unknown = "{\"kind\": \"row\", \"env\": \"Pong-v5\", \"budget\": 1, \
                       \"demo_return\": 0, \"beyond_the_paper\": \"-\", \"section\": \"-\"}";
        let err = refused(unknown);
        assert!(err.to_string().contains("unknown env Pong-v5"), "{err}");
        let run = "{\"kind\": \"run\", \"env\": \"CartPole-v1\", \"budget\": 100, \
                   \"method\": \"pofd\", \"seed\": 0, \"dense_return\": 9, \
                   \"sparse_return\": null, \"env_steps\": 100, \"declared\": true}";
        let err = refused(&format!("{run}\n{run}\n"));
        assert!(err.to_string().contains("seed 0 at 100 twice"), "{err}");
        let long = run.replace("\"env_steps\": 100", "\"env_steps\": 101");
        let err = refused(&long);
        assert!(
            err.to_string().contains("past its row's budget 100"),
            "{err}"
        );
    }
}
