//! `pofd up`: the distributed run on one host. It starts a demo store, a learner and N
//! actors as processes of this same binary, supervises them (restarts with backoff, clean
//! shutdown on Ctrl-C, no orphans) and imports the preset's demonstration into the store.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::Context;
use pofd_learner::TrainConfig;
use pofd_learner::run::owner;
use pofd_transport::shm;

use crate::config::{ConfigArgs, resolve_config};
use crate::secure::{ServeTlsArgs, ensure_token_file, token_file};
use crate::signals::{Stopped, shutdown_flag};
use pofd_demo_store::blocking::BlockingClient;
use pofd_lab::supervise::{Outcome, Supervised, supervise};
use pofd_learner::config::DemoSource;

#[derive(clap::Args, Clone)]
pub struct UpArgs {
    #[command(flatten)]
    config: ConfigArgs,
    /// Actor processes: a number, or `auto` (one per core: actors step only what the learner
    /// grants, so they leave it a core while it updates); 0 starts none (actors join over
    /// gRPC: `pofd actor --transport grpc --learner URL`).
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
    /// one named by --store gets it with every request (default: the run's token).
    #[arg(long)]
    store_token_file: Option<PathBuf>,
    /// Address of the demo store `pofd up` starts (port 0: a free one).
    #[arg(long, default_value = "127.0.0.1:50051")]
    store_listen: SocketAddr,
    /// Address of the learner's PolicyService and ActorService (port 0: a free one).
    #[arg(long, default_value = "127.0.0.1:50052")]
    policy_listen: SocketAddr,
    /// Bearer token file that gRPC actors joining the run must present (default: the
    /// run's token, DIR/token, made at the first start, readable by its owner only).
    #[arg(long)]
    actor_token_file: Option<PathBuf>,
    /// Bearer token file that clients of the learner's PolicyService must present
    /// (default: none, the policy is open to whoever reaches it).
    #[arg(long)]
    policy_token_file: Option<PathBuf>,
    /// TLS of the store and the learner (both serve with the same directory).
    #[command(flatten)]
    tls: ServeTlsArgs,
    /// Oldest policy version a chunk may have acted with, behind the current one (0: every
    /// chunk acted with the newest policy).
    #[arg(long, default_value_t = 1)]
    max_lag: u64,
    /// No progress lines from the processes: only errors.
    #[arg(long)]
    quiet: bool,
    /// The learner writes a short clip (GIF) of the current policy into DIR/videos every K
    /// iterations, drawn on a thread beside training (off by default).
    #[arg(long, value_name = "K")]
    video_every: Option<usize>,
}

