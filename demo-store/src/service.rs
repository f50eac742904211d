//! The DemoStore gRPC service over [`Storage`].
//!
//! Puts arrive as client streams of pieces, are assembled in memory up to a size limit and
//! within the store's upload budget (all puts' bytes at once), validated, and committed in
//! one transaction when the stream ends; nothing is stored when the stream breaks or
//! validation fails. Gets stream the info, then pieces of the payload.

use std::pin::Pin;
use std::sync::Arc;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use bytes::Bytes;
use pofd_proto::v1 as pb;
use pofd_proto::v1::demo_store_server::DemoStore;
use tokio_stream::Stream;
use tonic::{Request, Response, Status, Streaming};

use crate::Error;
use crate::auth::Auth;
use crate::convert::{decode_demo, demo_info};
use crate::storage::Storage;
use pofd_proto::convert::content_hash;

/// Payload pieces on the wire (well under gRPC's 4 MiB default message limit).
pub const PIECE_BYTES: usize = 1 << 20;
pub const MAX_DEMO_BYTES: usize = 512 << 20;
pub const MAX_CHECKPOINT_BYTES: usize = 1 << 30;
const MAX_RUN_ID: usize = 128;

type PieceStream<T> = Pin<Box<dyn Stream<Item = Result<T, Status>> + Send>>;

#[derive(Clone)]
pub struct DemoStoreService {
    storage: Storage,
    auth: Auth,
    uploads: UploadBudget,
}

/// The bytes all puts may hold in memory at once. A put that finds no room waits a while
/// (10 s by default) for other puts to finish, then is refused with RESOURCE_EXHAUSTED (the
/// learner retries its checkpoints), so the store's memory stays bounded under any load and
/// puts that hold part of the budget each can never wait on one another for good.
#[derive(Clone)]
pub struct UploadBudget {
    room: Arc<tokio::sync::Semaphore>,
    bytes: usize,
    wait: Duration,
}

/// How long a put waits for room in the upload budget, unless told otherwise.
pub const UPLOAD_WAIT: Duration = Duration::from_secs(10);

impl UploadBudget {
    /// A budget of `bytes`, a put waiting up to `wait` for room (a budget under
    /// [`MAX_CHECKPOINT_BYTES`] refuses the largest checkpoints whatever the load).
    pub fn new(bytes: usize, wait: Duration) -> UploadBudget {
        UploadBudget {
            room: Arc::new(tokio::sync::Semaphore::new(bytes)),
            bytes,
            wait,
        }
    }

    /// Adds `n` bytes to what `held` reserves.
    async fn reserve(
        &self,
        held: &mut Option<tokio::sync::OwnedSemaphorePermit>,
        n: usize,
    ) -> Result<(), Status> {
        let n = u32::try_from(n).map_err(|_| Status::invalid_argument("data: piece too large"))?;
        let permit = tokio::time::timeout(self.wait, self.room.clone().acquire_many_owned(n))
            .await
            .map_err(|_| {
                Status::resource_exhausted(format!(
                    "the store holds its upload budget of {} MiB in other puts; retry",
                    self.bytes >> 20
                ))
            })?
            .map_err(|_| Status::unavailable("the store is stopping"))?;
        match held {
            Some(h) => h.merge(permit),
            None => *held = Some(permit),
        }
        Ok(())
    }
}

impl Default for UploadBudget {
    fn default() -> UploadBudget {
        UploadBudget::new(DEFAULT_UPLOAD_BUDGET, UPLOAD_WAIT)
    }
}

/// The upload budget unless told otherwise: two of the largest checkpoints.
pub const DEFAULT_UPLOAD_BUDGET: usize = 2 * MAX_CHECKPOINT_BYTES;

fn now_ms() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as i64)
}

fn pieces<T: Send + 'static>(head: T, data: Vec<u8>, wrap: fn(Bytes) -> T) -> PieceStream<T> {
    let data = Bytes::from(data);
    let mut items = vec![Ok(head)];
    let mut at = 0;
    while at < data.len() {
        let end = (at + PIECE_BYTES).min(data.len());
        items.push(Ok(wrap(data.slice(at..end))));
        at = end;
    }
    Box::pin(tokio_stream::iter(items))
}

async fn blocking<T: Send + 'static>(
    f: impl FnOnce() -> Result<T, Error> + Send + 'static,
) -> Result<T, Status> {
    tokio::task::spawn_blocking(f)
        .await
        .map_err(|e| Status::internal(format!("storage task: {e}")))?
        .map_err(Status::from)
}

