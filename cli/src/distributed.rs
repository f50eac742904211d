//! The distributed run on one host: `pofd learner` and `pofd actor` processes talking over
//! iceoryx2 shared memory, and `pofd up`, which starts and supervises them.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::Context;
use pofd_actor::VecEnv;
use pofd_actor::rollout::Rollout;
use pofd_actor::runner::{self, ActorOptions};
use pofd_core::demo::Demonstration;
use pofd_core::wire::{self, ChunkHeader};
use pofd_learner::checkpoint::Checkpoint;
use pofd_learner::policy_service::{LivePolicy, PolicyEndpoint, PolicyServer, Snapshot};
use pofd_learner::runner::{Gatherer, Hooks};
use pofd_learner::{Learner, TrainConfig};
use pofd_proto::auth::{Auth, read_token_file};
use pofd_transport::mix::{FanoutTx, MergedRx};
use pofd_transport::{ChunkTx, WeightsRx, grpc, shm};

use crate::best::Best;
use crate::store_link::{STORE_PREFIX, StoreLink};
use crate::train::{
    ConfigArgs, Progress, load_demos, resolve_config, sparse_spec, truncate_metrics,
};

/// Set by SIGINT or SIGTERM, or when the process that started this one is gone (so a
/// killed supervisor never leaves orphans behind).
fn shutdown_flag(supervised: bool) -> Arc<AtomicBool> {
    let flag = Arc::new(AtomicBool::new(false));
    let f = flag.clone();
    std::thread::spawn(move || {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .expect("signal runtime");
        rt.block_on(crate::signals::interrupted());
        f.store(true, Ordering::Relaxed);
    });
    if supervised {
        let parent = std::os::unix::process::parent_id();
        let f = flag.clone();
        std::thread::spawn(move || {
            while std::os::unix::process::parent_id() == parent {
                std::thread::sleep(Duration::from_millis(200));
            }
            f.store(true, Ordering::Relaxed);
        });
    }
    flag
}

#[derive(clap::Args, Clone)]
pub struct LearnerArgs {
    #[command(flatten)]
    config: ConfigArgs,
    /// The run id: names the shared-memory services and the run's checkpoints.
    #[arg(long)]
    run: String,
    /// The run directory (metrics.jsonl, latest.ckpt, final.ckpt).
    #[arg(long)]
    out: PathBuf,
    /// The demo store: demonstrations named `store:ID` come from it, checkpoints go to it,
    /// and a restarted learner resumes from the run's newest one there (without a store:
    /// from DIR/latest.ckpt).
    #[arg(long)]
    store: Option<String>,
    /// Bearer token file for the demo store's writes (checkpoints), when it requires one.
    #[arg(long)]
    store_token_file: Option<PathBuf>,
    /// Address of the PolicyService (port 0 picks one; the address is written to
    /// DIR/policy.addr).
    #[arg(long, default_value = "127.0.0.1:50052")]
    listen: SocketAddr,
    /// Oldest policy version a chunk may have acted with, behind the current one.
    #[arg(long, default_value_t = 1)]
    max_lag: u64,
    /// Bearer token file that gRPC actors must present (shared-memory actors, on this host,
    /// need none).
    #[arg(long)]
    actor_token_file: Option<PathBuf>,
    /// No progress lines: only errors.
    #[arg(long)]
    quiet: bool,
    /// Started by `pofd up`: exit when it is gone.
    #[arg(long, hide = true)]
    supervised: bool,
}

/// The demonstrations of a config, from the store when it names one there.
fn learner_demos(
    config: &TrainConfig,
    store: Option<&mut StoreLink>,
) -> anyhow::Result<Option<Demonstration>> {
    let Some(id) = config
        .demos
        .as_deref()
        .and_then(|d| d.strip_prefix(STORE_PREFIX))
    else {
        return load_demos(config);
    };
    let store = store.ok_or_else(|| {
        anyhow::anyhow!("demos = `{STORE_PREFIX}{id}` needs a demo store: pass --store URL")
    })?;
    let demo = store.demo(id)?;
    anyhow::ensure!(
        demo.env_id == config.env,
        "demonstration `{id}` is of {}, the run trains {}",
        demo.env_id,
        config.env
    );
    Ok(Some(demo))
}

