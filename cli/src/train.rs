//! `pofd train`: the in-process trainer. Rollouts in a `VecEnv`, chunks handed in memory to
//! the learner, metrics per iteration in DIR/metrics.jsonl, checkpoints in DIR.

use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use pofd_actor::rollout::Rollout;
use pofd_actor::runner::{self, ActorOptions};
use pofd_actor::{SparseSpec, VecEnv};
use pofd_core::Backend;
use pofd_core::demo::Demonstration;
use pofd_core::wire::ChunkHeader;
use pofd_learner::checkpoint::Checkpoint;
use pofd_learner::config::{Algo, Optimizer};
use pofd_learner::runner::{Gatherer, Hooks};
use pofd_learner::{IterationMetrics, Learner, TrainConfig};
use pofd_transport::inproc;

use crate::best::{self, Best};
use crate::presets;

#[derive(clap::Args, Clone)]
pub struct TrainArgs {
    #[command(flatten)]
    pub config: ConfigArgs,
    /// Output directory (metrics.jsonl, final.ckpt, best.ckpt, config.toml).
    #[arg(long)]
    pub out: PathBuf,
    /// No progress line.
    #[arg(long)]
    pub quiet: bool,
    /// Keep DIR/latest.ckpt current (every `checkpoint_every` iterations, 20 when that is 0)
    /// and continue from it when it exists: an interrupted run resumes where it stopped.
    #[arg(long)]
    pub resume: bool,
    /// Start from another run's checkpoint (its policy, optimiser, discriminator and env
    /// steps) under this run's configuration: a branch, e.g. a later phase with another
    /// lambda1. With --resume, a run that has its own latest.ckpt continues from that instead.
    #[arg(long, value_name = "CKPT")]
    pub from: Option<PathBuf>,
}

/// The flags that make a training configuration (shared by train, expert, learner, actor, up).
#[derive(clap::Args, Clone)]
pub struct ConfigArgs {
    /// A preset embedded in the binary (`pofd presets` lists them).
    #[arg(long)]
    pub preset: Option<String>,
    /// A TOML config file (same keys as the presets); applied after the preset.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Environment id.
    #[arg(long)]
    pub env: Option<String>,
    /// ppo (environment reward only), pofd (plus lambda1 * -log D), gail (-log D only).
    #[arg(long)]
    algo: Option<String>,
    /// The policy optimiser: ppo (clipped surrogate) or trpo (natural gradient in a KL trust
    /// region, `[trpo]` in a config).
    #[arg(long)]
    optimizer: Option<String>,
    /// Demonstrations: a .npz file (either layout of ../shared/demos/NPZ.md) or builtin:NAME.
    #[arg(long)]
    demos: Option<String>,
    /// Weight of the shaping reward -log D (the paper's lambda1).
    #[arg(long)]
    lambda1: Option<f64>,
    /// Epochs of behavioural cloning on the demonstrations before training (0: none).
    #[arg(long)]
    bc_epochs: Option<usize>,
    /// Train on a sparse reward: goal | survival:STEPS[:every] | progress:UNIT |
    /// threshold:OBS_INDEX:VALUE | reach:EPS:HOLD_STEPS.
    #[arg(long)]
    sparse: Option<String>,
    /// Total env steps (for `pofd expert`: the most it may use).
    #[arg(long)]
    steps: Option<u64>,
    /// Seed of the envs, the networks' initial weights and the sampling (default: the
    /// config's).
    #[arg(long)]
    seed: Option<u64>,
    /// Envs stepped together.
    #[arg(long)]
    envs: Option<usize>,
    /// burn's backend for the discriminator, TRPO and cloning: flex (default) or ndarray.
    #[arg(long)]
    backend: Option<String>,
    /// Checkpoint every K iterations besides the final one.
    #[arg(long)]
    checkpoint_every: Option<usize>,
}

impl ConfigArgs {
    /// Neither a preset, a config file nor an env: the defaults alone.
    pub fn names_nothing(&self) -> bool {
        self.preset.is_none() && self.config.is_none() && self.env.is_none()
    }
}

