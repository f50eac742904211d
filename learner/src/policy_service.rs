//! PolicyService: the live policy over gRPC. The learner loop publishes a [`Snapshot`]
//! after every update into a [`LivePolicy`] (a watch channel, so the loop never waits on a
//! client); `GetPolicyInfo`, `Act` and `WatchPolicy` read the newest one. `pofd serve`
//! runs the same service over a checkpoint's fixed snapshot. Other services can share the
//! address (the learner's ActorService for gRPC actors), handed in as tonic `Routes`.

use std::future::Future;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use pofd_core::EnvSpec;
use pofd_core::policy::Agent;
use pofd_core::policy::agent::Decision;
use pofd_core::policy::weights::PolicyWeights;
use pofd_proto::auth::Guard;
use pofd_proto::v1 as pb;
use pofd_proto::v1::policy_service_server::{PolicyService, PolicyServiceServer};
use rand::SeedableRng;
use tokio::net::TcpListener;
use tokio::sync::watch;
use tonic::{Request, Response, Status};

use crate::Error;
use crate::Learner;
use crate::checkpoint::Checkpoint;

/// Most values one `Act` request may carry (a batch of observations).
pub const MAX_ACT_VALUES: usize = 1 << 20;

/// One published policy and where training stood.
#[derive(Debug, Clone)]
pub struct Snapshot {
    pub weights: PolicyWeights,
    pub iteration: u64,
    pub env_steps: u64,
    pub recent_returns: Vec<f64>,
}

impl Snapshot {
    /// Where `learner` stands, with `weights` (its current ones, already extracted).
    pub fn of(learner: &Learner, weights: PolicyWeights) -> Snapshot {
        Snapshot {
            weights,
            iteration: learner.iteration() as u64,
            env_steps: learner.env_steps(),
            recent_returns: learner.recent_returns(),
        }
    }

    pub fn from_checkpoint(ckpt: &Checkpoint) -> Result<Snapshot, Error> {
        Ok(Snapshot {
            weights: PolicyWeights::from_bytes(&ckpt.weights)?,
            iteration: ckpt.meta.iteration as u64,
            env_steps: ckpt.meta.env_steps,
            recent_returns: ckpt.meta.recent_returns.clone(),
        })
    }

    fn mean_return(&self) -> Option<f64> {
        let r = &self.recent_returns;
        (!r.is_empty()).then(|| r.iter().sum::<f64>() / r.len() as f64)
    }

    fn version(&self) -> pb::PolicyVersion {
        pb::PolicyVersion {
            version: self.weights.version,
            iteration: self.iteration,
            env_steps: self.env_steps,
            mean_return: self.mean_return(),
        }
    }
}

/// The publishing end, held by the learner loop.
pub struct LivePolicy(watch::Sender<Arc<Snapshot>>);

impl LivePolicy {
    pub fn new(first: Snapshot) -> LivePolicy {
        LivePolicy(watch::Sender::new(Arc::new(first)))
    }

    pub fn publish(&self, snapshot: Snapshot) {
        self.0.send_replace(Arc::new(snapshot));
    }
}

/// An agent and the policy version it was built from.
type VersionedAgent = (u64, Arc<Agent>);

/// The service over the newest snapshot.
pub struct PolicyServer {
    run_id: String,
    algo: String,
    spec: &'static EnvSpec,
    live: watch::Receiver<Arc<Snapshot>>,
    /// The agent built from the newest weights, rebuilt when the version changes.
    agent: Arc<Mutex<Option<VersionedAgent>>>,
    fresh_seeds: Arc<AtomicU64>,
}

impl PolicyServer {
    pub fn new(
        run_id: &str,
        algo: &str,
        spec: &'static EnvSpec,
        live: &LivePolicy,
    ) -> PolicyServer {
        let clock = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as u64);
        PolicyServer {
            run_id: run_id.into(),
            algo: algo.into(),
            spec,
            live: live.0.subscribe(),
            agent: Arc::new(Mutex::new(None)),
            fresh_seeds: Arc::new(AtomicU64::new(clock)),
        }
    }
}

fn invalid(msg: String) -> Status {
    Status::invalid_argument(msg)
}

#[tonic::async_trait]
impl PolicyService for PolicyServer {
    async fn get_policy_info(
        &self,
        _: Request<pb::GetPolicyInfoRequest>,
    ) -> Result<Response<pb::PolicyInfo>, Status> {
        let s = self.live.borrow().clone();
        Ok(Response::new(pb::PolicyInfo {
            run_id: self.run_id.clone(),
            spec: Some(pofd_proto::convert::env_spec(self.spec)),
            version: s.weights.version,
            iteration: s.iteration,
            env_steps: s.env_steps,
            recent_returns: s.recent_returns.clone(),
            algo: self.algo.clone(),
        }))
    }