/// Writes the local latest checkpoint and, with a store, uploads it.
fn checkpoint(
    learner: &Learner,
    path: &std::path::Path,
    store: Option<&mut StoreLink>,
    run: &str,
) -> anyhow::Result<Checkpoint> {
    let ckpt = learner.checkpoint()?;
    ckpt.save(path)?;
    if let Some(store) = store {
        store.put_checkpoint(run, &ckpt)?;
    }
    Ok(ckpt)
}

/// In a run directory, the id of the run whose checkpoints and metrics it holds: written by
/// its first learner, so a learner of another run id does not carry them on under its name.
const RUN_ID_FILE: &str = "run-id";

/// The run `dir` belongs to (none before a learner has trained there).
fn run_of(dir: &Path) -> anyhow::Result<Option<String>> {
    let file = dir.join(RUN_ID_FILE);
    match std::fs::read_to_string(&file) {
        Ok(id) => Ok(Some(id.trim().to_string())),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(e).with_context(|| format!("cannot read {}", file.display())),
    }
}

/// Refuses `dir` for `run` when it is another run's directory.
fn check_run_dir(dir: &Path, run: &str) -> anyhow::Result<()> {
    match run_of(dir)? {
        Some(owner) if owner != run => anyhow::bail!(
            "{} is the directory of run {owner} (its checkpoints and metrics): give --run \
             {owner} to carry that run on, or another --out for run {run}",
            dir.display()
        ),
        _ => Ok(()),
    }
}

