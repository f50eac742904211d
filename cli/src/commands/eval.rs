//! `pofd eval`: a checkpoint's policy on fresh episodes; mean and std of the dense return
//! (and of the sparse one when the run had a sparse reward).

use std::path::PathBuf;

use pofd_actor::VecEnv;
use pofd_core::policy::agent::Decision;
use pofd_core::policy::weights::PolicyWeights;
use pofd_learner::checkpoint::Checkpoint;
use rand::SeedableRng;

use crate::config::sparse_spec;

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
}

impl EvalArgs {
    /// The defaults of `pofd eval --checkpoint F --episodes N`.
    pub fn of(checkpoint: PathBuf, episodes: usize) -> EvalArgs {
        EvalArgs {
            checkpoint,
            episodes,
            envs: 8,
            seed: 1_000_000,
            stochastic: false,
            json: true,
        }
    }
}

#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Evaluation {
    pub env: String,
    pub episodes: usize,
    pub mean_return: f64,
    pub std_return: f64,
    pub mean_sparse_return: Option<f64>,
    pub std_sparse_return: Option<f64>,
    pub mean_length: f64,
}

/// Mean and (population) standard deviation.
pub fn mean_std(v: &[f64]) -> (f64, f64) {
    let m = v.iter().sum::<f64>() / v.len() as f64;
    let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64;
    (m, var.sqrt())
}

pub fn evaluate(ckpt: &Checkpoint, args: &EvalArgs) -> anyhow::Result<Evaluation> {
    anyhow::ensure!(args.episodes > 0, "--episodes must be at least 1");
    anyhow::ensure!(args.envs > 0, "--envs must be at least 1");
    let config = &ckpt.meta.config;
    let spec = pofd_core::env::spec(&config.env)?;
    let weights = PolicyWeights::from_bytes(&ckpt.weights)?;
    weights.check_env(spec)?;
    let agent = &weights.agent;
    let sparse = sparse_spec(config)?;
    let envs = args.envs.min(args.episodes);
    let mut venv = VecEnv::new(&config.env, sparse.as_ref(), envs)?;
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
    while done.iter().zip(&quota).any(|(d, q)| d < q) {
        weights.normalizer.normalize(venv.obs(), &mut normalized);
        agent.decide(&normalized, !args.stochastic, &mut rng, &mut decision);
        venv.step(&decision.env_actions)?;
        for ep in venv.take_finished() {
            if done[ep.env_index] < quota[ep.env_index] {
                done[ep.env_index] += 1;
                dense.push(ep.dense_return);
                lengths.push(ep.length as f64);
                if let Some(s) = ep.sparse_return {
                    sparse_returns.push(s);
                }
            }
        }
    }
    let (mean_return, std_return) = mean_std(&dense);
    let sparse_stats = (!sparse_returns.is_empty()).then(|| mean_std(&sparse_returns));
    Ok(Evaluation {
        env: config.env.clone(),
        episodes: dense.len(),
        mean_return,
        std_return,
        mean_sparse_return: sparse_stats.map(|s| s.0),
        std_sparse_return: sparse_stats.map(|s| s.1),
        mean_length: mean_std(&lengths).0,
    })
}

pub fn run(args: &EvalArgs) -> anyhow::Result<()> {
    let ckpt = Checkpoint::load(&args.checkpoint)?;
    let e = evaluate(&ckpt, args)?;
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
