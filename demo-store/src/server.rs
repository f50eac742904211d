//! Serving: the DemoStore service plus gRPC health and reflection on one listener (TLS when
//! given one), with a graceful shutdown that lets in-flight requests (writes included)
//! finish.

use std::future::Future;
use std::path::Path;

use pofd_proto::v1::demo_store_server::DemoStoreServer;
use tokio::net::TcpListener;

use crate::Error;
use crate::service::{DemoStoreService, UploadBudget};
use crate::storage::Storage;
pub use pofd_proto::auth::Guard;

/// Largest gRPC message accepted or sent (payloads stream in 1 MiB pieces below it).
pub const MAX_MESSAGE_BYTES: usize = 8 << 20;

/// Serves the store in `data_dir` on `listener` until `shutdown` resolves (every checkpoint
/// kept, the default upload budget).
pub async fn serve(
    listener: TcpListener,
    data_dir: &Path,
    guard: Guard,
    shutdown: impl Future<Output = ()> + Send,
) -> Result<(), Error> {
    let storage = open(data_dir).await?;
    serve_storage(listener, storage, guard, UploadBudget::default(), shutdown).await
}

/// Opens the store's database under `data_dir` (off the async threads; a database library
/// that panics on a damaged file is an error here, not a crash).
pub async fn open(data_dir: &Path) -> Result<Storage, Error> {
    let dir = data_dir.to_path_buf();
    tokio::task::spawn_blocking(move || Storage::open(&dir))
        .await
        .map_err(|e| Error::Storage(format!("{}: {e}", data_dir.display())))?
}

/// Serves an opened store until `shutdown`.
pub async fn serve_storage(
    listener: TcpListener,
    storage: Storage,
    guard: Guard,
    uploads: UploadBudget,
    shutdown: impl Future<Output = ()> + Send,
) -> Result<(), Error> {
    let (health, health_service) = tonic_health::server::health_reporter();
    health
        .set_serving::<DemoStoreServer<DemoStoreService>>()
        .await;
    let reflection = tonic_reflection::server::Builder::configure()
        .register_encoded_file_descriptor_set(pofd_proto::v1::FILE_DESCRIPTOR_SET)
        .build_v1()
        .map_err(|e| Error::Storage(format!("reflection: {e}")))?;
    let store = DemoStoreServer::new(DemoStoreService::new(storage, guard.auth, uploads))
        .max_decoding_message_size(MAX_MESSAGE_BYTES)
        .max_encoding_message_size(MAX_MESSAGE_BYTES);
    pofd_proto::tls::server(guard.tls.as_ref())
        .map_err(|e| Error::Invalid(e.to_string()))?
        .add_service(health_service)
        .add_service(reflection)
        .add_service(store)
        // Without TCP_NODELAY, Nagle's algorithm against delayed ACKs stalls each streamed
        // response ~40 ms (seen here: 20 small gets took 0.8 s).
        .serve_with_incoming_shutdown(
            tonic::transport::server::TcpIncoming::from(listener).with_nodelay(Some(true)),
            shutdown,
        )
        .await
        .map_err(|e| Error::Transport(e.to_string()))
}
