//! `pofd bench train` (whole-process training env steps/s of a preset, and the time per env
//! step by part) and `pofd bench backends` (the hand-written policy paths against burn).

use pofd_core::Backend;
use pofd_core::stats::{median, median_range};
use pofd_lab::bench::{TimedTrainer, TrainTiming, env_seconds, random_demo};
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
    /// Which trainers to time, in one run: ppo, pofd, gail, gail-imitation (GAIL with
    /// imitation's discriminator settings: 32x32, 4 steps of 1024 + 1024 pairs), sac (no
    /// demonstration), rlpd (at its defaults) and rlpd-published (RLPD's published 10
    /// critics and G = 20). The off-policy rows learn from their first iteration on.
    #[arg(long, value_enum, default_value = "ppo", value_delimiter = ',')]
    algos: Vec<Trainer>,
    /// Iterations each row times per round (after one untimed warm-up iteration).
    #[arg(long, default_value_t = 5)]
    iterations: usize,
    /// Rounds: each times every row once, in turn; medians and spreads are over rounds.
    #[arg(long, default_value_t = 3)]
    rounds: usize,
    /// burn's backend.
    #[arg(long, value_enum, default_value = "flex")]
    backend: Backend,
    /// Print JSON lines instead of a table.
    #[arg(long)]
    json: bool,
    /// No progress line: only the table (or the JSON) and errors.
    #[arg(long)]
    quiet: bool,
}

/// A trainer `pofd bench train` times.
#[derive(Clone, Copy, clap::ValueEnum)]
enum Trainer {
    Ppo,
    Pofd,
    Gail,
    /// GAIL with imitation's discriminator settings.
    GailImitation,
    Sac,
    Rlpd,
    /// RLPD with its paper's ensemble of 10 critics and G = 20.
    RlpdPublished,
}

