//! `pofd bench ...`: benchmark tables (`up`: the distributed run against `pofd train`).

mod up;

use pofd_actor::bench::{BenchParams, BenchRow, bench_env, median};
use pofd_actor::rollout::Rollout;
use pofd_learner::{IterationMetrics, Learner};

#[derive(clap::Subcommand)]
pub enum BenchCommand {
    /// Single-thread env steps/s against a bare mj_step loop on the same model.
    Envs(EnvBenchArgs),
    /// Whole-process training env steps/s of a preset, and the time per env step by part.
    Train(TrainBenchArgs),
    /// Policy inference and PPO minibatch steps, hand-written against burn (flex, ndarray).
    Backends(BackendBenchArgs),
    /// Demo store puts and gets per second and MB/s on loopback.
    Store(StoreBenchArgs),
    /// `pofd up` with 1 and 2 actors against `pofd train`, the physics limit, the transports.
    Up(Box<up::UpBenchArgs>),
}

#[derive(clap::Args)]
pub struct EnvBenchArgs {
    /// Env id to measure (repeat for several); all envs when omitted.
    #[arg(long = "env")]
    envs: Vec<String>,
    /// Env steps per timed run (default: about a second of work per env).
    #[arg(long)]
    steps: Option<usize>,
    /// Timed runs per side; the median is reported.
    #[arg(long, default_value_t = 3)]
    rounds: usize,
    /// Seed of the random actions stepped.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Print JSON lines instead of a table.
    #[arg(long)]
    json: bool,
}

fn print_row(row: &BenchRow, json: bool) {
    if json {
        let line = serde_json::json!({
            "env": row.env,
            "steps": row.steps,
            "resets": row.resets,
            "env_steps_per_s": row.env_steps_per_s,
            "bare_steps_per_s": row.bare_steps_per_s,
            "ratio": row.ratio(),
        });
        println!("{line}");
        return;
    }
    let bare = row
        .bare_steps_per_s
        .map_or_else(|| "-".to_string(), |b| format!("{b:.0}"));
    let ratio = row
        .ratio()
        .map_or_else(|| "-".to_string(), |r| format!("{r:.3}"));
    println!(
        "{:<27} {:>8} {:>7} {:>12.0} {:>12} {:>7}",
        row.env, row.steps, row.resets, row.env_steps_per_s, bare, ratio
    );
}

pub fn run(cmd: &BenchCommand) -> anyhow::Result<()> {
    match cmd {
        BenchCommand::Envs(args) => env_bench(args),
        BenchCommand::Train(args) => train_bench(args),
        BenchCommand::Backends(args) => backend_bench(args),
        BenchCommand::Store(args) => store_bench(args),
        BenchCommand::Up(args) => up::run(args),
    }
}

fn env_bench(args: &EnvBenchArgs) -> anyhow::Result<()> {
    anyhow::ensure!(args.rounds > 0, "--rounds must be at least 1");
    anyhow::ensure!(args.steps != Some(0), "--steps must be at least 1");
    let params = BenchParams {
        envs: args.envs.clone(),
        steps: args.steps,
        rounds: args.rounds,
        seed: args.seed,
    };
    let specs = params.specs()?;
    if !args.json {
        println!(
            "single thread, median of {} rounds; bare = mj_step x frame_skip on the same model, \
             same actions and resets",
            args.rounds
        );
        println!(
            "{:<27} {:>8} {:>7} {:>12} {:>12} {:>7}",
            "env", "steps", "resets", "env steps/s", "bare steps/s", "ratio"
        );
    }
    // Rows are printed as they finish: the whole table takes a while.
    for spec in specs {
        print_row(&bench_env(spec, &params)?, args.json);
    }
    Ok(())
}

/// `pofd bench train`: whole-process training throughput of the in-process trainer per
/// algorithm, in one run, and where the time goes.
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
    let steps = learner.params().config.ppo.rollout_steps;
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
    let sparse = crate::config::sparse_spec(config)?;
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
    let steps = (config.ppo.rollout_steps * config.envs * iterations) as f64;
    Ok(TrainTiming {
        steps_per_s: steps / wall_s,
        rollout_s,
        update_s,
        wall_s,
    })
}

