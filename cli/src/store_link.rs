//! The demo store as the run's checkpoint store: a run's checkpoints go to it under their
//! policy version, and a restarted learner resumes from its newest one.

use pofd_demo_store::blocking::BlockingClient;
use pofd_learner::checkpoint::Checkpoint;
use pofd_learner::run::CheckpointStore;
use pofd_proto::v1 as pb;

/// The checkpoints of run `run` in a demo store.
pub struct StoreCheckpoints<'a> {
    pub store: &'a mut BlockingClient,
    pub run: &'a str,
}

impl StoreCheckpoints<'_> {
    /// The run's newest checkpoint there, read and checked.
    pub fn newest_checkpoint(&mut self) -> anyhow::Result<Option<Checkpoint>> {
        let Some((info, data)) = self.store.newest_checkpoint(self.run)? else {
            return Ok(None);
        };
        let name = format!("{}:{}/{}", self.store.url, self.run, info.version);
        Ok(Some(Checkpoint::from_bytes(&data, &name)?))
    }
}

impl CheckpointStore for StoreCheckpoints<'_> {
    fn newest(&mut self) -> Result<Option<Checkpoint>, pofd_learner::Error> {
        self.newest_checkpoint().map_err(pofd_learner::Error::hook)
    }

    fn put(&mut self, ckpt: &Checkpoint) -> Result<(), pofd_learner::Error> {
        let info = pb::CheckpointInfo {
            run_id: self.run.into(),
            version: ckpt.meta.policy_version,
            env_id: ckpt.meta.config.env.clone(),
            iteration: ckpt.meta.iteration as u64,
            env_steps: ckpt.meta.env_steps,
            recent_returns: ckpt.meta.recent_returns.clone(),
            ..Default::default()
        };
        self.store
            .put_checkpoint(info, ckpt.to_bytes())
            .map_err(pofd_learner::Error::hook)
    }
}