/// Defaults, then the preset, then the config file, then the flags.
pub fn resolve_config(args: &ConfigArgs) -> anyhow::Result<TrainConfig> {
    let mut text = String::new();
    if let Some(name) = &args.preset {
        text = presets::preset(name)?.to_string();
    }
    let mut config = TrainConfig::from_toml(&text).context("preset")?;
    if let Some(path) = &args.config {
        let user = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read config {}", path.display()))?;
        // The file overrides the preset key by key: merge the two TOML tables.
        let mut base: toml::Table = toml::from_str(&text)?;
        let over: toml::Table =
            toml::from_str(&user).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        merge(&mut base, over);
        config = TrainConfig::from_toml(&toml::to_string(&base)?)
            .with_context(|| format!("config {}", path.display()))?;
    }
    if let Some(env) = &args.env {
        config.env = env.clone();
    }
    if let Some(algo) = &args.algo {
        config.algo = algo
            .parse::<Algo>()
            .map_err(|e| anyhow::anyhow!("--algo: {e}"))?;
    }
    if let Some(o) = &args.optimizer {
        config.optimizer = o
            .parse::<Optimizer>()
            .map_err(|e| anyhow::anyhow!("--optimizer: {e}"))?;
    }
    if let Some(d) = &args.demos {
        config.demos = Some(d.clone());
    }
    if let Some(l) = args.lambda1 {
        config.pofd.lambda1 = l;
    }
    if let Some(e) = args.bc_epochs {
        config.bc.epochs = e;
    }
    if let Some(s) = &args.sparse {
        config.sparse = Some(s.clone());
    }
    if let Some(steps) = args.steps {
        config.steps = steps;
    }
    if let Some(seed) = args.seed {
        config.seed = seed;
    }
    if let Some(envs) = args.envs {
        config.envs = envs;
    }
    if let Some(b) = &args.backend {
        config.backend = b.parse::<Backend>()?;
    }
    if let Some(k) = args.checkpoint_every {
        config.checkpoint_every = k;
    }
    Ok(config)
}

fn merge(base: &mut toml::Table, over: toml::Table) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

/// The sparse spec of a config, checked against its env.
pub fn sparse_spec(config: &TrainConfig) -> anyhow::Result<Option<SparseSpec>> {
    let Some(s) = &config.sparse else {
        return Ok(None);
    };
    let spec: SparseSpec = s.parse()?;
    spec.check(pofd_core::env::spec(&config.env)?)?;
    Ok(Some(spec))
}

/// The config's demonstrations, read and checked against its env (None when it names none).
pub fn load_demos(config: &TrainConfig) -> anyhow::Result<Option<Demonstration>> {
    let Some(name) = &config.demos else {
        return Ok(None);
    };
    anyhow::ensure!(
        !name.starts_with(crate::store_link::STORE_PREFIX),
        "demos = `{name}` lives in a demo store: train with `pofd up` or `pofd learner --store URL`"
    );
    let spec = pofd_core::env::spec(&config.env)?;
    let bytes = match name.strip_prefix("builtin:") {
        Some(builtin) => crate::demos::builtin(builtin)?.to_vec(),
        None => {
            std::fs::read(name).with_context(|| format!("cannot read demonstrations {name}"))?
        }
    };
    let (demo, _notes) = pofd_demo_store::npz::import(&bytes, spec, name)
        .with_context(|| format!("demonstrations {name}"))?;
    Ok(Some(demo))
}

pub(crate) fn fmt_opt(x: Option<f64>) -> String {
    x.map_or_else(|| "-".into(), |v| format!("{v:.1}"))
}

pub fn run(args: &TrainArgs) -> anyhow::Result<()> {
    let config = resolve_config(&args.config)?;
    train(
        config,
        &args.out,
        args.quiet,
        None,
        args.resume,
        args.from.as_deref(),
    )?;
    Ok(())
}

#[derive(clap::Args)]
pub struct ExpertArgs {
    #[command(flatten)]
    train: TrainArgs,
    /// Stop as soon as the mean dense return of the last 10 episodes reaches R; final.ckpt
    /// is then the policy that collected them.
    #[arg(long, allow_hyphen_values = true)]
    stop_at_return: f64,
}

