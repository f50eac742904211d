//! `pofd demo-store` (the server) and the client commands `pofd demos ...` and
//! `pofd checkpoints ...`.

use std::net::SocketAddr;
use std::path::PathBuf;

use anyhow::Context;
use pofd_demo_store::auth::Auth;
use pofd_demo_store::client;
use pofd_demo_store::service::{UPLOAD_WAIT, UploadBudget};
use pofd_demo_store::storage::Retention;
use pofd_proto::v1 as pb;

use crate::secure::{ServeTlsArgs, TlsArgs, token};

#[derive(clap::Args)]
pub struct ServeArgs {
    /// Address to listen on (port 0 picks a free port; the chosen address is printed).
    #[arg(long, default_value = "127.0.0.1:50051")]
    listen: SocketAddr,
    /// Data directory (the database lives in DIR/store.redb).
    #[arg(long)]
    data: PathBuf,
    /// File holding a bearer token that every write must carry.
    #[arg(long)]
    token_file: Option<PathBuf>,
    /// Reads (listings, demonstrations, checkpoints) need the token too.
    #[arg(long, requires = "token_file")]
    guard_reads: bool,
    /// Checkpoints kept per run as new ones arrive: the newest K, and the best (the highest
    /// mean recent return); 0 keeps every one.
    #[arg(long, default_value_t = 5)]
    keep_checkpoints: usize,
    /// MiB that all uploads may hold in memory at once (at least one largest checkpoint,
    /// 1024); a put finding no room waits 10 s, then is refused with RESOURCE_EXHAUSTED.
    #[arg(long, default_value_t = 2048, value_parser = clap::value_parser!(u64).range(1024..))]
    upload_budget_mib: u64,
    #[command(flatten)]
    tls: ServeTlsArgs,
    /// Check every stored demonstration and checkpoint against its content hash, offline
    /// (the store must not be running), then exit: 0 when all are intact.
    #[arg(long)]
    check: bool,
    /// Started by `pofd up`: stop when it is gone.
    #[arg(long, hide = true)]
    supervised: bool,
}

#[derive(clap::Args)]
pub struct StoreArgs {
    /// The demo store's URL.
    #[arg(long, default_value = "http://127.0.0.1:50051", global = true)]
    store: String,
    /// Bearer token file, sent with every request (writes need it; reads when the store
    /// guards them).
    #[arg(long, global = true)]
    token_file: Option<PathBuf>,
    #[command(flatten)]
    tls: TlsArgs,
    /// Print JSON instead of a table.
    #[arg(long, global = true)]
    json: bool,
}

#[derive(clap::Subcommand)]
pub enum DemosCommand {
    /// List demonstrations.
    Ls {
        /// Only this env's (its id, e.g. Hopper-v4).
        #[arg(long)]
        env: Option<String>,
        /// Only those whose dense return is at least this.
        #[arg(long, allow_negative_numbers = true)]
        min_return: Option<f64>,
        /// Only those whose dense return is at most this.
        #[arg(long, allow_negative_numbers = true)]
        max_return: Option<f64>,
    },
    /// Import a .npz demonstration (baselines or flat layout) for an env.
    Import {
        /// The .npz file.
        file: PathBuf,
        /// The env its episodes were recorded on (its id, e.g. Hopper-v4).
        #[arg(long)]
        env: String,
        /// Where it came from (default: the file name).
        #[arg(long)]
        source: Option<String>,
    },
    /// Export a demonstration as .npz (flat layout).
    Export {
        /// The demonstration's id (as `pofd demos ls` lists it).
        id: String,
        /// The .npz file to write.
        file: PathBuf,
    },
    /// Delete a demonstration.
    Rm {
        /// The demonstration's id.
        id: String,
    },
}

#[derive(clap::Subcommand)]
pub enum CheckpointsCommand {
    /// List checkpoints (metadata only).
    Ls {
        /// Only this run's.
        #[arg(long)]
        run: Option<String>,
    },
    /// Fetch a checkpoint (the newest of the run unless --version).
    Get {
        /// The run whose checkpoint to fetch.
        #[arg(long)]
        run: String,
        /// The policy version to fetch (default: the newest).
        #[arg(long)]
        version: Option<u64>,
        /// The file to write it to.
        #[arg(long)]
        out: PathBuf,
    },
    /// Upload a checkpoint file (as `pofd train` writes one) under a run: a policy to
    /// share, or a run to carry on elsewhere.
    Put {
        /// The checkpoint file.
        file: PathBuf,
        /// The run to file it under.
        #[arg(long)]
        run: String,
        /// The version to file it under (default: its policy version).
        #[arg(long)]
        version: Option<u64>,
    },
    /// Delete a checkpoint, or every checkpoint of a run.
    Rm {
        /// The run whose checkpoints to delete.
        #[arg(long)]
        run: String,
        /// The version to delete.
        #[arg(long, required_unless_present = "all", conflicts_with = "all")]
        version: Option<u64>,
        /// Every checkpoint of the run.
        #[arg(long)]
        all: bool,
    },
}

