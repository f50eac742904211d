//! `pofd train` and `pofd expert`: a run in one process. The actor steps its envs on its own
//! thread and talks to the learner over in-process channels, exactly as actor processes do
//! over shared memory; in sync mode (policy lag 0) it waits for each update, so a seeded run
//! is the same step for step as one actor process against a learner process.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use pofd_actor::rollout::Rollout;
use pofd_actor::runner::{self, ActorOptions};
use pofd_actor::{SparseSpec, VecEnv};
use pofd_core::wire::ChunkHeader;
use pofd_learner::TrainConfig;
use pofd_learner::config::Algo;
use pofd_learner::run::{Ended, Run, RunOptions, STOP_WINDOW, Start, fmt_return};
use pofd_learner::runner::Gatherer;
use pofd_transport::inproc;

use crate::config::{ConfigArgs, load_demos, resolve_config};
use crate::presets;

#[derive(clap::Args, Clone)]
pub struct TrainArgs {
    #[command(flatten)]
    pub config: ConfigArgs,
    /// Output directory (metrics.jsonl, latest.ckpt, best.ckpt, final.ckpt, config.toml).
    #[arg(long)]
    pub out: PathBuf,
    /// No progress line.
    #[arg(long)]
    pub quiet: bool,
    /// Continue from DIR/latest.ckpt when it exists (it is kept every `checkpoint_every`
    /// iterations, 10 when that is 0): an interrupted run resumes where it stopped.
    #[arg(long)]
    pub resume: bool,
    /// Start from another run's checkpoint (its policy, optimiser, discriminator and env
    /// steps) under this run's configuration: a branch, e.g. a later phase with another
    /// lambda1. With --resume, a run that has its own latest.ckpt continues from that instead.
    #[arg(long, value_name = "CKPT")]
    pub from: Option<PathBuf>,
}

pub fn run(args: &TrainArgs) -> anyhow::Result<()> {
    let config = resolve_config(&args.config)?;
    let start = start_of(args);
    train(&config, &args.out, args.quiet, None, start)?;
    Ok(())
}

fn start_of(args: &TrainArgs) -> Start<'_> {
    let from = args.from.as_deref();
    if args.resume {
        Start::Resume {
            from,
            budget_may_change: false,
        }
    } else {
        Start::New { from }
    }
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
        &config,
        out,
        args.train.quiet,
        Some(args.stop_at_return),
        start_of(&args.train),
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
            fmt_return(last_return),
            out.join("final.ckpt").display()
        );
    }
    Ok(())
}

/// Where the run name of in-process chunks comes from: there is only one run.
const IN_PROCESS_RUN: &str = "in-process";

/// Trains `config` into `out` in this process; with `stop_at_return`, stops as soon as the
/// mean return of the last [`STOP_WINDOW`] episodes reaches it (the paper's insufficiently
/// trained expert).
pub fn train(
    config: &TrainConfig,
    out: &std::path::Path,
    quiet: bool,
    stop_at_return: Option<f64>,
    start: Start,
) -> anyhow::Result<Ended> {
    let sparse = config.sparse_spec()?;
    let demos = load_demos(config, None)?;
    let options = RunOptions {
        start,
        run_id: None,
        stop_at_return,
        quiet,
    };
    let run = Run::open(config, demos.as_ref(), out, &options, None)?;
    let (chunk_tx, mut chunk_rx) = inproc::chunk_channel(16);
    let (mut weights_tx, hub) = inproc::weights_channel();
    let stop = Arc::new(AtomicBool::new(false));
    let actor = {
        let (config, stop, weights_rx) = (config.clone(), stop.clone(), hub.subscribe());
        std::thread::spawn(move || act(&config, sparse, chunk_tx, weights_rx, &stop))
    };
    let mut gatherer = Gatherer::new(IN_PROCESS_RUN, &config.env, 0);
    let finished = run.train(
        &mut gatherer,
        &mut chunk_rx,
        &mut weights_tx,
        &mut |_, _| {},
        None,
        &|| false,
    );
    stop.store(true, Ordering::Relaxed);
    let acted = actor
        .join()
        .map_err(|_| anyhow::anyhow!("the actor thread panicked"))?;
    let finished = finished?;
    acted?;
    Ok(finished.ended)
}

/// The in-process actor: the loop of `pofd actor`, over channels.
fn act(
    config: &TrainConfig,
    sparse: Option<SparseSpec>,
    mut chunks: inproc::InprocChunkTx,
    mut weights: inproc::InprocWeightsRx,
    stop: &AtomicBool,
) -> anyhow::Result<()> {
    let venv = VecEnv::new(&config.env, sparse.as_ref(), config.envs)?;
    let spec = venv.spec();
    let mut rollout = Rollout::new(venv, config.seed, 0)?;
    let opts = ActorOptions {
        header: ChunkHeader {
            run_id: IN_PROCESS_RUN.into(),
            env_id: spec.id.into(),
        },
        rollout_steps: config.rollout.steps,
        max_lag: 0,
    };
    runner::run(
        &mut rollout,
        spec,
        &mut weights,
        &mut chunks,
        &opts,
        &|| stop.load(Ordering::Relaxed),
    )?;
    Ok(())
}
