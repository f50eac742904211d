//! `pofd train` and `pofd expert`: a run in one process ([`pofd_lab::local`]).

use std::path::PathBuf;

use pofd_lab::local::{LocalOptions, train};
use pofd_learner::config::Algo;
use pofd_learner::presets;
use pofd_learner::run::{Ended, STOP_WINDOW, Start, fmt_return};

use crate::config::{ConfigArgs, resolve_config};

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
    /// Train into an --out that holds another run, replacing its files (without this, such a
    /// directory is refused).
    #[arg(long, conflicts_with = "resume")]
    pub overwrite: bool,
    /// Write a short clip (GIF) of the current policy into DIR/videos every K iterations,
    /// drawn on a thread beside training (off by default).
    #[arg(long, value_name = "K")]
    pub video_every: Option<usize>,
}

pub fn run(args: &TrainArgs) -> anyhow::Result<()> {
    let config = resolve_config(&args.config, args.quiet)?;
    let start = start_of(args);
    let options = LocalOptions {
        quiet: args.quiet,
        stop_at_return: None,
        video_every: args.video_every,
    };
    train(&config, &args.out, options, start)?;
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
        Start::New {
            from,
            overwrite: args.overwrite,
        }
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
    let mut config = resolve_config(&args.train.config, args.train.quiet)?;
    if args.train.config.preset.is_none()
        && let Some(name) = presets::tuned_for(&config.env, false)
    {
        let mut with_preset = args.train.config.clone();
        with_preset.preset = Some(name.to_string());
        config = resolve_config(&with_preset, true)?;
    }
    anyhow::ensure!(
        config.sparse.is_none() && config.algo == Algo::Ppo,
        "pofd expert trains ppo on the dense reward; drop --sparse / --algo (or pick a dense \
         preset)"
    );
    let out = &args.train.out;
    let options = LocalOptions {
        quiet: args.train.quiet,
        stop_at_return: Some(args.stop_at_return),
        video_every: args.train.video_every,
    };
    let ended = train(&config, out, options, start_of(&args.train))?;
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
