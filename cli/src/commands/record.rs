//! `pofd record`: sample whole episodes from a checkpoint's policy and keep those whose dense
//! return lies in a band, as a demonstration file (.npz, the flat layout of docs/NPZ.md).

use std::path::PathBuf;

use pofd_actor::record::{RecordOptions, ReturnBand};
use pofd_lab::policy::record_checkpoint;
use pofd_learner::checkpoint::Checkpoint;

#[derive(clap::Args)]
pub struct RecordArgs {
    /// The (insufficiently trained) policy to record.
    #[arg(long)]
    checkpoint: PathBuf,
    /// Episodes to keep.
    #[arg(long, default_value_t = 1)]
    episodes: usize,
    /// Keep only episodes whose dense return is in LO:HI (inclusive).
    #[arg(long, allow_hyphen_values = true)]
    return_band: Option<String>,
    /// Give up after sampling this many episodes (default: 200 per episode to keep).
    #[arg(long)]
    max_tries: Option<usize>,
    /// Seed of the recorded episodes and of the sampled actions.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Take the most likely action instead of sampling.
    #[arg(long)]
    deterministic: bool,
    /// Output .npz.
    #[arg(long)]
    out: PathBuf,
    /// No progress line and no summary: only errors.
    #[arg(long)]
    quiet: bool,
}

pub fn run(args: &RecordArgs) -> anyhow::Result<()> {
    anyhow::ensure!(args.episodes > 0, "--episodes must be at least 1");
    let band = args
        .return_band
        .as_deref()
        .map(str::parse::<ReturnBand>)
        .transpose()?;
    let max_tries = args.max_tries.unwrap_or(200 * args.episodes);
    anyhow::ensure!(max_tries > 0, "--max-tries must be at least 1");
    let ckpt = Checkpoint::load(&args.checkpoint)?;
    let source = format!("pofd record {}", args.checkpoint.display());
    let options = RecordOptions {
        episodes: args.episodes,
        band,
        max_tries,
        seed: args.seed,
        deterministic: args.deterministic,
        progress: !args.quiet,
    };
    let r = record_checkpoint(&ckpt, &source, &options)?;
    let npz = pofd_demo_store::npz::export(&r.demo)?;
    super::write_file(&args.out, &npz)?;
    if args.quiet {
        return Ok(());
    }
    let returns = r.demo.episode_returns.as_deref().unwrap_or_default();
    eprintln!(
        "kept {} of {} sampled episodes ({} steps), dense returns {:?}; wrote {}",
        returns.len(),
        r.sampled.len(),
        r.demo.len(),
        returns,
        args.out.display()
    );
    Ok(())
}
