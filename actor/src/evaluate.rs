//! A policy on fresh episodes: mean and std of the dense return, and of the sparse one when
//! the envs pay one, with every episode's own (`pofd eval`, and `pofd reproduce`'s 500-episode
//! protocol, whose raw data they are).

use pofd_core::policy::agent::Decision;
use pofd_core::policy::weights::PolicyWeights;
use pofd_core::progress::Ticker;
use pofd_core::stats::mean_std;
use rand::SeedableRng;
use serde::{Deserialize, Serialize};

use crate::{Error, SparseSpec, VecEnv};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    pub env: String,
    pub episodes: usize,
    pub mean_return: f64,
    pub std_return: f64,
    pub mean_sparse_return: Option<f64>,
    pub std_sparse_return: Option<f64>,
    pub mean_length: f64,
    /// Every episode's dense return, in the order the episodes ended (a result written before
    /// they were kept has none).
    #[serde(default)]
    pub returns: Vec<f64>,
    /// Every episode's sparse return, when the envs pay one.
    #[serde(default)]
    pub sparse_returns: Vec<f64>,
    /// Every episode's length.
    #[serde(default)]
    pub lengths: Vec<u32>,
}

/// How a policy is evaluated.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EvalOptions {
    /// Episodes to run (the paper's 500).
    pub episodes: usize,
    /// Envs stepped together (each runs its share of the episodes).
    pub envs: usize,
    /// Seed of the episodes and of sampled actions.
    pub seed: u64,
    /// Sample actions instead of taking the most likely one.
    pub stochastic: bool,
    /// A progress line with an ETA on stderr.
    pub progress: bool,
}

impl Default for EvalOptions {
    /// The paper's protocol: 500 episodes of the most likely action, on seeds no training
    /// run uses.
    fn default() -> EvalOptions {
        EvalOptions {
            episodes: 500,
            envs: 8,
            seed: 1_000_000,
            stochastic: false,
            progress: false,
        }
    }
}

/// Runs `weights`' policy on `env` (paying `sparse` too, when given) for `options.episodes`
/// episodes.
pub fn evaluate(
    weights: &PolicyWeights,
    env: &str,
    sparse: Option<&SparseSpec>,
    options: &EvalOptions,
) -> Result<Evaluation, Error> {
    if options.episodes == 0 || options.envs == 0 {
        return Err(Error::Options(
            "--episodes and --envs must be at least 1".into(),
        ));
    }
    let args = options;
    weights.check_env(pofd_core::env::spec(env)?)?;
    let agent = &weights.agent;
    let envs = args.envs.min(args.episodes);
    let mut venv = VecEnv::new(env, sparse, envs)?;
    venv.reset(args.seed)?;
    // Each env runs a fixed share, so short episodes are not over-represented.
    let quota: Vec<usize> = (0..envs)
        .map(|i| args.episodes / envs + usize::from(i < args.episodes % envs))
        .collect();
    let mut done = vec![0usize; envs];
    let (mut dense, mut sparse_returns, mut lengths) = (Vec::new(), Vec::new(), Vec::new());
    let mut rng = rand_pcg::Pcg64::seed_from_u64(args.seed);
    let mut normalized = Vec::new();
    let mut decision = Decision::default();
    let mut ticker = Ticker::new(
        format!("eval {env}"),
        "episodes",
        args.episodes as u64,
        !args.progress,
    );
    while done.iter().zip(&quota).any(|(d, q)| d < q) {
        weights.normalizer.normalize(venv.obs(), &mut normalized);
        agent.decide(&normalized, !args.stochastic, &mut rng, &mut decision);
        venv.step(&decision.env_actions)?;
        for ep in venv.take_finished() {
            if done[ep.env_index] < quota[ep.env_index] {
                done[ep.env_index] += 1;
                dense.push(ep.dense_return);
                lengths.push(ep.length as u32);
                if let Some(s) = ep.sparse_return {
                    sparse_returns.push(s);
                }
                ticker.advance(1);
            }
        }
    }
    let (mean_return, std_return) = mean_std(&dense);
    let sparse_stats = (!sparse_returns.is_empty()).then(|| mean_std(&sparse_returns));
    Ok(Evaluation {
        env: env.to_string(),
        episodes: dense.len(),
        mean_return,
        std_return,
        mean_sparse_return: sparse_stats.map(|s| s.0),
        std_sparse_return: sparse_stats.map(|s| s.1),
        mean_length: mean_std(&lengths.iter().map(|&l| f64::from(l)).collect::<Vec<_>>()).0,
        returns: dense,
        sparse_returns,
        lengths,
    })
}
