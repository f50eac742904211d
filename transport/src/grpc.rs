//! gRPC for actors on other hosts: `pofd.v1.ActorService`, served by the learner beside its
//! PolicyService. Chunks travel as a client stream (one encoded chunk per message, the same
//! bytes as over shared memory, validated by the same learner code), weights as a server
//! stream that starts with the newest. Both calls carry the actor's bearer token, over TLS
//! when the learner's URL is `https://`.
//!
//! - Learner side: [`actor_service`] gives the tonic service plus the learner's ends, a
//!   [`ChunkRx`] (an in-process queue the streams feed) and a [`WeightsTx`] (a watch channel).
//! - Actor side: [`GrpcChunkTx`] and [`GrpcWeightsRx`], synchronous over their own runtime so
//!   the actor loop stays the same; both reconnect by themselves after a learner restart.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use pofd_proto::auth::Auth;
use pofd_proto::remote::{AuthedChannel, Remote, chain, refused_by_tls};
use pofd_proto::v1 as pb;
use pofd_proto::v1::actor_service_client::ActorServiceClient;
use pofd_proto::v1::actor_service_server::{ActorService, ActorServiceServer};
use tokio::sync::{mpsc, watch};
use tonic::{Request, Response, Status, Streaming};

use crate::inproc::{self, InprocChunkRx, InprocChunkTx};
use crate::{ChunkTx, Error, WeightsRx, WeightsTx};

/// Largest gRPC message: a chunk is at most `wire::MAX_CHUNK_BYTES`.
pub const MAX_MESSAGE_BYTES: usize = pofd_core::wire::MAX_CHUNK_BYTES + 1024;

fn grpc(what: &'static str) -> impl Fn(String) -> Error {
    move |detail| Error::Grpc { what, detail }
}

/// The learner's ActorService.
pub struct ActorServer {
    run_id: String,
    chunks: InprocChunkTx,
    weights: watch::Receiver<Option<Arc<Vec<u8>>>>,
    auth: Auth,
}

/// The learner's end of the weights: publishing replaces the newest.
pub struct GrpcWeightsTx(watch::Sender<Option<Arc<Vec<u8>>>>);

impl WeightsTx for GrpcWeightsTx {
    fn publish(&mut self, weights: &[u8]) -> Result<(), Error> {
        self.0.send_replace(Some(Arc::new(weights.to_vec())));
        Ok(())
    }

    fn refresh(&mut self) -> Result<(), Error> {
        Ok(()) // a new stream starts with the newest value anyway
    }
}

/// The service and the learner's ends of it; `buffer` chunks are held before the oldest is
/// dropped (like the shared-memory buffer).
pub fn actor_service(
    run_id: &str,
    auth: Auth,
    buffer: usize,
) -> (
    ActorServiceServer<ActorServer>,
    InprocChunkRx,
    GrpcWeightsTx,
) {
    let (chunks, rx) = inproc::chunk_channel(buffer);
    let (weights_tx, weights) = watch::channel(None);
    let server = ActorServer {
        run_id: run_id.into(),
        chunks,
        weights,
        auth,
    };
    let service = ActorServiceServer::new(server)
        .max_decoding_message_size(MAX_MESSAGE_BYTES)
        .max_encoding_message_size(MAX_MESSAGE_BYTES);
    (service, rx, GrpcWeightsTx(weights_tx))
}

#[tonic::async_trait]
impl ActorService for ActorServer {
    async fn stream_chunks(
        &self,
        request: Request<Streaming<pb::ChunkMessage>>,
    ) -> Result<Response<pb::StreamChunksResponse>, Status> {
        self.auth.check(request.metadata(), "an actor")?;
        let mut stream = request.into_inner();
        let mut tx = self.chunks.clone();
        // The learner dropping its weights end means it is stopping: streams end then, or
        // the server's graceful shutdown would wait for actors that never hang up.
        let mut learner = self.weights.clone();
        let mut received = 0;
        loop {
            tokio::select! {
                msg = stream.message() => {
                    let Some(msg) = msg? else { break };
                    // The learner decodes and validates; here a chunk is only bytes.
                    tx.send(&msg.chunk)
                        .map_err(|e| Status::unavailable(e.to_string()))?;
                    received += 1;
                }
                changed = learner.changed() => {
                    if changed.is_err() {
                        return Err(Status::unavailable("the learner is stopping"));
                    }
                }
            }
        }
        Ok(Response::new(pb::StreamChunksResponse { received }))
    }

    type WatchWeightsStream =
        tokio_stream::wrappers::ReceiverStream<Result<pb::WeightsMessage, Status>>;

    async fn watch_weights(
        &self,
        request: Request<pb::WatchWeightsRequest>,
    ) -> Result<Response<Self::WatchWeightsStream>, Status> {
        self.auth.check(request.metadata(), "an actor")?;
        let run = &request.get_ref().run_id;
        if *run != self.run_id {
            return Err(Status::failed_precondition(format!(
                "run_id: this learner trains run `{}`, not `{run}`",
                self.run_id
            )));
        }
        let mut weights = self.weights.clone();
        let (tx, rx) = mpsc::channel(2);
        tokio::spawn(async move {
            loop {
                let newest = weights.borrow_and_update().clone();
                if let Some(w) = newest {
                    let msg = pb::WeightsMessage {
                        weights: w.as_ref().clone().into(),
                    };
                    if tx.send(Ok(msg)).await.is_err() {
                        return;
                    }
                }
                if weights.changed().await.is_err() {
                    return;
                }
            }
        });
        Ok(Response::new(tokio_stream::wrappers::ReceiverStream::new(
            rx,
        )))
    }
}