fn check_run_id(run_id: &str) -> Result<(), Status> {
    let ok = !run_id.is_empty()
        && run_id.len() <= MAX_RUN_ID
        && run_id
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "._-".contains(c));
    if ok {
        Ok(())
    } else {
        Err(Status::invalid_argument(format!(
            "run_id: `{run_id}` must be 1-{MAX_RUN_ID} characters of A-Z a-z 0-9 . _ -"
        )))
    }
}

impl DemoStoreService {
    pub fn new(storage: Storage, auth: Auth, uploads: UploadBudget) -> DemoStoreService {
        DemoStoreService {
            storage,
            auth,
            uploads,
        }
    }
}

#[tonic::async_trait]
impl DemoStore for DemoStoreService {
    async fn put_demo(
        &self,
        request: Request<Streaming<pb::PutDemoChunk>>,
    ) -> Result<Response<pb::PutDemoResponse>, Status> {
        self.auth.check_write(request.metadata())?;
        let mut stream = request.into_inner();
        let mut payload = Vec::new();
        let mut reserved = None;
        while let Some(piece) = stream.message().await? {
            if payload.len() + piece.data.len() > MAX_DEMO_BYTES {
                return Err(Status::invalid_argument(format!(
                    "data: the demonstration is over the {MAX_DEMO_BYTES}-byte limit"
                )));
            }
            self.uploads
                .reserve(&mut reserved, piece.data.len())
                .await?;
            payload.extend_from_slice(&piece.data);
        }
        let demo = decode_demo(&payload)?;
        let mut info = demo_info(&demo, &payload);
        info.created_at_unix_ms = now_ms();
        let storage = self.storage.clone();
        let (info, existed) = blocking(move || storage.put_demo(&info, &payload)).await?;
        Ok(Response::new(pb::PutDemoResponse {
            info: Some(info),
            existed,
        }))
    }

    async fn list_demos(
        &self,
        request: Request<pb::ListDemosRequest>,
    ) -> Result<Response<pb::ListDemosResponse>, Status> {
        self.auth.check_read(request.metadata())?;
        let r = request.into_inner();
        if !r.env_id.is_empty() {
            pofd_core::env::spec(&r.env_id)
                .map_err(|e| Status::invalid_argument(format!("env_id: {e}")))?;
        }
        for (name, v) in [("min_return", r.min_return), ("max_return", r.max_return)] {
            if v.is_some_and(f64::is_nan) {
                return Err(Status::invalid_argument(format!("{name}: NaN")));
            }
        }
        let storage = self.storage.clone();
        let mut demos = blocking(move || storage.list_demos()).await?;
        demos.retain(|d| {
            (r.env_id.is_empty() || d.env_id == r.env_id)
                && r.min_return
                    .is_none_or(|lo| d.dense_return.is_some_and(|x| x >= lo))
                && r.max_return
                    .is_none_or(|hi| d.dense_return.is_some_and(|x| x <= hi))
        });
        demos.sort_by(|a, b| {
            a.created_at_unix_ms
                .cmp(&b.created_at_unix_ms)
                .then(a.id.cmp(&b.id))
        });
        Ok(Response::new(pb::ListDemosResponse { demos }))
    }

    type GetDemoStream = PieceStream<pb::GetDemoChunk>;

    async fn get_demo(
        &self,
        request: Request<pb::GetDemoRequest>,
    ) -> Result<Response<Self::GetDemoStream>, Status> {
        self.auth.check_read(request.metadata())?;
        let id = request.into_inner().id;
        let storage = self.storage.clone();
        let lookup = id.clone();
        let (info, data) = blocking(move || storage.get_demo(&lookup))
            .await?
            .ok_or_else(|| Status::not_found(format!("no demonstration with id `{id}`")))?;
        let head = pb::GetDemoChunk {
            part: Some(pb::get_demo_chunk::Part::Info(info)),
        };
        Ok(Response::new(pieces(head, data, |b| pb::GetDemoChunk {
            part: Some(pb::get_demo_chunk::Part::Data(b)),
        })))
    }

    async fn delete_demo(
        &self,
        request: Request<pb::DeleteDemoRequest>,
    ) -> Result<Response<pb::DeleteDemoResponse>, Status> {
        self.auth.check_write(request.metadata())?;
        let id = request.into_inner().id;
        let storage = self.storage.clone();
        let deleted = blocking(move || storage.delete_demo(&id)).await?;
        Ok(Response::new(pb::DeleteDemoResponse { deleted }))
    }

