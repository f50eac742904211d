//! `DIR/best.ckpt`: the best policy of a run so far, by the mean dense return of the recent
//! training episodes at checkpoint time (SB3's best model, without a separate evaluation).
//! PPO sometimes slips late in a run; the run keeps its best policy beside the final one.

use std::path::{Path, PathBuf};

use pofd_learner::checkpoint::Checkpoint;

/// Fewer recent episodes than this say too little about a policy to call it the best.
const MIN_EPISODES: usize = 20;

/// How often `pofd train` offers its policy, in iterations (`pofd up` offers each of its
/// store checkpoints, every `checkpoint_every`, 10 by default there too).
pub const OFFER_EVERY: usize = 10;

fn mean_return(ckpt: &Checkpoint) -> Option<f64> {
    let r = &ckpt.meta.recent_returns;
    (r.len() >= MIN_EPISODES).then(|| r.iter().sum::<f64>() / r.len() as f64)
}

pub struct Best {
    path: PathBuf,
    mean_return: f64,
}

impl Best {
    /// Continues from the run's best.ckpt when it has one (a resumed run).
    pub fn open(dir: &Path) -> Best {
        let path = dir.join("best.ckpt");
        let mean_return = Checkpoint::load(&path)
            .ok()
            .and_then(|c| mean_return(&c))
            .unwrap_or(f64::NEG_INFINITY);
        Best { path, mean_return }
    }

    /// A new run: an earlier run's best.ckpt in the directory is not this run's.
    pub fn fresh(dir: &Path) -> anyhow::Result<Best> {
        let path = dir.join("best.ckpt");
        match std::fs::remove_file(&path) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                return Err(
                    anyhow::Error::new(e).context(format!("cannot remove {}", path.display()))
                );
            }
            _ => {}
        }
        Ok(Best {
            path,
            mean_return: f64::NEG_INFINITY,
        })
    }

    pub fn offer(&mut self, ckpt: &Checkpoint) -> anyhow::Result<()> {
        if let Some(m) = mean_return(ckpt).filter(|&m| m > self.mean_return) {
            ckpt.save(&self.path)?;
            self.mean_return = m;
        }
        Ok(())
    }
}
