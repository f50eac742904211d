//! `pofd policy info|act|watch` (clients of a live PolicyService) and `pofd serve` (the
//! PolicyService alone, over a checkpoint).

use std::net::SocketAddr;
use std::path::PathBuf;

use anyhow::Context;
use pofd_learner::checkpoint::Checkpoint;
use pofd_learner::policy_service::{self, LivePolicy, PolicyServer, Snapshot};
use pofd_proto::v1 as pb;
use pofd_proto::v1::policy_service_client::PolicyServiceClient;

use pofd_demo_store::blocking::BlockingClient;

use crate::secure::{ServeTlsArgs, TlsArgs, token};
use crate::store_link::StoreCheckpoints;

#[derive(clap::Args)]
pub struct PolicyArgs {
    /// The PolicyService's URL (a learner's, or `pofd serve`'s).
    #[arg(long, default_value = "http://127.0.0.1:50052", global = true)]
    learner: String,
    /// Bearer token file, for a PolicyService that requires one.
    #[arg(long, global = true)]
    token_file: Option<PathBuf>,
    #[command(flatten)]
    tls: TlsArgs,
    /// Print JSON.
    #[arg(long, global = true)]
    json: bool,
    #[command(subcommand)]
    command: PolicyCommand,
}

#[derive(clap::Subcommand)]
pub enum PolicyCommand {
    /// Run, env, spaces, version, iteration, env steps, recent returns.
    Info,
    /// Actions for observations; each --obs is one comma-separated row.
    Act {
        /// An observation, as comma-separated numbers (repeat for several).
        #[arg(long = "obs", required = true, allow_hyphen_values = true)]
        obs: Vec<String>,
        /// Sample instead of taking the most likely action.
        #[arg(long)]
        sample: bool,
        /// Seed of the sampling.
        #[arg(long)]
        seed: Option<u64>,
    },
    /// Prints each policy version as it is published.
    Watch {
        /// Stop after this many versions.
        #[arg(long)]
        count: Option<usize>,
    },
}

fn runtime() -> anyhow::Result<tokio::runtime::Runtime> {
    Ok(tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?)
}

fn status(e: tonic::Status) -> anyhow::Error {
    anyhow::anyhow!("{}", pofd_proto::remote::describe(&e))
}

fn parse_rows(rows: &[String]) -> anyhow::Result<Vec<f64>> {
    let mut values = Vec::new();
    for (r, row) in rows.iter().enumerate() {
        for (c, x) in row.split(',').enumerate() {
            let v: f64 = x.trim().parse().map_err(|_| {
                anyhow::anyhow!("--obs row {r}, value {c}: `{}` is not a number", x.trim())
            })?;
            values.push(v);
        }
    }
    Ok(values)
}

pub fn client(args: &PolicyArgs) -> anyhow::Result<()> {
    runtime()?.block_on(async {
        let remote = args
            .tls
            .remote(&args.learner, token(args.token_file.as_deref())?)?;
        let mut c = PolicyServiceClient::new(remote.connect().await?);
        match &args.command {
            PolicyCommand::Info => {
                let i = c
                    .get_policy_info(pb::GetPolicyInfoRequest {})
                    .await
                    .map_err(status)?
                    .into_inner();
                let env = i.spec.as_ref().map_or("", |s| s.id.as_str());
                let mean = (!i.recent_returns.is_empty())
                    .then(|| i.recent_returns.iter().sum::<f64>() / i.recent_returns.len() as f64);
                if args.json {
                    println!(
                        "{}",
                        serde_json::json!({
                            "run": i.run_id, "env": env, "algo": i.algo, "version": i.version,
                            "iteration": i.iteration, "env_steps": i.env_steps,
                            "recent_returns": i.recent_returns, "mean_return": mean,
                        })
                    );
                } else {
                    println!(
                        "run {} ({} on {env}): version {}, iteration {}, {} env steps, mean return {}",
                        i.run_id,
                        i.algo,
                        i.version,
                        i.iteration,
                        i.env_steps,
                        mean.map_or("-".into(), |m| format!("{m:.2}"))
                    );
                }
            }
            PolicyCommand::Act { obs, sample, seed } => {
                let req = pb::ActRequest {
                    observations: parse_rows(obs)?,
                    deterministic: !sample,
                    seed: *seed,
                };
                let r = c.act(req).await.map_err(status)?.into_inner();
                let dim = (r.action_dim as usize).max(1);
                let rows: Vec<Vec<f64>> = r.actions.chunks(dim).map(<[f64]>::to_vec).collect();
                if args.json {
                    println!(
                        "{}",
                        serde_json::json!({"version": r.version, "actions": rows})
                    );
                } else {
                    for row in &rows {
                        let cells: Vec<String> = row.iter().map(|a| format!("{a}")).collect();
                        println!("{}", cells.join(","));
                    }
                    eprintln!("(policy version {})", r.version);
                }
            }
            PolicyCommand::Watch { count } => {
                let mut stream = c
                    .watch_policy(pb::WatchPolicyRequest {})
                    .await
                    .map_err(status)?
                    .into_inner();
                let mut seen = 0;
                while let Some(v) = stream.message().await.map_err(status)? {
                    if args.json {
                        println!(
                            "{}",
                            serde_json::json!({
                                "version": v.version, "iteration": v.iteration,
                                "env_steps": v.env_steps, "mean_return": v.mean_return,
                            })
                        );
                    } else {
                        println!(
                            "version {} iteration {} env steps {} mean return {}",
                            v.version,
                            v.iteration,
                            v.env_steps,
                            v.mean_return.map_or("-".into(), |m| format!("{m:.2}"))
                        );
                    }
                    seen += 1;
                    if count.is_some_and(|n| seen >= n) {
                        break;
                    }
                }
            }
        }
        Ok(())
    })
}

