//! `pofd reproduce`: the paper's Table 1 on this project's envs, with one command. Per env:
//! the insufficiently trained demonstrator and its one recorded demonstration, then every
//! method and seed, each final policy evaluated on the paper's protocol (500 episodes, dense
//! return; Reacher sparse), DIR/table.md with the paper's columns beside ours, and one
//! learning-curve PNG per env.
//!
//! Layout (what makes it resumable): DIR/ENV/demonstrator/, DIR/ENV/demo.npz,
//! DIR/ENV/METHOD/seedS/ (a training directory, resumed from its latest.ckpt when
//! interrupted) and DIR/ENV/METHOD/seedS/result.json once evaluated: a run with a result is
//! never redone, so the table can be built across several sittings. Each run holds its
//! directory's lock while it trains, and a run held by another process is left to it until
//! this one's own runs are done, then waited for (its env's demonstrator is waited for at
//! once), so several `pofd reproduce` over the same envs share the runs out between them and
//! each writes the whole table.

use std::path::{Path, PathBuf};

use anyhow::Context;
use pofd_core::demo::Demonstration;
use pofd_learner::checkpoint::Checkpoint;
use pofd_learner::config::{Algo, Optimizer};
use pofd_learner::{IterationMetrics, TrainConfig};
use serde::{Deserialize, Serialize};

use crate::commands::eval::{EvalArgs, Evaluation, evaluate, mean_std};
use crate::commands::record::{ReturnBand, record};
use crate::commands::store::write_atomically;
use crate::commands::{plot, train};
use crate::presets;
use pofd_learner::run::{Ended, RunDir, Start, fmt_return};

