//! `pofd train`: the in-process trainer. Rollouts in a `VecEnv`, chunks handed in memory to
//! the learner, metrics per iteration in DIR/metrics.jsonl, checkpoints in DIR.

use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use pofd_actor::rollout::Rollout;
use pofd_actor::{SparseSpec, VecEnv};
use pofd_core::Backend;
use pofd_learner::config::Algo;
use pofd_learner::{IterationMetrics, Learner, TrainConfig};

use crate::presets;

#[derive(clap::Args)]
pub struct TrainArgs {
    /// A preset embedded in the binary (cartpole, hopper).
    #[arg(long)]
    preset: Option<String>,
    /// A TOML config file (same keys as the presets); applied after the preset.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Environment id.
    #[arg(long)]
    env: Option<String>,
    /// Algorithm: ppo.
    #[arg(long)]
    algo: Option<String>,
    /// Train on a sparse reward: goal | survival:STEPS[:every] | progress:UNIT |
    /// threshold:OBS_INDEX:VALUE | reach:EPS:HOLD_STEPS.
    #[arg(long)]
    sparse: Option<String>,
    /// Total env steps.
    #[arg(long)]
    steps: Option<u64>,
    #[arg(long)]
    seed: Option<u64>,
    /// Envs stepped together.
    #[arg(long)]
    envs: Option<usize>,
    /// flex (default) or ndarray.
    #[arg(long)]
    backend: Option<String>,
    /// Checkpoint every K iterations besides the final one.
    #[arg(long)]
    checkpoint_every: Option<usize>,
    /// Output directory (metrics.jsonl, final.ckpt, config.toml).
    #[arg(long)]
    out: PathBuf,
    /// No progress line.
    #[arg(long)]
    quiet: bool,
}

/// Defaults, then the preset, then the config file, then the flags.
pub fn resolve_config(args: &TrainArgs) -> anyhow::Result<TrainConfig> {
    let mut text = String::new();
    if let Some(name) = &args.preset {
        text = presets::preset(name)?.to_string();
    }
    let mut config = TrainConfig::from_toml(&text).context("preset")?;
    if let Some(path) = &args.config {
        let user = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read config {}", path.display()))?;
        // The file overrides the preset key by key: merge the two TOML tables.
        let mut base: toml::Table = toml::from_str(&text)?;
        let over: toml::Table =
            toml::from_str(&user).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        merge(&mut base, over);
        config = TrainConfig::from_toml(&toml::to_string(&base)?)
            .with_context(|| format!("config {}", path.display()))?;
    }
    if let Some(env) = &args.env {
        config.env = env.clone();
    }
    if let Some(algo) = &args.algo {
        config.algo = match algo.as_str() {
            "ppo" => Algo::Ppo,
            other => anyhow::bail!("unknown --algo `{other}`; valid: ppo"),
        };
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
    if let Some(b) = &args.backend {
        config.backend = b.parse::<Backend>()?;
    }
    if let Some(k) = args.checkpoint_every {
        config.checkpoint_every = k;
    }
    Ok(config)
}

fn merge(base: &mut toml::Table, over: toml::Table) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

/// The sparse spec of a config, checked against its env.
pub fn sparse_spec(config: &TrainConfig) -> anyhow::Result<Option<SparseSpec>> {
    let Some(s) = &config.sparse else {
        return Ok(None);
    };
    let spec: SparseSpec = s.parse()?;
    spec.check(pofd_core::env::spec(&config.env)?)?;
    Ok(Some(spec))
}

fn fmt_opt(x: Option<f64>) -> String {
    x.map_or_else(|| "-".into(), |v| format!("{v:.1}"))
}

pub fn run(args: &TrainArgs) -> anyhow::Result<()> {
    let config = resolve_config(args)?;
    let sparse = sparse_spec(&config)?;
    let params = config.clone().check()?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    std::fs::write(args.out.join("config.toml"), toml::to_string(&config)?)?;
    let venv = VecEnv::new(&config.env, sparse.as_ref(), config.envs)?;
    let mut rollout = Rollout::new(venv, config.seed, 0)?;
    let mut learner = Learner::new(params);
    let mut metrics = std::fs::File::create(args.out.join("metrics.jsonl"))?;
    let tty = std::io::stderr().is_terminal() && !args.quiet;
    let total = config.steps;
    let started = Instant::now();
    while !learner.is_done() {
        let m = iterate(&mut rollout, &mut learner)?;
        writeln!(metrics, "{}", serde_json::to_string(&m)?)?;
        let overall = m.env_steps as f64 / started.elapsed().as_secs_f64();
        let line = format!(
            "[{:>5.1}%] {}/{} steps  {:.0} steps/s  return {}  sparse {}",
            100.0 * m.env_steps as f64 / total as f64,
            m.env_steps,
            total,
            overall,
            fmt_opt(m.mean_return),
            fmt_opt(m.mean_sparse_return)
        );
        if tty {
            eprint!("\r{line}   ");
        } else if !args.quiet && (m.iteration % 10 == 0 || learner.is_done()) {
            eprintln!("{line}");
        }
        if config.checkpoint_every > 0 && m.iteration % config.checkpoint_every == 0 {
            save(
                &learner,
                &args.out.join(format!("iter-{:06}.ckpt", m.iteration)),
            )?;
        }
    }
    if tty {
        eprintln!();
    }
    let final_path = args.out.join("final.ckpt");
    save(&learner, &final_path)?;
    if !args.quiet {
        eprintln!(
            "trained {} env steps in {:.1} s; checkpoint {}",
            learner.env_steps(),
            started.elapsed().as_secs_f64(),
            final_path.display()
        );
    }
    Ok(())
}

/// One iteration of the in-process trainer: collect a chunk with the current policy, update.
pub fn iterate(rollout: &mut Rollout, learner: &mut Learner) -> anyhow::Result<IterationMetrics> {
    let steps = learner.params().config.ppo.rollout_steps;
    let t0 = Instant::now();
    let chunk = rollout.collect(
        learner.policy(),
        learner.normalizer(),
        learner.version(),
        steps,
    )?;
    let rollout_s = t0.elapsed().as_secs_f64();
    let mut m = learner.update(&[chunk])?;
    m.rollout_s = rollout_s;
    m.steps_per_s = learner.params().batch as f64 / (rollout_s + m.update_s);
    Ok(m)
}

fn save(learner: &Learner, path: &Path) -> anyhow::Result<()> {
    learner.checkpoint()?.save(path)?;
    Ok(())
}