/// `pofd expert`: dense-reward PPO (the env's dense preset when there is one) that stops at
/// a target return.
pub fn expert(args: &ExpertArgs) -> anyhow::Result<()> {
    anyhow::ensure!(
        args.stop_at_return.is_finite(),
        "--stop-at-return must be a number"
    );
    let mut config = resolve_config(&args.train.config)?;
    if args.train.config.preset.is_none()
        && let Some(name) = presets::dense_for(&config.env)
    {
        let mut with_preset = args.train.config.clone();
        with_preset.preset = Some(name.to_string());
        config = resolve_config(&with_preset)?;
    }
    anyhow::ensure!(
        config.sparse.is_none() && config.algo == Algo::Ppo,
        "pofd expert trains ppo on the dense reward; drop --sparse / --algo (or pick a dense \
         preset)"
    );
    let out = &args.train.out;
    let ended = train(
        config,
        out,
        args.train.quiet,
        Some(args.stop_at_return),
        args.train.resume,
        args.train.from.as_deref(),
    )?;
    if let Ended::Budget {
        env_steps,
        last_return,
    } = ended
    {
        anyhow::bail!(
            "the mean return of the last {STOP_WINDOW} episodes never reached {} within \
             {env_steps} env steps (the last 100's mean: {}); the checkpoint is {}; raise --steps",
            args.stop_at_return,
            fmt_opt(last_return),
            out.join("final.ckpt").display()
        );
    }
    Ok(())
}

/// How a run ended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Ended {
    /// The mean return reached the stop return: final.ckpt is the policy that had it.
    StopReturn,
    /// Every env step of the budget was used (without a stop return, the only way to end).
    Budget {
        env_steps: u64,
        /// The mean return of metrics' last 100 episodes.
        last_return: Option<f64>,
    },
}

/// Another process holds the run directory's lock: the run is going on there. Its own type,
/// so that `pofd reproduce` can leave such a run to that process instead of failing it.
#[derive(Debug)]
pub struct RunInUse {
    pub lock: PathBuf,
}

impl std::fmt::Display for RunInUse {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let dir = self.lock.parent().unwrap_or(&self.lock);
        write!(
            f,
            "{} is in use by another pofd process (it holds {}); wait for it or stop it",
            dir.display(),
            self.lock.display()
        )
    }
}

impl std::error::Error for RunInUse {}

/// Holds `DIR/run.lock` (an advisory lock the OS drops when the process ends, however it
/// ends) while a run writes its directory (its training, and `pofd reproduce`'s evaluation of
/// it): two processes on one run directory (two `pofd reproduce` over the same env, a
/// `--resume` started twice) would interleave their metrics and checkpoints.
pub fn lock_run_dir(out: &Path) -> anyhow::Result<std::fs::File> {
    let path = out.join("run.lock");
    let file = std::fs::File::create(&path)
        .with_context(|| format!("cannot create {}", path.display()))?;
    match file.try_lock() {
        Ok(()) => Ok(file),
        Err(std::fs::TryLockError::WouldBlock) => Err(RunInUse { lock: path }.into()),
        Err(std::fs::TryLockError::Error(e)) => {
            Err(e).with_context(|| format!("cannot lock {}", path.display()))
        }
    }
}