impl Trainer {
    fn name(self) -> &'static str {
        match self {
            Trainer::Ppo => "ppo",
            Trainer::Pofd => "pofd",
            Trainer::Gail => "gail",
            Trainer::GailImitation => "gail-imitation",
            Trainer::Sac => "sac",
            Trainer::Rlpd => "rlpd",
            Trainer::RlpdPublished => "rlpd-published",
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
    /// Rounds of the DDPGfD step's paths, interleaved (continuous-action envs).
    #[arg(long, default_value_t = 3)]
    rounds: usize,
}

pub fn train_bench(args: &TrainBenchArgs) -> anyhow::Result<()> {
    anyhow::ensure!(args.iterations > 0, "--iterations must be at least 1");
    anyhow::ensure!(args.rounds > 0, "--rounds must be at least 1");
    let mut base = presets::layered(args.preset.as_deref(), None)?;
    if let Some(env) = &args.env {
        base.env = env.clone();
    }
    let name = args.preset.clone().unwrap_or_else(|| "defaults".into());
    base.backend = args.backend;
    let batch = base.rollout.steps * base.envs;
    base.steps = (batch * (1 + args.rounds * args.iterations)) as u64;
    let steps = (batch * args.iterations) as f64;
    let demo = match pofd_lab::demos::load(&base, None)? {
        Some(d) => d,
        None => random_demo(&base.env)?,
    };
    let mut trainers = Vec::new();
    for &trainer in &args.algos {
        let mut config = base.clone();
        config.algo = match trainer {
            Trainer::Ppo => Algo::Ppo,
            Trainer::Pofd => Algo::Pofd,
            Trainer::Gail | Trainer::GailImitation => Algo::Gail,
            Trainer::Sac => Algo::Sac,
            Trainer::Rlpd | Trainer::RlpdPublished => Algo::Rlpd,
        };
        // Off-policy rows time their updates from the first iteration on.
        config.sac.learning_starts = config.sac.minibatch;
        match trainer {
            Trainer::Sac => config.demos = None,
            Trainer::RlpdPublished => {
                config.rlpd.critics = 10;
                config.rlpd.target_subset = 2;
                config.rlpd.updates_per_step = 20.0;
            }
            _ => {}
        }
        if let Trainer::GailImitation = trainer {
            config.discriminator.hidden = vec![32, 32];
            config.discriminator.steps = 4;
            config.discriminator.minibatch = 2048;
        }
        let demo = config.needs_demos().then_some(&demo);
        trainers.push((trainer, TimedTrainer::new(&config, demo)?));
    }
    // Rounds of every row in turn, the env alone (same env count and steps, random actions)
    // among them, so a busy moment of the machine lands on all rows of a round alike.
    let mut env_s = Vec::new();
    let mut timings: Vec<Vec<TrainTiming>> = vec![Vec::new(); trainers.len()];
    let rows = (args.rounds * (1 + trainers.len())) as u64;
    let mut ticker =
        pofd_core::progress::Ticker::new("bench train", "rows timed", rows, args.quiet);
    for _ in 0..args.rounds {
        env_s.push(env_seconds(&base, args.iterations)?);
        ticker.advance(1);
        for ((_, trainer), times) in trainers.iter_mut().zip(&mut timings) {
            times.push(trainer.time(args.iterations)?);
            ticker.advance(1);
        }
    }
    drop(ticker);
    let per_step = |s: f64| 1e6 * s / steps;
    let env_us = per_step(median(env_s));
    // Each round's rate over the same round's ppo rate (the first ppo row).
    let ppo = args.algos.iter().position(|t| matches!(t, Trainer::Ppo));
    if !args.json {
        println!(
            "{name} ({}, {} envs, {} backend), {} rounds of {} iterations of {batch} steps, \
             rows interleaved; medians (lowest-highest); per env step in us:",
            base.env, base.envs, args.backend, args.rounds, args.iterations
        );
        println!(
            "{:<15} {:>20} {:>20} {:>8} {:>8} {:>8} {:>8} {:>8}",
            "trainer", "env steps/s", "vs ppo", "total", "env", "infer", "update", "events"
        );
    }
    let mut unsteady = Vec::new();
    for ((trainer, _), times) in trainers.iter().zip(&timings) {
        let rates: Vec<f64> = times.iter().map(|t| t.steps_per_s).collect();
        let (rate, rate_lo, rate_hi) = median_range(&rates);
        let ratio = ppo.map(|p| {
            let r: Vec<f64> = times
                .iter()
                .zip(&timings[p])
                .map(|(t, b)| t.steps_per_s / b.steps_per_s)
                .collect();
            median_range(&r)
        });
        if let Some((r, lo, hi)) = ratio
            && (hi - lo) > 0.05 * r
        {
            unsteady.push(trainer.name());
        }
        let part = |f: fn(&TrainTiming) -> f64| per_step(median(times.iter().map(f).collect()));
        let (total, update, events) = (
            part(|t| t.wall_s),
            part(|t| t.update_s),
            part(|t| t.events_s),
        );
        let infer = (part(|t| t.rollout_s) - env_us).max(0.0);
        if args.json {
            let row = serde_json::json!({
                "preset": name, "trainer": trainer.name(), "env": base.env,
                "backend": args.backend.to_string(), "envs": base.envs, "batch": batch,
                "iterations": args.iterations, "rounds": args.rounds,
                "steps_per_s": rate, "steps_per_s_min": rate_lo, "steps_per_s_max": rate_hi,
                "ratio_to_ppo": ratio.map(|r| r.0), "ratio_to_ppo_min": ratio.map(|r| r.1),
                "ratio_to_ppo_max": ratio.map(|r| r.2), "us_per_step": total,
                "env_us_per_step": env_us, "inference_us_per_step": infer,
                "update_us_per_step": update, "events_us_per_step": events,
            });
            println!("{row}");
        } else {
            println!(
                "{:<15} {:>20} {:>20} {total:>8.1} {env_us:>8.1} {infer:>8.1} {update:>8.1} \
                 {events:>8.3}",
                trainer.name(),
                format!("{rate:.0} ({rate_lo:.0}-{rate_hi:.0})"),
                ratio.map_or_else(
                    || "-".into(),
                    |(r, lo, hi)| format!("{r:.3} ({lo:.3}-{hi:.3})")
                ),
            );
        }
    }
    if !args.json {
        if !unsteady.is_empty() {
            println!(
                "the ratio of {} to ppo moved more than 5% between rounds: the machine was \
                 busy; trust it only with more --rounds",
                unsteady.join(", ")
            );
        }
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
        "{} networks (64x64 tanh policy + value; D 100x100, gradient penalty 0.1), 1 thread, median of {} reps",
        args.env, args.reps
    );
    println!(
        "{:<12} {:>10} {:>10} {:>10} {:>14} {:>16} {:>14}",
        "path",
        "infer b1",
        "infer b8",
        "infer b64",
        "PPO step mb64",
        "PPO step mb2048",
        "D step mb256"
    );
    for (name, r) in &rows {
        println!(
            "{:<12} {:>8.1}us {:>8.1}us {:>8.1}us {:>12.1}us {:>14.1}us {:>12.1}us",
            name, r[0], r[1], r[2], r[3], r[4], r[5]
        );
    }
    for (name, r) in &rows[1..] {
        let x: Vec<f64> = r.iter().zip(&rows[0].1).map(|(b, h)| b / h).collect();
        println!(
            "{:<12} {:>9.2}x {:>9.2}x {:>9.2}x {:>13.2}x {:>15.2}x {:>13.2}x",
            format!("{}/hand", name.trim_start_matches("burn ")),
            x[0],
            x[1],
            x[2],
            x[3],
            x[4],
            x[5]
        );
    }
    if pofd_core::env::spec(&args.env)?
        .action_space()
        .is_discrete()
    {
        return Ok(());
    }
    // DDPGfD's step: the critic and the actor through it, 256 transitions (its default
    // minibatch), at the width of the presets' networks and at SB3's 256x256.
    let reps = (args.reps / 4).max(1);
    println!(
        "\n{} DDPGfD gradient step (critic + actor + targets, minibatch 256), 1 thread; \
         {} rounds of {reps} steps per path, interleaved; medians of the rounds' medians \
         (lowest-highest)",
        args.env, args.rounds
    );
    println!(
        "{:<12} {:>26} {:>26}",
        "path", "64x64 us (x hand)", "256x256 us (x hand)"
    );
    let narrow = pofd_learner::bench::ddpg_steps(&args.env, &[64, 64], 256, reps, args.rounds)?;
    let wide = pofd_learner::bench::ddpg_steps(&args.env, &[256, 256], 256, reps, args.rounds)?;
    let cell = |rows: &[(String, Vec<f64>)], i: usize| {
        let (us, lo, hi) = median_range(&rows[i].1);
        let ratios: Vec<f64> = rows[i]
            .1
            .iter()
            .zip(&rows[0].1)
            .map(|(t, h)| t / h)
            .collect();
        let (x, _, _) = median_range(&ratios);
        format!("{us:.0} ({lo:.0}-{hi:.0}) x{x:.2}")
    };
    for (i, (name, _)) in narrow.iter().enumerate() {
        println!("{name:<12} {:>26} {:>26}", cell(&narrow, i), cell(&wide, i));
    }
    // RLPD's critic ensemble: the default (4 critics on the presets' 64x64) and the published
    // setting's ensemble (10 critics, 256x256), minibatch 256.
    println!(
        "\n{} RLPD critic ensemble step (every LayerNorm critic one step towards the same \
         targets, Adam, soft targets; minibatch 256), 1 thread; {} rounds of {reps} steps per \
         path, interleaved; medians of the rounds' medians (lowest-highest)",
        args.env, args.rounds
    );
    println!(
        "{:<12} {:>26} {:>26}",
        "path", "4 x 64x64 us (x hand)", "10 x 256x256 us (x hand)"
    );
    let ensemble = |critics: usize, hidden: &[usize]| {
        pofd_learner::bench::critic_ensemble_steps(
            &args.env,
            hidden,
            critics,
            256,
            reps,
            args.rounds,
        )
    };
    let default = ensemble(4, &[64, 64])?;
    let published = ensemble(10, &[256, 256])?;
    for (i, (name, _)) in default.iter().enumerate() {
        println!(
            "{name:<12} {:>26} {:>26}",
            cell(&default, i),
            cell(&published, i)
        );
    }
    Ok(())
}
