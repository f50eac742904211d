//! `DIR/best.ckpt`: the best policy of a run so far, by the mean dense return of the recent
//! training episodes at checkpoint time (SB3's best model, without a separate evaluation).
//! PPO sometimes slips late in a run; the run keeps its best policy beside the final one.

use std::path::{Path, PathBuf};

use crate::Error;
use crate::checkpoint::Checkpoint;

/// Fewer recent episodes than this say too little about a policy to call it the best.
const MIN_EPISODES: usize = 20;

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
    pub fn fresh(dir: &Path) -> Result<Best, Error> {
        let path = dir.join("best.ckpt");
        match std::fs::remove_file(&path) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                return Err(Error::Io {
                    path: path.display().to_string(),
                    what: "cannot remove".into(),
                    reason: e.to_string(),
                });
            }
            _ => {}
        }
        Ok(Best {
            path,
            mean_return: f64::NEG_INFINITY,
        })
    }

    /// Keeps `ckpt` as best.ckpt when its recent episodes did better than the best so far.
    pub fn offer(&mut self, ckpt: &Checkpoint) -> Result<(), Error> {
        if let Some(m) = mean_return(ckpt).filter(|&m| m > self.mean_return) {
            ckpt.save(&self.path)?;
            self.mean_return = m;
        }
        Ok(())
    }
}
