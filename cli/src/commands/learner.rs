//! `pofd learner`: the learner process of a distributed run. Chunks come from actors on
//! this host over shared memory and from anywhere over gRPC (the ActorService beside the
//! PolicyService); checkpoints go to the demo store, from which a restarted learner resumes.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::Ordering;

use pofd_lab::video::Videographer;
use pofd_learner::policy_service::{LivePolicy, PolicyEndpoint, PolicyServer, Snapshot};
use pofd_learner::run::{CheckpointStore, Ended, Run, RunOptions, Start};
use pofd_learner::runner::Gatherer;
use pofd_proto::auth::Auth;
use pofd_transport::mix::{FanoutTx, MergedRx};
use pofd_transport::{grpc, shm};

use crate::config::{ConfigArgs, resolve_config};
use crate::secure::{ServeTlsArgs, token};
use crate::signals::{Stopped, shutdown_flag};
use crate::store_link::StoreCheckpoints;
use pofd_demo_store::blocking::BlockingClient;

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
    /// Bearer token file for the demo store, when it requires one.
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
    /// Bearer token file that clients of the PolicyService must present (default: it is
    /// open to whoever reaches it).
    #[arg(long)]
    policy_token_file: Option<PathBuf>,
    /// TLS of the PolicyService and ActorService (and of the connection to an https://
    /// store, with the same directory).
    #[command(flatten)]
    tls: ServeTlsArgs,
    /// No progress lines: only errors.
    #[arg(long)]
    quiet: bool,
    /// Write a short clip (GIF) of the current policy into DIR/videos every K iterations,
    /// drawn on a thread beside training (off by default).
    #[arg(long, value_name = "K")]
    video_every: Option<usize>,
    /// Started by `pofd up`: exit when it is gone.
    #[arg(long, hide = true)]
    supervised: bool,
}

/// How long a finished learner retries the last checkpoint a store that is out did not take.
const STORE_PATIENCE: std::time::Duration = std::time::Duration::from_secs(30);

pub fn run(args: &LearnerArgs) -> anyhow::Result<()> {
    let config = resolve_config(&args.config, args.quiet)?;
    pofd_transport::check_run_id(&args.run)?;
    let stop = shutdown_flag(args.supervised);
    let actor_auth = Auth::new(token(args.actor_token_file.as_deref())?);
    // The listener's exposure counts the actor token: it guards what may change training.
    let guard = args
        .tls
        .guard("--listen", args.listen, actor_auth.clone())?;
    let policy_guard = pofd_proto::auth::Guard {
        auth: Auth::new(token(args.policy_token_file.as_deref())?),
        tls: guard.tls,
    };
    let mut store = match &args.store {
        Some(url) => {
            let remote = args
                .tls
                .tls
                .remote(url, token(args.store_token_file.as_deref())?)?;
            Some(BlockingClient::connect(&remote)?)
        }
        None => None,
    };
    let demos = pofd_lab::demos::load(&config, store.as_mut())?;
    let mut checkpoints = store
        .as_mut()
        .map(|store| StoreCheckpoints::new(store, &args.run));
    let options = RunOptions {
        start: Start::Resume {
            from: None,
            budget_may_change: true,
        },
        run_id: Some(&args.run),
        stop_at_return: None,
        quiet: args.quiet,
    };
    let run = Run::open(
        &config,
        demos.as_ref(),
        &args.out,
        &options,
        checkpoints.as_mut().map(|c| c as &mut dyn CheckpointStore),
    )?;
    shm::remove_stale()?;
    let learner = run.learner();
    let spec = learner.params().spec;
    let live = LivePolicy::new(Snapshot::of(learner, learner.weights()));
    let (actor_service, grpc_chunks, grpc_weights) =
        grpc::actor_service(&args.run, actor_auth, shm::CHUNK_BUFFER);
    let endpoint = PolicyEndpoint::start(
        args.listen,
        PolicyServer::new(&args.run, &config.algo.to_string(), spec, &live),
        tonic::service::Routes::new(actor_service),
        policy_guard,
    )?;
    std::fs::write(args.out.join("policy.addr"), endpoint.addr.to_string())?;
    if !args.quiet {
        eprintln!(
            "learner: PolicyService and ActorService on {}://{}",
            args.tls.scheme(),
            endpoint.addr
        );
    }
    // Shared-memory actors on this host and gRPC actors anywhere, in one run.
    let mut chunks = MergedRx(vec![
        Box::new(shm::ShmChunkRx::open(&args.run)?),
        Box::new(grpc_chunks),
    ]);
    let weights_len = pofd_core::grant::max_len(learner.weights().to_bytes().len());
    let mut weights = FanoutTx(vec![
        Box::new(shm::ShmWeightsTx::open(&args.run, weights_len)?),
        Box::new(grpc_weights),
    ]);
    let sparse = config.sparse_spec()?;
    let mut gatherer = Gatherer::new(&args.run, spec.id, sparse.as_ref(), args.max_lag);
    let mut videographer = args
        .video_every
        .map(|every| Videographer::start(&config.env, &args.out, every))
        .transpose()?;
    let finished = run.train(
        &mut gatherer,
        &mut chunks,
        &mut weights,
        &mut |learner, published| {
            if let Some(v) = videographer.as_mut() {
                v.offer(learner.iteration(), published);
            }
            live.publish(Snapshot::of(learner, published.clone()))
        },
        checkpoints.as_mut().map(|c| c as &mut dyn CheckpointStore),
        &|| stop.load(Ordering::Relaxed),
    )?;
    // Ending the weights and policy streams lets the server's graceful shutdown finish.
    drop(weights);
    drop(live);
    drop(endpoint);
    if let Some(c) = checkpoints.as_mut() {
        c.flush(STORE_PATIENCE, &|| stop.load(Ordering::Relaxed))?;
    }
    if let Some(v) = videographer {
        v.finish(args.quiet)?;
    }
    if !args.quiet {
        let i = &finished.intake;
        eprintln!(
            "learner: chunks accepted {}, stale {} ({:.1}% of the steps simulated, dropped{}), \
             invalid {}, foreign {}, paid by another reward {}, of a lost policy {}, lost \
             {}{}",
            i.accepted,
            i.stale,
            100.0 * i.stale_fraction(),
            gatherer
                .stale_by_actor
                .iter()
                .map(|(id, n)| format!("; actor {id}: {n}"))
                .collect::<String>(),
            i.invalid,
            i.foreign,
            i.other_reward,
            i.ahead,
            i.lost,
            finished
                .last_refusal
                .as_ref()
                .map(|r| format!(" (last refusal: {r})"))
                .unwrap_or_default()
        );
    }
    if let Ended::Interrupted {
        iteration,
        env_steps,
    } = finished.ended
    {
        return Err(Stopped(format!(
            "learner: stopped at iteration {iteration}, {env_steps} env steps; {} holds it",
            args.out.join("latest.ckpt").display()
        ))
        .into());
    }
    let png = args.out.join("learning-curve.png");
    pofd_lab::plot::curve(&args.out, &png, &args.run)?;
    if !args.quiet {
        eprintln!("learner: learning curve {}", png.display());
    }
    Ok(())
}