fn runtime() -> Result<tokio::runtime::Runtime, Error> {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .map_err(|e| grpc("runtime")(e.to_string()))
}

fn channel(runtime: &tokio::runtime::Runtime, learner: &Remote) -> Result<AuthedChannel, Error> {
    let _guard = runtime.enter();
    learner
        .connect_lazy()
        .map_err(|e| grpc("learner")(e.to_string()))
}

/// A chunk stream in flight: where chunks go, and the call that ends with the stream.
type OpenStream = (
    mpsc::Sender<pb::ChunkMessage>,
    tokio::task::JoinHandle<Result<(), Status>>,
);

/// An actor's chunk stream to a learner.
pub struct GrpcChunkTx {
    runtime: tokio::runtime::Runtime,
    channel: AuthedChannel,
    stream: Option<OpenStream>,
    /// Why the last stream ended, for the actor's log.
    pub last_error: Option<String>,
}

impl GrpcChunkTx {
    pub fn connect(learner: &Remote) -> Result<GrpcChunkTx, Error> {
        let runtime = runtime()?;
        let channel = channel(&runtime, learner)?;
        Ok(GrpcChunkTx {
            runtime,
            channel,
            stream: None,
            last_error: None,
        })
    }

    fn open_stream(&mut self) {
        let (tx, rx) = mpsc::channel(2);
        let mut client = ActorServiceClient::new(self.channel.clone())
            .max_encoding_message_size(MAX_MESSAGE_BYTES)
            .max_decoding_message_size(MAX_MESSAGE_BYTES);
        let req = Request::new(tokio_stream::wrappers::ReceiverStream::new(rx));
        let task = self
            .runtime
            .spawn(async move { client.stream_chunks(req).await.map(|_| ()) });
        self.stream = Some((tx, task));
    }
}

impl ChunkTx for GrpcChunkTx {
    /// 1 once the chunk is handed to a live stream; 0 while no learner answers (the stream
    /// ended: it is reopened on the next send).
    fn send(&mut self, chunk: &[u8]) -> Result<usize, Error> {
        if let Some((_, task)) = &self.stream
            && task.is_finished()
        {
            let (_, task) = self.stream.take().expect("checked");
            self.last_error = match self.runtime.block_on(task) {
                Ok(Ok(())) => Some("the learner closed the stream".into()),
                Ok(Err(status)) => {
                    if status.code() == tonic::Code::Unauthenticated {
                        return Err(grpc("chunk stream")(status.message().to_string()));
                    }
                    if refused_by_tls(&status) {
                        return Err(grpc("chunk stream")(chain(&status)));
                    }
                    Some(format!("{}: {}", status.code(), status.message()))
                }
                Err(e) => Some(e.to_string()),
            };
            return Ok(0);
        }
        if self.stream.is_none() {
            self.open_stream();
        }
        let (tx, _) = self.stream.as_ref().expect("opened");
        let msg = pb::ChunkMessage {
            chunk: chunk.to_vec().into(),
        };
        // Waits while HTTP/2 flow control holds the stream back, not longer than a second.
        let sent = self
            .runtime
            .block_on(async { tokio::time::timeout(Duration::from_secs(1), tx.send(msg)).await });
        Ok(usize::from(matches!(sent, Ok(Ok(())))))
    }
}

/// An actor's view of the learner's weights: a background stream keeps the newest.
pub struct GrpcWeightsRx {
    _runtime: tokio::runtime::Runtime,
    newest: Arc<Mutex<Option<Vec<u8>>>>,
    refused: Arc<Mutex<Option<String>>>,
}

impl GrpcWeightsRx {
    pub fn connect(learner: &Remote, run_id: &str) -> Result<GrpcWeightsRx, Error> {
        let runtime = runtime()?;
        let channel = channel(&runtime, learner)?;
        let newest = Arc::new(Mutex::new(None));
        let refused = Arc::new(Mutex::new(None));
        let (slot, refusal, run) = (newest.clone(), refused.clone(), run_id.to_string());
        runtime.spawn(async move {
            loop {
                let mut client = ActorServiceClient::new(channel.clone())
                    .max_decoding_message_size(MAX_MESSAGE_BYTES);
                let req = pb::WatchWeightsRequest {
                    run_id: run.clone(),
                };
                match client.watch_weights(req).await {
                    Ok(stream) => {
                        let mut stream = stream.into_inner();
                        while let Ok(Some(msg)) = stream.message().await {
                            *slot.lock().expect("weights slot") = Some(msg.weights.to_vec());
                        }
                    }
                    Err(status)
                        if matches!(
                            status.code(),
                            tonic::Code::Unauthenticated | tonic::Code::FailedPrecondition
                        ) =>
                    {
                        *refusal.lock().expect("refusal") = Some(status.message().to_string());
                        return;
                    }
                    Err(status) if refused_by_tls(&status) => {
                        *refusal.lock().expect("refusal") = Some(chain(&status));
                        return;
                    }
                    Err(_) => {} // not up yet, or restarting
                }
                tokio::time::sleep(Duration::from_millis(200)).await;
            }
        });
        Ok(GrpcWeightsRx {
            _runtime: runtime,
            newest,
            refused,
        })
    }
}

impl WeightsRx for GrpcWeightsRx {
    fn newest(&mut self) -> Result<Option<Vec<u8>>, Error> {
        if let Some(why) = self.refused.lock().expect("refusal").clone() {
            return Err(grpc("weights stream")(why));
        }
        Ok(self.newest.lock().expect("weights slot").take())
    }
}