pub fn learner(args: &LearnerArgs) -> anyhow::Result<()> {
    let mut config = resolve_config(&args.config)?;
    if config.checkpoint_every == 0 {
        config.checkpoint_every = 10;
    }
    pofd_transport::check_run_id(&args.run)?;
    let stop = shutdown_flag(args.supervised);
    let store_token = args
        .store_token_file
        .as_deref()
        .map(read_token_file)
        .transpose()?;
    let mut store = match &args.store {
        Some(url) => Some(StoreLink::connect(url)?.with_token(store_token)),
        None => None,
    };
    let demos = learner_demos(&config, store.as_mut())?;
    let params = config.clone().check()?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    check_run_dir(&args.out, &args.run)?;
    let latest = args.out.join("latest.ckpt");
    let resume_from = match store.as_mut() {
        Some(s) => s.newest_checkpoint(&args.run)?,
        None => None,
    };
    let resume_from = match resume_from {
        Some(c) => Some(c),
        None if latest.exists() => Some(Checkpoint::load(&latest)?),
        None => None,
    };
    // Checked before anything is written: a refused learner leaves the run as it was.
    if let Some(ckpt) = &resume_from
        && let Some(difference) = ckpt.meta.differs_beyond_budget(&config, demos.as_ref())
    {
        anyhow::bail!(
            "run {} (iteration {}) was trained with {difference} than this learner's; a \
             resumed run may change only --steps and --checkpoint-every: give another --run \
             and --out to start a new one",
            args.run,
            ckpt.meta.iteration
        );
    }
    std::fs::write(args.out.join(RUN_ID_FILE), &args.run)?;
    std::fs::write(args.out.join("config.toml"), toml::to_string(&config)?)?;
    let mut learner = match &resume_from {
        Some(ckpt) => {
            let l = Learner::resume(params, ckpt, demos.as_ref())?;
            truncate_metrics(&args.out.join("metrics.jsonl"), l.iteration())?;
            if !args.quiet {
                eprintln!(
                    "learner: resumed run {} at iteration {}, {} env steps",
                    args.run,
                    l.iteration(),
                    l.env_steps()
                );
            }
            l
        }
        None => Learner::new(params, demos.as_ref())?,
    };
    shm::remove_stale()?;
    let spec = pofd_core::env::spec(&config.env)?;
    let live = LivePolicy::new(Snapshot::of(&learner, learner.weights()));
    let algo = format!("{:?}", config.algo).to_lowercase();
    let auth = match &args.actor_token_file {
        Some(f) => Auth::from_file(f)?,
        None => Auth::new(None),
    };
    let (actor_service, grpc_chunks, grpc_weights) =
        grpc::actor_service(&args.run, auth, shm::CHUNK_BUFFER);
    let endpoint = PolicyEndpoint::start(
        args.listen,
        PolicyServer::new(&args.run, &algo, spec, &live),
        Some(actor_service),
    )?;
    std::fs::write(args.out.join("policy.addr"), endpoint.addr.to_string())?;
    if !args.quiet {
        eprintln!(
            "learner: PolicyService and ActorService on http://{}",
            endpoint.addr
        );
    }
    // Shared-memory actors on this host and gRPC actors anywhere, in one run.
    let mut chunks = MergedRx(vec![
        Box::new(shm::ShmChunkRx::open(&args.run)?),
        Box::new(grpc_chunks),
    ]);
    let weights_len = learner.weights().to_bytes().len();
    let mut weights = FanoutTx(vec![
        Box::new(shm::ShmWeightsTx::open(&args.run, weights_len)?),
        Box::new(grpc_weights),
    ]);
    let mut progress = Progress::new(
        &args.out,
        config.steps,
        args.quiet,
        None,
        learner.env_steps(),
        true,
    )?;
    let mut gatherer = Gatherer::new(&args.run, spec.id, args.max_lag);
    let every = config.checkpoint_every;
    let mut best = Best::open(&args.out);
    let stopping = || stop.load(Ordering::Relaxed);
    let intake = pofd_learner::runner::run(
        &mut learner,
        &mut gatherer,
        &mut chunks,
        &mut weights,
        Hooks {
            on_iteration: &mut |learner, m, published| {
                live.publish(Snapshot::of(learner, published.clone()));
                let result = progress.record(learner, m).and_then(|_| {
                    if m.iteration.is_multiple_of(every) {
                        best.offer(&checkpoint(learner, &latest, store.as_mut(), &args.run)?)?;
                    }
                    Ok(())
                });
                result.map_err(pofd_learner::Error::hook)
            },
            stop: &stopping,
        },
    )?;
    // A run resumed at its end trained nothing, and its checkpoint stands: another of the same
    // version would differ in what a resume does not restore, and the store refuses that.
    if resume_from.map(|c| c.meta.iteration) != Some(learner.iteration()) {
        best.offer(&checkpoint(&learner, &latest, store.as_mut(), &args.run)?)?;
    }
    // Ending the weights and policy streams lets the server's graceful shutdown finish.
    drop(weights);
    drop(live);
    drop(endpoint);
    if !args.quiet {
        eprintln!(
            "learner: chunks accepted {}, stale {}, invalid {}, foreign {}, lost {}{}",
            intake.accepted,
            intake.stale,
            intake.invalid,
            intake.foreign,
            intake.lost,
            gatherer
                .last_refusal
                .as_ref()
                .map(|r| format!(" (last refusal: {r})"))
                .unwrap_or_default()
        );
    }
    anyhow::ensure!(
        learner.is_done(),
        "stopped at iteration {}, {} env steps; {} holds it",
        learner.iteration(),
        learner.env_steps(),
        latest.display()
    );
    progress.finish(&learner, &args.out)?;
    let png = args.out.join("learning-curve.png");
    crate::plot::curve(&args.out, &png, &args.run)?;
    if !args.quiet {
        eprintln!("learner: learning curve {}", png.display());
    }
    Ok(())
}

#[derive(clap::Args, Clone)]
pub struct ActorArgs {
    #[command(flatten)]
    config: ConfigArgs,
    /// The run id of the learner to feed (it names the shared-memory services; over gRPC the
    /// learner refuses an actor of another run).
    #[arg(long)]
    run: String,
    /// This actor's number (its seed derives from it), or `auto`: one derived from the host
    /// name, for replicas that cannot be numbered (`docker compose --scale`).
    #[arg(long, default_value = "0")]
    actor_id: String,
    /// Envs this actor steps (default: the config's); the learner's batch stays the config's.
    #[arg(long = "actor-envs", value_name = "E")]
    actor_envs: Option<usize>,
    /// The learner's max policy lag: at most lag + 1 chunks per policy version (0: wait
    /// for every update, deterministic).
    #[arg(long, default_value_t = 1)]
    max_lag: u64,
    /// shm (the learner on this host) or grpc (the learner at --learner, anywhere).
    #[arg(long, default_value = "shm")]
    transport: String,
    /// The learner's URL, for --transport grpc.
    #[arg(long)]
    learner: Option<String>,
    /// Bearer token file for a learner that requires one (--transport grpc).
    #[arg(long)]
    token_file: Option<PathBuf>,
    /// Started by `pofd up`: exit when it is gone.
    #[arg(long, hide = true)]
    supervised: bool,
}