    async fn put_checkpoint(
        &self,
        request: Request<Streaming<pb::PutCheckpointChunk>>,
    ) -> Result<Response<pb::PutCheckpointResponse>, Status> {
        use pb::put_checkpoint_chunk::Part;
        self.auth.check_write(request.metadata())?;
        let mut stream = request.into_inner();
        let mut info = match stream.message().await? {
            Some(pb::PutCheckpointChunk {
                part: Some(Part::Info(info)),
            }) => info,
            _ => {
                return Err(Status::invalid_argument(
                    "info: the first message of PutCheckpoint must carry the checkpoint info",
                ));
            }
        };
        check_run_id(&info.run_id)?;
        pofd_core::env::spec(&info.env_id)
            .map_err(|e| Status::invalid_argument(format!("env_id: {e}")))?;
        if let Some(i) = info.recent_returns.iter().position(|x| !x.is_finite()) {
            return Err(Status::invalid_argument(format!(
                "recent_returns: entry {i} is not finite"
            )));
        }
        let mut payload = Vec::new();
        let mut reserved = None;
        while let Some(piece) = stream.message().await? {
            match piece.part {
                Some(Part::Data(d)) => {
                    if payload.len() + d.len() > MAX_CHECKPOINT_BYTES {
                        return Err(Status::invalid_argument(format!(
                            "data: the checkpoint is over the {MAX_CHECKPOINT_BYTES}-byte limit"
                        )));
                    }
                    self.uploads.reserve(&mut reserved, d.len()).await?;
                    payload.extend_from_slice(&d);
                }
                _ => {
                    return Err(Status::invalid_argument(
                        "data: only payload pieces may follow the info",
                    ));
                }
            }
        }
        if payload.is_empty() {
            return Err(Status::invalid_argument(
                "data: the checkpoint payload is empty",
            ));
        }
        info.content_hash = content_hash(&payload);
        info.size_bytes = payload.len() as u64;
        info.created_at_unix_ms = now_ms();
        let storage = self.storage.clone();
        let (info, existed) = blocking(move || storage.put_checkpoint(&info, &payload)).await?;
        Ok(Response::new(pb::PutCheckpointResponse {
            info: Some(info),
            existed,
        }))
    }

    type GetCheckpointStream = PieceStream<pb::GetCheckpointChunk>;

    async fn get_checkpoint(
        &self,
        request: Request<pb::GetCheckpointRequest>,
    ) -> Result<Response<Self::GetCheckpointStream>, Status> {
        self.auth.check_read(request.metadata())?;
        let r = request.into_inner();
        check_run_id(&r.run_id)?;
        let storage = self.storage.clone();
        let (run, version) = (r.run_id.clone(), r.version);
        let (info, data) = blocking(move || storage.get_checkpoint(&run, version))
            .await?
            .ok_or_else(|| {
                Status::not_found(match r.version {
                    Some(v) => format!("run `{}` has no checkpoint version {v}", r.run_id),
                    None => format!("run `{}` has no checkpoint", r.run_id),
                })
            })?;
        let head = pb::GetCheckpointChunk {
            part: Some(pb::get_checkpoint_chunk::Part::Info(info)),
        };
        Ok(Response::new(pieces(head, data, |b| {
            pb::GetCheckpointChunk {
                part: Some(pb::get_checkpoint_chunk::Part::Data(b)),
            }
        })))
    }

    async fn list_checkpoints(
        &self,
        request: Request<pb::ListCheckpointsRequest>,
    ) -> Result<Response<pb::ListCheckpointsResponse>, Status> {
        self.auth.check_read(request.metadata())?;
        let run_id = request.into_inner().run_id;
        if !run_id.is_empty() {
            check_run_id(&run_id)?;
        }
        let storage = self.storage.clone();
        let checkpoints = blocking(move || storage.list_checkpoints(&run_id)).await?;
        Ok(Response::new(pb::ListCheckpointsResponse { checkpoints }))
    }

    async fn delete_checkpoints(
        &self,
        request: Request<pb::DeleteCheckpointsRequest>,
    ) -> Result<Response<pb::DeleteCheckpointsResponse>, Status> {
        self.auth.check_write(request.metadata())?;
        let r = request.into_inner();
        check_run_id(&r.run_id)?;
        let storage = self.storage.clone();
        let deleted = blocking(move || storage.delete_checkpoints(&r.run_id, r.version)).await?;
        Ok(Response::new(pb::DeleteCheckpointsResponse {
            deleted: deleted as u32,
        }))
    }
}