/// Trains `config` into `out`; with `stop_at_return`, stops as soon as the mean return of
/// the last [`STOP_WINDOW`] episodes reaches it (the paper's insufficiently trained
/// expert), and final.ckpt is the policy that collected the episodes which reached it. `resume`:
/// continue from `out/latest.ckpt` when there is one, and keep it current.
pub fn train(
    config: TrainConfig,
    out: &Path,
    quiet: bool,
    stop_at_return: Option<f64>,
    resume: bool,
    from: Option<&Path>,
) -> anyhow::Result<Ended> {
    let sparse = sparse_spec(&config)?;
    let demos = load_demos(&config)?;
    let params = config.clone().check()?;
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let _in_use = lock_run_dir(out)?;
    let latest = out.join("latest.ckpt");
    let resumed = if resume && latest.exists() {
        let ckpt = Checkpoint::load(&latest)?;
        if let Some(difference) = ckpt.meta.differs_from(&config, demos.as_ref()) {
            anyhow::bail!(
                "{} was trained with {difference} than this run's; remove it to start over",
                latest.display()
            );
        }
        Some(ckpt)
    } else {
        None
    };
    let branched = match (&resumed, from) {
        (None, Some(path)) => {
            let ckpt = Checkpoint::load(path)?;
            anyhow::ensure!(
                !params.is_spent(ckpt.meta.env_steps),
                "{} is at {} env steps already; --steps (the total, {}) leaves no iteration \
                 of {} after that",
                path.display(),
                ckpt.meta.env_steps,
                config.steps,
                params.batch
            );
            Some((ckpt, path))
        }
        _ => None,
    };
    std::fs::write(out.join("config.toml"), toml::to_string(&config)?)?;
    let mut learner = match (&resumed, &branched) {
        (Some(ckpt), _) => {
            let l = Learner::resume(params, ckpt, demos.as_ref())?;
            truncate_metrics(&out.join("metrics.jsonl"), l.iteration())?;
            if !quiet {
                eprintln!(
                    "resumed from {} at iteration {}, {} env steps",
                    latest.display(),
                    l.iteration(),
                    l.env_steps()
                );
            }
            l
        }
        (None, Some((ckpt, path))) => {
            let l = Learner::resume(params, ckpt, demos.as_ref())
                .with_context(|| format!("cannot start from {}", path.display()))?;
            if !quiet {
                eprintln!(
                    "starting from {} at iteration {}, {} env steps",
                    path.display(),
                    l.iteration(),
                    l.env_steps()
                );
            }
            l
        }
        (None, None) => Learner::new(params, demos.as_ref())?,
    };
    if let (Some(r), false) = (learner.pretraining(), quiet) {
        eprintln!(
            "behavioural cloning: {} epochs, -log pi(a|s) {:.3} -> {:.3}",
            r.epochs, r.first_nll, r.last_nll
        );
    }
    // The actor runs on its own thread and talks to the learner over in-process channels,
    // exactly as actor processes do over shared memory. In sync mode (policy lag 0) it
    // waits for each update, so a seeded run is the same step for step as one actor
    // process against a learner process.
    let (mut chunk_tx, mut chunk_rx) = inproc::chunk_channel(16);
    let (mut weights_tx, hub) = inproc::weights_channel();
    let stop = Arc::new(AtomicBool::new(false));
    let actor = {
        let (config, stop, sparse) = (config.clone(), stop.clone(), sparse.clone());
        std::thread::spawn(move || -> anyhow::Result<()> {
            let venv = VecEnv::new(&config.env, sparse.as_ref(), config.envs)?;
            let spec = venv.spec();
            let mut rollout = Rollout::new(venv, config.seed, 0)?;
            let opts = ActorOptions {
                header: ChunkHeader {
                    run_id: IN_PROCESS_RUN.into(),
                    env_id: spec.id.into(),
                },
                rollout_steps: config.ppo.rollout_steps,
                max_lag: 0,
            };
            let mut weights_rx = hub.subscribe();
            runner::run(
                &mut rollout,
                spec,
                &mut weights_rx,
                &mut chunk_tx,
                &opts,
                &|| stop.load(Ordering::Relaxed),
            )?;
            Ok(())
        })
    };
    let mut progress = Progress::new(
        out,
        config.steps,
        quiet,
        stop_at_return,
        learner.env_steps(),
        resumed.is_some(),
    )?;
    progress.acting(&learner)?;
    let latest_every = match (resume, config.checkpoint_every) {
        (false, _) => 0,
        (true, 0) => 20,
        (true, k) => k,
    };
    let mut best = match resumed {
        Some(_) => Best::open(out),
        None => Best::fresh(out)?,
    };
    let mut gatherer = Gatherer::new(IN_PROCESS_RUN, &config.env, 0);
    let checkpoint_every = config.checkpoint_every;
    let reached = std::cell::Cell::new(false);
    let outcome = pofd_learner::runner::run(
        &mut learner,
        &mut gatherer,
        &mut chunk_rx,
        &mut weights_tx,
        Hooks {
            on_iteration: &mut |learner, m, _| {
                let result = (|| -> anyhow::Result<()> {
                    // The row first: a checkpoint of iteration k is resumed with the rows up
                    // to k kept, so row k must be on disk before the checkpoint is.
                    progress.record(learner, m)?;
                    let due = |every: usize| every > 0 && m.iteration.is_multiple_of(every);
                    let (numbered, current, offered) = (
                        due(checkpoint_every),
                        due(latest_every),
                        due(best::OFFER_EVERY),
                    );
                    if numbered || current || offered {
                        // One checkpoint serves all three, taken once.
                        let ckpt = learner.checkpoint()?;
                        if numbered {
                            ckpt.save(&out.join(format!("iter-{:06}.ckpt", m.iteration)))?;
                        }
                        if current {
                            ckpt.save(&latest)?;
                        }
                        if offered {
                            best.offer(&ckpt)?;
                        }
                    }
                    reached.set(progress.reached());
                    Ok(())
                })();
                result.map_err(pofd_learner::Error::hook)
            },
            stop: &|| reached.get(),
        },
    );
    stop.store(true, Ordering::Relaxed);
    let actor_result = actor
        .join()
        .map_err(|_| anyhow::anyhow!("the actor thread panicked"))?;
    outcome?;
    actor_result?;
    best.offer(&learner.checkpoint()?)?;
    progress.finish(&learner, out)
}

