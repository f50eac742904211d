//! `pofd record`: sample whole episodes from a checkpoint's policy and keep those whose dense
//! return lies in a band, as a demonstration file (.npz, the flat layout of docs/NPZ.md).

use std::path::PathBuf;

use pofd_actor::{SparseSpec, VecEnv};
use pofd_core::demo::Demonstration;
use pofd_core::policy::agent::Decision;
use pofd_core::policy::weights::PolicyWeights;
use pofd_learner::checkpoint::Checkpoint;
use rand::SeedableRng;

use crate::config::sparse_spec;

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
}

/// A closed interval of returns.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReturnBand {
    pub low: f64,
    pub high: f64,
}

impl std::str::FromStr for ReturnBand {
    type Err = anyhow::Error;
    fn from_str(s: &str) -> anyhow::Result<ReturnBand> {
        let bad = || anyhow::anyhow!("--return-band `{s}`: expected LO:HI with LO <= HI");
        let (lo, hi) = s.split_once(':').ok_or_else(bad)?;
        let (low, high): (f64, f64) = (
            lo.trim().parse().map_err(|_| bad())?,
            hi.trim().parse().map_err(|_| bad())?,
        );
        if low.partial_cmp(&high).is_none_or(|o| o.is_gt()) {
            return Err(bad());
        }
        Ok(ReturnBand { low, high })
    }
}

/// Episodes of one policy, sampled until `episodes` fall in `band` or `max_tries` ran.
pub struct Recording {
    pub demo: Demonstration,
    /// Dense returns of every sampled episode, kept or not.
    pub sampled: Vec<f64>,
}

pub fn record(
    ckpt: &Checkpoint,
    source: &str,
    episodes: usize,
    band: Option<ReturnBand>,
    max_tries: usize,
    seed: u64,
    deterministic: bool,
) -> anyhow::Result<Recording> {
    let config = &ckpt.meta.config;
    let spec = pofd_core::env::spec(&config.env)?;
    let weights = PolicyWeights::from_bytes(&ckpt.weights)?;
    weights.check_env(spec)?;
    let agent = &weights.agent;
    // The paper's sparse reward rides along, so the demo also carries its sparse return.
    let sparse = sparse_spec(config)?.or_else(|| SparseSpec::paper_default(&config.env));
    let mut venv = VecEnv::new(&config.env, sparse.as_ref(), 1)?;
    venv.reset(seed)?;
    let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
    let (mut normalized, mut decision) = (Vec::new(), Decision::default());
    let mut demo = Demonstration {
        env_id: spec.id.to_string(),
        source: source.to_string(),
        obs_dim: spec.obs_dim,
        action_dim: spec.action_dim(),
        discrete: matches!(spec.action, pofd_core::env::ActionSpec::Discrete { .. }),
        obs: Vec::new(),
        actions: Vec::new(),
        rewards: Some(Vec::new()),
        episode_lengths: Vec::new(),
        episode_returns: Some(Vec::new()),
        sparse_returns: sparse.as_ref().map(|_| Vec::new()),
    };
    let (mut obs, mut actions, mut rewards) = (Vec::new(), Vec::new(), Vec::new());
    let mut sampled = Vec::new();
    while demo.episode_lengths.len() < episodes {
        if sampled.len() >= max_tries {
            let (lo, hi) = sampled
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &r| {
                    (a.min(r), b.max(r))
                });
            anyhow::bail!(
                "only {} of {episodes} episodes had a return in the band after {} tries \
                 (returns seen: {lo:.1} to {hi:.1}); widen --return-band or raise --max-tries",
                demo.episode_lengths.len(),
                sampled.len()
            );
        }
        weights.normalizer.normalize(venv.obs(), &mut normalized);
        agent.decide(&normalized, deterministic, &mut rng, &mut decision);
        obs.extend(venv.obs().iter().map(|&x| x as f32));
        actions.extend(decision.env_actions.iter().map(|&x| x as f32));
        venv.step(&decision.env_actions)?;
        rewards.push(venv.rewards()[0] as f32);
        for ep in venv.take_finished() {
            sampled.push(ep.dense_return);
            let kept = band.is_none_or(|b| (b.low..=b.high).contains(&ep.dense_return));
            if kept && demo.episode_lengths.len() < episodes {
                demo.obs.append(&mut obs);
                demo.actions.append(&mut actions);
                demo.rewards.as_mut().expect("rewards").append(&mut rewards);
                demo.episode_lengths.push(ep.length);
                demo.episode_returns
                    .as_mut()
                    .expect("returns")
                    .push(ep.dense_return);
                if let (Some(s), Some(r)) = (demo.sparse_returns.as_mut(), ep.sparse_return) {
                    s.push(r);
                }
            }
            obs.clear();
            actions.clear();
            rewards.clear();
        }
    }
    demo.validate()?;
    Ok(Recording { demo, sampled })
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
    let r = record(
        &ckpt,
        &source,
        args.episodes,
        band,
        max_tries,
        args.seed,
        args.deterministic,
    )?;
    crate::commands::store::write_atomically(&args.out, &pofd_demo_store::npz::export(&r.demo)?)?;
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