/// One row of the paper's Table 1 and how this project reproduces it.
struct Task {
    /// The directory name and the `--env` spelling.
    key: &'static str,
    env: &'static str,
    /// Dense PPO: the expert column, and the demonstrator (stopped early).
    dense_preset: &'static str,
    /// The sparse-reward POfD preset; ppo-sparse and gail are its other algos.
    sparse_preset: &'static str,
    /// The demonstrator stops once its recent mean dense return reaches this.
    demonstrator_stop: f64,
    /// The most env steps the demonstrator may take to get there (default: its dense
    /// preset's budget).
    demonstrator_budget: Option<u64>,
    /// The recorded demonstration's dense return lies here (about the paper's demo column,
    /// never above its expert).
    demo_band: ReturnBand,
    /// Episodes in the demonstration (the paper: one; Reacher 15).
    demo_episodes: usize,
    /// The paper's demonstration, expert and POfD columns, as printed.
    paper: [&'static str; 3],
    /// Reacher is reported on its sparse return.
    report_sparse: bool,
}

const TASKS: [Task; 8] = [
    Task {
        key: "cartpole",
        env: "CartPole-v1",
        dense_preset: "cartpole",
        sparse_preset: "cartpole-sparse",
        demonstrator_stop: 45.0,
        demonstrator_budget: None,
        demo_band: ReturnBand {
            low: 40.0,
            high: 55.0,
        },
        demo_episodes: 1,
        paper: ["49", "500", "500 +- 0"],
        report_sparse: false,
    },
    Task {
        key: "mountaincar",
        env: "MountainCar-v0",
        dense_preset: "mountaincar",
        sparse_preset: "mountaincar-sparse",
        demonstrator_stop: -165.0,
        demonstrator_budget: None,
        demo_band: ReturnBand {
            low: -170.0,
            high: -160.0,
        },
        demo_episodes: 1,
        paper: ["-165.0", "-98.75", "-98.35 +- 9.35"],
        report_sparse: false,
    },
    Task {
        key: "hopper",
        env: "Hopper-v4",
        dense_preset: "hopper",
        sparse_preset: "hopper-sparse",
        demonstrator_stop: 800.0,
        demonstrator_budget: None,
        demo_band: ReturnBand {
            low: 700.0,
            high: 900.0,
        },
        demo_episodes: 1,
        paper: ["793.86", "3571.38", "3652.23 +- 263.62"],
        report_sparse: false,
    },
    Task {
        key: "inverteddoublependulum",
        env: "InvertedDoublePendulum-v4",
        dense_preset: "inverteddoublependulum",
        sparse_preset: "inverteddoublependulum-sparse",
        demonstrator_stop: 520.0,
        demonstrator_budget: None,
        demo_band: ReturnBand {
            low: 450.0,
            high: 600.0,
        },
        demo_episodes: 1,
        paper: ["520.23", "8399.86", "9116.08 +- 1290.74"],
        report_sparse: false,
    },
    Task {
        key: "reacher",
        env: "Reacher-v4",
        dense_preset: "reacher",
        sparse_preset: "reacher-sparse",
        demonstrator_stop: -5.0,
        demonstrator_budget: None,
        demo_band: ReturnBand {
            low: -6.0,
            high: -3.0,
        },
        demo_episodes: 15,
        paper: ["0.73", "0.75", "0.86 +- 0.34"],
        report_sparse: true,
    },
    Task {
        key: "halfcheetah",
        env: "HalfCheetah-v4",
        dense_preset: "halfcheetah",
        sparse_preset: "halfcheetah-sparse",
        demonstrator_stop: 1828.0,
        // With the SB3 settings the preset had, dense PPO reached 1828 at about 1M steps, on
        // either side of the 1M budget; with Zoo's it gets there in about 75k.
        demonstrator_budget: None,
        // HalfCheetah learns fast and its episodes are 1000 steps, so the stop window then
        // in use (the last 100 episodes, now 10) lagged the policy: one demonstrator stopped
        // at 555k steps with episodes mostly 2000-2500 and none in 1780:1880 in 200 tries.
        demo_band: ReturnBand {
            low: 1600.0,
            high: 2000.0,
        },
        demo_episodes: 1,
        paper: ["1827.77", "4463.46", "4771.15 +- 646.96"],
        report_sparse: false,
    },
    Task {
        key: "walker2d",
        env: "Walker2d-v4",
        dense_preset: "walker2d",
        sparse_preset: "walker2d-sparse",
        demonstrator_stop: 1701.0,
        // It may need more than the dense preset's 1M (the builtin demonstration was made with 3M).
        demonstrator_budget: Some(3_000_000),
        demo_band: ReturnBand {
            low: 1600.0,
            high: 1800.0,
        },
        demo_episodes: 1,
        paper: ["1701.13", "6717.08", "7687.47 +- 394.97"],
        report_sparse: false,
    },
    Task {
        key: "humanoid",
        env: "Humanoid-v4",
        dense_preset: "humanoid",
        sparse_preset: "humanoid-sparse",
        demonstrator_stop: 2800.0,
        // The humanoid preset's mean training return is 830 at its 1M and 2292 at 3M (seed
        // 0, the demonstrator's), so it gets 3M, as Walker2d's: it stopped at 2.65M and
        // recorded a 2666 episode. Had it ended short of 2800, its last policy would still
        // sample the band (7 tries gave a 2896 episode at 3M).
        demonstrator_budget: Some(3_000_000),
        demo_band: ReturnBand {
            low: 2600.0,
            high: 2900.0,
        },
        demo_episodes: 1,
        paper: ["2800.05", "9575.40", "9823.43 +- 2015.48"],
        report_sparse: false,
    },
];

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Method {
    /// Dense-reward training to the budget: the paper's expert column.
    Expert,
    PpoSparse,
    Gail,
    Pofd,
}

impl Method {
    const ALL: [Method; 4] = [
        Method::Expert,
        Method::PpoSparse,
        Method::Gail,
        Method::Pofd,
    ];

    fn name(self) -> &'static str {
        match self {
            Method::Expert => "expert",
            Method::PpoSparse => "ppo-sparse",
            Method::Gail => "gail",
            Method::Pofd => "pofd",
        }
    }

    fn parse(s: &str) -> anyhow::Result<Method> {
        Method::ALL
            .into_iter()
            .find(|m| m.name() == s)
            .ok_or_else(|| {
                anyhow::anyhow!(
                    "--methods: unknown method `{s}`; valid: expert, ppo-sparse, gail, pofd"
                )
            })
    }
}

