//! The store's embedded database (redb, one file under the data directory).
//!
//! Every put is one write transaction committed with redb's default immediate durability, so
//! a put is acknowledged only after it is on disk, and a put torn by a crash is never visible.
//! Demonstrations are content-addressed: the id is the start of the SHA-256 of the encoded
//! `Demonstration`, so re-putting the same content is idempotent.

use std::path::Path;
use std::sync::Arc;

use pofd_proto::convert::content_hash;
use pofd_proto::v1::{CheckpointInfo, DemoInfo};
use prost::Message;
use redb::{Database, ReadableDatabase, ReadableTable, TableDefinition};

use crate::Error;

const DEMO_INFO: TableDefinition<&str, &[u8]> = TableDefinition::new("demo_info");
const DEMO_DATA: TableDefinition<&str, &[u8]> = TableDefinition::new("demo_data");
const CKPT_INFO: TableDefinition<(&str, u64), &[u8]> = TableDefinition::new("checkpoint_info");
const CKPT_DATA: TableDefinition<(&str, u64), &[u8]> = TableDefinition::new("checkpoint_data");

#[derive(Clone)]
pub struct Storage {
    db: Arc<Database>,
    retention: Retention,
}

/// What [`Storage::check`] found.
#[derive(Debug, Default)]
pub struct Checked {
    pub demos: usize,
    pub checkpoints: usize,
    /// One line per damaged item, naming it.
    pub damaged: Vec<String>,
}

/// Which checkpoints of a run are kept as new ones arrive: the newest `keep_newest` (0: every
/// one) and the best, the one with the highest mean recent return (the newest of equals).
#[derive(Clone, Copy, Debug, Default)]
pub struct Retention {
    pub keep_newest: usize,
}

fn db_err(e: impl std::fmt::Display) -> Error {
    Error::Storage(e.to_string())
}

/// `data` when it is what `hash` says it is: a stored byte is verified before it is served.
/// (An empty hash, of an item stored before hashes were kept, cannot be checked.)
pub fn verified(what: &str, hash: &str, data: Vec<u8>) -> Result<Vec<u8>, Error> {
    if hash.is_empty() || content_hash(&data) == hash {
        return Ok(data);
    }
    Err(Error::Corrupt(format!(
        "{what}: its bytes do not match their content hash {hash} (the store's file is \
         damaged); it is not served"
    )))
}

impl Storage {
    /// Opens (or creates) `DIR/store.redb`. A file that is there but empty, or whose tables
    /// cannot be read through, is refused here, not at the first request.
    pub fn open(dir: &Path) -> Result<Storage, Error> {
        std::fs::create_dir_all(dir)
            .map_err(|e| Error::Storage(format!("{}: {e}", dir.display())))?;
        let file = dir.join("store.redb");
        if std::fs::metadata(&file).is_ok_and(|m| m.len() == 0) {
            return Err(Error::Storage(format!(
                "{} is empty (0 bytes), not a store: restore it, or remove it to start an \
                 empty store",
                file.display()
            )));
        }
        let db = Database::create(&file)
            .map_err(|e| Error::Storage(format!("{}: {e}", file.display())))?;
        let mut txn = db.begin_write().map_err(db_err)?;
        txn.set_quick_repair(true);
        txn.open_table(DEMO_INFO).map_err(db_err)?;
        txn.open_table(DEMO_DATA).map_err(db_err)?;
        txn.open_table(CKPT_INFO).map_err(db_err)?;
        txn.open_table(CKPT_DATA).map_err(db_err)?;
        txn.commit().map_err(db_err)?;
        let storage = Storage {
            db: Arc::new(db),
            retention: Retention::default(),
        };
        // Every info row read once: a damaged index fails now, with the file named.
        storage
            .list_demos()
            .and_then(|_| storage.list_checkpoints(""))
            .map_err(|e| Error::Storage(format!("{}: {e}", file.display())))?;
        Ok(storage)
    }

    /// Every stored demonstration and checkpoint read and checked against its content hash
    /// (`pofd demo-store --check`): what was checked, and what is damaged, named.
    pub fn check(&self) -> Result<Checked, Error> {
        let mut checked = Checked::default();
        let mut note = |item: Result<(), Error>| match item {
            Ok(()) => Ok(()),
            Err(Error::Corrupt(why)) => {
                checked.damaged.push(why);
                Ok(())
            }
            Err(e) => Err(e),
        };
        let demos = self.list_demos()?;
        for d in &demos {
            note(self.get_demo(&d.id).map(|_| ()))?;
        }
        let checkpoints = self.list_checkpoints("")?;
        for c in &checkpoints {
            note(self.get_checkpoint(&c.run_id, Some(c.version)).map(|_| ()))?;
        }
        checked.demos = demos.len();
        checked.checkpoints = checkpoints.len();
        Ok(checked)
    }