pub fn actor(args: &ActorArgs) -> anyhow::Result<()> {
    let config = resolve_config(&args.config)?;
    let sparse = sparse_spec(&config)?;
    config.clone().check()?;
    pofd_transport::check_run_id(&args.run)?;
    let envs = args.actor_envs.unwrap_or(config.envs);
    anyhow::ensure!(
        (1..=4096).contains(&envs),
        "--actor-envs must be in 1..=4096, got {envs}"
    );
    let stop = shutdown_flag(args.supervised);
    // A restarted actor cleans up after the one that was killed.
    shm::remove_stale()?;
    let venv = VecEnv::new(&config.env, sparse.as_ref(), envs)?;
    let spec = venv.spec();
    let actor_id = parse_actor_id(&args.actor_id)?;
    let seed = config.seed.wrapping_add(u64::from(actor_id) * 1_000_003);
    let mut rollout = Rollout::new(venv, seed, actor_id)?;
    let chunk_bytes = wire::encoded_len(
        config.ppo.rollout_steps,
        envs,
        spec.obs_dim,
        spec.action_dim(),
    );
    let (mut chunks, mut weights): (Box<dyn ChunkTx>, Box<dyn WeightsRx>) =
        match args.transport.as_str() {
            "shm" => {
                anyhow::ensure!(
                    args.learner.is_none() && args.token_file.is_none(),
                    "--learner and --token-file are for --transport grpc"
                );
                (
                    Box::new(shm::ShmChunkTx::open(&args.run, actor_id, chunk_bytes)?),
                    Box::new(shm::ShmWeightsRx::open(&args.run, actor_id)?),
                )
            }
            "grpc" => {
                let url = args
                    .learner
                    .as_deref()
                    .ok_or_else(|| anyhow::anyhow!("--transport grpc needs --learner URL"))?;
                let token = args
                    .token_file
                    .as_deref()
                    .map(read_token_file)
                    .transpose()?;
                (
                    Box::new(grpc::GrpcChunkTx::connect(url, token.clone())?),
                    Box::new(grpc::GrpcWeightsRx::connect(url, &args.run, token)?),
                )
            }
            other => anyhow::bail!("--transport `{other}`: shm or grpc"),
        };
    let opts = ActorOptions {
        header: ChunkHeader {
            run_id: args.run.clone(),
            env_id: spec.id.into(),
        },
        rollout_steps: config.ppo.rollout_steps,
        max_lag: args.max_lag,
    };
    let stats = runner::run(
        &mut rollout,
        spec,
        weights.as_mut(),
        chunks.as_mut(),
        &opts,
        &|| stop.load(Ordering::Relaxed),
    )?;
    eprintln!(
        "actor {}: {} chunks sent, {} unheard, newest policy version {}",
        actor_id, stats.chunks_sent, stats.chunks_unheard, stats.newest_version
    );
    Ok(())
}

/// `auto`: FNV-1a of the host name, in 1000..2^31 (away from `pofd up`'s 0..N).
fn parse_actor_id(text: &str) -> anyhow::Result<u32> {
    if text != "auto" {
        return text
            .parse()
            .map_err(|_| anyhow::anyhow!("--actor-id `{text}`: a number or `auto`"));
    }
    let host = std::fs::read_to_string("/proc/sys/kernel/hostname")
        .unwrap_or_default()
        .trim()
        .to_string();
    anyhow::ensure!(!host.is_empty(), "--actor-id auto: this host has no name");
    let h = host.bytes().fold(0x811c_9dc5u32, |h, b| {
        (h ^ u32::from(b)).wrapping_mul(0x0100_0193)
    });
    Ok(1000 + h % ((1 << 31) - 1000))
}