/// Where the run name of in-process chunks comes from: there is only one run.
const IN_PROCESS_RUN: &str = "in-process";

/// The stop return is reached when the mean of this many latest episodes reaches it. The
/// 100 of metrics' mean return lag a fast learner: CartPole's demonstrator once stopped at a
/// mean of 45 with a policy whose own episodes ran 113 to 500.
const STOP_WINDOW: usize = 10;

/// metrics.jsonl, the progress line, and the expert's stop condition.
pub struct Progress {
    metrics: std::fs::File,
    total: u64,
    quiet: bool,
    tty: bool,
    started: Instant,
    last: Instant,
    first_steps: u64,
    last_steps: u64,
    stop_at_return: Option<f64>,
    reached: bool,
    last_return: Option<f64>,
    /// With a stop return: the policy collecting the current iteration's episodes. When
    /// they reach the return, this (not the updated one) is the final checkpoint, the policy
    /// that has the return: PPO's next update can be much better (CartPole: from a mean of
    /// 45 to episodes of 145 to 500).
    acting: Option<pofd_learner::checkpoint::Checkpoint>,
}

impl Progress {
    /// `start_steps`: the env steps the run starts from (a resumed or branched one), which its
    /// rates leave out; `append`: a resumed run continues its metrics.jsonl.
    pub fn new(
        out: &Path,
        total: u64,
        quiet: bool,
        stop_at_return: Option<f64>,
        start_steps: u64,
        append: bool,
    ) -> anyhow::Result<Progress> {
        let metrics = std::fs::OpenOptions::new()
            .create(true)
            .write(true)
            .append(append)
            .truncate(!append)
            .open(out.join("metrics.jsonl"))?;
        Ok(Progress {
            metrics,
            total,
            quiet,
            tty: std::io::stderr().is_terminal() && !quiet,
            started: Instant::now(),
            last: Instant::now(),
            first_steps: start_steps,
            last_steps: start_steps,
            stop_at_return,
            reached: false,
            last_return: None,
            acting: None,
        })
    }

    /// Notes `learner`'s policy as the one collecting the next iteration (with a stop return).
    pub fn acting(&mut self, learner: &Learner) -> anyhow::Result<()> {
        if self.stop_at_return.is_some() && !self.reached {
            self.acting = Some(learner.checkpoint()?);
        }
        Ok(())
    }