    async fn act(
        &self,
        request: Request<pb::ActRequest>,
    ) -> Result<Response<pb::ActResponse>, Status> {
        let req = request.into_inner();
        let dim = self.spec.obs_dim;
        let n = req.observations.len();
        if n == 0 || !n.is_multiple_of(dim) {
            return Err(invalid(format!(
                "observations: {n} values is not a whole number of rows of {dim} (the observation size of {})",
                self.spec.id
            )));
        }
        if n > MAX_ACT_VALUES {
            return Err(invalid(format!(
                "observations: {n} values is over the limit of {MAX_ACT_VALUES} per request"
            )));
        }
        if let Some(i) = req.observations.iter().position(|x| !x.is_finite()) {
            return Err(invalid(format!(
                "observations: value {i} (row {}, column {}) is not finite",
                i / dim,
                i % dim
            )));
        }
        let snapshot = self.live.borrow().clone();
        let version = snapshot.weights.version;
        let cache = self.agent.clone();
        let seed = req.seed.unwrap_or_else(|| {
            self.fresh_seeds
                .fetch_add(0x9e37_79b9_7f4a_7c15, Ordering::Relaxed)
        });
        let decision = tokio::task::spawn_blocking(move || {
            let agent = {
                let mut slot = cache.lock().expect("agent cache");
                match &*slot {
                    Some((v, a)) if *v == version => a.clone(),
                    _ => {
                        let a = Arc::new(snapshot.weights.agent.clone());
                        *slot = Some((version, a.clone()));
                        a
                    }
                }
            };
            let mut normalized = Vec::new();
            snapshot
                .weights
                .normalizer
                .normalize(&req.observations, &mut normalized);
            let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
            let mut decision = Decision::default();
            agent.decide(&normalized, req.deterministic, &mut rng, &mut decision);
            decision
        })
        .await
        .map_err(|e| Status::internal(format!("act: {e}")))?;
        Ok(Response::new(pb::ActResponse {
            actions: decision.env_actions,
            action_dim: self.spec.action_dim() as u32,
            version,
        }))
    }

    type WatchPolicyStream =
        tokio_stream::wrappers::ReceiverStream<Result<pb::PolicyVersion, Status>>;

    async fn watch_policy(
        &self,
        _: Request<pb::WatchPolicyRequest>,
    ) -> Result<Response<Self::WatchPolicyStream>, Status> {
        let mut live = self.live.clone();
        let (tx, rx) = tokio::sync::mpsc::channel(16);
        tokio::spawn(async move {
            loop {
                let v = live.borrow_and_update().version();
                if tx.send(Ok(v)).await.is_err() {
                    return; // the client hung up
                }
                if live.changed().await.is_err() {
                    return; // the publisher is gone: the stream ends
                }
            }
        });
        Ok(Response::new(tokio_stream::wrappers::ReceiverStream::new(
            rx,
        )))
    }
}

/// Serves the policy, health and reflection on `listener` until `shutdown` resolves, TLS
/// and the policy's token as `guard` says (health and reflection stay open to probes).
pub async fn serve(
    listener: TcpListener,
    server: PolicyServer,
    extra: tonic::service::Routes,
    guard: Guard,
    shutdown: impl Future<Output = ()> + Send,
) -> Result<(), Error> {
    let (health, health_service) = tonic_health::server::health_reporter();
    health
        .set_serving::<PolicyServiceServer<PolicyServer>>()
        .await;
    let reflection = tonic_reflection::server::Builder::configure()
        .register_encoded_file_descriptor_set(pb::FILE_DESCRIPTOR_SET)
        .build_v1()
        .map_err(|e| Error::Serve(format!("reflection: {e}")))?;
    let auth = guard.auth;
    let policy = PolicyServiceServer::with_interceptor(server, move |req: Request<()>| {
        auth.check(req.metadata(), "the policy")?;
        Ok(req)
    });
    let routes = extra
        .add_service(health_service)
        .add_service(reflection)
        .add_service(policy);
    pofd_proto::tls::server(guard.tls.as_ref())
        .map_err(|e| Error::Serve(e.to_string()))?
        .add_routes(routes)
        .serve_with_incoming_shutdown(
            tonic::transport::server::TcpIncoming::from(listener).with_nodelay(Some(true)),
            shutdown,
        )
        .await
        .map_err(|e| Error::Serve(e.to_string()))
}

/// How long a stopping server waits for open streams.
const SHUTDOWN_GRACE: std::time::Duration = std::time::Duration::from_secs(2);

/// The service on its own runtime thread, for the synchronous learner loop; dropping it
/// stops the server.
pub struct PolicyEndpoint {
    pub addr: SocketAddr,
    stop: Option<tokio::sync::watch::Sender<bool>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl PolicyEndpoint {
    /// Serves the policy, and the `extra` services beside it (the ActorService of gRPC
    /// actors, from `pofd-transport`).
    pub fn start(
        listen: SocketAddr,
        server: PolicyServer,
        extra: tonic::service::Routes,
        guard: Guard,
    ) -> Result<PolicyEndpoint, Error> {
        // TLS material that does not load fails the start, not the serving thread.
        pofd_proto::tls::server(guard.tls.as_ref()).map_err(|e| Error::Serve(e.to_string()))?;
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .enable_all()
            .build()
            .map_err(|e| Error::Serve(e.to_string()))?;
        let listener = runtime
            .block_on(TcpListener::bind(listen))
            .map_err(|e| Error::Serve(format!("cannot listen on {listen}: {e}")))?;
        let addr = listener
            .local_addr()
            .map_err(|e| Error::Serve(e.to_string()))?;
        let (stop, stopped) = tokio::sync::watch::channel(false);
        let thread = std::thread::spawn(move || {
            let mut graceful = stopped.clone();
            let shutdown = async move {
                let _ = graceful.changed().await;
            };
            // Streams that outlive the stop (a client watching) get a grace period, then
            // the runtime goes with them.
            let mut hard = stopped;
            let deadline = async move {
                let _ = hard.changed().await;
                tokio::time::sleep(SHUTDOWN_GRACE).await;
            };
            let result = runtime.block_on(async {
                tokio::select! {
                    r = serve(listener, server, extra, guard, shutdown) => r,
                    () = deadline => Ok(()),
                }
            });
            if let Err(e) = result {
                eprintln!("pofd: {e}");
            }
            runtime.shutdown_background();
        });
        Ok(PolicyEndpoint {
            addr,
            stop: Some(stop),
            thread: Some(thread),
        })
    }
}

impl Drop for PolicyEndpoint {
    fn drop(&mut self) {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(true);
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