#[derive(clap::Args)]
pub struct ReproduceArgs {
    /// An env (cartpole, mountaincar, or its id) or `all`.
    #[arg(long, default_value = "all")]
    env: String,
    /// Comma-separated: expert, ppo-sparse, gail, pofd.
    #[arg(long, default_value = "expert,ppo-sparse,gail,pofd")]
    methods: String,
    /// Seeds per method (0..N).
    #[arg(long, default_value_t = 3)]
    seeds: u64,
    /// Env steps per run (default: each preset's).
    #[arg(long)]
    budget: Option<u64>,
    /// Evaluation episodes per final policy (the paper's 500).
    #[arg(long, default_value_t = 500)]
    episodes: usize,
    /// The policy optimiser of every run: ppo or trpo (default: the presets', ppo).
    #[arg(long)]
    optimizer: Option<String>,
    /// The directory of the runs and the table (DIR/table.md, DIR/ENV/METHOD/seedN); an
    /// existing one is carried on from.
    #[arg(long)]
    out: PathBuf,
    /// No progress lines: only errors.
    #[arg(long)]
    quiet: bool,
}

/// What one finished run contributes to the table.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct RunResult {
    method: String,
    seed: u64,
    evaluation: Evaluation,
    env_steps: u64,
    /// Training time, summed over the sittings it took (rollout + update of every iteration).
    wall_s: f64,
}

fn select_tasks(spec: &str) -> anyhow::Result<Vec<&'static Task>> {
    if spec == "all" {
        return Ok(TASKS.iter().collect());
    }
    spec.split(',')
        .map(|name| {
            TASKS
                .iter()
                .find(|t| t.key == name || t.env == name)
                .ok_or_else(|| {
                    let known: Vec<&str> = TASKS.iter().map(|t| t.key).collect();
                    anyhow::anyhow!(
                        "--env `{name}`: no reproduction task for it yet; available: {}, all",
                        known.join(", ")
                    )
                })
        })
        .collect()
}

fn preset_config(name: &str) -> anyhow::Result<TrainConfig> {
    Ok(TrainConfig::from_toml(presets::preset(name)?)?)
}

/// The recorded demonstration's returns (the .npz layout has no sparse return).
#[derive(Debug, Clone, Serialize, Deserialize)]
struct DemoReturns {
    dense: f64,
    sparse: Option<f64>,
}

/// The demonstration of `task`: made once (demonstrator, then the recorded episodes in the
/// band), then read back. Returns its path and its reported return.
fn demonstration(task: &Task, dir: &Path, quiet: bool) -> anyhow::Result<(PathBuf, f64)> {
    let path = dir.join("demo.npz");
    let returns_path = dir.join("demo.json");
    if !returns_path.exists() {
        let demonstrator = dir.join("demonstrator");
        let done = demonstrator.join("final.ckpt");
        let mut config = preset_config(task.dense_preset)?;
        config.steps = task.demonstrator_budget.unwrap_or(config.steps);
        // A demonstrator finished under another configuration (a smaller budget, say) is
        // trained again, not recorded from; `train` refuses its latest.ckpt with the reason.
        let finished =
            Checkpoint::load(&done).is_ok_and(|c| c.meta.differs_from(&config, None).is_none());
        if !finished {
            let ended = train::train(
                &config,
                &demonstrator,
                quiet,
                Some(task.demonstrator_stop),
                RESUME,
            )
            .with_context(|| format!("{}: the demonstrator", task.env))?;
            // Short of the stop return, the band still decides whether its episodes will do.
            if let (Ended::Budget { last_return, .. }, false) = (ended, quiet) {
                eprintln!(
                    "reproduce: {}: the demonstrator used its budget short of {} (last mean \
                     {}); recording from its last policy",
                    task.env,
                    task.demonstrator_stop,
                    fmt_return(last_return)
                );
            }
        }
        let ckpt = Checkpoint::load(&done)?;
        let recording = record(
            &ckpt,
            &format!("pofd reproduce {}", done.display()),
            task.demo_episodes,
            Some(task.demo_band),
            200 * task.demo_episodes,
            0,
            false,
        )
        .with_context(|| format!("{}: recording the demonstration", task.env))?;
        let demo = &recording.demo;
        let returns = DemoReturns {
            dense: demo.mean_return().context("the recording has no return")?,
            sparse: demo.mean_sparse_return(),
        };
        write_atomically(&path, &pofd_demo_store::npz::export(demo)?)?;
        write_atomically(&returns_path, serde_json::to_string(&returns)?.as_bytes())?;
    }
    let returns: DemoReturns = serde_json::from_str(&std::fs::read_to_string(&returns_path)?)
        .with_context(|| format!("{}: remove it to record again", returns_path.display()))?;
    let reported = if task.report_sparse {
        returns
            .sparse
            .context("the demonstration has no sparse return")?
    } else {
        returns.dense
    };
    Ok((path, reported))
}