/// `pofd health URL`: the gRPC health check of a pofd service (for container health checks).
#[derive(clap::Args)]
pub struct HealthArgs {
    /// The service's URL, e.g. http://127.0.0.1:50051.
    url: String,
    /// The service name to ask about (default: the server as a whole).
    #[arg(long, default_value = "")]
    service: String,
    #[command(flatten)]
    tls: TlsArgs,
}

pub fn health(args: &HealthArgs) -> anyhow::Result<()> {
    use tonic_health::pb::health_check_response::ServingStatus;
    runtime()?.block_on(async {
        let channel = args.tls.remote(&args.url, None)?.connect().await?;
        let status = tonic_health::pb::health_client::HealthClient::new(channel)
            .check(tonic_health::pb::HealthCheckRequest {
                service: args.service.clone(),
            })
            .await
            .map_err(status)?
            .into_inner()
            .status;
        anyhow::ensure!(
            status == ServingStatus::Serving as i32,
            "{} is not serving (status {status})",
            args.url
        );
        println!("serving");
        Ok(())
    })
}

#[derive(clap::Args)]
pub struct ServeArgs {
    /// A checkpoint file.
    #[arg(long, conflicts_with = "store", required_unless_present = "store")]
    checkpoint: Option<PathBuf>,
    /// A demo store: serve the newest checkpoint of --run there.
    #[arg(long, requires = "run")]
    store: Option<String>,
    /// The run whose newest checkpoint to serve (with --store), or the run id to report
    /// (with --checkpoint; default: the file's name).
    #[arg(long)]
    run: Option<String>,
    /// Address of the PolicyService (port 0: a free one).
    #[arg(long, default_value = "127.0.0.1:50052")]
    listen: SocketAddr,
    /// Bearer token file that clients must present.
    #[arg(long)]
    token_file: Option<PathBuf>,
    /// Bearer token file for a --store that requires one.
    #[arg(long, requires = "store")]
    store_token_file: Option<PathBuf>,
    #[command(flatten)]
    tls: ServeTlsArgs,
}

pub fn serve(args: &ServeArgs) -> anyhow::Result<()> {
    let guard = args.tls.guard(
        "--listen",
        args.listen,
        pofd_proto::auth::Auth::new(token(args.token_file.as_deref())?),
    )?;
    let (ckpt, run) = match (&args.checkpoint, &args.store, &args.run) {
        (Some(path), _, run) => {
            let run = run.clone().unwrap_or_else(|| {
                path.file_stem()
                    .map_or("checkpoint".into(), |s| s.to_string_lossy().into_owned())
            });
            (Checkpoint::load(path)?, run)
        }
        (None, Some(url), Some(run)) => {
            let mut store = BlockingClient::connect(
                &args
                    .tls
                    .tls
                    .remote(url, token(args.store_token_file.as_deref())?)?,
            )?;
            let ckpt = StoreCheckpoints::new(&mut store, run)
                .checkpoint(None)?
                .ok_or_else(|| anyhow::anyhow!("run `{run}` has no checkpoint in {url}"))?;
            (ckpt, run.clone())
        }
        _ => anyhow::bail!("pass --checkpoint FILE, or --store URL with --run ID"),
    };
    let config = &ckpt.meta.config;
    let spec = pofd_core::env::spec(&config.env)?;
    let snapshot = Snapshot::from_checkpoint(&ckpt)?;
    snapshot.weights.check_env(spec)?;
    let version = snapshot.weights.version;
    let live = LivePolicy::new(snapshot);
    let algo = config.algo.to_string();
    let server = PolicyServer::new(&run, &algo, spec, &live);
    runtime()?.block_on(async {
        let listener = tokio::net::TcpListener::bind(args.listen)
            .await
            .with_context(|| format!("cannot listen on {}", args.listen))?;
        println!(
            "pofd serve: run {run} ({} on {}), policy version {version}, on {}://{}",
            algo,
            spec.id,
            args.tls.scheme(),
            listener.local_addr()?
        );
        policy_service::serve(
            listener,
            server,
            tonic::service::Routes::default(),
            guard,
            crate::signals::interrupted(),
        )
        .await?;
        Ok(())
    })
}
