//! `pofd bench train` (whole-process training env steps/s of a preset, and the time per env
//! step by part) and `pofd bench backends` (the hand-written policy paths against burn).

use pofd_actor::rollout::Rollout;
use pofd_learner::{IterationMetrics, Learner};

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
    #[arg(long, default_value = "ppo", value_delimiter = ',')]
    algos: Vec<String>,
    /// Iterations to time (after one untimed warm-up iteration).
    #[arg(long, default_value_t = 5)]
    iterations: usize,
    /// flex or ndarray.
    #[arg(long, default_value = "flex")]
    backend: String,
    /// Print JSON lines instead of a table.
    #[arg(long)]
    json: bool,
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

/// 2048 steps of uniformly random actions as a demonstration: its quality does not matter
/// for throughput (imitation's GAIL benchmark uses the same).
fn random_demo(env: &str) -> anyhow::Result<pofd_core::demo::Demonstration> {
    let spec = pofd_core::env::spec(env)?;
    let steps = 2048;
    let mut venv = pofd_actor::VecEnv::new(env, None, 1)?;
    venv.reset(0)?;
    let actions = pofd_actor::bench::random_actions(spec, steps, 1);
    let (mut obs, mut lengths, mut at) = (Vec::new(), Vec::new(), 0);
    for row in actions.chunks_exact(spec.action_dim()) {
        obs.extend(venv.obs().iter().map(|&x| x as f32));
        venv.step(row)?;
        for ep in venv.take_finished() {
            lengths.push(ep.length);
            at += ep.length;
        }
    }
    if at < steps {
        lengths.push(steps - at);
    }
    Ok(pofd_core::demo::Demonstration {
        env_id: spec.id.into(),
        source: "random actions".into(),
        obs_dim: spec.obs_dim,
        action_dim: spec.action_dim(),
        discrete: matches!(spec.action, pofd_core::env::ActionSpec::Discrete { .. }),
        obs,
        actions: actions.iter().map(|&a| a as f32).collect(),
        rewards: None,
        episode_lengths: lengths,
        episode_returns: None,
        sparse_returns: None,
    })
}

/// One trainer's throughput.
struct TrainTiming {
    steps_per_s: f64,
    rollout_s: f64,
    update_s: f64,
    wall_s: f64,
}

/// One iteration of the in-process trainer without its threads: collect a chunk with the
/// current policy, update.
fn iterate(rollout: &mut Rollout, learner: &mut Learner) -> anyhow::Result<IterationMetrics> {
    let steps = learner.params().config.rollout.steps;
    let t0 = std::time::Instant::now();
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

fn time_training(
    config: &pofd_learner::TrainConfig,
    demo: Option<&pofd_core::demo::Demonstration>,
    iterations: usize,
) -> anyhow::Result<TrainTiming> {
    use pofd_actor::VecEnv;
    use std::time::Instant;

    let params = config.clone().check()?;
    let sparse = config.sparse_spec()?;
    let mut rollout = Rollout::new(
        VecEnv::new(&config.env, sparse.as_ref(), config.envs)?,
        0,
        0,
    )?;
    let mut learner = Learner::new(params, demo)?;
    iterate(&mut rollout, &mut learner)?;
    let start = Instant::now();
    let (mut rollout_s, mut update_s) = (0.0, 0.0);
    for _ in 0..iterations {
        let m = iterate(&mut rollout, &mut learner)?;
        rollout_s += m.rollout_s;
        update_s += m.update_s;
    }
    let wall_s = start.elapsed().as_secs_f64();
    let steps = (config.rollout.steps * config.envs * iterations) as f64;
    Ok(TrainTiming {
        steps_per_s: steps / wall_s,
        rollout_s,
        update_s,
        wall_s,
    })
}

pub fn train_bench(args: &TrainBenchArgs) -> anyhow::Result<()> {
    use pofd_actor::VecEnv;
    use pofd_learner::config::Algo;
    use std::time::Instant;

    anyhow::ensure!(args.iterations > 0, "--iterations must be at least 1");
    let text = match &args.preset {
        Some(p) => crate::presets::preset(p)?,
        None => "",
    };
    let mut base = pofd_learner::TrainConfig::from_toml(text)?;
    if let Some(env) = &args.env {
        base.env = env.clone();
    }
    let name = args.preset.clone().unwrap_or_else(|| "defaults".into());
    base.backend = args.backend.parse()?;
    let batch = base.rollout.steps * base.envs;
    base.steps = (batch * (args.iterations + 1)) as u64;
    let steps = (batch * args.iterations) as f64;
    let demo = match crate::config::load_demos(&base, None)? {
        Some(d) => d,
        None => random_demo(&base.env)?,
    };
    // The env alone, same env count and steps, random actions.
    let spec = pofd_core::env::spec(&base.env)?;
    let sparse = base.sparse_spec()?;
    let mut venv = VecEnv::new(&base.env, sparse.as_ref(), base.envs)?;
    venv.reset(0)?;
    let actions = pofd_actor::bench::random_actions(spec, batch, 0);
    let a = spec.action_dim() * base.envs;
    let t0 = Instant::now();
    for _ in 0..args.iterations {
        for row in actions.chunks_exact(a) {
            venv.step(row)?;
        }
    }
    let env_s = t0.elapsed().as_secs_f64();
    let per_step = |s: f64| 1e6 * s / steps;
    if !args.json {
        println!(
            "{name} ({}, {} envs, {} backend), {} iterations of {batch} steps; per env step in us:",
            base.env, base.envs, args.backend, args.iterations
        );
        println!(
            "{:<15} {:>12} {:>8} {:>8} {:>8} {:>8} {:>8}",
            "trainer", "env steps/s", "vs ppo", "total", "env", "infer", "update"
        );
    }
    let mut ppo_rate = None;
    for algo in &args.algos {
        let mut config = base.clone();
        let imitation_like = algo == "gail-imitation";
        config.algo = if imitation_like {
            Algo::Gail
        } else {
            algo.parse::<Algo>()
                .map_err(|e| anyhow::anyhow!("--algos: {e}, gail-imitation"))?
        };
        if imitation_like {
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
            "backend": args.backend,
            "envs": base.envs,
            "batch": batch,
            "iterations": args.iterations,
            "steps_per_s": t.steps_per_s,
            "ratio_to_ppo": ratio,
            "us_per_step": per_step(t.wall_s),
            "env_us_per_step": per_step(env_s),
            "inference_us_per_step": per_step((t.rollout_s - env_s).max(0.0)),
            "update_us_per_step": per_step(t.update_s),
        });
        if args.json {
            println!("{row}");
        } else {
            println!(
                "{:<15} {:>12.0} {:>8} {:>8.1} {:>8.1} {:>8.1} {:>8.1}",
                algo,
                t.steps_per_s,
                ratio.map_or_else(|| "-".into(), |r| format!("{r:.3}")),
                per_step(t.wall_s),
                per_step(env_s),
                per_step((t.rollout_s - env_s).max(0.0)),
                per_step(t.update_s)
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
