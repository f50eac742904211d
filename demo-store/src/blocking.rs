//! A blocking handle on the demo store, for callers without an async runtime of their own
//! (the learner process, `pofd up`, `pofd serve`): demonstrations by id, a run's newest
//! checkpoint, checkpoint uploads. It owns a single-threaded runtime.

use pofd_core::demo::Demonstration;
use pofd_proto::v1 as pb;

use crate::Error;
use crate::client::{self, Client};
use pofd_proto::remote::Remote;

pub struct BlockingClient {
    runtime: tokio::runtime::Runtime,
    client: Client,
    pub url: String,
}

impl BlockingClient {
    pub fn connect(store: &Remote) -> Result<BlockingClient, Error> {
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .map_err(|e| Error::Transport(e.to_string()))?;
        let client = runtime.block_on(client::connect(store))?;
        Ok(BlockingClient {
            runtime,
            client,
            url: store.url.clone(),
        })
    }

    /// Connects, retrying while a just-started store comes up.
    pub fn connect_within(
        store: &Remote,
        wait: std::time::Duration,
    ) -> Result<BlockingClient, Error> {
        let deadline = std::time::Instant::now() + wait;
        loop {
            match BlockingClient::connect(store) {
                Ok(s) => return Ok(s),
                Err(e) if std::time::Instant::now() > deadline => return Err(e),
                Err(_) => std::thread::sleep(std::time::Duration::from_millis(100)),
            }
        }
    }

    pub fn demo(&mut self, id: &str) -> Result<Demonstration, Error> {
        let (_, demo) = self
            .runtime
            .block_on(client::get_demo(&mut self.client, id))
            .map_err(|e| {
                Error::Transport(format!("demonstration `{id}` from {}: {e}", self.url))
            })?;
        Ok(demo)
    }

    /// Stores a demonstration (idempotent: the same content keeps its id); returns the id.
    pub fn put_demo(&mut self, demo: &Demonstration) -> Result<String, Error> {
        let r = self
            .runtime
            .block_on(client::put_demo(&mut self.client, demo))?;
        Ok(r.info.unwrap_or_default().id)
    }

    /// The run's checkpoint `version`, or its newest (its info and payload), if it has one.
    pub fn checkpoint(
        &mut self,
        run: &str,
        version: Option<u64>,
    ) -> Result<Option<(pb::CheckpointInfo, Vec<u8>)>, Error> {
        match self
            .runtime
            .block_on(client::get_checkpoint(&mut self.client, run, version))
        {
            Ok(found) => Ok(Some(found)),
            Err(Error::Status(s)) if s.code() == tonic::Code::NotFound => Ok(None),
            Err(e) => Err(e),
        }
    }

    /// The versions of the run's checkpoints, newest first.
    pub fn checkpoint_versions(&mut self, run: &str) -> Result<Vec<u64>, Error> {
        let req = pb::ListCheckpointsRequest { run_id: run.into() };
        let listed = self
            .runtime
            .block_on(self.client.list_checkpoints(req))?
            .into_inner()
            .checkpoints;
        Ok(listed.iter().rev().map(|c| c.version).collect())
    }

    /// Uploads a checkpoint. One already stored with that run and version and the same
    /// content is fine; a different one is refused by the store (reported).
    pub fn put_checkpoint(
        &mut self,
        info: pb::CheckpointInfo,
        payload: Vec<u8>,
    ) -> Result<(), Error> {
        self.runtime
            .block_on(client::put_checkpoint(&mut self.client, info, payload))?;
        Ok(())
    }
}
