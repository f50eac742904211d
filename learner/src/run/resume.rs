//! Which checkpoint a run carries on from: the newest that loads and fits, the store's
//! (newest first) before `DIR/latest.ckpt`. A checkpoint that cannot be used (damaged bytes,
//! another network shape, a version other than the one it is stored under) is skipped with a
//! warning, so one bad checkpoint never stops a run; one of another run (other settings,
//! another demonstration) is refused, since carrying on from an older one would hide it.

use pofd_core::demo::Demonstration;

use super::{CheckpointStore, RunDir};
use crate::checkpoint::Checkpoint;
use crate::{Error, Learner, TrainParams};

/// The learner resumed from the newest usable checkpoint; `None` when there is none at all.
/// `same_run` refuses a checkpoint of another run.
pub fn newest_usable(
    dir: &RunDir,
    store: Option<&mut dyn CheckpointStore>,
    params: &TrainParams,
    demos: Option<&Demonstration>,
    same_run: &dyn Fn(&Checkpoint) -> Result<(), Error>,
) -> Result<Option<Learner>, Error> {
    let mut skipped = Vec::new();
    let mut attempt = |name: String, loaded: Result<Checkpoint, Error>| {
        let unusable = match loaded {
            Ok(ckpt) => {
                same_run(&ckpt)?; // another run's: refused, not skipped
                match Learner::resume(params.clone(), &ckpt, demos) {
                    Ok(learner) => return Ok(Some(learner)),
                    Err(e) => e,
                }
            }
            Err(e) => e,
        };
        eprintln!("warning: skipping checkpoint {name}: {unusable}");
        skipped.push(name);
        Ok::<_, Error>(None)
    };
    if let Some(store) = store {
        for version in store.versions()? {
            let loaded = store.get(version).and_then(|ckpt| {
                let own = ckpt.meta.policy_version;
                if own == version {
                    Ok(ckpt)
                } else {
                    Err(Error::Refused(format!(
                        "it holds policy version {own}, not the version it is stored under"
                    )))
                }
            });
            if let Some(r) = attempt(format!("version {version} in the store"), loaded)? {
                return Ok(Some(r));
            }
        }
    }
    let latest = dir.join("latest.ckpt");
    if latest.exists() {
        let name = latest.display().to_string();
        if let Some(r) = attempt(name, Checkpoint::load(&latest))? {
            return Ok(Some(r));
        }
    }
    if skipped.is_empty() {
        return Ok(None);
    }
    Err(Error::Refused(format!(
        "no checkpoint of this run can be resumed ({} skipped: {}); remove them to start \
         over (`pofd checkpoints rm --run RUN --all`, and DIR/latest.ckpt)",
        skipped.len(),
        skipped.join(", ")
    )))
}