    /// Writes the iteration's row (with its wall-clock rate) and the progress line; says
    /// whether the stop condition was met.
    pub fn record(&mut self, learner: &Learner, m: &IterationMetrics) -> anyhow::Result<()> {
        let mut m = m.clone();
        let now = Instant::now();
        let dt = now.duration_since(self.last).as_secs_f64();
        m.steps_per_s = (m.env_steps - self.last_steps) as f64 / dt.max(1e-9);
        m.rollout_s = (dt - m.update_s).max(0.0);
        self.last = now;
        self.last_steps = m.env_steps;
        self.last_return = m.mean_return;
        writeln!(self.metrics, "{}", serde_json::to_string(&m)?)?;
        let overall =
            (m.env_steps - self.first_steps) as f64 / self.started.elapsed().as_secs_f64();
        let mut line = format!(
            "[{:>5.1}%] {}/{} steps  {:.0} steps/s  return {}  sparse {}",
            100.0 * m.env_steps as f64 / self.total as f64,
            m.env_steps,
            self.total,
            overall,
            fmt_opt(m.mean_return),
            fmt_opt(m.mean_sparse_return)
        );
        if let Some(d) = &m.discriminator {
            line += &format!(
                "  D(policy) {:.2} D(expert) {:.2}",
                d.mean_d_policy, d.mean_d_expert
            );
        }
        if let Some(stop) = self.stop_at_return {
            let returns = learner.recent_returns();
            let window = &returns[returns.len().saturating_sub(STOP_WINDOW)..];
            self.reached = returns.len() >= STOP_WINDOW
                && window.iter().sum::<f64>() / window.len() as f64 >= stop;
        }
        self.acting(learner)?;
        if self.tty {
            eprint!("\r{line}   ");
        } else if !self.quiet
            && (m.iteration.is_multiple_of(10) || learner.is_done() || self.reached)
        {
            eprintln!("{line}");
        }
        Ok(())
    }

    pub fn reached(&self) -> bool {
        self.reached
    }

    /// The final checkpoint and the closing line; says how the run ended.
    pub fn finish(self, learner: &Learner, out: &Path) -> anyhow::Result<Ended> {
        if self.tty {
            eprintln!();
        }
        let final_path = out.join("final.ckpt");
        match (&self.acting, self.reached) {
            (Some(acting), true) => acting.save(&final_path)?,
            _ => save(learner, &final_path)?,
        }
        if !self.quiet {
            eprintln!(
                "trained {} env steps in {:.1} s; checkpoint {}",
                learner.env_steps(),
                self.started.elapsed().as_secs_f64(),
                final_path.display()
            );
        }
        Ok(if self.reached {
            Ended::StopReturn
        } else {
            Ended::Budget {
                env_steps: learner.env_steps(),
                last_return: self.last_return,
            }
        })
    }
}

/// One iteration of the in-process trainer: collect a chunk with the current policy, update.
pub fn iterate(rollout: &mut Rollout, learner: &mut Learner) -> anyhow::Result<IterationMetrics> {
    let steps = learner.params().config.ppo.rollout_steps;
    let t0 = Instant::now();
    let chunk = rollout.collect(
        learner.policy(),
        learner.normalizer(),
        learner.version(),
        steps,
    )?;
    let rollout_s = t0.elapsed().as_secs_f64();
    let mut m = learner.update(&[chunk])?;
    m.rollout_s = rollout_s;
    m.steps_per_s = learner.params().batch as f64 / (rollout_s + m.update_s);
    Ok(m)
}

/// A resumed run's metrics keep the rows up to its checkpoint: the iterations after it
/// are trained again.
pub fn truncate_metrics(path: &std::path::Path, iteration: usize) -> anyhow::Result<()> {
    let Ok(text) = std::fs::read_to_string(path) else {
        return Ok(());
    };
    let kept: String = text
        .lines()
        .filter(|line| {
            serde_json::from_str::<serde_json::Value>(line)
                .ok()
                .and_then(|v| v["iteration"].as_u64())
                .is_some_and(|i| i as usize <= iteration)
        })
        .map(|line| format!("{line}\n"))
        .collect();
    let tmp = path.with_extension("jsonl.partial");
    std::fs::write(&tmp, kept)?;
    std::fs::rename(&tmp, path)?;
    Ok(())
}

pub fn save(learner: &Learner, path: &Path) -> anyhow::Result<()> {
    learner.checkpoint()?.save(path)?;
    Ok(())
}
