//! The runs of one env: its demonstration (made once), then each method and seed trained,
//! resumed or left to another process, and evaluated.

use std::cell::Cell;
use std::path::{Path, PathBuf};
use std::time::Instant;

use pofd_actor::evaluate::{EvalOptions, Evaluation};
use pofd_actor::record::RecordOptions;
use pofd_core::demo::Demonstration;
use pofd_core::file::write_atomically;
use pofd_core::progress::fmt_duration;
use pofd_learner::checkpoint::Checkpoint;
use pofd_learner::config::{Algo, Optimizer, Schedule};
use pofd_learner::presets::preset_config;
use pofd_learner::run::{Ended, RunDir, Start, fmt_return};
use pofd_learner::{IterationMetrics, TrainConfig};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result, Within};
use crate::local::{self, LocalOptions};
use crate::policy::{evaluate_checkpoint, record_checkpoint};

use super::Reproduction;
use super::tasks::{Method, Setting, Task};

/// What one finished run contributes to the table.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(super) struct RunResult {
    pub(super) method: String,
    pub(super) seed: u64,
    pub(super) evaluation: Evaluation,
    pub(super) env_steps: u64,
    /// Training time, summed over the sittings it took (rollout + update of every iteration).
    pub(super) wall_s: f64,
}

/// The recorded demonstration's returns (the .npz layout has no sparse return).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(super) struct DemoReturns {
    pub(super) dense: f64,
    pub(super) sparse: Option<f64>,
}

/// The demonstration of `task`: made once (demonstrator, then the recorded episodes in the
/// band), then read back. Returns its path and its reported return.
pub(super) fn demonstration(task: &Task, dir: &Path, quiet: bool) -> Result<(PathBuf, f64)> {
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
            let options = LocalOptions {
                quiet,
                stop_at_return: Some(task.demonstrator_stop),
                video_every: None,
            };
            let ended = local::train(&config, &demonstrator, options, RESUME)
                .within(|| format!("{}: the demonstrator", task.env))?;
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
        let options = RecordOptions {
            episodes: task.demo_episodes,
            band: Some(task.demo_band),
            max_tries: 200 * task.demo_episodes,
            seed: 0,
            deterministic: false,
            progress: !quiet,
        };
        let recording = record_checkpoint(
            &ckpt,
            &format!("pofd reproduce {}", done.display()),
            &options,
        )
        .within(|| format!("{}: recording the demonstration", task.env))?;
        let demo = &recording.demo;
        let returns = DemoReturns {
            dense: demo
                .mean_return()
                .ok_or_else(|| Error::Invalid("the recording has no return".into()))?,
            sparse: demo.mean_sparse_return(),
        };
        write_file(&path, &pofd_demo_store::npz::export(demo)?)?;
        write_file(&returns_path, serde_json::to_string(&returns)?.as_bytes())?;
    }
    let returns: DemoReturns = serde_json::from_str(&std::fs::read_to_string(&returns_path)?)
        .within(|| format!("{}: remove it to record again", returns_path.display()))?;
    let reported = if task.report_sparse {
        returns
            .sparse
            .ok_or_else(|| Error::Invalid("the demonstration has no sparse return".into()))?
    } else {
        returns.dense
    };
    Ok((path, reported))
}