/// [`demonstration`], waiting while another process trains the demonstrator: every run of
/// the env needs its demonstration, and that process will have made it.
fn demonstration_once_free(task: &Task, dir: &Path, quiet: bool) -> anyhow::Result<(PathBuf, f64)> {
    once_free(
        || demonstration(task, dir, quiet),
        |lock| {
            if !quiet {
                eprintln!(
                    "reproduce: {}: waiting for the process that trains the demonstrator (it \
                     holds {})",
                    task.env,
                    lock.display()
                );
            }
        },
    )
}

/// Every run of reproduce carries on what its directory holds, under the same settings.
const RESUME: Start = Start::Resume {
    from: None,
    budget_may_change: false,
};

/// The lock another process holds, when that is why `e` happened.
fn held_lock(e: &anyhow::Error) -> Option<&str> {
    match e.downcast_ref::<pofd_learner::Error>() {
        Some(pofd_learner::Error::RunInUse { lock, .. }) => Some(lock),
        _ => None,
    }
}

/// `attempt` again every 2 s while another process holds its run's lock (`waiting` is told
/// which lock, once); then its own result, whatever it is.
fn once_free<T>(
    attempt: impl Fn() -> anyhow::Result<T>,
    waiting: impl FnOnce(&Path),
) -> anyhow::Result<T> {
    let mut waiting = Some(waiting);
    loop {
        let done = attempt();
        let Some(lock) = done.as_ref().err().and_then(held_lock) else {
            return done;
        };
        if let Some(tell) = waiting.take() {
            tell(Path::new(lock));
        }
        std::thread::sleep(std::time::Duration::from_secs(2));
    }
}

/// DIR/ENV/METHOD/seedS.
fn run_dir(env_dir: &Path, method: Method, seed: u64) -> PathBuf {
    env_dir.join(method.name()).join(format!("seed{seed}"))
}

fn method_config(
    task: &Task,
    method: Method,
    seed: u64,
    demo: &Path,
    args: &ReproduceArgs,
) -> anyhow::Result<TrainConfig> {
    let mut config = match method {
        Method::Expert => preset_config(task.dense_preset)?,
        _ => preset_config(task.sparse_preset)?,
    };
    match method {
        Method::Expert | Method::PpoSparse => {
            config.algo = Algo::Ppo;
            config.demos = None;
        }
        Method::Gail | Method::Pofd => {
            config.algo = if method == Method::Gail {
                Algo::Gail
            } else {
                Algo::Pofd
            };
            config.demos = Some(demo.display().to_string());
        }
    }
    config.seed = seed;
    if let Some(b) = args.budget {
        config.steps = b;
    }
    if let Some(o) = &args.optimizer {
        config.optimizer = o
            .parse::<Optimizer>()
            .map_err(|e| anyhow::anyhow!("--optimizer: {e}"))?;
    }
    Ok(config)
}

fn training_seconds(dir: &Path) -> anyhow::Result<(u64, f64)> {
    let text = std::fs::read_to_string(dir.join("metrics.jsonl"))?;
    let (mut steps, mut wall) = (0, 0.0);
    for line in text.lines() {
        let m: IterationMetrics = serde_json::from_str(line)?;
        steps = m.env_steps;
        wall += m.rollout_s + m.update_s;
    }
    Ok((steps, wall))
}