fn actor_count(spec: &str) -> anyhow::Result<usize> {
    if spec == "auto" {
        return Ok(std::thread::available_parallelism().map_or(2, |n| n.get()));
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

/// The address a child will listen on, found free now: a busy port fails at once, named, not
/// after the child's retries; port 0 becomes a free port now, so that a restarted child keeps
/// its address.
fn free_address(addr: SocketAddr, flag: &str) -> anyhow::Result<SocketAddr> {
    let probe = std::net::TcpListener::bind(addr).with_context(|| {
        format!(
            "--{flag} {addr} is not free (another pofd up, or another program, listens \
             there): choose another address, or port 0 for a free one"
        )
    })?;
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

pub fn run(args: &UpArgs) -> anyhow::Result<()> {
    let mut config_args = args.config.clone();
    if config_args.names_nothing() {
        config_args.preset = Some(DEFAULT_PRESET.into());
    }
    let mut config = resolve_config(&config_args, args.quiet)?;
    config.clone().check()?;
    let demos = pofd_lab::demos::load(&config, None)?;
    let n = actor_count(&args.actors)?;
    // The learner would fail at start, again at every restart.
    if let Some(every) = args.video_every {
        pofd_lab::video::Videographer::check(&config.env, every)?;
    }
    let (run, out) = run_and_dir(args, &config_args, &config)?;
    let tokens = Tokens::of(args, &out)?;
    // Refused here, before anything starts, as the children would refuse it.
    let guard_of = |flag, addr, file: &Path| -> anyhow::Result<()> {
        let auth = pofd_proto::auth::Auth::new(Some(token_file(file)?));
        args.tls.guard(flag, addr, auth).map(|_| ())
    };
    guard_of("--policy-listen", args.policy_listen, &tokens.actor)?;
    if args.store.is_none() {
        guard_of("--store-listen", args.store_listen, &tokens.store)?;
    }
    let policy_addr = free_address(args.policy_listen, "policy-listen")?;
    // Every child is a process of this same binary.
    let exe = std::env::current_exe().context("cannot find this program's path")?;
    let mut children = Vec::new();
    let store_url = match &args.store {
        Some(url) => url.clone(),
        None => start_store(args, &tokens, &out, &exe, &mut children)?,
    };
    let policy_url = format!("{}://{policy_addr}", args.tls.scheme());
    let stop = shutdown_flag(false);
    let result = (|| -> anyhow::Result<Outcome> {
        // The preset's demonstration goes into the store (idempotent: the same content keeps
        // its id), and the learner reads it from there.
        if let Some(demo) = &demos {
            let remote = args
                .tls
                .tls
                .remote(&store_url, Some(token_file(&tokens.store)?))?;
            let mut store = BlockingClient::connect_within(&remote, Duration::from_secs(20))
                .with_context(|| format!("the demo store at {store_url} did not come up"))?;
            let id = store.put_demo(demo)?;
            config.demos = Some(DemoSource::Store(id).to_string());
        }
        let config_path = out.join("up.toml");
        std::fs::write(&config_path, toml::to_string(&config)?)?;
        std::fs::write(
            out.join("endpoints.json"),
            serde_json::to_string_pretty(&serde_json::json!({
                "run": run, "store": store_url, "policy": policy_url,
                "token": tokens.actor, "tls": args.tls.tls.tls,
            }))?,
        )?;
        // Envs are shared out among the actors, rounded up so that one chunk from each fills
        // a batch.
        let per_actor = config.envs.div_ceil(n.max(1));
        let common = flags(&[
            ("run", run.clone()),
            ("config", config_path.display().to_string()),
        ]);
        let learner = learner_args(args, &tokens, &common, &out, &store_url, policy_addr);
        children.push(Supervised::new("learner".into(), exe.clone(), learner).finishing_the_run());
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
            children.push(Supervised::new(format!("actor {i}"), exe.clone(), actor));
        }
        if !args.quiet {
            eprintln!(
                "pofd up: run {run}, {} on {}, learner + {n} actor{} x {per_actor} envs, store {store_url}, policy {policy_url}, in {}; gRPC actors and store writes need the token in {}",
                config.algo,
                config.env,
                if n == 1 { "" } else { "s" },
                out.display(),
                tokens.actor.display()
            );
        }
        Ok(supervise(&mut children, &stop, args.quiet)?)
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
        Outcome::Interrupted => Err(Stopped(format!(
            "stopped; the run resumes from its latest checkpoint with `pofd up --run {run} --out \
             {}` and the same flags (--steps may change)",
            out.display()
        ))
        .into()),
    }
}

/// The run's id and directory: --run, else the run an existing --out holds (so the same
/// command carries it on), else the preset or env name and the start time; the directory
/// is --out, else runs/RUN. Refused before anything starts when the directory is another
/// run's.
fn run_and_dir(
    args: &UpArgs,
    config_args: &ConfigArgs,
    config: &TrainConfig,
) -> anyhow::Result<(String, PathBuf)> {
    let held = match (&args.run, &args.out) {
        (None, Some(out)) => owner(out)?,
        _ => None,
    };
    let run = match args.run.clone().or(held) {
        Some(run) => run,
        None => {
            let base = config_args
                .preset
                .clone()
                .unwrap_or_else(|| config.env.to_lowercase().replace(['.', '_'], "-"));
            let stamp = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)?
                .as_secs();
            format!("{base}-{stamp}")
        }
    };
    pofd_transport::check_run_id(&run)?;
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("runs").join(&run));
    pofd_learner::run::check_owner(&out, &run)?;
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    Ok((run, out))
}

/// The token files of a run: the user's, or else the run's own (DIR/token).
struct Tokens {
    store: PathBuf,
    actor: PathBuf,
}

impl Tokens {
    fn of(args: &UpArgs, out: &Path) -> anyhow::Result<Tokens> {
        let own = out.join("token");
        if args.store_token_file.is_none() || args.actor_token_file.is_none() {
            ensure_token_file(&own)?;
        }
        Ok(Tokens {
            store: args.store_token_file.clone().unwrap_or_else(|| own.clone()),
            actor: args.actor_token_file.clone().unwrap_or(own),
        })
    }
}

/// Starts the run's own demo store (its data in DIR/store); returns its URL.
fn start_store(
    args: &UpArgs,
    tokens: &Tokens,
    out: &Path,
    exe: &Path,
    children: &mut Vec<Supervised>,
) -> anyhow::Result<String> {
    let addr = free_address(args.store_listen, "store-listen")?;
    let mut store = Supervised::new(
        "demo store".into(),
        exe.to_path_buf(),
        [
            vec!["demo-store".to_string()],
            flags(&[
                ("listen", addr.to_string()),
                ("data", out.join("store").display().to_string()),
                ("token-file", tokens.store.display().to_string()),
            ]),
            args.tls.child_flags(),
            vec!["--supervised".into()],
        ]
        .concat(),
    );
    store.start(args.quiet)?;
    children.push(store);
    Ok(format!("{}://{addr}", args.tls.scheme()))
}

/// The learner's command line.
fn learner_args(
    args: &UpArgs,
    tokens: &Tokens,
    common: &[String],
    out: &Path,
    store_url: &str,
    policy_addr: SocketAddr,
) -> Vec<String> {
    [
        vec!["learner".to_string()],
        common.to_vec(),
        flags(&[
            ("out", out.display().to_string()),
            ("store", store_url.to_string()),
            ("listen", policy_addr.to_string()),
            ("max-lag", args.max_lag.to_string()),
            ("actor-token-file", tokens.actor.display().to_string()),
            ("store-token-file", tokens.store.display().to_string()),
        ]),
        args.tls.child_flags(),
        vec!["--supervised".into()],
        if args.quiet {
            vec!["--quiet".into()]
        } else {
            vec![]
        },
        token_flag("policy-token-file", &args.policy_token_file),
        match args.video_every {
            Some(k) => flags(&[("video-every", k.to_string())]),
            None => vec![],
        },
    ]
    .concat()
}

/// `--NAME FILE` when a token file is given.
fn token_flag(name: &str, file: &Option<PathBuf>) -> Vec<String> {
    match file {
        Some(f) => flags(&[(name, f.display().to_string())]),
        None => vec![],
    }
}
