//! `pofd actor`: an actor process of a distributed run. It steps its envs with the newest
//! weights and sends chunks to the learner over shared memory (on this host) or gRPC.

use std::path::PathBuf;
use std::sync::atomic::Ordering;

use pofd_actor::VecEnv;
use pofd_actor::rollout::Rollout;
use pofd_actor::runner::{self, ActorOptions};
use pofd_core::link::{ChunkTx, WeightsRx};
use pofd_core::wire::{self, ChunkHeader};
use pofd_transport::{grpc, shm};

use crate::config::{ConfigArgs, resolve_config};
use crate::signals::shutdown_flag;

/// How an actor reaches its learner.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Transport {
    /// iceoryx2 shared memory: the learner is on this host.
    Shm,
    /// gRPC: the learner at --learner, anywhere.
    Grpc,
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
    /// shm (the learner on this host) or grpc (the learner at --learner, anywhere).
    #[arg(long, value_enum, default_value_t = Transport::Shm)]
    transport: Transport,
    /// The learner's URL, for --transport grpc.
    #[arg(long)]
    learner: Option<String>,
    /// Bearer token file for a learner that requires one (--transport grpc).
    #[arg(long)]
    token_file: Option<PathBuf>,
    /// TLS to an https:// learner (--transport grpc).
    #[command(flatten)]
    tls: crate::secure::TlsArgs,
    /// Started by `pofd up`: exit when it is gone.
    #[arg(long, hide = true)]
    supervised: bool,
}

pub fn run(args: &ActorArgs) -> anyhow::Result<()> {
    let config = resolve_config(&args.config, false)?;
    let sparse = config.sparse_spec()?;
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
    let chunk_bytes =
        wire::encoded_len(config.rollout.steps, envs, spec.obs_dim, spec.action_dim());
    let (mut chunks, mut weights): (Box<dyn ChunkTx>, Box<dyn WeightsRx>) = match args.transport {
        Transport::Shm => {
            anyhow::ensure!(
                args.learner.is_none() && args.token_file.is_none() && args.tls.tls.is_none(),
                "--learner, --token-file and --tls are for --transport grpc"
            );
            (
                Box::new(shm::ShmChunkTx::open(&args.run, actor_id, chunk_bytes)?),
                Box::new(shm::ShmWeightsRx::open(&args.run, actor_id)?),
            )
        }
        Transport::Grpc => {
            let url = args
                .learner
                .as_deref()
                .ok_or_else(|| anyhow::anyhow!("--transport grpc needs --learner URL"))?;
            let learner = args
                .tls
                .remote(url, crate::secure::token(args.token_file.as_deref())?)?;
            (
                Box::new(grpc::GrpcChunkTx::connect(&learner)?),
                Box::new(grpc::GrpcWeightsRx::connect(&learner, &args.run)?),
            )
        }
    };
    let opts = ActorOptions {
        header: ChunkHeader {
            run_id: args.run.clone(),
            env_id: spec.id.into(),
            sparse: sparse.as_ref().map(ToString::to_string),
        },
        rollout_steps: config.rollout.steps,
        // Shared memory and gRPC lose a chunk when a learner restarts.
        lossless: false,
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