/// The result of the run in `dir` when it has one, for `config` on `demos` only: a changed
/// preset, flag or demonstration is a new run, refused until its directory is removed. The
/// demonstration is compared by content, so DIR can be moved (or built on another machine)
/// and its finished runs still count.
fn finished(
    dir: &Path,
    config: &TrainConfig,
    demos: Option<&Demonstration>,
) -> anyhow::Result<Option<RunResult>> {
    let result_path = dir.join("result.json");
    let Ok(text) = std::fs::read_to_string(&result_path) else {
        return Ok(None);
    };
    let trained = Checkpoint::load(&dir.join("final.ckpt"))
        .with_context(|| format!("{} has a result: remove it to redo the run", dir.display()))?;
    if let Some(difference) = trained.meta.differs_from(config, demos) {
        anyhow::bail!(
            "{} was trained with {difference} than this command gives (a changed preset, \
             --budget, --optimizer or demonstration); remove the directory to redo it",
            dir.display()
        );
    }
    serde_json::from_str(&text)
        .map(Some)
        .with_context(|| format!("{}: remove it to redo the run", result_path.display()))
}

/// Trains and evaluates one run (its directory under `env_dir`) unless it already has a result.
fn run_one(
    task: &Task,
    method: Method,
    seed: u64,
    demo: &Path,
    env_dir: &Path,
    args: &ReproduceArgs,
) -> anyhow::Result<RunResult> {
    let dir = &run_dir(env_dir, method, seed);
    let result_path = dir.join("result.json");
    let config = method_config(task, method, seed, demo, args)?;
    let demos = crate::config::load_demos(&config, None)?;
    let demos = demos.as_ref();
    if let Some(done) = finished(dir, &config, demos)? {
        return Ok(done);
    }
    // The run is one process's, its evaluation too (two would spend the same minutes twice):
    // a run another process holds is left to it before anything is said about it, so a
    // process waiting for it does not announce it at every try.
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let mut _held = Some(RunDir::lock(dir)?);
    // Another process may have finished it between the first look and the lock.
    if let Some(done) = finished(dir, &config, demos)? {
        return Ok(done);
    }
    if !args.quiet {
        eprintln!("reproduce: {} {} seed {seed}", task.env, method.name());
    }
    let final_path = dir.join("final.ckpt");
    // final.ckpt is written once training is over: then only the evaluation is left.
    if !Checkpoint::load(&final_path).is_ok_and(|c| c.meta.differs_from(&config, demos).is_none()) {
        _held = None; // train takes the lock itself
        train::train(&config, dir, args.quiet, None, RESUME)
            .with_context(|| format!("{} {} seed {seed}", task.env, method.name()))?;
        _held = Some(RunDir::lock(dir)?);
        if let Some(done) = finished(dir, &config, demos)? {
            return Ok(done);
        }
    }
    let mut ckpt = Checkpoint::load(&final_path)?;
    if ckpt.meta.config.sparse.is_none() {
        // The dense expert is scored on the sparse reward too, for its line beside the
        // others' (the env is the same; the sparse spec only adds the column).
        ckpt.meta.config.sparse = preset_config(task.sparse_preset)?.sparse;
    }
    let evaluation = evaluate(&ckpt, &EvalArgs::of(final_path, args.episodes))?;
    let (env_steps, wall_s) = training_seconds(dir)?;
    let result = RunResult {
        method: method.name().into(),
        seed,
        evaluation,
        env_steps,
        wall_s,
    };
    write_atomically(
        &result_path,
        serde_json::to_string_pretty(&result)?.as_bytes(),
    )?;
    Ok(result)
}

/// What a run is judged on: its final policy's mean dense return (Reacher: sparse).
fn score(task: &Task, r: &RunResult) -> f64 {
    if task.report_sparse {
        r.evaluation.mean_sparse_return.unwrap_or(f64::NAN)
    } else {
        r.evaluation.mean_return
    }
}

/// The finished runs of one method.
fn runs_of(results: &[RunResult], method: Method) -> Vec<&RunResult> {
    results
        .iter()
        .filter(|r| r.method == method.name())
        .collect()
}

/// One method's mean score over the seeds it has results for.
fn mean_score(task: &Task, results: &[RunResult], method: Method) -> Option<f64> {
    let scores: Vec<f64> = runs_of(results, method)
        .into_iter()
        .map(|r| score(task, r))
        .collect();
    (!scores.is_empty()).then(|| mean_std(&scores).0)
}

