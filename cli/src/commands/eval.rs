//! `pofd eval`: a checkpoint's policy on fresh episodes; mean and std of the dense return
//! (and of the sparse one when the run had a sparse reward).

use std::path::PathBuf;

use pofd_actor::evaluate::EvalOptions;
use pofd_lab::policy::evaluate_checkpoint;
use pofd_learner::checkpoint::Checkpoint;

#[derive(clap::Args)]
pub struct EvalArgs {
    /// The checkpoint file whose policy to evaluate.
    #[arg(long)]
    checkpoint: PathBuf,
    /// Episodes to run (the paper's 500).
    #[arg(long, default_value_t = 500)]
    episodes: usize,
    /// Envs stepped together (each runs its share of the episodes).
    #[arg(long, default_value_t = 8)]
    envs: usize,
    /// Seed of the evaluation episodes (distinct from training seeds by default).
    #[arg(long, default_value_t = 1_000_000)]
    seed: u64,
    /// Sample actions instead of taking the most likely one.
    #[arg(long)]
    stochastic: bool,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
    /// No progress line: only the result and errors.
    #[arg(long)]
    quiet: bool,
}

pub fn run(args: &EvalArgs) -> anyhow::Result<()> {
    let ckpt = Checkpoint::load(&args.checkpoint)?;
    let options = EvalOptions {
        episodes: args.episodes,
        envs: args.envs,
        seed: args.seed,
        stochastic: args.stochastic,
        progress: !args.quiet,
    };
    let e = evaluate_checkpoint(&ckpt, &options)?;
    if args.json {
        println!("{}", serde_json::to_string(&e)?);
    } else {
        println!(
            "{}: {} episodes, return {:.2} +- {:.2}, length {:.1}",
            e.env, e.episodes, e.mean_return, e.std_return, e.mean_length
        );
        if let (Some(m), Some(s)) = (e.mean_sparse_return, e.std_sparse_return) {
            println!("sparse return {m:.3} +- {s:.3}");
        }
    }
    Ok(())
}
