//! `pofd reproduce`: the paper's Table 1 on this project's envs, with one command
//! ([`pofd_lab::reproduce`] has the layout that makes it resumable and shared).

use std::path::PathBuf;

use pofd_lab::reproduce::{
    Method, Reproduction, Setting, at_a_glance, run as reproduce, table_from_data,
};
use pofd_learner::config::Optimizer;

#[derive(clap::Args)]
pub struct ReproduceArgs {
    /// An env (cartpole, mountaincar, or its id) or `all`.
    #[arg(long, default_value = "all")]
    env: String,
    /// Comma-separated. dqfd runs on the envs with discrete actions, ddpgfd on the others
    /// (the paper's off-policy baselines), and so do sac (the sparse reward, no
    /// demonstration) and rlpd (with it), beyond the paper; each is n/a in the table
    /// elsewhere.
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "expert,ppo-sparse,gail,pofd"
    )]
    methods: Vec<Method>,
    /// Seeds per method (K..K+N, K the first seed): the paper's five unless told otherwise;
    /// the table says where a cell has fewer. Tune on other seeds than these.
    #[arg(long, default_value_t = pofd_lab::reproduce::DECLARED_SEEDS as u64)]
    seeds: u64,
    /// The first of every method's seeds: a set declared apart from the seeds the presets
    /// were tuned on (0-2 for most of them) starts past those.
    #[arg(long, default_value_t = 0)]
    first_seed: u64,
    /// Env steps per run (default: each preset's).
    #[arg(long)]
    budget: Option<u64>,
    /// Evaluation episodes per final policy (the paper's 500).
    #[arg(long, default_value_t = 500)]
    episodes: usize,
    /// The policy optimiser of every run (default: the setting's).
    #[arg(long, value_enum)]
    optimizer: Option<Optimizer>,
    /// pofd: today's presets; paper: the paper's setting over them (TRPO, a constant lambda1:
    /// the preset's starting value, MountainCar POfD's 0.01; a critic reading the observation
    /// alone, no entropy bonus; the expert the same on the dense reward). Give each setting
    /// its own --out.
    #[arg(long, value_enum, default_value = "pofd")]
    setting: Setting,
    /// The directory of the runs and the table (DIR/table.md, DIR/ENV/METHOD/seedN); an
    /// existing one is carried on from.
    #[arg(long, required_unless_present_any = ["glance", "table_only"])]
    out: Option<PathBuf>,
    /// Train nothing: print table.md rebuilt from a reproduction's raw data alone
    /// (DIR/data.jsonl.gz, written beside every table.md).
    #[arg(long, value_name = "DATA", conflicts_with_all = ["env", "methods", "seeds", "first_seed", "budget", "glance"])]
    table_only: Option<PathBuf>,
    /// Train nothing: print docs/RESULTS.md's at-a-glance table rebuilt from its per-run data
    /// (docs/results/at-a-glance.jsonl), judged by the rule `pofd reproduce` judges by.
    #[arg(long, value_name = "JSONL", conflicts_with_all = ["env", "methods", "seeds", "first_seed", "budget"])]
    glance: Option<PathBuf>,
    /// With --glance: draw the aggregate performance profiles into this PNG.
    #[arg(long, value_name = "PNG", requires = "glance")]
    profiles: Option<PathBuf>,
    /// No progress lines: only errors.
    #[arg(long)]
    quiet: bool,
}

pub fn run(args: &ReproduceArgs) -> anyhow::Result<()> {
    if let Some(data) = &args.glance {
        print!("{}", at_a_glance(data, args.profiles.as_deref())?);
        return Ok(());
    }
    if let Some(data) = &args.table_only {
        print!("{}", table_from_data(data)?);
        return Ok(());
    }
    let Some(out) = args.out.clone() else {
        anyhow::bail!("--out DIR is needed to reproduce (or --glance, or --table-only)");
    };
    Ok(reproduce(&Reproduction {
        env: args.env.clone(),
        methods: args.methods.clone(),
        seeds: args.seeds,
        first_seed: args.first_seed,
        budget: args.budget,
        episodes: args.episodes,
        optimizer: args.optimizer,
        setting: args.setting,
        out,
        quiet: args.quiet,
    })?)
}