    /// Checkpoints are pruned by `retention` from the next put of each run on.
    pub fn with_retention(self, retention: Retention) -> Storage {
        Storage { retention, ..self }
    }

    /// A write transaction with quick repair: redb then saves its allocator state and commits
    /// in two phases, so reopening after a crash is nearly instant instead of a walk over the
    /// whole file (seen here: seconds per restart once the file holds a few hundred puts).
    fn write(&self) -> Result<redb::WriteTransaction, Error> {
        let mut txn = self.db.begin_write().map_err(db_err)?;
        txn.set_quick_repair(true);
        Ok(txn)
    }

    /// Stores a demonstration whose info the caller filled (id and hash included); returns the
    /// stored info and whether it was already there.
    pub fn put_demo(&self, info: &DemoInfo, data: &[u8]) -> Result<(DemoInfo, bool), Error> {
        let txn = self.write()?;
        let existing = {
            let infos = txn.open_table(DEMO_INFO).map_err(db_err)?;
            infos
                .get(info.id.as_str())
                .map_err(db_err)?
                .map(|v| DemoInfo::decode(v.value()))
                .transpose()
                .map_err(db_err)?
        };
        if let Some(existing) = existing {
            return Ok((existing, true));
        }
        {
            let mut infos = txn.open_table(DEMO_INFO).map_err(db_err)?;
            infos
                .insert(info.id.as_str(), info.encode_to_vec().as_slice())
                .map_err(db_err)?;
            let mut blobs = txn.open_table(DEMO_DATA).map_err(db_err)?;
            blobs.insert(info.id.as_str(), data).map_err(db_err)?;
        }
        txn.commit().map_err(db_err)?;
        Ok((info.clone(), false))
    }

    pub fn list_demos(&self) -> Result<Vec<DemoInfo>, Error> {
        let txn = self.db.begin_read().map_err(db_err)?;
        let infos = txn.open_table(DEMO_INFO).map_err(db_err)?;
        let mut out = Vec::new();
        for row in infos.iter().map_err(db_err)? {
            let (_, v) = row.map_err(db_err)?;
            out.push(DemoInfo::decode(v.value()).map_err(db_err)?);
        }
        Ok(out)
    }

    pub fn get_demo(&self, id: &str) -> Result<Option<(DemoInfo, Vec<u8>)>, Error> {
        let txn = self.db.begin_read().map_err(db_err)?;
        let infos = txn.open_table(DEMO_INFO).map_err(db_err)?;
        let Some(info) = infos.get(id).map_err(db_err)? else {
            return Ok(None);
        };
        let info = DemoInfo::decode(info.value()).map_err(db_err)?;
        let blobs = txn.open_table(DEMO_DATA).map_err(db_err)?;
        let data = blobs
            .get(id)
            .map_err(db_err)?
            .ok_or_else(|| Error::Storage(format!("demonstration {id} has no data")))?
            .value()
            .to_vec();
        let data = verified(&format!("demonstration {id}"), &info.content_hash, data)?;
        Ok(Some((info, data)))
    }

    pub fn delete_demo(&self, id: &str) -> Result<bool, Error> {
        let txn = self.write()?;
        let deleted = {
            let mut infos = txn.open_table(DEMO_INFO).map_err(db_err)?;
            let mut blobs = txn.open_table(DEMO_DATA).map_err(db_err)?;
            let had = infos.remove(id).map_err(db_err)?.is_some();
            blobs.remove(id).map_err(db_err)?;
            had
        };
        txn.commit().map_err(db_err)?;
        Ok(deleted)
    }

    /// Stores a checkpoint; the same (run, version) with the same content is idempotent, with
    /// other content it is refused (acknowledged data is never overwritten).
    pub fn put_checkpoint(
        &self,
        info: &CheckpointInfo,
        data: &[u8],
    ) -> Result<(CheckpointInfo, bool), Error> {
        let key = (info.run_id.as_str(), info.version);
        let txn = self.write()?;
        let existing = {
            let infos = txn.open_table(CKPT_INFO).map_err(db_err)?;
            infos
                .get(key)
                .map_err(db_err)?
                .map(|v| CheckpointInfo::decode(v.value()))
                .transpose()
                .map_err(db_err)?
        };
        if let Some(existing) = existing {
            if existing.content_hash == info.content_hash {
                return Ok((existing, true));
            }
            return Err(Error::Conflict(format!(
                "run {} already has a different checkpoint version {}",
                info.run_id, info.version
            )));
        }
        {
            let mut infos = txn.open_table(CKPT_INFO).map_err(db_err)?;
            infos
                .insert(key, info.encode_to_vec().as_slice())
                .map_err(db_err)?;
            let mut blobs = txn.open_table(CKPT_DATA).map_err(db_err)?;
            blobs.insert(key, data).map_err(db_err)?;
        }
        let doomed = self.pruned(&txn, &info.run_id)?;
        remove_checkpoints(&txn, &info.run_id, &doomed)?;
        txn.commit().map_err(db_err)?;
        Ok((info.clone(), false))
    }

