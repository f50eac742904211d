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

mod aggregate;
mod data;
mod glance;
mod runs;
mod table;
mod tasks;

use std::path::PathBuf;

use pofd_learner::config::Optimizer;

use crate::error::{Result, Within, ensure};
use crate::plot;

pub use data::DATA_FILE;
pub use glance::at_a_glance;
use runs::{Sitting, demonstration_once_free, once_free, run_dir, run_one};
pub use table::DECLARED_SEEDS;
use table::{efficiency_lines, goal_line, row, run_lines};
use tasks::select_tasks;
pub use tasks::{Method, Setting};

/// What to reproduce, and where.
#[derive(Debug, Clone)]
pub struct Reproduction {
    /// An env (cartpole, mountaincar, or its id), several comma-separated, or `all`.
    pub env: String,
    pub methods: Vec<Method>,
    /// Seeds per method: `first_seed..first_seed + seeds`.
    pub seeds: u64,
    /// The first seed of every method's seeds (0 unless told: a fresh set is declared by
    /// starting it past the seeds the presets were tuned on).
    pub first_seed: u64,
    /// Env steps per run (default: each preset's).
    pub budget: Option<u64>,
    /// Evaluation episodes per final policy (the paper's 500).
    pub episodes: usize,
    /// The policy optimiser of every run (default: the setting's).
    pub optimizer: Option<Optimizer>,
    /// Today's presets or the paper's setting over them.
    pub setting: Setting,
    /// The directory of the runs and the table; an existing one is carried on from.
    pub out: PathBuf,
    /// No progress lines: only errors.
    pub quiet: bool,
}

impl Reproduction {
    /// The seeds every method runs.
    pub fn seed_range(&self) -> std::ops::Range<u64> {
        self.first_seed..self.first_seed + self.seeds
    }
}