/// [`demonstration`], waiting while another process trains the demonstrator: every run of
/// the env needs its demonstration, and that process will have made it.
pub(super) fn demonstration_once_free(
    task: &Task,
    dir: &Path,
    quiet: bool,
) -> Result<(PathBuf, f64)> {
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
pub(super) const RESUME: Start = Start::Resume {
    from: None,
    budget_may_change: false,
};

/// `attempt` again every 2 s while another process holds its run's lock (`waiting` is told
/// which lock, once); then its own result, whatever it is.
pub(super) fn once_free<T>(
    attempt: impl Fn() -> Result<T>,
    waiting: impl FnOnce(&Path),
) -> Result<T> {
    let mut waiting = Some(waiting);
    loop {
        let done = attempt();
        let Some(lock) = done.as_ref().err().and_then(Error::held_lock) else {
            return done;
        };
        if let Some(tell) = waiting.take() {
            tell(Path::new(lock));
        }
        std::thread::sleep(std::time::Duration::from_secs(2));
    }
}

/// DIR/ENV/METHOD/seedS.
pub(super) fn run_dir(env_dir: &Path, method: Method, seed: u64) -> PathBuf {
    env_dir.join(method.name()).join(format!("seed{seed}"))
}

pub(super) fn method_config(
    task: &Task,
    method: Method,
    seed: u64,
    demo: &Path,
    args: &Reproduction,
) -> Result<TrainConfig> {
    let mut config = match (method, args.setting) {
        (Method::Expert, Setting::Pofd) => preset_config(task.dense_preset)?,
        (Method::Expert, Setting::Paper) => {
            // The fair expert: the sparse preset's network, gamma and budget, dense reward.
            let mut c = preset_config(task.sparse_preset)?;
            c.sparse = None;
            c
        }
        _ => preset_config(task.sparse_preset)?,
    };
    if args.setting == Setting::Paper {
        paper_setting(&mut config, task, method);
    }
    match method {
        Method::Expert | Method::PpoSparse | Method::Sac => {
            config.algo = match method {
                Method::Sac => Algo::Sac,
                _ => Algo::Ppo,
            };
            config.demos = None;
        }
        Method::Gail | Method::Pofd | Method::Dqfd | Method::Ddpgfd | Method::Rlpd => {
            config.algo = match method {
                Method::Gail => Algo::Gail,
                Method::Dqfd => Algo::Dqfd,
                Method::Ddpgfd => Algo::Ddpgfd,
                Method::Rlpd => Algo::Rlpd,
                _ => Algo::Pofd,
            };
            config.demos = Some(demo.display().to_string());
        }
    }
    config.seed = seed;
    if let Some(b) = args.budget {
        config.steps = b;
    }
    if let Some(o) = args.optimizer {
        config.optimizer = o;
    }
    Ok(config)
}

/// The paper's setting (docs/METHOD.md) over a preset: TRPO, lambda1 held constant (at the
/// task's `paper_lambda1` for POfD where it has one), a critic that reads the observation
/// alone, no entropy bonus.
fn paper_setting(config: &mut TrainConfig, task: &Task, method: Method) {
    config.optimizer = Optimizer::Trpo;
    config.pofd.schedule = Schedule::Constant;
    // Only POfD weighs D against the env's reward; GAIL's lambda1 is a scale.
    if let (Method::Pofd, Some(lambda1)) = (method, task.paper_lambda1) {
        config.pofd.lambda1 = lambda1;
    }
    config.policy.critic_reward_state = false;
    config.entropy.lambda2 = 0.0;
    config.entropy.schedule = Schedule::Constant;
}

pub(super) fn training_seconds(dir: &Path) -> Result<(u64, f64)> {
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
pub(super) fn finished(
    dir: &Path,
    config: &TrainConfig,
    demos: Option<&Demonstration>,
) -> Result<Option<RunResult>> {
    let result_path = dir.join("result.json");
    let Ok(text) = std::fs::read_to_string(&result_path) else {
        return Ok(None);
    };
    let trained = Checkpoint::load(&dir.join("final.ckpt"))
        .within(|| format!("{} has a result: remove it to redo the run", dir.display()))?;
    if let Some(difference) = trained.meta.differs_from(config, demos) {
        return Err(Error::Invalid(format!(
            "{} was trained with {difference} than this command gives (a changed preset, \
             --budget, --optimizer or demonstration); remove the directory to redo it",
            dir.display()
        )));
    }
    serde_json::from_str(&text)
        .map(Some)
        .within(|| format!("{}: remove it to redo the run", result_path.display()))
}

/// How far this sitting of a reproduction is: the runs it found without a result and their
/// budgets, those it has finished since, and when the rest will be done at the pace kept so
/// far (env steps of budget per second, training and evaluation together).
pub(super) struct Sitting {
    runs: usize,
    budget: u64,
    finished_runs: Cell<usize>,
    finished_budget: Cell<u64>,
    /// Finished by another process sharing the runs: out of the plan, not of the pace.
    elsewhere: Cell<u64>,
    started: Instant,
}

impl Sitting {
    /// The runs of `tasks` x `args.methods` x seeds under `args.out` that have no result yet.
    pub(super) fn plan(tasks: &[&Task], args: &Reproduction) -> Result<Sitting> {
        let (mut runs, mut budget) = (0, 0);
        for task in tasks {
            let env_dir = args.out.join(task.key);
            for &method in args.methods.iter().filter(|m| m.fits(task)) {
                for seed in args.seed_range() {
                    if !run_dir(&env_dir, method, seed).join("result.json").exists() {
                        let demo = env_dir.join("demo.npz");
                        runs += 1;
                        budget += method_config(task, method, seed, &demo, args)?.steps;
                    }
                }
            }
        }
        Ok(Sitting {
            runs,
            budget,
            finished_runs: Cell::new(0),
            finished_budget: Cell::new(0),
            elsewhere: Cell::new(0),
            started: Instant::now(),
        })
    }

    /// `run 4 of 27 this sitting; the rest in about 2h07m` (no time before a run is done).
    fn line(&self) -> String {
        let done = self.finished_budget.get();
        let left = self.budget.saturating_sub(done + self.elsewhere.get());
        let rate = done as f64 / self.started.elapsed().as_secs_f64();
        let eta = if done > 0 {
            format!("; the rest in about {}", fmt_duration(left as f64 / rate))
        } else {
            String::new()
        };
        format!(
            "run {} of {} this sitting{eta}",
            self.finished_runs.get() + 1,
            self.runs
        )
    }

    fn finished(&self, budget: u64, here: bool) {
        if here {
            self.finished_runs.set(self.finished_runs.get() + 1);
            self.finished_budget
                .set(self.finished_budget.get() + budget);
        } else {
            self.elsewhere.set(self.elsewhere.get() + budget);
        }
    }
}

/// Trains and evaluates one run (its directory under `env_dir`) unless it already has a result.
pub(super) fn run_one(
    task: &Task,
    method: Method,
    seed: u64,
    demo: &Path,
    env_dir: &Path,
    args: &Reproduction,
    sitting: &Sitting,
) -> Result<RunResult> {
    let dir = &run_dir(env_dir, method, seed);
    let result_path = dir.join("result.json");
    let config = method_config(task, method, seed, demo, args)?;
    let demos = crate::demos::load(&config, None)?;
    let demos = demos.as_ref();
    if let Some(done) = finished(dir, &config, demos)? {
        return Ok(done);
    }
    // The run is one process's, its evaluation too (two would spend the same minutes twice):
    // a run another process holds is left to it before anything is said about it, so a
    // process waiting for it does not announce it at every try.
    std::fs::create_dir_all(dir).within(|| format!("cannot create {}", dir.display()))?;
    let mut _held = Some(RunDir::lock(dir)?);
    // Another process may have finished it between the first look and the lock.
    if let Some(done) = finished(dir, &config, demos)? {
        sitting.finished(config.steps, false);
        return Ok(done);
    }
    if !args.quiet {
        eprintln!(
            "reproduce: {} {} seed {seed} ({})",
            task.env,
            method.name(),
            sitting.line()
        );
    }
    let final_path = dir.join("final.ckpt");
    // final.ckpt is written once training is over: then only the evaluation is left.
    if !Checkpoint::load(&final_path).is_ok_and(|c| c.meta.differs_from(&config, demos).is_none()) {
        _held = None; // train takes the lock itself
        let options = LocalOptions {
            quiet: args.quiet,
            ..LocalOptions::default()
        };
        local::train(&config, dir, options, RESUME)
            .within(|| format!("{} {} seed {seed}", task.env, method.name()))?;
        _held = Some(RunDir::lock(dir)?);
        if let Some(done) = finished(dir, &config, demos)? {
            sitting.finished(config.steps, false);
            return Ok(done);
        }
    }
    let mut ckpt = Checkpoint::load(&final_path)?;
    if ckpt.meta.config.sparse.is_none() {
        // The dense expert is scored on the sparse reward too, for its line beside the
        // others' (the env is the same; the sparse spec only adds the column).
        ckpt.meta.config.sparse = preset_config(task.sparse_preset)?.sparse;
    }
    let options = EvalOptions {
        episodes: args.episodes,
        progress: !args.quiet,
        ..EvalOptions::default()
    };
    let evaluation = evaluate_checkpoint(&ckpt, &options)?;
    let (env_steps, wall_s) = training_seconds(dir)?;
    let result = RunResult {
        method: method.name().into(),
        seed,
        evaluation,
        env_steps,
        wall_s,
    };
    write_file(
        &result_path,
        serde_json::to_string_pretty(&result)?.as_bytes(),
    )?;
    sitting.finished(config.steps, true);
    Ok(result)
}

fn write_file(path: &Path, bytes: &[u8]) -> Result<()> {
    write_atomically(path, bytes).within(|| format!("cannot write {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reproduce::tasks::TASKS;

    fn reproduction(setting: Setting) -> Reproduction {
        Reproduction {
            env: "all".into(),
            methods: Method::ALL.to_vec(),
            seeds: 5,
            first_seed: 0,
            budget: None,
            episodes: 500,
            optimizer: None,
            setting,
            out: PathBuf::from("unused"),
            quiet: true,
        }
    }

    /// Every run of the paper's setting takes TRPO, a constant lambda1, an observation-only
    /// critic and no entropy bonus, and its expert is the sparse preset's own network and
    /// budget on the dense reward; the pofd setting keeps the presets as they are.
    #[test]
    fn the_papers_setting_takes_its_optimiser_schedule_critic_and_a_fair_expert() {
        let demo = Path::new("demo.npz");
        let hopper = TASKS.iter().find(|t| t.key == "hopper").unwrap();
        let sparse = preset_config(hopper.sparse_preset).unwrap();
        assert!(sparse.policy.critic_reward_state && sparse.pofd.schedule == Schedule::Linear);
        for method in [
            Method::Expert,
            Method::PpoSparse,
            Method::Gail,
            Method::Pofd,
        ] {
            let paper = method_config(hopper, method, 3, demo, &reproduction(Setting::Paper));
            let c = paper.unwrap();
            assert_eq!(c.optimizer, Optimizer::Trpo, "{method:?}");
            assert_eq!(c.pofd.schedule, Schedule::Constant, "{method:?}");
            assert!(!c.policy.critic_reward_state, "{method:?}");
            assert_eq!(c.entropy.lambda2, 0.0, "{method:?}");
            assert_eq!((c.seed, c.steps), (3, sparse.steps), "{method:?}");
            assert_eq!(c.policy.hidden, sparse.policy.hidden, "{method:?}");
            assert_eq!(c.gae.gamma, sparse.gae.gamma, "{method:?}");
            assert_eq!(c.sparse.is_none(), method == Method::Expert, "{method:?}");
        }
        let ours = method_config(hopper, Method::Pofd, 0, demo, &reproduction(Setting::Pofd));
        let ours = ours.unwrap();
        assert!(ours.policy.critic_reward_state && ours.pofd.schedule == Schedule::Linear);
        let expert = method_config(
            hopper,
            Method::Expert,
            0,
            demo,
            &reproduction(Setting::Pofd),
        );
        assert_eq!(
            expert.unwrap().steps,
            preset_config("hopper").unwrap().steps
        );
    }

    /// Where a task names the paper setting's lambda1, POfD takes it and no other method
    /// does; the pofd setting keeps the preset's.
    #[test]
    fn the_papers_lambda1_of_a_task_weighs_pofds_runs_alone() {
        let demo = Path::new("demo.npz");
        let mountaincar = TASKS.iter().find(|t| t.key == "mountaincar").unwrap();
        let preset = preset_config(mountaincar.sparse_preset)
            .unwrap()
            .pofd
            .lambda1;
        let lambda1 = |method, setting| {
            let c = method_config(mountaincar, method, 0, demo, &reproduction(setting));
            c.unwrap().pofd.lambda1
        };
        assert_eq!(mountaincar.paper_lambda1, Some(0.01));
        assert_eq!(lambda1(Method::Pofd, Setting::Paper), 0.01);
        assert_eq!(lambda1(Method::Gail, Setting::Paper), preset);
        assert_eq!(lambda1(Method::Pofd, Setting::Pofd), preset);
        assert_ne!(preset, 0.01);
    }

    /// The plan counts every run without a result and its budget; the time left is the
    /// budget left at the pace of the runs this sitting finished, and a run another process
    /// finished leaves the plan without speeding the pace.
    #[test]
    fn a_sitting_counts_its_runs_and_tells_the_time_left_from_its_pace() {
        let out = std::env::temp_dir().join(format!("pofd-sitting-{}", std::process::id()));
        let cartpole = TASKS.iter().find(|t| t.key == "cartpole").unwrap();
        let args = Reproduction {
            env: "cartpole".into(),
            methods: vec![Method::PpoSparse, Method::Pofd],
            seeds: 2,
            first_seed: 0,
            budget: Some(1000),
            out: out.clone(),
            ..reproduction(Setting::Pofd)
        };
        let done = run_dir(&out.join("cartpole"), Method::Pofd, 1);
        std::fs::create_dir_all(&done).unwrap();
        std::fs::write(done.join("result.json"), "{}").unwrap();
        let mut sitting = Sitting::plan(&[cartpole], &args).unwrap();
        assert_eq!((sitting.runs, sitting.budget), (3, 3000));
        assert_eq!(sitting.line(), "run 1 of 3 this sitting");
        sitting.started -= std::time::Duration::from_secs(100);
        sitting.finished(1000, true);
        sitting.finished(1000, false);
        // 1,000 steps of budget in 100 s; 1,000 left: about 100 s.
        let line = sitting.line();
        assert!(
            line.starts_with("run 2 of 3 this sitting; the rest in about 1m4"),
            "{line}"
        );
        std::fs::remove_dir_all(&out).unwrap();
    }
}
