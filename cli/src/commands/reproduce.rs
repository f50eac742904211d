//! `pofd reproduce`: the paper's Table 1 on this project's envs, with one command
//! ([`pofd_lab::reproduce`] has the layout that makes it resumable and shared).

use std::path::PathBuf;

use pofd_lab::reproduce::{Method, Reproduction, run as reproduce};
use pofd_learner::config::Optimizer;

#[derive(clap::Args)]
pub struct ReproduceArgs {
    /// An env (cartpole, mountaincar, or its id) or `all`.
    #[arg(long, default_value = "all")]
    env: String,
    /// Comma-separated. dqfd runs on the envs with discrete actions, ddpgfd on the others
    /// (the paper's off-policy baselines); each is n/a in the table elsewhere.
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "expert,ppo-sparse,gail,pofd"
    )]
    methods: Vec<Method>,
    /// Seeds per method (0..N).
    #[arg(long, default_value_t = 3)]
    seeds: u64,
    /// Env steps per run (default: each preset's).
    #[arg(long)]
    budget: Option<u64>,
    /// Evaluation episodes per final policy (the paper's 500).
    #[arg(long, default_value_t = 500)]
    episodes: usize,
    /// The policy optimiser of every run (default: the presets', ppo).
    #[arg(long, value_enum)]
    optimizer: Option<Optimizer>,
    /// The directory of the runs and the table (DIR/table.md, DIR/ENV/METHOD/seedN); an
    /// existing one is carried on from.
    #[arg(long)]
    out: PathBuf,
    /// No progress lines: only errors.
    #[arg(long)]
    quiet: bool,
}

pub fn run(args: &ReproduceArgs) -> anyhow::Result<()> {
    Ok(reproduce(&Reproduction {
        env: args.env.clone(),
        methods: args.methods.clone(),
        seeds: args.seeds,
        budget: args.budget,
        episodes: args.episodes,
        optimizer: args.optimizer,
        out: args.out.clone(),
        quiet: args.quiet,
    })?)
}