fn runtime() -> anyhow::Result<tokio::runtime::Runtime> {
    Ok(tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?)
}

pub fn serve(args: &ServeArgs) -> anyhow::Result<()> {
    if args.check {
        return check(&args.data);
    }
    let auth = Auth::new(token(args.token_file.as_deref())?).guarding_reads(args.guard_reads);
    let guard = args.tls.guard("--listen", args.listen, auth)?;
    runtime()?.block_on(async {
        let listener = tokio::net::TcpListener::bind(args.listen)
            .await
            .with_context(|| format!("cannot listen on {}", args.listen))?;
        let addr = listener.local_addr()?;
        // Said once the database is open: a store that cannot open it never says it listens.
        let storage = pofd_demo_store::server::open(&args.data)
            .await?
            .with_retention(Retention {
                keep_newest: args.keep_checkpoints,
            });
        println!(
            "pofd demo-store listening on {}://{addr}, data in {}",
            args.tls.scheme(),
            args.data.display()
        );
        let shutdown = async {
            crate::signals::stopped(args.supervised).await;
            eprintln!("pofd demo-store: shutting down after in-flight requests");
        };
        pofd_demo_store::server::serve_storage(
            listener,
            storage,
            guard,
            UploadBudget::new((args.upload_budget_mib as usize) << 20, UPLOAD_WAIT),
            shutdown,
        )
        .await?;
        Ok(())
    })
}

/// `pofd demo-store --check`: every item read and checked, the damaged ones named.
fn check(data: &std::path::Path) -> anyhow::Result<()> {
    let file = data.join("store.redb");
    anyhow::ensure!(
        file.exists(),
        "{} holds no store ({} is missing)",
        data.display(),
        file.display()
    );
    let storage = pofd_demo_store::storage::Storage::open(data)?;
    let checked = storage.check()?;
    for why in &checked.damaged {
        println!("damaged: {why}");
    }
    let summary = format!(
        "{} demonstrations and {} checkpoints checked in {}",
        checked.demos,
        checked.checkpoints,
        file.display()
    );
    anyhow::ensure!(
        checked.damaged.is_empty(),
        "{summary}: {} damaged",
        checked.damaged.len()
    );
    println!("{summary}: all intact");
    Ok(())
}

/// The store as these flags reach it.
async fn connect(args: &StoreArgs) -> anyhow::Result<client::Client> {
    let remote = args
        .tls
        .remote(&args.store, token(args.token_file.as_deref())?)?;
    Ok(client::connect(&remote).await?)
}

fn fmt_opt(x: Option<f64>) -> String {
    x.map_or_else(|| "-".into(), |v| format!("{v:.2}"))
}

fn demo_json(d: &pb::DemoInfo) -> serde_json::Value {
    serde_json::json!({
        "id": d.id, "env_id": d.env_id, "source": d.source, "dense_return": d.dense_return,
        "sparse_return": d.sparse_return, "length": d.length, "episodes": d.episodes,
        "created_at_unix_ms": d.created_at_unix_ms, "content_hash": d.content_hash,
        "size_bytes": d.size_bytes,
    })
}

fn checkpoint_json(c: &pb::CheckpointInfo) -> serde_json::Value {
    serde_json::json!({
        "run_id": c.run_id, "version": c.version, "env_id": c.env_id, "iteration": c.iteration,
        "env_steps": c.env_steps, "recent_returns": c.recent_returns,
        "created_at_unix_ms": c.created_at_unix_ms, "content_hash": c.content_hash,
        "size_bytes": c.size_bytes,
    })
}