    /// The versions of `run` that retention no longer keeps.
    fn pruned(&self, txn: &redb::WriteTransaction, run: &str) -> Result<Vec<u64>, Error> {
        let keep = self.retention.keep_newest;
        let infos = txn.open_table(CKPT_INFO).map_err(db_err)?;
        let mut scored = Vec::new();
        for row in infos.range((run, 0)..=(run, u64::MAX)).map_err(db_err)? {
            let (k, v) = row.map_err(db_err)?;
            let info = CheckpointInfo::decode(v.value()).map_err(db_err)?;
            let r = &info.recent_returns;
            let mean = (!r.is_empty()).then(|| r.iter().sum::<f64>() / r.len() as f64);
            scored.push((k.value().1, mean));
        }
        if keep == 0 || scored.len() <= keep {
            return Ok(Vec::new());
        }
        let best = scored
            .iter()
            .filter_map(|&(v, m)| m.map(|m| (v, m)))
            .max_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)))
            .map(|(v, _)| v);
        let newest = scored.len() - keep;
        Ok(scored[..newest]
            .iter()
            .map(|&(v, _)| v)
            .filter(|&v| Some(v) != best)
            .collect())
    }

    /// Deletes one checkpoint of `run`, or every one; returns how many went.
    pub fn delete_checkpoints(&self, run: &str, version: Option<u64>) -> Result<usize, Error> {
        let txn = self.write()?;
        let versions: Vec<u64> = {
            let infos = txn.open_table(CKPT_INFO).map_err(db_err)?;
            let range = match version {
                Some(v) => infos.range((run, v)..=(run, v)),
                None => infos.range((run, 0)..=(run, u64::MAX)),
            };
            range
                .map_err(db_err)?
                .map(|row| row.map(|(k, _)| k.value().1).map_err(db_err))
                .collect::<Result<_, _>>()?
        };
        remove_checkpoints(&txn, run, &versions)?;
        txn.commit().map_err(db_err)?;
        Ok(versions.len())
    }

    /// Checkpoint infos of one run (every run when `run_id` is empty), by run then version.
    pub fn list_checkpoints(&self, run_id: &str) -> Result<Vec<CheckpointInfo>, Error> {
        let txn = self.db.begin_read().map_err(db_err)?;
        let infos = txn.open_table(CKPT_INFO).map_err(db_err)?;
        let mut out = Vec::new();
        let rows = if run_id.is_empty() {
            infos.iter().map_err(db_err)?
        } else {
            infos
                .range((run_id, 0)..=(run_id, u64::MAX))
                .map_err(db_err)?
        };
        for row in rows {
            let (_, v) = row.map_err(db_err)?;
            out.push(CheckpointInfo::decode(v.value()).map_err(db_err)?);
        }
        Ok(out)
    }

    /// A checkpoint by version, or the run's newest.
    pub fn get_checkpoint(
        &self,
        run_id: &str,
        version: Option<u64>,
    ) -> Result<Option<(CheckpointInfo, Vec<u8>)>, Error> {
        let txn = self.db.begin_read().map_err(db_err)?;
        let infos = txn.open_table(CKPT_INFO).map_err(db_err)?;
        let found = match version {
            Some(v) => infos
                .get((run_id, v))
                .map_err(db_err)?
                .map(|i| (v, i.value().to_vec())),
            None => infos
                .range((run_id, 0)..=(run_id, u64::MAX))
                .map_err(db_err)?
                .next_back()
                .transpose()
                .map_err(db_err)?
                .map(|(k, i)| (k.value().1, i.value().to_vec())),
        };
        let Some((v, info)) = found else {
            return Ok(None);
        };
        let info = CheckpointInfo::decode(info.as_slice()).map_err(db_err)?;
        let blobs = txn.open_table(CKPT_DATA).map_err(db_err)?;
        let data = blobs
            .get((run_id, v))
            .map_err(db_err)?
            .ok_or_else(|| Error::Storage(format!("checkpoint {run_id}/{v} has no data")))?
            .value()
            .to_vec();
        let data = verified(
            &format!("checkpoint {run_id} version {v}"),
            &info.content_hash,
            data,
        )?;
        Ok(Some((info, data)))
    }
}

fn remove_checkpoints(
    txn: &redb::WriteTransaction,
    run: &str,
    versions: &[u64],
) -> Result<(), Error> {
    let mut infos = txn.open_table(CKPT_INFO).map_err(db_err)?;
    let mut blobs = txn.open_table(CKPT_DATA).map_err(db_err)?;
    for &v in versions {
        infos.remove((run, v)).map_err(db_err)?;
        blobs.remove((run, v)).map_err(db_err)?;
    }
    Ok(())
}