/// Makes what `args.out` lacks of the reproduction, writes DIR/table.md and prints it; fails
/// when a run failed (the table lists it).
pub fn run(args: &Reproduction) -> Result<()> {
    let tasks = select_tasks(&args.env)?;
    let methods = &args.methods;
    ensure(!methods.is_empty(), || "--methods names none".into())?;
    ensure(args.seeds > 0, || "--seeds must be at least 1".into())?;
    ensure(args.first_seed.checked_add(args.seeds).is_some(), || {
        format!(
            "--first-seed {} leaves no room for --seeds {}",
            args.first_seed, args.seeds
        )
    })?;
    ensure(args.episodes > 0, || "--episodes must be at least 1".into())?;
    ensure(args.budget != Some(0), || {
        "--budget must be at least 1 env step".into()
    })?;
    std::fs::create_dir_all(&args.out)
        .within(|| format!("cannot create {}", args.out.display()))?;
    let sitting = Sitting::plan(&tasks, args)?;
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
        for &method in methods.iter().filter(|m| m.fits(task)) {
            for seed in args.seed_range() {
                // A failed run (a diverged one, say) is reported, not fatal: the other runs
                // still make the table, and the next sitting tries it again.
                match run_one(task, method, seed, &demo, &dir, args, &sitting) {
                    Ok(r) => results.push(r),
                    Err(e) if e.held_lock().is_some() => {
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
    let (mut efficiency, mut kept) = (Vec::new(), Vec::new());
    for (task, dir, demo, demo_return, mut results, left) in envs {
        for (method, seed) in left {
            match once_free(
                || run_one(task, method, seed, &demo, &dir, args, &sitting),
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
            .filter(|m| m.fits(task))
            .flat_map(|m| args.seed_range().map(|seed| run_dir(&dir, *m, seed)))
            .filter(|d| d.join("metrics.jsonl").exists())
            .collect();
        plot::draw(&plot::Plot {
            dirs: run_dirs,
            png: dir.join("learning-curves.png"),
            // Dense for every env: the expert's training has no sparse column to plot.
            sparse: false,
            title: Some(format!(
                "{}: dense return during training (demonstration {demo_return:.1})",
                task.env
            )),
        })?;
        rows.push(row(task, demo_return, methods, &results));
        goals.push(goal_line(task, demo_return, &results));
        runs.extend(run_lines(task, &results));
        let curves: Vec<Vec<(u64, f64)>> = results
            .iter()
            .map(|r| {
                let method = Method::named(&r.method).expect("a result names its method");
                data::curve(&run_dir(&dir, method, r.seed)).unwrap_or_default()
            })
            .collect();
        efficiency.extend(efficiency_lines(task, &results, &curves));
        kept.push((task, demo_return, dir, results));
    }
    data::write(
        &args.out.join(DATA_FILE),
        &command_line(args),
        args.episodes,
        methods,
        &kept,
    )?;
    let table = tables(
        &command_line(args),
        args.episodes,
        &rows,
        &goals,
        &efficiency,
        &runs,
    );
    let table = table
        + &listed(
            "Runs that failed (left out of the means; the next sitting retries them)",
            &failures,
        );
    std::fs::write(args.out.join("table.md"), &table)?;
    println!("{table}");
    ensure(failures.is_empty(), || {
        format!(
            "{} run(s) failed; see {}",
            failures.len(),
            args.out.join("table.md").display()
        )
    })
}

/// table.md's text: the rows beside the paper's, the goal's parts, every run.
fn tables(
    command: &str,
    episodes: usize,
    rows: &[String],
    goals: &[String],
    efficiency: &[String],
    runs: &[String],
) -> String {
    format!(
        "# pofd reproduce: the paper's Table 1, ours beside it\n\n\
         Command: `pofd reproduce {}`\n\n\
         Each of ours: mean +- std over seeds (seed count in brackets) of each final policy's \
         mean dense return (Reacher: sparse) over {} evaluation episodes (deterministic actions). Demo: the paper's \
         / ours. Env steps: the longest run; wall: the training seconds of all runs of the \
         row.\n\n\
         | env | demo (paper / ours) | paper expert | paper POfD | expert | ppo-sparse | gail \
         | pofd | dqfd | ddpgfd | sac | rlpd | env steps | wall s |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n{}\n\n\
         n/a: the method is not for the env's actions (DQfD: discrete; DDPGfD, SAC, RLPD: \
         continuous). SAC (no demonstration) and RLPD (the demonstration) are beyond the \
         paper.\n\n\
         Against the goal: POfD's mean over seeds is met at or above the paper's POfD, \
         level where the paper's number lies inside the 95% percentile-bootstrap interval \
         of that mean (seeds resampled), short otherwise (our own dense expert beside it, \
         never in its place; fewer seeds than the {} declared are said); PPO-sparse below \
         POfD; GAIL at or below the demonstration; DQfD or DDPGfD below POfD.\n\n\
         | env | POfD | PPO-sparse | GAIL | DQfD / DDPGfD |\n\
         |---|---|---|---|---|\n{}\n\n\
         Sample efficiency and cost, per method: its runs, their mean training seconds, and \
         the mean over them of the training return (the recent episodes' mean, stochastic \
         policies, as the curves plot it) at each fraction of the budget (the env's longest \
         run); a count in brackets where fewer runs reached it.\n\n\
         | env | method | runs | wall s per run | 25% | 50% | 75% | 100% |\n\
         |---|---|---|---|---|---|---|---|\n{}\n\n\
         Every run: its final policy's dense return (mean +- std over the evaluation \
         episodes), sparse return and episode length, its env steps and training seconds.\n\n\
         | env | method | seed | dense return | sparse return | length | env steps | wall s |\n\
         |---|---|---|---|---|---|---|---|\n{}\n",
        command,
        episodes,
        rows.join("\n"),
        DECLARED_SEEDS,
        goals.join("\n"),
        efficiency.join("\n"),
        runs.join("\n")
    )
}

/// Rebuilds table.md's tables from a reproduction's data file ([`DATA_FILE`]) alone,
/// training nothing and reading no run directory.
pub fn table_from_data(path: &std::path::Path) -> Result<String> {
    let data = data::read(path)?;
    let (mut rows, mut goals, mut runs) = (Vec::new(), Vec::new(), Vec::new());
    let mut efficiency = Vec::new();
    for env in &data.envs {
        rows.push(row(env.task, env.demo_return, &data.methods, &env.results));
        goals.push(goal_line(env.task, env.demo_return, &env.results));
        efficiency.extend(efficiency_lines(env.task, &env.results, &env.curves));
        runs.extend(run_lines(env.task, &env.results));
    }
    Ok(tables(
        &data.command,
        data.episodes,
        &rows,
        &goals,
        &efficiency,
        &runs,
    ))
}

/// A titled bullet list under the tables, or nothing.
fn listed(title: &str, items: &[String]) -> String {
    if items.is_empty() {
        return String::new();
    }
    let bullets: Vec<String> = items.iter().map(|i| format!("- {i}")).collect();
    format!("\n{title}:\n\n{}\n", bullets.join("\n"))
}

fn command_line(args: &Reproduction) -> String {
    let methods: Vec<&str> = args.methods.iter().map(|m| m.name()).collect();
    let mut parts = vec![
        format!("--env {}", args.env),
        format!("--methods {}", methods.join(",")),
        format!("--seeds {}", args.seeds),
    ];
    if args.first_seed > 0 {
        parts.push(format!("--first-seed {}", args.first_seed));
    }
    if let Some(b) = args.budget {
        parts.push(format!("--budget {b}"));
    }
    parts.push(format!("--episodes {}", args.episodes));
    if let Some(o) = &args.optimizer {
        parts.push(format!("--optimizer {o}"));
    }
    if args.setting == Setting::Paper {
        parts.push("--setting paper".into());
    }
    parts.push(format!("--out {}", args.out.display()));
    parts.join(" ")
}