pub fn demos(args: &StoreArgs, cmd: &DemosCommand) -> anyhow::Result<()> {
    runtime()?.block_on(async {
        let mut c = connect(args).await?;
        match cmd {
            DemosCommand::Ls {
                env,
                min_return,
                max_return,
            } => {
                let req = pb::ListDemosRequest {
                    env_id: env.clone().unwrap_or_default(),
                    min_return: *min_return,
                    max_return: *max_return,
                };
                let demos = c
                    .list_demos(req)
                    .await
                    .map_err(pofd_demo_store::Error::from)?
                    .into_inner()
                    .demos;
                if args.json {
                    let rows: Vec<_> = demos.iter().map(demo_json).collect();
                    println!("{}", serde_json::to_string_pretty(&rows)?);
                } else {
                    println!(
                        "{:<17} {:<26} {:>8} {:>8} {:>10} {:>8}  source",
                        "id", "env", "episodes", "steps", "return", "sparse"
                    );
                    for d in &demos {
                        println!(
                            "{:<17} {:<26} {:>8} {:>8} {:>10} {:>8}  {}",
                            d.id,
                            d.env_id,
                            d.episodes,
                            d.length,
                            fmt_opt(d.dense_return),
                            fmt_opt(d.sparse_return),
                            d.source
                        );
                    }
                }
            }
            DemosCommand::Import { file, env, source } => {
                let spec = pofd_core::env::spec(env)?;
                let bytes = std::fs::read(file)
                    .with_context(|| format!("cannot read {}", file.display()))?;
                let source = source
                    .clone()
                    .unwrap_or_else(|| format!("import:{}", file.display()));
                let (demo, notes) = pofd_demo_store::npz::import(&bytes, spec, &source)
                    .with_context(|| format!("{}", file.display()))?;
                let r = client::put_demo(&mut c, &demo).await?;
                let info = r.info.unwrap_or_default();
                if args.json {
                    println!(
                        "{}",
                        serde_json::json!({"id": info.id, "existed": r.existed, "read_as": notes})
                    );
                } else {
                    for n in notes {
                        eprintln!("read {}: {n}", file.display());
                    }
                    println!(
                        "{} {}",
                        info.id,
                        if r.existed {
                            "(already stored)"
                        } else {
                            "stored"
                        }
                    );
                }
            }
            DemosCommand::Export { id, file } => {
                let (_, demo) = client::get_demo(&mut c, id).await?;
                super::write_file(file, &pofd_demo_store::npz::export(&demo)?)?;
                if !args.json {
                    println!(
                        "wrote {} ({} steps, {} episodes)",
                        file.display(),
                        demo.len(),
                        demo.episode_lengths.len()
                    );
                }
            }
            DemosCommand::Rm { id } => {
                let deleted = client::delete_demo(&mut c, id).await?;
                anyhow::ensure!(deleted, "no demonstration with id `{id}`");
                if !args.json {
                    println!("deleted {id}");
                }
            }
        }
        Ok(())
    })
}

pub fn checkpoints(args: &StoreArgs, cmd: &CheckpointsCommand) -> anyhow::Result<()> {
    runtime()?.block_on(async {
        let mut c = connect(args).await?;
        match cmd {
            CheckpointsCommand::Ls { run } => {
                let req = pb::ListCheckpointsRequest {
                    run_id: run.clone().unwrap_or_default(),
                };
                let list = c
                    .list_checkpoints(req)
                    .await
                    .map_err(pofd_demo_store::Error::from)?
                    .into_inner()
                    .checkpoints;
                if args.json {
                    let rows: Vec<_> = list.iter().map(checkpoint_json).collect();
                    println!("{}", serde_json::to_string_pretty(&rows)?);
                } else {
                    println!(
                        "{:<24} {:>8} {:>10} {:>12} {:>12} {:>10}  env",
                        "run", "version", "iteration", "env steps", "return", "bytes"
                    );
                    for k in &list {
                        let mean = (!k.recent_returns.is_empty()).then(|| {
                            k.recent_returns.iter().sum::<f64>() / k.recent_returns.len() as f64
                        });
                        println!(
                            "{:<24} {:>8} {:>10} {:>12} {:>12} {:>10}  {}",
                            k.run_id,
                            k.version,
                            k.iteration,
                            k.env_steps,
                            fmt_opt(mean),
                            k.size_bytes,
                            k.env_id
                        );
                    }
                }
            }
            CheckpointsCommand::Put { file, run, version } => {
                let ckpt = pofd_learner::checkpoint::Checkpoint::load(file)?;
                let m = &ckpt.meta;
                let info = pb::CheckpointInfo {
                    run_id: run.clone(),
                    version: version.unwrap_or(m.policy_version),
                    env_id: m.config.env.clone(),
                    iteration: m.iteration as u64,
                    env_steps: m.env_steps,
                    recent_returns: m.recent_returns.clone(),
                    ..Default::default()
                };
                let r = client::put_checkpoint(&mut c, info, ckpt.to_bytes()).await?;
                let info = r.info.unwrap_or_default();
                if args.json {
                    println!("{}", checkpoint_json(&info));
                } else {
                    println!(
                        "{} run {} version {} ({} bytes)",
                        if r.existed {
                            "already stored:"
                        } else {
                            "stored"
                        },
                        info.run_id,
                        info.version,
                        info.size_bytes
                    );
                }
            }
            CheckpointsCommand::Rm { run, version, .. } => {
                let deleted = client::delete_checkpoints(&mut c, run, *version).await?;
                anyhow::ensure!(
                    deleted > 0,
                    "run `{run}` has no checkpoint{}",
                    version.map_or(String::new(), |v| format!(" version {v}"))
                );
                if args.json {
                    println!("{}", serde_json::json!({ "deleted": deleted }));
                } else {
                    println!(
                        "deleted {deleted} checkpoint{} of {run}",
                        if deleted == 1 { "" } else { "s" }
                    );
                }
            }
            CheckpointsCommand::Get { run, version, out } => {
                let (info, data) = client::get_checkpoint(&mut c, run, *version).await?;
                super::write_file(out, &data)?;
                if args.json {
                    println!("{}", checkpoint_json(&info));
                } else {
                    println!(
                        "wrote {} (run {}, version {}, {} bytes)",
                        out.display(),
                        info.run_id,
                        info.version,
                        data.len()
                    );
                }
            }
        }
        Ok(())
    })
}
