//! Which checkpoint a run carries on from: the newest that loads and fits, the store's
//! (newest first) before `DIR/latest.ckpt`. A checkpoint that cannot be used (damaged bytes,
//! another network shape, a version other than the one it is stored under, another run's
//! settings or demonstration) is skipped with a warning, so one bad checkpoint never stops
//! a run. When none can be used, the run is refused: for another run's settings with what
//! differs (the user changed them), else with every checkpoint skipped and why.

use pofd_core::demo::Demonstration;

use super::{CheckpointStore, RunDir};
use crate::checkpoint::Checkpoint;
use crate::{Error, Learner, TrainParams};

/// The learner resumed from the newest usable checkpoint; `None` when there is none at all.
/// `same_run` says what makes a checkpoint another run's.
pub fn newest_usable(
    dir: &RunDir,
    store: Option<&mut dyn CheckpointStore>,
    params: &TrainParams,
    demos: Option<&Demonstration>,
    same_run: &dyn Fn(&Checkpoint) -> Result<(), Error>,
) -> Result<Option<Learner>, Error> {
    let mut skipped = Vec::new();
    let mut another_run = None;
    let mut attempt = |name: String, loaded: Result<Checkpoint, Error>| {
        let unusable = match loaded.and_then(|ckpt| same_run(&ckpt).map(|()| ckpt)) {
            Ok(ckpt) => match Learner::resume(params.clone(), &ckpt, demos) {
                Ok(learner) => return Some(learner),
                Err(e) => e,
            },
            Err(e @ Error::Refused(_)) => {
                let text = e.to_string();
                another_run.get_or_insert(e);
                Error::Refused(text)
            }
            Err(e) => e,
        };
        eprintln!("warning: skipping checkpoint {name}: {unusable}");
        skipped.push(name);
        None
    };
    if let Some(store) = store {
        for version in store.versions()? {
            let loaded = store.get(version).and_then(|ckpt| {
                let own = ckpt.meta.policy_version;
                if own == version {
                    Ok(ckpt)
                } else {
                    Err(Error::Hook(format!(
                        "it holds policy version {own}, not the version it is stored under"
                    )))
                }
            });
            if let Some(l) = attempt(format!("version {version} in the store"), loaded) {
                return Ok(Some(l));
            }
        }
    }
    let latest = dir.join("latest.ckpt");
    if latest.exists() {
        let name = latest.display().to_string();
        if let Some(l) = attempt(name, Checkpoint::load(&latest)) {
            return Ok(Some(l));
        }
    }
    if skipped.is_empty() {
        return Ok(None);
    }
    if let Some(refusal) = another_run {
        return Err(refusal);
    }
    Err(Error::Refused(format!(
        "no checkpoint of this run can be resumed ({} skipped: {}); remove them to start \
         over (`pofd checkpoints rm --run RUN --all`, and DIR/latest.ckpt)",
        skipped.len(),
        skipped.join(", ")
    )))
}
