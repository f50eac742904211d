//! The demo store as the run's checkpoint store: a run's checkpoints go to it under their
//! policy version, and a restarted learner resumes from its newest usable one. A store that
//! is down (or too busy) does not stop training: the checkpoint is kept locally
//! (latest.ckpt), the next one is offered at the next cadence, and the last one is retried
//! at the end ([`StoreCheckpoints::flush`]).

use std::time::{Duration, Instant};

use pofd_demo_store::blocking::BlockingClient;
use pofd_learner::checkpoint::Checkpoint;
use pofd_learner::run::CheckpointStore;
use pofd_proto::v1 as pb;

/// The checkpoints of run `run` in a demo store.
pub struct StoreCheckpoints<'a> {
    pub store: &'a mut BlockingClient,
    pub run: &'a str,
    /// The newest checkpoint the store did not take while it was out, if any.
    pub unsent: Option<Checkpoint>,
}

/// Whether a failed upload is the store being away (retry later), not a refusal.
fn is_outage(e: &pofd_demo_store::Error) -> bool {
    use tonic::Code;
    match e {
        pofd_demo_store::Error::Transport(_) => true,
        pofd_demo_store::Error::Status(s) => matches!(
            s.code(),
            Code::Unavailable | Code::ResourceExhausted | Code::DeadlineExceeded | Code::Cancelled
        ),
        _ => false,
    }
}

impl<'a> StoreCheckpoints<'a> {
    pub fn new(store: &'a mut BlockingClient, run: &'a str) -> StoreCheckpoints<'a> {
        StoreCheckpoints {
            store,
            run,
            unsent: None,
        }
    }

    /// Uploads `ckpt`; a store that is out is reported and the checkpoint kept for later.
    fn upload(&mut self, ckpt: &Checkpoint) -> Result<(), pofd_demo_store::Error> {
        let info = pb::CheckpointInfo {
            run_id: self.run.into(),
            version: ckpt.meta.policy_version,
            env_id: ckpt.meta.config.env.clone(),
            iteration: ckpt.meta.iteration as u64,
            env_steps: ckpt.meta.env_steps,
            recent_returns: ckpt.meta.recent_returns.clone(),
            ..Default::default()
        };
        match self.store.put_checkpoint(info, ckpt.to_bytes()) {
            Ok(()) => {
                if self.unsent.take().is_some() {
                    eprintln!(
                        "learner: the store at {} takes checkpoints again (version {})",
                        self.store.url, ckpt.meta.policy_version
                    );
                }
                Ok(())
            }
            Err(e) if is_outage(&e) => {
                if self.unsent.is_none() {
                    eprintln!(
                        "learner: warning: the store at {} did not take checkpoint version {} ({e}); \
                         training goes on, latest.ckpt has it, and the next checkpoint is \
                         offered again",
                        self.store.url, ckpt.meta.policy_version
                    );
                }
                self.unsent = Some(ckpt.clone());
                Ok(())
            }
            Err(e) => Err(e),
        }
    }

    /// Retries the checkpoint the store did not take, for up to `patience` or until
    /// `stopped()` (a learner told to stop, or whose parent is gone, does not linger); says
    /// so when it still cannot (the run's directory has it).
    pub fn flush(&mut self, patience: Duration, stopped: &dyn Fn() -> bool) -> anyhow::Result<()> {
        let deadline = Instant::now() + patience;
        while let Some(ckpt) = self.unsent.clone() {
            if Instant::now() > deadline || stopped() {
                eprintln!(
                    "learner: warning: the store at {} never took checkpoint version {}; it is \
                     in the run directory (latest.ckpt, final.ckpt)",
                    self.store.url, ckpt.meta.policy_version
                );
                break;
            }
            std::thread::sleep(Duration::from_secs(1));
            self.upload(&ckpt)?;
        }
        Ok(())
    }

    /// The run's checkpoint `version` (or its newest) there, read and checked.
    pub fn checkpoint(&mut self, version: Option<u64>) -> anyhow::Result<Option<Checkpoint>> {
        let Some((info, data)) = self.store.checkpoint(self.run, version)? else {
            return Ok(None);
        };
        let name = format!("{}:{}/{}", self.store.url, self.run, info.version);
        Ok(Some(Checkpoint::from_bytes(&data, &name)?))
    }
}

impl CheckpointStore for StoreCheckpoints<'_> {
    fn versions(&mut self) -> Result<Vec<u64>, pofd_learner::Error> {
        self.store
            .checkpoint_versions(self.run)
            .map_err(pofd_learner::Error::hook)
    }

    fn get(&mut self, version: u64) -> Result<Checkpoint, pofd_learner::Error> {
        self.checkpoint(Some(version))
            .map_err(pofd_learner::Error::hook)?
            .ok_or_else(|| {
                pofd_learner::Error::hook(format!("version {version} is gone from the store"))
            })
    }

    fn put(&mut self, ckpt: &Checkpoint) -> Result<(), pofd_learner::Error> {
        self.upload(ckpt).map_err(pofd_learner::Error::hook)
    }
}
