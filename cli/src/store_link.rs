//! A synchronous handle on the demo store for the learner and `pofd up`: demonstrations
//! by id, the newest checkpoint of a run, checkpoint uploads.

use pofd_core::demo::Demonstration;
use pofd_demo_store::client::{self, Client};
use pofd_learner::checkpoint::Checkpoint;
use pofd_proto::v1 as pb;

/// Demonstrations named `store:ID` in a config live in the demo store.
pub const STORE_PREFIX: &str = "store:";

pub struct StoreLink {
    runtime: tokio::runtime::Runtime,
    client: Client,
    pub url: String,
    /// The store's bearer token, for writes to a store that requires one.
    token: Option<String>,
}

impl StoreLink {
    pub fn connect(url: &str) -> anyhow::Result<StoreLink> {
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()?;
        let client = runtime.block_on(client::connect(url))?;
        Ok(StoreLink {
            runtime,
            client,
            url: url.into(),
            token: None,
        })
    }

    /// Writes carry this bearer token.
    pub fn with_token(self, token: Option<String>) -> StoreLink {
        StoreLink { token, ..self }
    }

    /// Connects, retrying while a just-started store comes up.
    pub fn connect_within(url: &str, wait: std::time::Duration) -> anyhow::Result<StoreLink> {
        let deadline = std::time::Instant::now() + wait;
        loop {
            match StoreLink::connect(url) {
                Ok(s) => return Ok(s),
                Err(e) if std::time::Instant::now() > deadline => return Err(e),
                Err(_) => std::thread::sleep(std::time::Duration::from_millis(100)),
            }
        }
    }

    pub fn demo(&mut self, id: &str) -> anyhow::Result<Demonstration> {
        let (_, demo) = self
            .runtime
            .block_on(client::get_demo(&mut self.client, id))
            .map_err(|e| anyhow::anyhow!("demonstration `{id}` from {}: {e}", self.url))?;
        Ok(demo)
    }

    /// Stores a demonstration (idempotent: the same content keeps its id); returns the id.
    pub fn put_demo(&mut self, demo: &Demonstration) -> anyhow::Result<String> {
        let r = self.runtime.block_on(client::put_demo(
            &mut self.client,
            demo,
            self.token.as_deref(),
        ))?;
        Ok(r.info.unwrap_or_default().id)
    }

    /// The run's newest checkpoint, if it has one.
    pub fn newest_checkpoint(&mut self, run: &str) -> anyhow::Result<Option<Checkpoint>> {
        match self
            .runtime
            .block_on(client::get_checkpoint(&mut self.client, run, None))
        {
            Ok((info, data)) => {
                let name = format!("{}:{run}/{}", self.url, info.version);
                Ok(Some(Checkpoint::from_bytes(&data, &name)?))
            }
            Err(pofd_demo_store::Error::Status(s)) if s.code() == tonic::Code::NotFound => Ok(None),
            Err(e) => Err(e.into()),
        }
    }

    /// Uploads a checkpoint under its policy version. One already stored with that version
    /// and the same content is fine; a different one is refused by the store (reported).
    pub fn put_checkpoint(&mut self, run: &str, ckpt: &Checkpoint) -> anyhow::Result<()> {
        let info = pb::CheckpointInfo {
            run_id: run.into(),
            version: ckpt.meta.policy_version,
            env_id: ckpt.meta.config.env.clone(),
            iteration: ckpt.meta.iteration as u64,
            env_steps: ckpt.meta.env_steps,
            recent_returns: ckpt.meta.recent_returns.clone(),
            ..Default::default()
        };
        self.runtime.block_on(client::put_checkpoint(
            &mut self.client,
            info,
            ckpt.to_bytes(),
            self.token.as_deref(),
        ))?;
        Ok(())
    }
}
