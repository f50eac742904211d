//! A reproduction's raw data in one compressed file, DIR/data.jsonl.gz, written with every
//! table.md: a line for the command, a line per env (its demonstration's return) and a line
//! per run (its result with every evaluation episode's return and length, its whole
//! configuration, its demonstration's hash, its training curve). It is what a repository
//! keeps of the runs, and `pofd reproduce --table-only FILE` rebuilds table.md from it alone.

use std::io::{BufRead, Write};
use std::path::{Path, PathBuf};

use flate2::Compression;
use flate2::read::GzDecoder;
use flate2::write::GzEncoder;
use pofd_learner::checkpoint::Checkpoint;
use pofd_learner::{IterationMetrics, TrainConfig};
use serde::{Deserialize, Serialize};

use super::runs::{RunResult, run_dir};
use super::tasks::{Method, Task};
use crate::error::{Error, Result, Within};

/// The data file's name in a reproduction's directory.
pub const DATA_FILE: &str = "data.jsonl.gz";

/// Points kept of a run's training curve: enough to redraw it, few enough to commit.
const CURVE_POINTS: usize = 200;

#[derive(Debug, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
enum Line {
    Command {
        command: String,
        episodes: usize,
        methods: Vec<String>,
    },
    Env {
        env: String,
        demo_return: f64,
    },
    Run {
        env: String,
        result: Box<RunResult>,
        config: Box<TrainConfig>,
        demos_hash: Option<String>,
        /// (env steps, mean training return of the recent episodes).
        curve: Vec<(u64, f64)>,
    },
}

/// One env of a data file: its demonstration's return, its runs' results and their
/// training curves (`curves[i]` is `results[i]`'s).
pub(super) struct EnvData {
    pub(super) task: &'static Task,
    pub(super) demo_return: f64,
    /// The runs' budget (the sparse preset's; the pofd setting's expert may take fewer).
    pub(super) budget: u64,
    pub(super) results: Vec<RunResult>,
    pub(super) curves: Vec<Vec<(u64, f64)>>,
    /// What each run was trained with: its configuration and its demonstration's hash
    /// (`runs[i]` is `results[i]`'s).
    pub(super) runs: Vec<(TrainConfig, Option<String>)>,
}

/// A data file read back.
pub(super) struct Data {
    pub(super) command: String,
    pub(super) episodes: usize,
    pub(super) methods: Vec<Method>,
    pub(super) envs: Vec<EnvData>,
}

/// A run's curve from its metrics.jsonl, thinned to [`CURVE_POINTS`] evenly spaced rows.
pub(super) fn curve(dir: &Path) -> Result<Vec<(u64, f64)>> {
    let path = dir.join("metrics.jsonl");
    let text =
        std::fs::read_to_string(&path).within(|| format!("cannot read {}", path.display()))?;
    let mut points = Vec::new();
    for line in text.lines().filter(|l| !l.trim().is_empty()) {
        let m: IterationMetrics =
            serde_json::from_str(line).within(|| format!("{}", path.display()))?;
        if let Some(r) = m.mean_return {
            points.push((m.env_steps, r));
        }
    }
    let every = points.len().div_ceil(CURVE_POINTS).max(1);
    let last = points.last().copied();
    let mut kept: Vec<(u64, f64)> = points.into_iter().step_by(every).collect();
    if let Some(l) = last.filter(|l| kept.last() != Some(l)) {
        kept.push(l);
    }
    Ok(kept)
}

/// Writes the data file of the envs' results (each with the directory of its runs).
pub(super) fn write(
    path: &Path,
    command: &str,
    episodes: usize,
    methods: &[Method],
    envs: &[(&'static Task, f64, PathBuf, Vec<RunResult>)],
) -> Result<()> {
    let mut lines = vec![Line::Command {
        command: command.to_string(),
        episodes,
        methods: methods.iter().map(|m| m.name().to_string()).collect(),
    }];
    for (task, demo_return, dir, results) in envs {
        lines.push(Line::Env {
            env: task.env.to_string(),
            demo_return: *demo_return,
        });
        for result in results {
            let method = Method::named(&result.method)
                .ok_or_else(|| Error::Invalid(format!("unknown method {}", result.method)))?;
            let run = run_dir(dir, method, result.seed);
            let ckpt = Checkpoint::load(&run.join("final.ckpt"))?;
            lines.push(Line::Run {
                env: task.env.to_string(),
                result: Box::new(result.clone()),
                config: Box::new(ckpt.meta.config),
                demos_hash: ckpt.meta.demos_hash,
                curve: curve(&run)?,
            });
        }
    }
    let mut gz = GzEncoder::new(Vec::new(), Compression::best());
    for line in &lines {
        serde_json::to_writer(&mut gz, line)?;
        gz.write_all(b"\n")?;
    }
    let bytes = gz.finish()?;
    pofd_core::file::write_atomically(path, &bytes)
        .within(|| format!("cannot write {}", path.display()))
}

/// Reads a data file back, refusing a line that does not parse or names an unknown env.
pub(super) fn read(path: &Path) -> Result<Data> {
    let file = std::fs::File::open(path).within(|| format!("cannot read {}", path.display()))?;
    let reader = std::io::BufReader::new(GzDecoder::new(file));
    let mut header = None;
    let mut envs: Vec<EnvData> = Vec::new();
    let at = |i: usize| format!("{}, line {}", path.display(), i + 1);
    let task_of = |env: &str, i: usize| {
        Task::named(env).ok_or_else(|| Error::Invalid(format!("{}: unknown env {env}", at(i))))
    };
    for (i, line) in reader.lines().enumerate() {
        let line = line.within(|| at(i))?;
        match serde_json::from_str(&line).within(|| at(i))? {
            Line::Command {
                command,
                episodes,
                methods,
            } => {
                let methods = methods
                    .iter()
                    .map(|n| {
                        Method::named(n)
                            .ok_or_else(|| Error::Invalid(format!("{}: unknown method {n}", at(i))))
                    })
                    .collect::<Result<Vec<_>>>()?;
                header = Some((command, episodes, methods));
            }
            Line::Env { env, demo_return } => envs.push(EnvData {
                task: task_of(&env, i)?,
                demo_return,
                budget: 0,
                results: Vec::new(),
                curves: Vec::new(),
                runs: Vec::new(),
            }),
            Line::Run {
                env,
                result,
                curve,
                config,
                demos_hash,
            } => {
                let task = task_of(&env, i)?;
                let owner = envs.iter_mut().rfind(|e| e.task.env == task.env);
                let owner = owner.ok_or_else(|| {
                    Error::Invalid(format!("{}: a run of {env} before its env line", at(i)))
                })?;
                owner.budget = owner.budget.max(config.steps);
                owner.results.push(*result);
                owner.curves.push(curve);
                owner.runs.push((*config, demos_hash));
            }
        }
    }
    let (command, episodes, methods) =
        header.ok_or_else(|| Error::Invalid(format!("{}: no command line", path.display())))?;
    Ok(Data {
        command,
        episodes,
        methods,
        envs,
    })
}
