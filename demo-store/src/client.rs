//! Client helpers: streaming puts and gets over the generated client. The connection
//! carries the remote's TLS and token, so every call (reads included) is authenticated.

use crate::storage::verified;
use bytes::Bytes;
use pofd_core::demo::Demonstration;
use pofd_proto::remote::{AuthedChannel, Remote};
use pofd_proto::v1 as pb;
use pofd_proto::v1::demo_store_client::DemoStoreClient;
use prost::Message;

use crate::Error;
use crate::server::MAX_MESSAGE_BYTES;
use crate::service::PIECE_BYTES;
use pofd_proto::convert::{demo_from_proto, encode_demo};

pub type Client = DemoStoreClient<AuthedChannel>;

pub async fn connect(store: &Remote) -> Result<Client, Error> {
    let channel = store.connect().await.map_err(|e| match e {
        pofd_proto::Error::Token(m) => Error::Invalid(m),
        e => Error::Transport(e.to_string()),
    })?;
    Ok(DemoStoreClient::new(channel)
        .max_decoding_message_size(MAX_MESSAGE_BYTES)
        .max_encoding_message_size(MAX_MESSAGE_BYTES))
}

fn split(payload: Vec<u8>) -> Vec<Bytes> {
    let b = Bytes::from(payload);
    (0..b.len())
        .step_by(PIECE_BYTES)
        .map(|at| b.slice(at..(at + PIECE_BYTES).min(b.len())))
        .collect()
}

/// Streams a demonstration's encoding in pieces.
pub async fn put_demo(
    client: &mut Client,
    demo: &Demonstration,
) -> Result<pb::PutDemoResponse, Error> {
    put_demo_bytes(client, encode_demo(demo)).await
}

/// Streams an already encoded demonstration (or anything claiming to be one).
pub async fn put_demo_bytes(
    client: &mut Client,
    payload: Vec<u8>,
) -> Result<pb::PutDemoResponse, Error> {
    let pieces: Vec<pb::PutDemoChunk> = split(payload)
        .into_iter()
        .map(|data| pb::PutDemoChunk { data })
        .collect();
    Ok(client
        .put_demo(tokio_stream::iter(pieces))
        .await?
        .into_inner())
}

/// A streamed get: its info message, then the payload pieces.
enum Piece<I> {
    Info(I),
    Data(Bytes),
}

async fn assemble<C, I>(
    mut stream: tonic::Streaming<C>,
    what: &str,
    piece: fn(C) -> Option<Piece<I>>,
) -> Result<(I, Vec<u8>), Error> {
    let mut info = None;
    let mut payload = Vec::new();
    while let Some(chunk) = stream.message().await? {
        match piece(chunk) {
            Some(Piece::Info(i)) => info = Some(i),
            Some(Piece::Data(d)) => payload.extend_from_slice(&d),
            None => {}
        }
    }
    let info = info.ok_or_else(|| Error::Transport(format!("{what} sent no info")))?;
    Ok((info, payload))
}

pub async fn get_demo(
    client: &mut Client,
    id: &str,
) -> Result<(pb::DemoInfo, Demonstration), Error> {
    use pb::get_demo_chunk::Part;
    let stream = client
        .get_demo(pb::GetDemoRequest { id: id.into() })
        .await?
        .into_inner();
    let (info, payload) = assemble(stream, "GetDemo", |c| match c.part? {
        Part::Info(i) => Some(Piece::Info(i)),
        Part::Data(d) => Some(Piece::Data(d)),
    })
    .await?;
    let payload = verified(&format!("demonstration {id}"), &info.content_hash, payload)?;
    let demo = pb::Demonstration::decode(payload.as_slice())
        .map_err(|e| Error::Transport(format!("GetDemo payload: {e}")))?;
    Ok((info, demo_from_proto(demo)))
}

pub async fn put_checkpoint(
    client: &mut Client,
    info: pb::CheckpointInfo,
    payload: Vec<u8>,
) -> Result<pb::PutCheckpointResponse, Error> {
    use pb::put_checkpoint_chunk::Part;
    let mut msgs = vec![pb::PutCheckpointChunk {
        part: Some(Part::Info(info)),
    }];
    msgs.extend(split(payload).into_iter().map(|d| pb::PutCheckpointChunk {
        part: Some(Part::Data(d)),
    }));
    Ok(client
        .put_checkpoint(tokio_stream::iter(msgs))
        .await?
        .into_inner())
}

pub async fn get_checkpoint(
    client: &mut Client,
    run_id: &str,
    version: Option<u64>,
) -> Result<(pb::CheckpointInfo, Vec<u8>), Error> {
    use pb::get_checkpoint_chunk::Part;
    let req = pb::GetCheckpointRequest {
        run_id: run_id.into(),
        version,
    };
    let stream = client.get_checkpoint(req).await?.into_inner();
    let (info, payload) = assemble(stream, "GetCheckpoint", |c| match c.part? {
        Part::Info(i) => Some(Piece::Info(i)),
        Part::Data(d) => Some(Piece::Data(d)),
    })
    .await?;
    let what = format!("checkpoint {} version {}", info.run_id, info.version);
    let payload = verified(&what, &info.content_hash, payload)?;
    Ok((info, payload))
}

pub async fn delete_demo(client: &mut Client, id: &str) -> Result<bool, Error> {
    Ok(client
        .delete_demo(pb::DeleteDemoRequest { id: id.into() })
        .await?
        .into_inner()
        .deleted)
}

/// Deletes a run's checkpoint `version`, or every one of the run; returns how many went.
pub async fn delete_checkpoints(
    client: &mut Client,
    run_id: &str,
    version: Option<u64>,
) -> Result<u32, Error> {
    let req = pb::DeleteCheckpointsRequest {
        run_id: run_id.into(),
        version,
    };
    Ok(client.delete_checkpoints(req).await?.into_inner().deleted)
}