#[derive(clap::Args, Clone)]
pub struct UpArgs {
    #[command(flatten)]
    config: ConfigArgs,
    /// Actor processes: a number, or `auto` (one per core left after the learner); 0 starts
    /// none (actors join over gRPC: `pofd actor --transport grpc --learner URL`).
    #[arg(long, default_value = "auto")]
    actors: String,
    /// Run id (default: the run an existing --out holds, else the preset or env name and the
    /// start time).
    #[arg(long)]
    run: Option<String>,
    /// Run directory (default runs/RUN; the demo store's data is in DIR/store).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Use this demo store instead of starting one.
    #[arg(long)]
    store: Option<String>,
    /// Bearer token file of the demo store: the one `pofd up` starts requires it for writes,
    /// one named by --store gets it with them.
    #[arg(long)]
    store_token_file: Option<PathBuf>,
    /// Address of the demo store `pofd up` starts (port 0: a free one).
    #[arg(long, default_value = "127.0.0.1:50051")]
    store_listen: SocketAddr,
    /// Address of the learner's PolicyService and ActorService (port 0: a free one).
    #[arg(long, default_value = "127.0.0.1:50052")]
    policy_listen: SocketAddr,
    /// Bearer token file that gRPC actors joining the run must present.
    #[arg(long)]
    actor_token_file: Option<PathBuf>,
    /// Oldest policy version a chunk may have acted with, behind the current one (0: every
    /// chunk acted with the newest policy).
    #[arg(long, default_value_t = 1)]
    max_lag: u64,
    /// No progress lines from the processes: only errors.
    #[arg(long)]
    quiet: bool,
}

/// A supervised child: how to start it, and its restarts.
struct Supervised {
    name: String,
    args: Vec<String>,
    child: Option<Child>,
    started: Instant,
    restarts: u32,
    /// Failures in a row within `QUICK_FAILURE` of starting: a child that cannot start
    /// (bad config, missing library) is not restarted forever.
    quick_failures: u32,
    next_start: Instant,
    /// Its successful exit ends the run (the learner).
    finishes_run: bool,
}

const QUICK_FAILURE: Duration = Duration::from_secs(5);
const MAX_QUICK_FAILURES: u32 = 5;

impl Supervised {
    fn new(name: String, args: Vec<String>) -> Supervised {
        Supervised {
            name,
            args,
            child: None,
            started: Instant::now(),
            restarts: 0,
            quick_failures: 0,
            next_start: Instant::now(),
            finishes_run: false,
        }
    }

    fn finishing_the_run(mut self) -> Supervised {
        self.finishes_run = true;
        self
    }
}

impl Supervised {
    fn start(&mut self, quiet: bool) -> anyhow::Result<()> {
        let exe = std::env::current_exe()?;
        let mut cmd = Command::new(exe);
        cmd.args(&self.args).stdin(Stdio::null());
        if !self.finishes_run {
            cmd.stdout(Stdio::null());
        }
        // The learner is given --quiet itself and then says only why it failed, which
        // `pofd up` points to; the other children's lines are dropped.
        if quiet && !self.finishes_run {
            cmd.stderr(Stdio::null());
        }
        self.child = Some(
            cmd.spawn()
                .with_context(|| format!("cannot start {}", self.name))?,
        );
        self.started = Instant::now();
        Ok(())
    }

    fn terminate(&mut self) {
        if let Some(child) = &mut self.child {
            // SIGTERM first (graceful), then SIGKILL after a grace period.
            let _ = Command::new("kill")
                .args(["-TERM", &child.id().to_string()])
                .status();
            let deadline = Instant::now() + Duration::from_secs(10);
            while Instant::now() < deadline {
                if let Ok(Some(_)) = child.try_wait() {
                    self.child = None;
                    return;
                }
                std::thread::sleep(Duration::from_millis(20));
            }
            let _ = child.kill();
            let _ = child.wait();
            self.child = None;
        }
    }
}

