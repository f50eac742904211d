//! `pofd bench ...`: benchmark tables (`up`: the distributed run against `pofd train`).

mod learner;
mod train;
mod up;

use pofd_actor::bench::{BenchParams, BenchRow, bench_env};

#[derive(clap::Subcommand)]
pub enum BenchCommand {
    /// Single-thread env steps/s against a bare mj_step loop on the same model.
    Envs(EnvBenchArgs),
    /// Whole-process training env steps/s of a preset, and the time per env step by part.
    Train(train::TrainBenchArgs),
    /// Env steps/s the learner can absorb per preset and thread count, fed recorded chunks
    /// as fast as it takes them, and the actor count at which it saturates.
    Learner(learner::LearnerBenchArgs),
    /// Policy inference and PPO minibatch steps, hand-written against burn (flex, ndarray).
    Backends(train::BackendBenchArgs),
    /// Demo store puts and gets per second and MB/s on loopback.
    Store(StoreBenchArgs),
    /// `pofd up` with 1 and 2 actors against `pofd train`, the physics limit, the transports.
    Up(Box<up::UpBenchArgs>),
    /// One chunk's round trip over each transport (shared memory, in-process, gRPC, gRPC
    /// with mutual TLS), interleaved over rounds.
    Transport(up::TransportBenchArgs),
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

fn print_row(row: &BenchRow, library: &str, json: bool) {
    if json {
        let line = serde_json::json!({
            "mujoco": library,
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
        BenchCommand::Train(args) => train::train_bench(args),
        BenchCommand::Learner(args) => learner::learner_bench(args),
        BenchCommand::Backends(args) => train::backend_bench(args),
        BenchCommand::Store(args) => store_bench(args),
        BenchCommand::Up(args) => up::run(args),
        BenchCommand::Transport(args) => up::transport_bench(args),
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
    let library = pofd_actor::mujoco::library();
    if !args.json {
        println!("{library}");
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
        print_row(&bench_env(spec, &params)?, &library, args.json);
    }
    Ok(())
}

/// `pofd bench train`: whole-process training throughput of the in-process trainer per
/// algorithm, in one run, and where the time goes.
/// `pofd bench store`: puts and gets per second and MB/s against a demo store on loopback.
#[derive(clap::Args)]
pub struct StoreBenchArgs {
    /// Operations of each kind.
    #[arg(long, default_value_t = 50)]
    reps: usize,
}

fn store_bench(args: &StoreBenchArgs) -> anyhow::Result<()> {
    anyhow::ensure!(args.reps > 0, "--reps must be at least 1");
    let dir = std::env::temp_dir().join(format!("pofd-bench-store-{}", std::process::id()));
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let reps = args.reps;
    let result = rt.block_on(pofd_demo_store::bench::measure(&dir, reps));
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
