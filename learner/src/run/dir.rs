//! The run directory: one run's files, held by one process at a time.
//!
//! `DIR/run.lock` is an advisory lock the OS drops when the process ends, however it ends:
//! two processes on one directory (two `pofd reproduce` over the same env, a resume started
//! twice) would interleave their metrics and checkpoints. `DIR/run-id` names the
//! distributed run the directory belongs to, so a learner of another run id does not carry
//! its checkpoints on under its own name.

use std::fs::File;
use std::path::{Path, PathBuf};

use crate::Error;

/// In a run directory, the id of the run whose checkpoints and metrics it holds.
const RUN_ID_FILE: &str = "run-id";

pub(super) fn io(path: &Path, what: &str, e: std::io::Error) -> Error {
    Error::Io {
        path: path.display().to_string(),
        what: what.into(),
        reason: e.to_string(),
    }
}

/// A run directory, locked for as long as this value lives.
pub struct RunDir {
    path: PathBuf,
    _lock: File,
}

impl RunDir {
    /// Creates `path` when missing and takes its lock; [`Error::RunInUse`] when another
    /// process holds it.
    pub fn lock(path: &Path) -> Result<RunDir, Error> {
        std::fs::create_dir_all(path).map_err(|e| io(path, "cannot create", e))?;
        let lock_path = path.join("run.lock");
        let file = File::create(&lock_path).map_err(|e| io(&lock_path, "cannot create", e))?;
        match file.try_lock() {
            Ok(()) => Ok(RunDir {
                path: path.to_path_buf(),
                _lock: file,
            }),
            Err(std::fs::TryLockError::WouldBlock) => Err(Error::RunInUse {
                dir: path.display().to_string(),
                lock: lock_path.display().to_string(),
            }),
            Err(std::fs::TryLockError::Error(e)) => Err(io(&lock_path, "cannot lock", e)),
        }
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn join(&self, file: &str) -> PathBuf {
        self.path.join(file)
    }

    /// Writes `DIR/file` in full (a temporary file renamed over it).
    pub fn write(&self, file: &str, contents: &[u8]) -> Result<(), Error> {
        let path = self.join(file);
        pofd_core::file::write_atomically(&path, contents).map_err(|e| io(&path, "cannot write", e))
    }

    /// Claims the directory for distributed run `run`; refused when it is another run's.
    pub fn claim(&self, run: &str) -> Result<(), Error> {
        check_owner(&self.path, run)?;
        self.write(RUN_ID_FILE, run.as_bytes())
    }

    /// A resumed run's metrics keep the rows up to its checkpoint: the iterations after it
    /// are trained again.
    pub fn truncate_metrics(&self, iteration: usize) -> Result<(), Error> {
        let path = self.join(super::METRICS);
        let Ok(text) = std::fs::read_to_string(&path) else {
            return Ok(());
        };
        let kept: String = text
            .lines()
            .filter(|line| {
                serde_json::from_str::<serde_json::Value>(line)
                    .ok()
                    .and_then(|v| v["iteration"].as_u64())
                    .is_some_and(|i| i as usize <= iteration)
            })
            .map(|line| format!("{line}\n"))
            .collect();
        self.write(super::METRICS, kept.as_bytes())
    }
}

/// The distributed run `dir` belongs to (none before a learner has trained there).
pub fn owner(dir: &Path) -> Result<Option<String>, Error> {
    let file = dir.join(RUN_ID_FILE);
    match std::fs::read_to_string(&file) {
        Ok(id) => Ok(Some(id.trim().to_string())),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(io(&file, "cannot read", e)),
    }
}

/// Refuses `dir` for `run` when it is another run's directory.
pub fn check_owner(dir: &Path, run: &str) -> Result<(), Error> {
    match owner(dir)? {
        Some(owner) if owner != run => Err(Error::RunDir(format!(
            "{} is the directory of run {owner} (its checkpoints and metrics): give --run \
             {owner} to carry that run on, or another --out for run {run}",
            dir.display()
        ))),
        _ => Ok(()),
    }
}