fn actor_count(spec: &str) -> anyhow::Result<usize> {
    if spec == "auto" {
        let cores = std::thread::available_parallelism().map_or(2, |n| n.get());
        return Ok((cores - 1).max(1));
    }
    let n: usize = spec
        .parse()
        .map_err(|_| anyhow::anyhow!("--actors `{spec}`: a number or `auto`"))?;
    anyhow::ensure!(
        n <= shm::MAX_ACTORS,
        "--actors must be in 0..={} (0: actors join over gRPC only)",
        shm::MAX_ACTORS
    );
    Ok(n)
}

/// Port 0 becomes a free port now, so that a restarted child keeps its address.
fn fixed_port(addr: SocketAddr) -> anyhow::Result<SocketAddr> {
    if addr.port() != 0 {
        return Ok(addr);
    }
    let probe = std::net::TcpListener::bind(addr)
        .with_context(|| format!("cannot find a free port on {}", addr.ip()))?;
    Ok(probe.local_addr()?)
}

fn flags(pairs: &[(&str, String)]) -> Vec<String> {
    pairs
        .iter()
        .flat_map(|(k, v)| [format!("--{k}"), v.clone()])
        .collect()
}

/// What `pofd up` trains when told nothing: POfD on sparse CartPole from the builtin
/// demonstration (a minute on two cores).
pub const DEFAULT_PRESET: &str = "cartpole-sparse";

pub fn up(args: &UpArgs) -> anyhow::Result<()> {
    let mut config_args = args.config.clone();
    if config_args.names_nothing() {
        config_args.preset = Some(DEFAULT_PRESET.into());
    }
    let mut config = resolve_config(&config_args)?;
    config.clone().check()?;
    let demos = load_demos(&config)?;
    let n = actor_count(&args.actors)?;
    let base = config_args
        .preset
        .clone()
        .unwrap_or_else(|| config.env.to_lowercase().replace(['.', '_'], "-"));
    let stamp = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)?
        .as_secs();
    // Without --run, an --out that holds a run names it: the same command carries it on.
    let held = match (&args.run, &args.out) {
        (None, Some(out)) => run_of(out)?,
        _ => None,
    };
    let run = args
        .run
        .clone()
        .or(held)
        .unwrap_or_else(|| format!("{base}-{stamp}"));
    pofd_transport::check_run_id(&run)?;
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("runs").join(&run));
    // Before the store starts: the learner would refuse it too, but after a child had run.
    check_run_dir(&out, &run)?;
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    let policy_addr = fixed_port(args.policy_listen)?;
    let mut children = Vec::new();
    let store_token = args
        .store_token_file
        .as_deref()
        .map(read_token_file)
        .transpose()?;
    let store_token_flag = |name: &str| match &args.store_token_file {
        Some(f) => flags(&[(name, f.display().to_string())]),
        None => vec![],
    };
    let store_url = match &args.store {
        Some(url) => url.clone(),
        None => {
            let addr = fixed_port(args.store_listen)?;
            let data = out.join("store");
            let mut store = Supervised::new(
                "demo store".into(),
                [
                    vec!["demo-store".to_string()],
                    flags(&[
                        ("listen", addr.to_string()),
                        ("data", data.display().to_string()),
                    ]),
                    store_token_flag("token-file"),
                ]
                .concat(),
            );
            store.start(args.quiet)?;
            children.push(store);
            format!("http://{addr}")
        }
    };
    let stop = shutdown_flag(false);
    let result = (|| {
        // The preset's demonstration goes into the store (idempotent: the same content keeps
        // its id), and the learner reads it from there.
        if let Some(demo) = &demos {
            let mut store = StoreLink::connect_within(&store_url, Duration::from_secs(20))
                .with_context(|| format!("the demo store at {store_url} did not come up"))?
                .with_token(store_token);
            let id = store.put_demo(demo)?;
            config.demos = Some(format!("{STORE_PREFIX}{id}"));
        }
        let config_path = out.join("up.toml");
        std::fs::write(&config_path, toml::to_string(&config)?)?;
        std::fs::write(
            out.join("endpoints.json"),
            serde_json::to_string_pretty(&serde_json::json!({
                "run": run, "store": store_url, "policy": format!("http://{policy_addr}"),
            }))?,
        )?;
        // Envs are shared out among the actors, rounded up so that one chunk from each fills
        // a batch (with max lag 0 an actor sends one chunk per version).
        let per_actor = config.envs.div_ceil(n.max(1));
        let common = flags(&[
            ("run", run.clone()),
            ("config", config_path.display().to_string()),
            ("max-lag", args.max_lag.to_string()),
        ]);
        let learner = [
            vec!["learner".to_string()],
            common.clone(),
            flags(&[
                ("out", out.display().to_string()),
                ("store", store_url.clone()),
                ("listen", policy_addr.to_string()),
            ]),
            vec!["--supervised".into()],
            if args.quiet {
                vec!["--quiet".into()]
            } else {
                vec![]
            },
            match &args.actor_token_file {
                Some(f) => flags(&[("actor-token-file", f.display().to_string())]),
                None => vec![],
            },
            store_token_flag("store-token-file"),
        ]
        .concat();
        children.push(Supervised::new("learner".into(), learner).finishing_the_run());
        for i in 0..n {
            let actor = [
                vec!["actor".to_string()],
                common.clone(),
                flags(&[
                    ("actor-id", i.to_string()),
                    ("actor-envs", per_actor.to_string()),
                ]),
                vec!["--supervised".into()],
            ]
            .concat();
            children.push(Supervised::new(format!("actor {i}"), actor));
        }
        if !args.quiet {
            eprintln!(
                "pofd up: run {run}, {} on {}, learner + {n} actor{} x {per_actor} envs, store {store_url}, policy http://{policy_addr}, in {}",
                format!("{:?}", config.algo).to_lowercase(),
                config.env,
                if n == 1 { "" } else { "s" },
                out.display()
            );
        }
        supervise(&mut children, &stop, args.quiet)
    })();
    // Actors first, the store last: the learner's final checkpoint goes to it.
    for c in children.iter_mut().rev() {
        c.terminate();
    }
    shm::remove_stale()?;
    match result? {
        Outcome::Finished => {
            if !args.quiet {
                eprintln!("pofd up: done; {}", out.display());
            }
            Ok(())
        }
        Outcome::Interrupted => anyhow::bail!(
            "interrupted; the run resumes from its latest checkpoint with `pofd up --run {run} --out {}` and the same flags (--steps may change)",
            out.display()
        ),
    }
}

