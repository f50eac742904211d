//! What one chunk costs each transport (`pofd bench up`): send then receive in one thread,
//! so the CPU cost shows without a wake-up; over gRPC, one hop through the learner's
//! ActorService on loopback.

use std::time::{Duration, Instant};

use pofd_proto::remote::Remote;
use pofd_proto::tls::{ServerTls, TlsDir};

use crate::{ChunkRx, ChunkTx, Error};

/// us per chunk and MB/s of sending then receiving `n` chunks of `bytes` bytes.
pub fn round_trip(
    tx: &mut dyn ChunkTx,
    rx: &mut dyn ChunkRx,
    bytes: usize,
    n: usize,
) -> Result<(f64, f64), Error> {
    let payload: Vec<u8> = (0..bytes).map(|i| i as u8).collect();
    // Until the subscriber is connected, iceoryx2 drops samples.
    let deadline = Instant::now() + Duration::from_secs(5);
    while tx.send(&payload)? == 0 {
        if Instant::now() >= deadline {
            return Err(Error::Disconnected("chunk"));
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    rx.recv(Duration::from_millis(100), &mut |_| {})?;
    let mut received = 0usize;
    let start = Instant::now();
    for _ in 0..n {
        tx.send(&payload)?;
        rx.recv(Duration::from_millis(100), &mut |b| {
            received += usize::from(b.len() == bytes);
        })?;
    }
    let s = start.elapsed().as_secs_f64();
    if received != n {
        return Err(Error::Lost { sent: n, received });
    }
    Ok((1e6 * s / n as f64, (bytes * n) as f64 / s / 1e6))
}

/// TLS for [`grpc_round_trip`]: the server's, and the client's directory.
pub struct LoopbackTls<'a> {
    pub server: &'a ServerTls,
    pub client: &'a TlsDir,
}

/// [`round_trip`] through a learner's ActorService on loopback, over TLS when given.
pub fn grpc_round_trip(
    run: &str,
    bytes: usize,
    n: usize,
    tls: Option<LoopbackTls>,
) -> Result<(f64, f64), Error> {
    let server = |e: std::io::Error| Error::Grpc {
        what: "loopback server",
        detail: e.to_string(),
    };
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .map_err(server)?;
    let (service, mut rx, _weights) = crate::grpc::actor_service(run, Default::default(), 16);
    let listener = runtime
        .block_on(tokio::net::TcpListener::bind("127.0.0.1:0"))
        .map_err(server)?;
    let scheme = if tls.is_some() { "https" } else { "http" };
    let url = format!("{scheme}://{}", listener.local_addr().map_err(server)?);
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let tls_error = |e: pofd_proto::Error| Error::Grpc {
        what: "TLS",
        detail: e.to_string(),
    };
    runtime.spawn(
        pofd_proto::tls::server(tls.as_ref().map(|t| t.server))
            .map_err(tls_error)?
            .add_service(service)
            .serve_with_incoming_shutdown(
                tonic::transport::server::TcpIncoming::from(listener).with_nodelay(Some(true)),
                async {
                    let _ = stopped.await;
                },
            ),
    );
    let learner = Remote::new(url).with_tls(tls.map(|t| t.client.clone()));
    let mut tx = crate::grpc::GrpcChunkTx::connect(&learner)?;
    let cost = round_trip(&mut tx, &mut rx, bytes, n);
    drop(tx);
    let _ = stop.send(());
    runtime.shutdown_background();
    cost
}
