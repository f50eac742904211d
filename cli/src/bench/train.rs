//! `pofd bench train` (whole-process training env steps/s of a preset, and the time per env
//! step by part) and `pofd bench backends` (the hand-written policy paths against burn).

use pofd_core::Backend;
use pofd_lab::bench::{env_seconds, random_demo, time_training};
use pofd_learner::config::Algo;
use pofd_learner::presets;

#[derive(clap::Args)]
pub struct TrainBenchArgs {
    /// A preset to measure (its env and hyperparameters); without one, the defaults
    /// (Stable-Baselines3's PPO hyperparameters) on --env.
    #[arg(long)]
    preset: Option<String>,
    /// The env (overrides the preset's).
    #[arg(long)]
    env: Option<String>,
    /// Which trainers to time, in one run: ppo, pofd, gail, and gail-imitation (GAIL with
    /// imitation's discriminator settings: 32x32, 4 steps of 1024 + 1024 pairs).
    #[arg(long, value_enum, default_value = "ppo", value_delimiter = ',')]
    algos: Vec<Trainer>,
    /// Iterations to time (after one untimed warm-up iteration).
    #[arg(long, default_value_t = 5)]
    iterations: usize,
    /// burn's backend.
    #[arg(long, value_enum, default_value = "flex")]
    backend: Backend,
    /// Print JSON lines instead of a table.
    #[arg(long)]
    json: bool,
}

/// A trainer `pofd bench train` times.
#[derive(Clone, Copy, clap::ValueEnum)]
enum Trainer {
    Ppo,
    Pofd,
    Gail,
    /// GAIL with imitation's discriminator settings.
    GailImitation,
}

impl Trainer {
    fn name(self) -> &'static str {
        match self {
            Trainer::Ppo => "ppo",
            Trainer::Pofd => "pofd",
            Trainer::Gail => "gail",
            Trainer::GailImitation => "gail-imitation",
        }
    }
}

/// `pofd bench backends`: policy inference and PPO minibatch steps on flex and ndarray.
#[derive(clap::Args)]
pub struct BackendBenchArgs {
    /// The env whose network shape to use.
    #[arg(long, default_value = "Hopper-v4")]
    env: String,
    /// Repetitions per measurement (median reported).
    #[arg(long, default_value_t = 200)]
    reps: usize,
}

pub fn train_bench(args: &TrainBenchArgs) -> anyhow::Result<()> {
    anyhow::ensure!(args.iterations > 0, "--iterations must be at least 1");
    let mut base = presets::layered(args.preset.as_deref(), None)?;
    if let Some(env) = &args.env {
        base.env = env.clone();
    }
    let name = args.preset.clone().unwrap_or_else(|| "defaults".into());
    base.backend = args.backend;
    let batch = base.rollout.steps * base.envs;
    base.steps = (batch * (args.iterations + 1)) as u64;
    let steps = (batch * args.iterations) as f64;
    let demo = match pofd_lab::demos::load(&base, None)? {
        Some(d) => d,
        None => random_demo(&base.env)?,
    };
    // The env alone, same env count and steps, random actions.
    let env_s = env_seconds(&base, args.iterations)?;
    let per_step = |s: f64| 1e6 * s / steps;
    if !args.json {
        println!(
            "{name} ({}, {} envs, {} backend), {} iterations of {batch} steps; per env step in us:",
            base.env, base.envs, args.backend, args.iterations
        );
        println!(
            "{:<15} {:>12} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8}",
            "trainer", "env steps/s", "vs ppo", "total", "env", "infer", "update", "events"
        );
    }
    let mut ppo_rate = None;
    for &trainer in &args.algos {
        let algo = trainer.name();
        let mut config = base.clone();
        config.algo = match trainer {
            Trainer::Ppo => Algo::Ppo,
            Trainer::Pofd => Algo::Pofd,
            Trainer::Gail | Trainer::GailImitation => Algo::Gail,
        };
        if let Trainer::GailImitation = trainer {
            config.discriminator.hidden = vec![32, 32];
            config.discriminator.steps = 4;
            config.discriminator.minibatch = 2048;
        }
        let uses_demo = config.needs_demos();
        let t = time_training(&config, uses_demo.then_some(&demo), args.iterations)?;
        if config.algo == Algo::Ppo {
            ppo_rate.get_or_insert(t.steps_per_s);
        }
        let ratio = ppo_rate.map(|p| t.steps_per_s / p);
        let row = serde_json::json!({
            "preset": name,
            "trainer": algo,
            "env": base.env,
            "backend": args.backend.to_string(),
            "envs": base.envs,
            "batch": batch,
            "iterations": args.iterations,
            "steps_per_s": t.steps_per_s,
            "ratio_to_ppo": ratio,
            "us_per_step": per_step(t.wall_s),
            "env_us_per_step": per_step(env_s),
            "inference_us_per_step": per_step((t.rollout_s - env_s).max(0.0)),
            "update_us_per_step": per_step(t.update_s),
            "events_us_per_step": per_step(t.events_s),
        });
        if args.json {
            println!("{row}");
        } else {
            println!(
                "{:<15} {:>12.0} {:>8} {:>8.1} {:>8.1} {:>8.1} {:>8.1} {:>8.3}",
                algo,
                t.steps_per_s,
                ratio.map_or_else(|| "-".into(), |r| format!("{r:.3}")),
                per_step(t.wall_s),
                per_step(env_s),
                per_step((t.rollout_s - env_s).max(0.0)),
                per_step(t.update_s),
                per_step(t.events_s)
            );
        }
    }
    if !args.json {
        println!(
            "anchors (tools/anchors/README.md; compare only with peers run in the same sitting): \
             on 2026-12-20's AMD EPYC, Stable-Baselines3 PPO 1,553 and imitation GAIL 1,309 \
             env steps/s (Hopper-v4, 1 thread, same PPO settings)"
        );
    }
    Ok(())
}

pub fn backend_bench(args: &BackendBenchArgs) -> anyhow::Result<()> {
    let rows = pofd_learner::bench::backends(&args.env, args.reps)?;
    println!(
        "{} network (64x64 tanh policy + value), 1 thread, median of {} reps",
        args.env, args.reps
    );
    println!(
        "{:<12} {:>10} {:>10} {:>10} {:>14} {:>16}",
        "path", "infer b1", "infer b8", "infer b64", "PPO step mb64", "PPO step mb2048"
    );
    for (name, r) in &rows {
        println!(
            "{:<12} {:>8.1}us {:>8.1}us {:>8.1}us {:>12.1}us {:>14.1}us",
            name, r[0], r[1], r[2], r[3], r[4]
        );
    }
    for (name, r) in &rows[1..] {
        let x: Vec<f64> = r.iter().zip(&rows[0].1).map(|(b, h)| b / h).collect();
        println!(
            "{:<12} {:>9.2}x {:>9.2}x {:>9.2}x {:>13.2}x {:>15.2}x",
            format!("{}/hand", name.trim_start_matches("burn ")),
            x[0],
            x[1],
            x[2],
            x[3],
            x[4]
        );
    }
    Ok(())
}