enum Outcome {
    Finished,
    Interrupted,
}

/// Starts every child, restarts crashed ones with exponential backoff (0.5 s doubling to
/// 10 s), and returns when the learner has finished or on Ctrl-C / SIGTERM.
fn supervise(
    children: &mut [Supervised],
    stop: &AtomicBool,
    quiet: bool,
) -> anyhow::Result<Outcome> {
    loop {
        if stop.load(Ordering::Relaxed) {
            return Ok(Outcome::Interrupted);
        }
        for c in children.iter_mut() {
            if c.child.is_none() {
                if Instant::now() >= c.next_start {
                    c.start(quiet)?;
                }
                continue;
            }
            let status = c.child.as_mut().expect("running").try_wait()?;
            let Some(status) = status else { continue };
            c.child = None;
            if c.finishes_run && status.success() {
                return Ok(Outcome::Finished);
            }
            if c.started.elapsed() < QUICK_FAILURE {
                c.quick_failures += 1;
                anyhow::ensure!(
                    c.quick_failures < MAX_QUICK_FAILURES,
                    "{} failed {MAX_QUICK_FAILURES} times in a row right after starting ({status}); its error is above",
                    c.name
                );
            } else {
                c.quick_failures = 0;
            }
            c.restarts += 1;
            let backoff =
                Duration::from_millis(500 * (1 << c.restarts.min(5))).min(Duration::from_secs(10));
            c.next_start = Instant::now() + backoff;
            eprintln!(
                "pofd up: {} exited ({status}); restart {} in {:.1} s",
                c.name,
                c.restarts,
                backoff.as_secs_f64()
            );
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}