/// The goal for one env, part by part: POfD at or above the paper's POfD (or, where
/// the scale differs, our own dense expert), PPO-sparse below POfD, GAIL at or below the
/// demonstration. "-" where a part's methods have no results.
fn goal_parts(
    paper_pofd: f64,
    demo_return: f64,
    mean: impl Fn(Method) -> Option<f64>,
) -> [String; 3] {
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
    let ppo_part = match (mean(Method::PpoSparse), pofd) {
        (Some(s), Some(p)) if s < p => format!("met: {:.2} below POfD", p - s),
        (Some(s), Some(p)) => format!("short: {:.2} above POfD", s - p),
        _ => "-".into(),
    };
    let gail_part = mean(Method::Gail).map_or("-".into(), |g| {
        if g <= demo_return {
            format!("met: {:.2} below the demonstration", demo_return - g)
        } else {
            format!("short: {:.2} above the demonstration", g - demo_return)
        }
    });
    [pofd_part, ppo_part, gail_part]
}

/// One env's line of the goal table.
fn goal_line(task: &Task, demo_return: f64, results: &[RunResult]) -> String {
    let paper_pofd = leading_number(task.paper[2]);
    let parts = goal_parts(paper_pofd, demo_return, |m| mean_score(task, results, m));
    format!("| {} | {} |", task.env, parts.join(" | "))
}

/// The number a paper column starts with (`9823.43 +- 2015.48` is 9823.43).
fn leading_number(column: &str) -> f64 {
    column
        .split_whitespace()
        .next()
        .and_then(|n| n.parse().ok())
        .unwrap_or(f64::NAN)
}