fn train_bench(args: &TrainBenchArgs) -> anyhow::Result<()> {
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
    let batch = base.ppo.rollout_steps * base.envs;
    base.steps = (batch * (args.iterations + 1)) as u64;
    let steps = (batch * args.iterations) as f64;
    let demo = match crate::config::load_demos(&base, None)? {
        Some(d) => d,
        None => random_demo(&base.env)?,
    };
    // The env alone, same env count and steps, random actions.
    let spec = pofd_core::env::spec(&base.env)?;
    let sparse = crate::config::sparse_spec(&base)?;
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

fn backend_bench(args: &BackendBenchArgs) -> anyhow::Result<()> {
    use burn::optim::{AdamConfig, GradientsParams};
    use burn::tensor::{Tensor, TensorData};
    use pofd_core::Backend;
    use pofd_core::policy::{Agent, Decision, PolicyConfig};
    use pofd_learner::adam::Adam;
    use pofd_learner::config::PpoConfig;
    use pofd_learner::ppo;
    use pofd_learner::update::{self, Batch};
    use rand::{Rng, SeedableRng};
    use std::time::Instant;

    anyhow::ensure!(args.reps > 0, "--reps must be at least 1");
    let spec = pofd_core::env::spec(&args.env)?;
    let mut rng = rand_pcg::Pcg64::seed_from_u64(0);
    let agent = Agent::new(spec, 0, &PolicyConfig::default(), &Backend::Flex.device());
    let time_us = |reps: usize, f: &mut dyn FnMut()| -> f64 {
        let times = (0..reps)
            .map(|_| {
                let t = Instant::now();
                f();
                t.elapsed().as_secs_f64() * 1e6
            })
            .collect();
        median(times)
    };
    let observations = |b: usize, rng: &mut rand_pcg::Pcg64| -> Vec<f32> {
        (0..b * spec.obs_dim)
            .map(|_| rng.random_range(-1.0..1.0))
            .collect()
    };
    let batch = |mb: usize, rng: &mut rand_pcg::Pcg64| {
        let n = mb * 4;
        let a = spec.action_dim();
        Batch {
            obs_dim: spec.obs_dim,
            action_dim: a,
            obs: observations(n, rng),
            actions: (0..n * a).map(|_| rng.random_range(-1.0..1.0)).collect(),
            log_probs: vec![-3.0; n],
            advantages: (0..n).map(|_| rng.random_range(-1.0..1.0)).collect(),
            returns: (0..n).map(|_| rng.random_range(-1.0..1.0)).collect(),
            ..Batch::default()
        }
    };
    let cfg = |mb: usize| PpoConfig {
        epochs: 1,
        minibatch: mb,
        ..PpoConfig::default()
    };
    println!(
        "{} network (64x64 tanh policy + value), 1 thread, median of {} reps",
        args.env, args.reps
    );
    println!(
        "{:<12} {:>10} {:>10} {:>10} {:>14} {:>16}",
        "path", "infer b1", "infer b8", "infer b64", "PPO step mb64", "PPO step mb2048"
    );
    let mut rows: Vec<(String, Vec<f64>)> = Vec::new();

    // The hand-written path: what pofd acts and trains with.
    let mut row = Vec::new();
    let mut decision = Decision::default();
    for b in [1usize, 8, 64] {
        let obs = observations(b, &mut rng);
        row.push(time_us(args.reps, &mut || {
            agent.decide(&obs, false, &mut rng.clone(), &mut decision);
            agent.value_into(&obs, &mut decision);
        }));
    }
    for mb in [64usize, 2048] {
        let (batch, cfg) = (batch(mb, &mut rng), cfg(mb));
        let (mut net, mut optim) = (agent.clone(), Adam::default());
        let reps = (args.reps / 20).max(2);
        let per_update = time_us(reps, &mut || {
            ppo::update(&mut net, &mut optim, &batch, &cfg, 3e-4, &mut rng.clone());
        });
        row.push(per_update / 4.0);
    }
    rows.push(("hand-written".into(), row));

    // The same network and loss in burn (autodiff, burn's Adam) on each backend.
    for backend in [Backend::Flex, Backend::Ndarray] {
        let mut row = Vec::new();
        let device = backend.device();
        let net = agent.to_net(&device);
        for b in [1usize, 8, 64] {
            let obs = observations(b, &mut rng);
            row.push(time_us(args.reps, &mut || {
                let x = Tensor::from_data(TensorData::new(obs.clone(), [b, spec.obs_dim]), &device);
                let (out, value) = net.forward(x.clone(), x);
                std::hint::black_box((out.into_data(), value.into_data()));
            }));
        }
        let ad = backend.autodiff_device();
        for mb in [64usize, 2048] {
            let (batch, cfg) = (batch(mb, &mut rng), cfg(mb));
            let idx: Vec<usize> = (0..mb).collect();
            let minibatch = update::gather(&batch, agent.kind, &idx, true, &ad);
            let mut net = Some(agent.to_net(&ad));
            let mut optim = AdamConfig::new().with_epsilon(1e-5).init();
            let reps = (args.reps / 20).max(2);
            row.push(time_us(reps, &mut || {
                let n = net.take().expect("net");
                let loss = ppo::reference_loss(&n, agent.kind, &minibatch, &cfg);
                let grads = GradientsParams::from_grads(loss.backward(), &n);
                net = Some(optim.step(3e-4, n, grads));
            }));
        }
        rows.push((format!("burn {backend}"), row));
    }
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

/// `pofd bench store`: puts and gets per second and MB/s against a demo store on loopback.
#[derive(clap::Args)]
pub struct StoreBenchArgs {
    /// Operations of each kind.
    #[arg(long, default_value_t = 50)]
    reps: usize,
}

fn store_bench(args: &StoreBenchArgs) -> anyhow::Result<()> {
    use pofd_demo_store::client;
    use std::time::Instant;

    anyhow::ensure!(args.reps > 0, "--reps must be at least 1");
    let dir = std::env::temp_dir().join(format!("pofd-bench-store-{}", std::process::id()));
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let reps = args.reps;
    let result = rt.block_on(async {
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await?;
        let url = format!("http://{}", listener.local_addr()?);
        let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
        let data = dir.clone();
        let server = tokio::spawn(async move {
            pofd_demo_store::server::serve(
                listener,
                &data,
                pofd_demo_store::auth::Auth::new(None),
                async {
                    stopped.await.ok();
                },
            )
            .await
        });
        let mut c = client::connect(&url).await?;
        let steps = 1000;
        let demo = |k: usize| pofd_core::demo::Demonstration {
            env_id: "Hopper-v4".into(),
            source: "bench".into(),
            obs_dim: 11,
            action_dim: 3,
            discrete: false,
            obs: (0..steps * 11)
                .map(|i| ((i + k) % 1000) as f32 * 1e-3)
                .collect(),
            actions: vec![0.1; steps * 3],
            rewards: Some(vec![1.0; steps]),
            episode_lengths: vec![steps],
            episode_returns: Some(vec![steps as f64]),
            sparse_returns: None,
        };
        let demo_bytes = pofd_proto::convert::encode_demo(&demo(0)).len() as f64;
        let demos: Vec<_> = (0..reps).map(demo).collect();
        let t = Instant::now();
        let mut ids = Vec::new();
        for d in &demos {
            ids.push(
                client::put_demo(&mut c, d, None)
                    .await?
                    .info
                    .unwrap_or_default()
                    .id,
            );
        }
        let put_demo_s = t.elapsed().as_secs_f64();
        let t = Instant::now();
        for id in &ids {
            client::get_demo(&mut c, id).await?;
        }
        let get_demo_s = t.elapsed().as_secs_f64();
        let ckpt = vec![7u8; 1 << 20];
        let t = Instant::now();
        for v in 0..reps as u64 {
            let info = pofd_proto::v1::CheckpointInfo {
                run_id: "bench".into(),
                version: v,
                env_id: "Hopper-v4".into(),
                ..Default::default()
            };
            let mut payload = ckpt.clone();
            payload[0] = v as u8;
            payload[1] = (v >> 8) as u8;
            client::put_checkpoint(&mut c, info, payload, None).await?;
        }
        let put_ckpt_s = t.elapsed().as_secs_f64();
        let t = Instant::now();
        for v in 0..reps as u64 {
            client::get_checkpoint(&mut c, "bench", Some(v)).await?;
        }
        let get_ckpt_s = t.elapsed().as_secs_f64();
        stop.send(()).ok();
        server.await??;
        Ok::<_, anyhow::Error>([
            ("put demo (1,000-step Hopper)", put_demo_s, demo_bytes),
            ("get demo (1,000-step Hopper)", get_demo_s, demo_bytes),
            ("put checkpoint (1 MiB)", put_ckpt_s, (1 << 20) as f64),
            ("get checkpoint (1 MiB)", get_ckpt_s, (1 << 20) as f64),
        ])
    });
    std::fs::remove_dir_all(&dir).ok();
    let rows = result?;
    println!("demo store on loopback, {reps} operations each, one client, durable commits");
    println!(
        "{:<30} {:>10} {:>10} {:>10}",
        "operation", "ops/s", "MB/s", "ms/op"
    );
    for (name, secs, bytes) in rows {
        println!(
            "{:<30} {:>10.1} {:>10.1} {:>10.2}",
            name,
            reps as f64 / secs,
            reps as f64 * bytes / secs / 1e6,
            1e3 * secs / reps as f64
        );
    }
    Ok(())
}
