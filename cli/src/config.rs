//! The training configuration as the commands take it: the flags every training command
//! shares, applied over the defaults, a preset and a config file
//! ([`pofd_learner::presets::layered`]).

use std::path::PathBuf;

use pofd_core::Backend;
use pofd_learner::TrainConfig;
use pofd_learner::config::{Algo, Optimizer};
use pofd_learner::presets;

/// The flags that make a training configuration (shared by train, expert, learner, actor, up).
#[derive(clap::Args, Clone)]
pub struct ConfigArgs {
    /// A preset embedded in the binary (`pofd presets` lists them); `none`: the defaults
    /// alone (without a preset or a config file, --env trains with its tuned preset).
    #[arg(long)]
    pub preset: Option<String>,
    /// A TOML config file (same keys as the presets); applied after the preset.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Environment id.
    #[arg(long)]
    pub env: Option<String>,
    /// ppo (environment reward only), pofd (plus lambda1 * -log D), gail (-log D only); and,
    /// off-policy with a replay memory, dqfd (discrete actions), ddpgfd, sac or rlpd
    /// (continuous).
    #[arg(long, value_enum)]
    algo: Option<Algo>,
    /// The policy optimiser: ppo (clipped surrogate) or trpo (natural gradient in a KL trust
    /// region, `[trpo]` in a config).
    #[arg(long, value_enum)]
    optimizer: Option<Optimizer>,
    /// Demonstrations: a .npz file (either layout of docs/NPZ.md) or builtin:NAME.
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
    #[arg(long, value_enum)]
    backend: Option<Backend>,
    /// Checkpoint every K iterations besides the final one.
    #[arg(long)]
    checkpoint_every: Option<usize>,
    /// The learner's threads: each minibatch's gradient over this many shards of its rows at
    /// once (a seeded run repeats exactly for a given count).
    #[arg(long)]
    learner_threads: Option<usize>,
}

/// `--preset none`: the defaults alone, not the env's tuned preset.
pub const NO_PRESET: &str = "none";

impl ConfigArgs {
    /// Neither a preset, a config file nor an env: the defaults alone.
    pub fn names_nothing(&self) -> bool {
        self.preset.is_none() && self.config.is_none() && self.env.is_none()
    }
}

/// Defaults, then the preset, then the config file, then the flags. With neither a preset nor
/// a config file, the env's tuned preset for what the flags ask (its sparse-reward one for
/// pofd, gail, demonstrations or a sparse reward, else its dense one), as rl-baselines3-zoo
/// does, said in one line unless `quiet`; `--preset none` is the defaults alone.
pub fn resolve_config(args: &ConfigArgs, quiet: bool) -> anyhow::Result<TrainConfig> {
    let preset = match (args.preset.as_deref(), &args.config, &args.env) {
        (Some(NO_PRESET), _, _) => None,
        (Some(name), _, _) => Some(name),
        (None, None, Some(env)) => {
            let sparse = args.sparse.is_some()
                || args.demos.is_some()
                || matches!(args.algo, Some(Algo::Pofd | Algo::Gail));
            let tuned = presets::tuned_for(env, sparse);
            if let (Some(name), false) = (tuned, quiet) {
                eprintln!(
                    "pofd: no preset named: {env} trains with the `{name}` preset's settings \
                     (flags override them; --preset {NO_PRESET}: the defaults alone)"
                );
            }
            tuned
        }
        (None, _, _) => None,
    };
    let mut config = presets::layered(preset, args.config.as_deref())?;
    if let Some(env) = &args.env {
        config.env = env.clone();
    }
    if let Some(algo) = args.algo {
        config.algo = algo;
    }
    if let Some(o) = args.optimizer {
        config.optimizer = o;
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
    if let Some(b) = args.backend {
        config.backend = b;
    }
    if let Some(k) = args.checkpoint_every {
        config.checkpoint_every = k;
    }
    if let Some(t) = args.learner_threads {
        config.learner_threads = t;
    }
    Ok(config)
}