/// One env's table row: ours beside the paper's.
fn row(task: &Task, demo_return: f64, methods: &[Method], results: &[RunResult]) -> String {
    let mut cells = vec![
        task.env.to_string(),
        format!("{} / {demo_return:.2}", task.paper[0]),
        task.paper[1].to_string(),
        task.paper[2].to_string(),
    ];
    let (mut steps, mut wall) = (Vec::new(), 0.0);
    for m in Method::ALL {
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
fn run_lines(task: &Task, results: &[RunResult]) -> Vec<String> {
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

pub fn run(args: &ReproduceArgs) -> anyhow::Result<()> {
    let tasks = select_tasks(&args.env)?;
    let methods = args
        .methods
        .split(',')
        .map(|m| Method::parse(m.trim()))
        .collect::<anyhow::Result<Vec<_>>>()?;
    anyhow::ensure!(args.seeds > 0, "--seeds must be at least 1");
    anyhow::ensure!(args.episodes > 0, "--episodes must be at least 1");
    anyhow::ensure!(
        args.budget != Some(0),
        "--budget must be at least 1 env step"
    );
    if let Some(o) = &args.optimizer {
        o.parse::<Optimizer>()
            .map_err(|e| anyhow::anyhow!("--optimizer: {e}"))?;
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    // First every run no other process holds; then, once those are done, the ones another
    // process held, waited for (and trained here if that process ended without them), so
    // that each process's table is whole, whichever of several sharing the runs ends last.
    let mut failures = Vec::new();
    let mut envs = Vec::new();
    for task in tasks {
        let dir = args.out.join(task.key);
        std::fs::create_dir_all(&dir)?;
        let (demo, demo_return) = demonstration_once_free(task, &dir, args.quiet)?;
        let (mut results, mut left) = (Vec::new(), Vec::new());
        for &method in &methods {
            for seed in 0..args.seeds {
                // A failed run (a diverged one, say) is reported, not fatal: the other runs
                // still make the table, and the next sitting tries it again.
                match run_one(task, method, seed, &demo, &dir, args) {
                    Ok(r) => results.push(r),
                    Err(e) if held_lock(&e).is_some() => {
                        if !args.quiet {
                            eprintln!(
                                "reproduce: another process is training or evaluating it; left to it"
                            );
                        }
                        left.push((method, seed));
                    }
                    Err(e) => failures.push(format!("{e:#}")),
                }
            }
        }
        envs.push((task, dir, demo, demo_return, results, left));
    }
    let (mut rows, mut goals, mut runs) = (Vec::new(), Vec::new(), Vec::new());
    for (task, dir, demo, demo_return, mut results, left) in envs {
        for (method, seed) in left {
            match once_free(
                || run_one(task, method, seed, &demo, &dir, args),
                |lock| {
                    if !args.quiet {
                        eprintln!(
                            "reproduce: {} {} seed {seed}: waiting for the process that trains \
                             or evaluates it (it holds {})",
                            task.env,
                            method.name(),
                            lock.display()
                        );
                    }
                },
            ) {
                Ok(r) => results.push(r),
                Err(e) => failures.push(format!("{e:#}")),
            }
        }
        results.sort_by_key(|r| {
            let method = Method::ALL.iter().position(|m| m.name() == r.method);
            (method, r.seed)
        });
        let run_dirs = methods
            .iter()
            .flat_map(|m| (0..args.seeds).map(|seed| run_dir(&dir, *m, seed)))
            .filter(|d| d.join("metrics.jsonl").exists())
            .collect();
        plot::run(&plot::PlotArgs::of(
            run_dirs,
            dir.join("learning-curves.png"),
            // Dense for every env: the expert's training has no sparse column to plot.
            false,
            format!(
                "{}: dense return during training (demonstration {demo_return:.1})",
                task.env
            ),
        ))?;
        rows.push(row(task, demo_return, &methods, &results));
        goals.push(goal_line(task, demo_return, &results));
        runs.extend(run_lines(task, &results));
    }
    let table = format!(
        "# pofd reproduce: the paper's Table 1, ours beside it\n\n\
         Command: `pofd reproduce {}`\n\n\
         Each of ours: mean +- std over seeds (seed count in brackets) of each final policy's \
         mean dense return (Reacher: sparse) over {} evaluation episodes (deterministic actions). Demo: the paper's \
         / ours. Env steps: the longest run; wall: the training seconds of all runs of the \
         row.\n\n\
         | env | demo (paper / ours) | paper expert | paper POfD | expert | ppo-sparse | gail \
         | pofd | env steps | wall s |\n\
         |---|---|---|---|---|---|---|---|---|---|\n{}\n\n\
         Against the goal (the issue's, by the means above): POfD at or above the paper's \
         POfD, or else at or above our own dense expert; PPO-sparse below POfD; GAIL at or \
         below the demonstration.\n\n\
         | env | POfD | PPO-sparse | GAIL |\n\
         |---|---|---|---|\n{}\n\n\
         Every run: its final policy's dense return (mean +- std over the evaluation \
         episodes), sparse return and episode length, its env steps and training seconds.\n\n\
         | env | method | seed | dense return | sparse return | length | env steps | wall s |\n\
         |---|---|---|---|---|---|---|---|\n{}\n",
        command_line(args),
        args.episodes,
        rows.join("\n"),
        goals.join("\n"),
        runs.join("\n")
    );
    let table = table
        + &listed(
            "Runs that failed (left out of the means; the next sitting retries them)",
            &failures,
        );
    std::fs::write(args.out.join("table.md"), &table)?;
    println!("{table}");
    anyhow::ensure!(
        failures.is_empty(),
        "{} run(s) failed; see {}",
        failures.len(),
        args.out.join("table.md").display()
    );
    Ok(())
}

/// A titled bullet list under the tables, or nothing.
fn listed(title: &str, items: &[String]) -> String {
    if items.is_empty() {
        return String::new();
    }
    let bullets: Vec<String> = items.iter().map(|i| format!("- {i}")).collect();
    format!("\n{title}:\n\n{}\n", bullets.join("\n"))
}

fn command_line(args: &ReproduceArgs) -> String {
    let mut parts = vec![
        format!("--env {}", args.env),
        format!("--methods {}", args.methods),
        format!("--seeds {}", args.seeds),
    ];
    if let Some(b) = args.budget {
        parts.push(format!("--budget {b}"));
    }
    parts.push(format!("--episodes {}", args.episodes));
    if let Some(o) = &args.optimizer {
        parts.push(format!("--optimizer {o}"));
    }
    parts.push(format!("--out {}", args.out.display()));
    parts.join(" ")
}

#[cfg(test)]
mod tests {
    use super::*;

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
        assert_eq!(parts, ["-", "-", "-"]);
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
